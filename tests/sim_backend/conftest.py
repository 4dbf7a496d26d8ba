"""Fixtures of the simulated-bench tests.

``make_rig`` builds a seeded :class:`SimBench` with its raw ``ziDAQServer``-shaped connection
(the device connected) and a few helpers that write nodes the way a script on the real data
server would; ``tk`` puts the real zhinst-toolkit on top of such a bench.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from zhinst.toolkit import Session

from sim_backend import ElectrodeDrive, HF2Noise, SimBench, SimHF2Connection, TaborStage
from sim_backend._gyro import GyroModel
from sim_backend._gyro_params import GyroParams


@dataclass
class Rig:
    """A simulated bench and its connected raw connection."""

    bench: SimBench
    conn: SimHF2Connection

    def path(self, rel: str) -> str:
        """Absolute node path of a device-relative one."""
        return f"/{self.bench.hf2_serial}/{rel}"

    def set(self, rel: str, value: Any) -> None:
        """Write one node."""
        self.conn.set(self.path(rel), value)

    def get(self, rel: str) -> float:
        """Read one node as a double."""
        return self.conn.getDouble(self.path(rel))

    def die(self, device_id: str = "cantilever-1") -> GyroModel:
        """The die model the bench simulates (at the die's present temperature)."""
        return self.bench.dies[device_id].model

    def params(self, device_id: str = "cantilever-1") -> GyroParams:
        """The parameters of that die (mass, modes, electrodes) at its present temperature."""
        return self.bench.dies[device_id].params

    def drive(
        self,
        output: int = 0,
        *,
        vdc_die_v: float,
        vac_die_pk_v: float,
        range_v: float = 1.0,
        on: bool = True,
    ) -> None:
        """Set signal output ``output`` so that the die sees ``Vdc + Vac cos ωt`` after the
        Tabor stage (offset and amplitude are fractions of the range, mixer channel 6 + n)."""
        g = self.bench.tabor.gain_v_per_v
        ch = 6 + output
        self.conn.set(
            [
                (self.path(f"sigouts/{output}/range"), range_v),
                (self.path(f"sigouts/{output}/offset"), vdc_die_v / (g * range_v)),
                (self.path(f"sigouts/{output}/amplitudes/{ch}"), vac_die_pk_v / (g * range_v)),
                (self.path(f"sigouts/{output}/enables/{ch}"), 1),
                (self.path(f"sigouts/{output}/on"), int(on)),
            ]
        )

    def demod(
        self,
        d: int = 0,
        *,
        tc_s: float,
        order: int,
        rate_hz: float,
        input: int = 0,
        osc: int = 0,
        harmonic: int = 1,
    ) -> None:
        """Configure and enable demodulator ``d``."""
        self.conn.set(
            [
                (self.path(f"demods/{d}/adcselect"), input),
                (self.path(f"demods/{d}/oscselect"), osc),
                (self.path(f"demods/{d}/harmonic"), harmonic),
                (self.path(f"demods/{d}/order"), order),
                (self.path(f"demods/{d}/timeconstant"), tc_s),
                (self.path(f"demods/{d}/rate"), rate_hz),
                (self.path(f"demods/{d}/enable"), 1),
            ]
        )

    def stream(self, d: int, duration_s: float) -> dict[str, np.ndarray]:
        """Subscribe demodulator ``d``, poll ``duration_s`` of bench time, unsubscribe."""
        node = self.path(f"demods/{d}/sample")
        self.conn.subscribe(node)
        try:
            data = self.conn.poll(duration_s, 100, 0, True)
        finally:
            self.conn.unsubscribe(node)
        out: dict[str, np.ndarray] = data[node]
        return out

    def mean_z(self, d: int, duration_s: float) -> complex:
        """Mean complex demodulator output X + jY over ``duration_s``."""
        s = self.stream(d, duration_s)
        return complex(np.mean(s["x"] + 1j * s["y"]))

    def sweep(
        self,
        start: float,
        stop: float,
        points: int,
        *,
        osc: int = 0,
        demod: int = 0,
        **nodes: float,
    ) -> dict[str, Any]:
        """One sweep of oscillator ``osc`` by the simulated sweeper module, ``demod`` recorded.

        Sweeper nodes are keyword arguments with ``__`` for ``/`` (``settling__time=0.1``).
        """
        sw = self.conn.sweep()
        sw.set("/device", self.bench.hf2_serial)
        sw.set("/gridnode", self.path(f"oscs/{osc}/freq"))
        sw.set("/start", start)
        sw.set("/stop", stop)
        sw.set("/samplecount", points)
        for key, value in nodes.items():
            sw.set("/" + key.replace("__", "/"), value)
        sample = self.path(f"demods/{demod}/sample")
        sw.subscribe(sample)
        sw.execute()
        while not sw.finished():
            self.bench.clock.sleep(0.5)
        rec: dict[str, Any] = sw.read()[sample][0][0]
        sw.unsubscribe(sample)
        return rec


RigFactory = Callable[..., Rig]


@pytest.fixture
def make_rig() -> RigFactory:
    """Factory of connected rigs: ``make_rig(devices, seed=..., noise=..., tabor=...)``.

    ``thermomechanical=False`` and ``frequency_noise=False`` turn the dies' thermal motion and
    frequency noise off (deterministic checks).
    """

    def make(
        devices: Sequence[str] = ("cantilever-1",),
        *,
        seed: int | None = 0,
        noise: HF2Noise | None = None,
        tabor: TaborStage | None = None,
        thermomechanical: bool = True,
        frequency_noise: bool = True,
    ) -> Rig:
        bench = SimBench(
            devices,
            seed=seed,
            noise=noise,
            tabor=tabor,
            thermomechanical=thermomechanical,
            frequency_noise=frequency_noise,
        )
        conn = bench.hf2_connection()
        conn.connectDevice(bench.hf2_serial, "USB")
        return Rig(bench, conn)

    return make


@pytest.fixture
def rig(make_rig: RigFactory) -> Rig:
    """Cantilever-1 (bottom electrode on output 0, sidewall on output 1, current on input 0),
    default noise, seed 0."""
    return make_rig()


@dataclass
class Toolkit:
    """The real zhinst-toolkit connected to a simulated HF2LI."""

    bench: SimBench
    conn: SimHF2Connection
    session: Session
    dev: Any  # zhinst.toolkit BaseInstrument (untyped)


@pytest.fixture
def tk() -> Toolkit:
    """``Session(..., connection=bench.hf2_connection())`` and ``connect_device``."""
    bench = SimBench(("cantilever-1",), seed=1)
    conn = bench.hf2_connection()
    session = Session("localhost", connection=conn)
    dev = session.connect_device(bench.hf2_serial)
    return Toolkit(bench, conn, session, dev)


def circular_drive(bench: SimBench, rate_dps: float) -> float:
    """Both electrodes on oscillator 0, 45° apart, modes matched, pure AC at half the orbit's
    frequency (3ω detection); returns the oscillator's frequency."""
    a_b, vdc_s = 0.8, 3.5
    die = bench.dies["cantilever-1"]
    a_s = bench.circular_side_vpk("cantilever-1", a_b)
    bench.set_operating_mismatch(
        "cantilever-1",
        0.0,
        bottom_vdc_v=a_b / math.sqrt(2.0),
        side_vdc_v=math.hypot(vdc_s, a_s / math.sqrt(2.0)),
    )
    at_rest = {"bottom": ElectrodeDrive(0.0, a_b, 1.0),
               "side": ElectrodeDrive(vdc_s, a_s, 1.0, phase_rad=math.pi / 4)}  # fmt: skip
    f_half = die.model.orbit_frequencies_hz(at_rest, rate_dps)[0] / 2
    h = bench.hf2
    g = bench.tabor.gain_v_per_v
    for o, (vdc, vac, ph) in enumerate(((0.0, a_b, 0.0), (vdc_s, a_s, 45.0))):
        ch = 3 * o + 2  # the MF mixer channel of the output's last demodulator
        for node, val in (("on", 1), ("range", 1.0), ("offset", vdc / g),
                          (f"enables/{ch}", 1), (f"amplitudes/{ch}", vac / g)):  # fmt: skip
            h.set(f"sigouts/{o}/{node}", val)
        h.set(f"demods/{ch}/oscselect", 0)
        h.set(f"demods/{ch}/phaseshift", ph)
    h.set("oscs/0/freq", f_half)
    return f_half
