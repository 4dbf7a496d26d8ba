"""The simulated bench: one clock, the simulated instruments, the dies wired to them."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from labgyro.catalog import device, die_noise_calibration
from labgyro.core import Clock, SimClock, WallClock
from sim_backend._fnoise import FrequencyNoise, FrequencyNoiseSpec
from sim_backend._gyro import (
    ElectrodeDrive,
    GyroModel,
    dominant_amplitudes,
    linear_orbit_frequencies_hz,
)
from sim_backend._gyro_params import GyroParams
from sim_backend._gyrodie import GyroDie
from sim_backend._truth import DieTruth, conservative_frequencies_hz
from sim_backend.aerotech import SimSoloist
from sim_backend.ika import HotPlateThermal, SimHotPlate
from sim_backend.keysight import HF2InputSpectrum, SimEXA
from sim_backend.zi import Attachment, HF2Noise, SimHF2Connection, SimHF2LI, TaborStage

__all__ = ["DieState", "SimBench"]

#: Resolution (s) of the die-temperature trace the dies follow while driven (hot plate).
FOLLOW_STEP_S = 0.5
#: A die's f(T), Q(T) are updated when the plate model's die temperature moved more than this
#: (°C): 1 mK is 0.1 mHz on the crab leg (-7 ppm/°C), 0.07 mHz on the cantilever.
FOLLOW_TOL_C = 1e-3
#: Most pieces one HF2 advance is split into.
FOLLOW_MAX_PIECES = 20_000


@dataclass(frozen=True, eq=False)
class DieState:
    """A die's state at one instant, what its :class:`DieTruth` is computed from
    (:meth:`SimBench.truth_state`): a copy, so the row can be computed later while the die
    moves on. The names are :class:`GyroDie`'s."""

    #: ``id()`` of the die (its at-rest memo's slot)
    die_id: int
    model: GyroModel
    drives: dict[str, ElectrodeDrive]
    x: np.ndarray
    rate_dps: float
    temp_c: float
    contact: bool
    y_integral_s: tuple[float, float]
    y_time_s: tuple[float, float]


class SimBench:
    """A simulated lab bench with thesis dies wired to the HF2LI.

    Wiring: with one device, its bottom (drive-mode) electrode is on HF2 output 0, its
    sidewall (sense-mode) electrode on output 1, both through the Tabor stage, and its
    current on input 0 through HF2TA channel 0. With two devices (the thesis's thermal setup)
    device ``i`` has its bottom electrode on output ``i`` and its current on input ``i``.

    Parameters
    ----------
    devices : sequence of str
        Catalog ids (one or two).
    seed : int or None
        Seed of every random process of the bench; the same seed gives the same run.
    realtime : bool
        Follow the wall clock instead of simulated time (``labgyro sim serve``, demos).
    q_state : {"initial", "aged"}
        Which of the catalog's Q values the dies have.
    tabor : TaborStage
        Gain and maximum output of the simulated Tabor 9400.
    noise : HF2Noise
        Electronic noise of the detection chain.
    thermomechanical : bool
        Include the dies' thermomechanical noise.
    frequency_noise : bool
        Give each mode the frequency noise (white, flicker and random-walk FM) whose Allan
        deviation has the catalog's bias-instability feature (thesis 5.5), where the catalog
        has one; the scale factor is κ/360 Hz per °/s per mode.
    table : bool
        Put the dies on a simulated ARMS-200 rate table (:attr:`table`, a
        :class:`~sim_backend.aerotech.SimSoloist` served on 127.0.0.1 on the bench clock):
        its true rate, ripple included, is then the rate input of every die (the HF2's
        ``rate_source``) and :meth:`set_rate` is refused; :meth:`station_config`
        gets an ``instruments.soloist`` section with the server's port.
    hotplate : bool
        Put the dies on a simulated IKA hot plate: :attr:`thermal` (a
        :class:`~sim_backend.ika.HotPlateThermal` on the bench clock: plate and die
        temperatures in closed form) behind :attr:`hotplate` (a
        :class:`~sim_backend.ika.SimHotPlate` NAMUR device on ``socket://127.0.0.1:PORT``);
        :meth:`station_config` gets an ``instruments.hotplate`` section. Every die then
        follows the model's *die* temperature (its f and Q through the catalog's thermal
        table): whenever the HF2 simulation advances, the interval is cut where the die
        temperature moves by more than ``FOLLOW_TOL_C`` (on a ``FOLLOW_STEP_S`` grid) and
        each piece runs at its mid temperature; an undriven die takes the temperature at
        the end. The error of this piecewise-constant temperature is at most ``FOLLOW_TOL_C``
        (1 mK) on a plateau and half a step of the ramp while heating: at the plate's
        5 K/min, 21 mK, i.e. 2.5 mHz on the crab leg (−7 ppm/°C) and 1.4 mHz on the
        cantilever, against the protocol's 0.2 Hz. :meth:`set_die_temperature` is then
        refused.
    hotplate_options : mapping, optional
        Keyword arguments of :class:`~sim_backend.ika.HotPlateThermal` (``ambient_c``,
        ``max_rate_k_per_min``, ``tau_die_s``, ``safety_temp_c`` ...).
    spectrum : bool
        Tap the first die's HF2 input with a simulated N9010A EXA (:attr:`exa`, a
        :class:`~sim_backend.keysight.SimEXA` SCPI server on 127.0.0.1 whose spectrum is the
        port current's lines × the HF2TA gain into 50 Ω, over the HF2 noise floor);
        :meth:`station_config` gets an ``instruments.spectrum_analyzer`` section with its
        VISA resource.
    hf2_options : sequence of str
        Installed options of the simulated HF2LI (``features/options``); with ``"MF"`` an
        output is driven by its mixer channel's demodulator (its oscillator and phase shift),
        so two electrodes can share one oscillator at a phase offset. Two oscillators are
        simulated either way.
    die_params : mapping of str to GyroParams, optional
        Dies to wire instead of their catalog builds (a virtual wafer's drawn die, wired
        under its design's catalog id); :meth:`station_config` then caps the die voltage
        at the margin times the smallest of their own pull-ins.
    """

    def __init__(
        self,
        devices: Sequence[str] = ("cantilever-1",),
        seed: int | None = 0,
        *,
        realtime: bool = False,
        q_state: str = "initial",
        tabor: TaborStage | None = None,
        noise: HF2Noise | None = None,
        serial: str = "dev1234",
        thermomechanical: bool = True,
        frequency_noise: bool = True,
        table: bool = False,
        hotplate: bool = False,
        hotplate_options: Mapping[str, Any] | None = None,
        spectrum: bool = False,
        hf2_options: Sequence[str] = ("PLL", "PID"),
        die_params: Mapping[str, GyroParams] | None = None,
    ) -> None:
        devices = list(devices)
        if not devices:
            raise ValueError("SimBench needs at least one device")
        if len(devices) > 2:
            raise ValueError(f"the HF2LI has two output/input pairs; got {len(devices)} devices")
        if len(set(devices)) != len(devices):
            raise ValueError(f"each device can be wired once: {devices}")
        self.clock: Clock = WallClock() if realtime else SimClock()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._truth_memo: dict[str, tuple[Any, DieTruth]] = {}
        self._truth_rest_memo: dict[int, tuple[Any, Any]] = {}
        self.tabor = tabor or TaborStage()
        self.q_state = q_state
        self.dies: dict[str, GyroDie] = {}
        for d in devices:
            spec = device(d)
            params = (die_params or {}).get(d) or GyroParams.from_catalog(spec, q_state=q_state)
            fnoise: dict[str, FrequencyNoise] = {}
            if frequency_noise and spec.noise is not None:
                # the die's own levels: the thesis's total at the catalog's operating point
                # less the readout and thermomechanical white FM there (catalog._noise)
                sf = params.angular_gain / 360.0
                for axis, mode in (("z", "drive"), ("x", "sense")):
                    levels = die_noise_calibration(spec, mode=mode, scale_factor_hz_per_dps=sf).die
                    fspec = FrequencyNoiseSpec(
                        white_fm_h0=levels.white_fm_h0,
                        flicker_fm_h_1=levels.flicker_fm_h_1,
                        random_walk_fm_h_2=levels.random_walk_fm_h_2,
                    )
                    fnoise[axis] = FrequencyNoise(fspec, self.rng)
            self.dies[d] = GyroDie(
                params,
                thermal=spec.thermal,
                noise=fnoise,
                thermomechanical=thermomechanical,
            )
        self.hf2 = SimHF2LI(
            clock=self.clock,
            rng=self.rng,
            serial=serial,
            noise=noise or HF2Noise(),
            options=tuple(str(o).upper() for o in hf2_options),
        )
        self._own_pull_in_v = [  # a comb has none (inf): its limit stays the catalog's
            die.params.static_pull_in_v("bottom")
            for d, die in self.dies.items()
            if d in (die_params or {}) and not die.params.bottom.is_comb
        ]
        self.wiring: dict[str, dict[str, Any]] = {}
        for i, (dev_id, die) in enumerate(self.dies.items()):
            electrodes = {"bottom": i} if len(self.dies) > 1 else {"bottom": 0, "side": 1}
            self.hf2.attach(die, electrodes=electrodes, input=i, tabor=self.tabor)
            self.wiring[dev_id] = {"electrodes": electrodes, "input": i}
        self._connection: SimHF2Connection | None = None
        self.table: SimSoloist | None = None
        if table:
            # its own generator (spawned, so the HF2's random stream is untouched): the
            # server thread draws the feedback noise whenever a query arrives
            self.table = SimSoloist(self.clock, rng=self.rng.spawn(1)[0]).start()
            self.hf2.rate_source = self.table.rate_dps
        self.thermal: HotPlateThermal | None = None
        self.hotplate: SimHotPlate | None = None
        if hotplate:
            opts: dict[str, Any] = {"seed": int(self.rng.spawn(1)[0].integers(2**31))}
            opts.update(hotplate_options or {})
            self.thermal = HotPlateThermal(self.clock, **opts)
            self.hotplate = SimHotPlate(thermal=self.thermal, use_pty=False).start()
            self._follow_plate(self.thermal)
        self.exa: SimEXA | None = None
        if spectrum:
            # on the simulated clock the server thread may advance the physics (its client,
            # the procedure, waits for the reply); in real time other clients may be running
            first = next(iter(self.wiring.values()))["input"]
            source = HF2InputSpectrum(self.hf2, first, advance=not realtime)
            self.exa = SimEXA(self.clock, source, rng=self.rng.spawn(1)[0]).start()

    @property
    def hf2_serial(self) -> str:
        """Serial of the simulated HF2LI (``dev1234``)."""
        return self.hf2.serial

    def hf2_connection(self, speed: float | None = None) -> SimHF2Connection:
        """The ``ziDAQServer``-shaped connection to give ``zhinst.toolkit.Session``.

        Without ``speed``: the bench's shared connection, on the bench clock alone (what
        procedures use: their waits stay instantaneous). With ``speed``: a new connection for
        a client that waits on the wall clock, the bench clock running ``speed`` times its
        wall time (1x while it holds a raw subscription; ``sim_backend.zi._client``).
        """
        if speed is not None:
            return SimHF2Connection(self.hf2, speed=speed)
        if self._connection is None:
            self._connection = SimHF2Connection(self.hf2)
        return self._connection

    def station_config(self) -> dict[str, Any]:
        """A station-file mapping describing this bench (validated like a real one)."""
        outputs = sorted(o for w in self.wiring.values() for o in w["electrodes"].values())
        wiring = []
        for d, w in self.wiring.items():
            entry: dict[str, Any] = {
                "device": d,
                "drive_output": w["electrodes"]["bottom"],
                "sense_input": w["input"],
            }
            if "side" in w["electrodes"]:
                entry["sense_output"] = w["electrodes"]["side"]
            wiring.append(entry)
        cfg: dict[str, Any] = {
            "name": "simulated-bench",
            "instruments": {
                "hf2li": {
                    "host": "localhost",
                    "port": 8005,
                    "serial": self.hf2_serial,
                    "interface": "USB",
                    "options": list(self.hf2.options),
                    "hf2ta_zctrl": self.hf2.hf2ta_zctrl,
                },
                "tabor": {
                    "gain_v_per_v": self.tabor.gain_v_per_v,
                    "max_output_v": self.tabor.max_output_v,
                    "hf2_outputs": outputs,
                },
            },
            "wiring": wiring,
            "limits": {"die_voltage_margin": 0.8},
        }
        if self._own_pull_in_v:  # drawn dies: their own pull-in, not the catalog's
            cfg["limits"]["max_die_voltage_v"] = 0.8 * min(self._own_pull_in_v)
        if self.table is not None:
            cfg["instruments"]["soloist"] = self._soloist_config()
        if self.hotplate is not None:
            # the socket ignores the serial settings (7E1 9600 defaults); a short timeout
            # keeps the no-reply fault tests quick (the device answers in microseconds)
            cfg["instruments"]["hotplate"] = {
                "url": self.hotplate.url,
                "timeout_s": 0.5,
                "max_temp_c": 120.0,
                "safe_temp_c": 30.0,
            }
        if self.exa is not None:
            source = self.exa.source
            cfg["instruments"]["spectrum_analyzer"] = {
                "resource": self.exa.resource,
                "timeout_s": 2.0,
                "sweep_timeout_s": 10.0,
                "hf2_input": source.input if isinstance(source, HF2InputSpectrum) else None,
            }
        return cfg

    def _soloist_config(self) -> dict[str, Any]:
        assert self.table is not None
        host, port = self.table.address
        return {
            "host": host,
            "port": port,
            "timeout_s": 2.0,
            "max_rate_dps": self.table.max_rate_dps,
            "max_accel_dps2": self.table.max_accel_dps2,
            "accel_dps2": 500.0,
        }

    def close(self) -> None:
        """Stop the simulated rate table's and hot plate's servers (no-op without them)."""
        if self.table is not None:
            self.table.close()
        if self.hotplate is not None:
            self.hotplate.close()
        if self.exa is not None:
            self.exa.close()

    # ------------------------------------------------------------------ hot plate
    def _follow_plate(self, thermal: HotPlateThermal) -> None:
        """Make every HF2 advance run the dies at the plate model's die temperature.

        ``SimHF2LI.advance`` (the one entry point of the physics: every node access, sweeper
        point and bench control goes through it) is wrapped on this instance: the interval
        from the simulator's time to the target is cut into pieces of nearly constant die
        temperature (see :meth:`_temperature_pieces`), each advanced at its temperature.
        """
        hf2 = self.hf2
        step = hf2.advance  # the class's method, bound: the wrapper calls it piece by piece

        def advance(until_s: float | None = None) -> None:
            now = hf2.clock.now()
            t1 = now if until_s is None else min(float(until_s), now)
            if t1 <= hf2.t_s:
                return
            for t_end, temp_c in self._temperature_pieces(thermal, hf2.t_s, t1):
                self._set_dies_temperature(temp_c)
                step(t_end)

        setattr(hf2, "advance", advance)  # noqa: B010 - an instance attribute, on purpose
        self._set_dies_temperature(thermal.die_temp_c())

    def _dies_driven(self) -> bool:
        for att in self.hf2.attachments:
            for drv in self.hf2.die_drives(att).values():
                if drv.vdc_v != 0.0 or drv.vac_pk_v != 0.0:
                    return True
        return False

    def _temperature_pieces(
        self, thermal: HotPlateThermal, t0: float, t1: float
    ) -> list[tuple[float, float]]:
        """(end time, die temperature) pieces of ``[t0, t1]``.

        A driven die: the die temperature at the midpoints of a ``FOLLOW_STEP_S`` grid,
        neighbours within ``FOLLOW_TOL_C`` merged (their mean temperature); undriven: one
        piece at the end temperature (a die at rest has no frequency to show).
        """
        if not self._dies_driven():
            return [(t1, thermal.die_temp_c(t1))]
        n = max(1, min(FOLLOW_MAX_PIECES, math.ceil((t1 - t0) / FOLLOW_STEP_S - 1e-9)))
        edges = t0 + (t1 - t0) * np.arange(1, n + 1) / n
        edges[-1] = t1
        _, temps = thermal.trace(edges - 0.5 * (t1 - t0) / n)
        level = np.round(temps / FOLLOW_TOL_C)
        ends = np.append(np.flatnonzero(level[1:] != level[:-1]), n - 1)
        starts = np.insert(ends[:-1] + 1, 0, 0)
        return [
            (float(edges[e]), float(np.mean(temps[s : e + 1])))
            for s, e in zip(starts, ends, strict=True)
        ]

    def _set_dies_temperature(self, temp_c: float) -> None:
        for die in self.dies.values():
            if abs(die.temp_c - temp_c) > 0.05 * FOLLOW_TOL_C:
                die.set_temperature(temp_c)

    def sync_temperature(self) -> float:
        """Bring the simulation (and the dies' temperature) up to now; the die temperature."""
        if self.thermal is None:
            raise RuntimeError("this bench has no hot plate (SimBench(..., hotplate=True))")
        self.hf2.advance()
        return float(next(iter(self.dies.values())).temp_c)

    # ------------------------------------------------------------------ bench controls
    def _attachment(self, device_id: str) -> Attachment:
        die = self.dies[device_id]
        return next(a for a in self.hf2.attachments if a.die is die)

    def set_rate(self, device_id: str | None, rate_dps: float) -> None:
        """Rotation rate seen by a die (all dies when ``device_id`` is None), °/s.

        Refused on a bench with a rate table: there the table's rate is the dies' input.
        """
        if self.table is not None:
            raise RuntimeError(
                "the dies sit on the simulated rate table: command its rate through the "
                "Soloist (station.table), not set_rate"
            )
        self.hf2.advance()
        for d, die in self.dies.items():
            if device_id is None or d == device_id:
                die.rate_dps = float(rate_dps)

    def set_operating_mismatch(
        self, device_id: str, mismatch_hz: float, *, bottom_vdc_v: float, side_vdc_v: float
    ) -> dict[str, float]:
        """Move the sense mode's mechanical frequency so the modes at rest differ by
        ``mismatch_hz`` under the given DC biases.

        The sense (x) mode's unbiased frequency is set so that the natural frequencies of
        the coupled modes at zero rate, with ``bottom_vdc_v`` on the bottom and
        ``side_vdc_v`` on the sidewall electrode (volts at the die, no AC), satisfy
        ``f_sense − f_drive = mismatch_hz``; the drive mode, Q, mass and electrodes are
        unchanged (the sidewall's pull-in follows the new stiffness).

        Returns
        -------
        dict
            ``f_sense_mechanical_hz`` (the value set, at the die's present temperature, and
            ``f_sense_mechanical_ref_hz`` at the catalog's reference temperature),
            ``f_drive_hz`` and ``f_sense_hz`` at that operating point.
        """
        self.hf2.advance()
        die = self.dies[device_id]
        drives = {
            "bottom": ElectrodeDrive(vdc_v=float(bottom_vdc_v)),
            "side": ElectrodeDrive(vdc_v=float(side_vdc_v)),
        }
        ref = die.params_ref
        f_ref = ref.sense.f0_hz
        for _ in range(50):
            die.params_ref = replace(ref, sense=replace(ref.sense, f0_hz=f_ref))
            die.set_temperature(die.temp_c)  # rebuilds the model (thermal ratios applied)
            f_z, f_x = die.model.mode_frequencies_hz(drives, 0.0)
            err = (f_x - f_z) - float(mismatch_hz)
            if abs(err) < 1e-7:
                break
            f_ref -= err * ref.sense.f0_hz / die.params.sense.f0_hz
        else:
            raise RuntimeError(f"{device_id}: mismatch {mismatch_hz} Hz not reached")
        return {
            "f_sense_mechanical_hz": die.params.sense.f0_hz,
            "f_sense_mechanical_ref_hz": f_ref,
            "f_drive_hz": f_z,
            "f_sense_hz": f_x,
        }

    def circular_side_vpk(self, device_id: str, bottom_vpk: float) -> float:
        """The sidewall AC amplitude that gives equal motion on both axes with
        ``bottom_vpk`` on the bottom electrode (pure AC at f0/2, V² forcing).

        The simulator's own answer (electrode slopes C1 at the static state and the Qs),
        used to set up a matched bench for a circular drive; the procedure measures it.
        """
        die = self.dies[device_id]
        m = die.model
        p = die.params
        ac = ElectrodeDrive(0.0, bottom_vpk, 1.0)
        drives = {"bottom": ac, "side": ac}
        u, _ = m.static_state(drives)
        c1b = m.capacitance_coefficients("bottom", u["bottom"])[1]
        c1s = m.capacitance_coefficients("side", u["side"])[1]
        return float(bottom_vpk * math.sqrt(c1b * p.drive.q / (c1s * p.sense.q)))

    def set_circular_mismatch(
        self, device_id: str, mismatch_hz: float, *, bottom_vpk: float
    ) -> dict[str, float]:
        """:meth:`set_operating_mismatch` under a circular drive's pure AC: ``bottom_vpk`` on
        the bottom electrode and the balanced :meth:`circular_side_vpk` on the sidewall (the
        electrostatic springs go with ⟨V²⟩ = A²/2, i.e. DC-equivalent biases A/√2).

        Returns that method's dict with the equivalent ``bottom_vdc_v``, ``side_vdc_v`` and
        the ``side_vpk`` used.
        """
        a_s = self.circular_side_vpk(device_id, bottom_vpk)
        vdc, vdc_s = bottom_vpk / math.sqrt(2.0), a_s / math.sqrt(2.0)
        info = self.set_operating_mismatch(
            device_id, mismatch_hz, bottom_vdc_v=vdc, side_vdc_v=vdc_s
        )
        return {"bottom_vdc_v": vdc, "side_vdc_v": vdc_s, "side_vpk": a_s, **info}

    def set_die_temperature(self, device_id: str | None, temp_c: float) -> None:
        """Die temperature (all dies when ``device_id`` is None), °C.

        Refused on a bench with a hot plate: there the plate model's die temperature rules.
        """
        if self.thermal is not None:
            raise RuntimeError(
                "the dies sit on the simulated hot plate: command its temperature through "
                "the NAMUR driver (station.plate), not set_die_temperature"
            )
        self.hf2.advance()
        for d, die in self.dies.items():
            if device_id is None or d == device_id:
                die.set_temperature(temp_c)

    def reset_device(self, device_id: str) -> None:
        """Free a die that stuck after pull-in or contact (what a probe-station reset does)."""
        self.hf2.advance()
        self.dies[device_id].reset()

    def truth(self, device_id: str) -> DieTruth:
        """What the simulator knows about a die under its present drive (for validation).

        Returns the natural frequencies of the coupled modes under the present drive (with
        electrostatic softening) and rate — where a resonance fit finds them — and their
        free-decay (damped) frequencies, their Q, the mechanical values, the port capacitance
        of each electrode and the contact state.
        """
        key, state = self.truth_state(device_id)
        # the same die in the same state gives the same row (a recorder asks once per table
        # at every poll): reuse it while nothing it is computed from has changed
        hit = self._truth_memo.get(device_id)
        if hit is not None and hit[0] == key:
            return hit[1]
        row = self.truth_of(state)
        self._truth_memo[device_id] = (key, row)
        return row

    def truth_state(self, device_id: str) -> tuple[tuple[Any, ...], DieState]:
        """A die's state now (the simulation brought up to the clock first), as its truth
        row is computed from it, and the key that is equal while that state is (the same
        time, model, drives, rate, temperature, contact and motion).

        :meth:`truth_of` gives the row, now or later (the state is a copy): a recorder
        takes the state at each poll and computes a batch of rows at once.
        """
        die = self.dies[device_id]
        att = self._attachment(device_id)
        self.hf2.advance()
        drives = self.hf2.die_drives(att)
        key = (
            device_id, self.hf2.t_s, id(die.model), tuple(sorted(drives.items())),
            die.rate_dps, die.temp_c, die.contact, die.x.tobytes(),
        )  # fmt: skip
        state = DieState(
            die_id=id(die),
            model=die.model,
            drives=drives,
            x=die.x.copy(),
            rate_dps=float(die.rate_dps),
            temp_c=float(die.temp_c),
            contact=bool(die.contact),
            y_integral_s=(float(die.y_integral_s[0]), float(die.y_integral_s[1])),
            y_time_s=(float(die.y_time_s[0]), float(die.y_time_s[1])),
        )
        return key, state

    def truth_of(self, state: DieState) -> DieTruth:
        """The truth row of a die's state (:meth:`truth_state`), whenever it is asked."""
        return self._truth(state, state.drives)

    def _truth_at_rest(
        self, die: GyroDie | DieState, drives: dict[str, ElectrodeDrive]
    ) -> tuple[tuple[float, float], tuple[float, float], dict[str, float]]:
        """The part of a die's truth its motion does not change: the natural and damped
        mode frequencies and the static state, reused while the electrodes' ⟨V²⟩, rate,
        temperature, contact and model are the same (a recording's polls ask at every row).

        Only each electrode's ⟨V²⟩ enters them (static deflection, electrostatic springs),
        not the drive's frequency or phase: a PLL moves those at every poll."""
        m = die.model
        msq = tuple(sorted((name, d.mean_square_v2) for name, d in drives.items()))
        key = (id(m), msq, die.rate_dps, die.temp_c, die.contact)
        slot = die.die_id if isinstance(die, DieState) else id(die)
        hit = self._truth_rest_memo.get(slot)
        if hit is not None and hit[0] == key:
            return hit[1]
        u_static, _ = m.static_state(drives, contact=die.contact)
        value = (
            m.mode_frequencies_hz(drives, die.rate_dps),
            m.mode_frequencies_hz(drives, die.rate_dps, damped=True),
            dict(u_static),
        )
        self._truth_rest_memo[slot] = (key, value)
        return value

    @staticmethod
    def _bent_frequencies(
        die: GyroDie | DieState,
        drives: dict[str, ElectrodeDrive],
        u_static: dict[str, float],
        dk: tuple[float, float],
    ) -> tuple[float, float, tuple[float, float]]:
        """The drive and sense frequencies bent by the motion's spring ``dk`` and the orbit
        pair: in closed form (:func:`conservative_frequencies_hz`, one set of matrices)
        where it names the modes as the model does, else by the model's eigenproblems."""
        m = die.model
        closed = None
        if not die.contact:  # the model's methods take the free static state
            K, _c, G = m.matrices(drives, u_static, die.rate_dps, amplitude_springs=dk)
            closed = conservative_frequencies_hz(K, G, m.m)
        if closed is None:
            fd, fs = m.mode_frequencies_hz(drives, die.rate_dps, amplitude_springs=dk)
        else:
            fd, fs = closed[0], closed[1]
        if closed is None:
            orbit = m.orbit_frequencies_hz(drives, die.rate_dps, amplitude_springs=dk)
        elif closed[2] is None:  # the model's 4×4 problem, from the matrices built above
            orbit = linear_orbit_frequencies_hz(K, G, m.m)
        else:
            orbit = closed[2]
        return fd, fs, orbit

    def _truth(self, die: GyroDie | DieState, drives: dict[str, ElectrodeDrive]) -> DieTruth:
        m = die.model
        p = m.params
        (f_drive, f_sense), (fd_damped, fs_damped), u_static = self._truth_at_rest(die, drives)
        dk = m.amplitude_springs(
            drives, u_static, dominant_amplitudes(die.x, m.phasor_frames(drives))
        )
        fd_bent, fs_bent, (f_plus, f_minus) = self._bent_frequencies(die, drives, u_static, dk)
        fz, fx = p.drive.f0_hz, p.sense.f0_hz
        bottom = drives.get("bottom")
        return DieTruth(
            f0_hz=f_drive,
            f_drive_hz=f_drive,
            f_sense_hz=f_sense,
            f_drive_damped_hz=fd_damped,
            # with the amplitude-dependent spring of the present motion (a bent resonance)
            f_drive_bent_hz=fd_bent,
            f_sense_bent_hz=fs_bent,
            f_sense_damped_hz=fs_damped,
            f0_mechanical_hz=fz,
            f_sense_mechanical_hz=fx,
            # damping c = m ω0/Q is fixed, so a softened mode has Q_eff = Q ω_eff/ω0
            q=p.drive.q * f_drive / fz,
            q_sense=p.sense.q * f_sense / fx,
            q_mechanical=p.drive.q,
            port_capacitance_f=p.bottom.port_capacitance_f,
            port_capacitance_side_f=p.side.port_capacitance_f,
            vdc_at_die_v=bottom.vdc_v if bottom else 0.0,
            vac_at_die_pk_v=bottom.vac_pk_v if bottom else 0.0,
            static_pull_in_v=p.static_pull_in_v("bottom"),
            rate_dps=die.rate_dps,
            temp_c=die.temp_c,
            contact=die.contact,
            f_orbit_plus_bent_hz=f_plus,
            f_orbit_minus_bent_hz=f_minus,
            y_drive_integral_s=float(die.y_integral_s[0]),
            y_drive_time_s=float(die.y_time_s[0]),
            y_sense_integral_s=float(die.y_integral_s[1]),
            y_sense_time_s=float(die.y_time_s[1]),
        )
