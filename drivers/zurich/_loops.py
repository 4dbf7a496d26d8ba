"""HF2LI phase-locked loops and PID controllers (options PLL, PID) on the toolkit node tree.

A PLL ``n`` takes over oscillator ``n``: it demodulates its input at ``harmonic`` × the
oscillator and steers the oscillator frequency within ``center ± range`` so that the phase
stays at ``setpoint`` (PI(D) gains in Hz/deg, Hz²/deg). While it runs, the oscillator it
drives is not the driver's to set (:meth:`HF2Loops.check_oscillator_free`). A PID here holds
the drive amplitude (AGC): input the R of a demodulator, output a signal output's amplitude.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from labgyro.core import InstrumentError

if TYPE_CHECKING:
    from drivers.zurich._hf2li import HF2LI

__all__ = [
    "PID_INPUTS",
    "PID_OUTPUTS",
    "HF2Loops",
    "PIDSettings",
    "PIDStatus",
    "PLLSettings",
    "PLLStatus",
]

N_PLLS = 2
N_PIDS = 4
MAX_FREQ_HZ = 50e6
#: PID input codes (HF2 node doc): demodulator X, Y, R, Theta; oscillator frequency.
PID_INPUTS = {"x": 0, "y": 1, "r": 2, "theta": 3, "osc_freq": 10}
#: PID output codes: signal output 1/2 amplitude, oscillator frequency, aux output, DIO.
PID_OUTPUTS = {"sigout0_amplitude": 0, "sigout1_amplitude": 1, "osc_freq": 2, "auxout": 3}


@dataclass(frozen=True)
class PLLSettings:
    """A PLL as the instrument took it."""

    pll: int
    input: int
    harmonic: int
    setpoint_deg: float
    center_hz: float
    range_hz: float
    p_hz_per_deg: float
    i_hz2_per_deg: float
    d_per_deg: float
    tc_s: float
    order: int
    enable: bool


@dataclass(frozen=True)
class PLLStatus:
    """Live state of a PLL."""

    locked: bool
    freq_delta_hz: float
    error_deg: float


@dataclass(frozen=True)
class PIDSettings:
    """A PID controller as the instrument took it."""

    pid: int
    input: str
    input_channel: int
    output: str
    output_channel: int
    setpoint: float
    p: float
    i: float
    d: float
    center: float
    range: float
    enable: bool


@dataclass(frozen=True)
class PIDStatus:
    """Live state of a PID: error and output shift from its centre."""

    error: float
    shift: float


class HF2Loops:
    """PLL and PID access of one :class:`~drivers.zurich.HF2LI`."""

    def __init__(self, hf2: HF2LI) -> None:
        self.hf2 = hf2
        self._status_queries: dict[
            tuple[str, tuple[int, ...], tuple[int, ...]],
            tuple[list[list[str]], list[str], str, str],
        ] = {}

    @property
    def device(self) -> Any:
        """The toolkit device (looked up afresh: a reconnection replaces it)."""
        return self.hf2.device

    def _require(self, option: str) -> None:
        if option not in self.hf2.options:
            raise InstrumentError(self.hf2.name, f"{option.lower()}s", f"no {option} option")

    # ------------------------------------------------------------------ PLL
    def configure_pll(
        self,
        pll: int,
        *,
        input: int,
        center_hz: float,
        range_hz: float,
        p_hz_per_deg: float,
        i_hz2_per_deg: float,
        tc_s: float,
        setpoint_deg: float = -90.0,
        harmonic: int = 1,
        d_per_deg: float = 0.0,
        order: int = 4,
        enable: bool = True,
    ) -> PLLSettings:
        """Configure (and by default start) PLL ``pll``; nothing is written on bad input.

        Auto-centre, auto time constant and auto-PID are switched off: labgyro designs the
        loop and records the gains it used.
        """
        self._require("PLL")
        if pll not in range(N_PLLS):
            raise ValueError(f"PLL index must be 0..{N_PLLS - 1}, got {pll}")
        if input not in (0, 1):
            raise ValueError(f"PLL input must be signal input 0 or 1, got {input}")
        if not (range_hz > 0 and center_hz - range_hz > 0 and center_hz + range_hz <= MAX_FREQ_HZ):
            raise ValueError(
                f"PLL centre ± range must lie in (0, {MAX_FREQ_HZ:g}] Hz "
                f"(got {center_hz} ± {range_hz})"
            )
        if not (tc_s > 0 and 1 <= order <= 8 and harmonic >= 1):
            raise ValueError(
                f"PLL filter: tc > 0, order 1..8, harmonic >= 1 (got {tc_s}, {order}, {harmonic})"
            )
        for name, v in (("P", p_hz_per_deg), ("I", i_hz2_per_deg), ("D", d_per_deg)):
            if not math.isfinite(v):
                raise ValueError(f"PLL {name} gain must be finite, got {v}")
        if not -180.0 <= setpoint_deg <= 180.0:
            raise ValueError(f"PLL setpoint must be within ±180°, got {setpoint_deg}")
        node = self.device.plls[pll]
        with self.hf2._errors(f"plls/{pll}"), self.device.set_transaction():
            node.enable(0)
            node.autocenter(0)
            node.autotimeconstant(0)
            node.autopid(0)
            node.adcselect(input)
            node.harmonic(harmonic)
            node.setpoint(setpoint_deg)
            node.freqcenter(center_hz)
            node.freqrange(range_hz)
            node.p(p_hz_per_deg)
            node.i(i_hz2_per_deg)
            node.d(d_per_deg)
            node.timeconstant(tc_s)
            node.order(order)
            node.enable(int(enable))
        return self.pll_settings(pll)

    def pll_settings(self, pll: int) -> PLLSettings:
        """Read a PLL back."""

        def read() -> PLLSettings:
            n = self.device.plls[pll]
            return PLLSettings(
                pll=pll,
                input=int(n.adcselect()),
                harmonic=int(n.harmonic()),
                setpoint_deg=float(n.setpoint()),
                center_hz=float(n.freqcenter()),
                range_hz=float(n.freqrange()),
                p_hz_per_deg=float(n.p()),
                i_hz2_per_deg=float(n.i()),
                d_per_deg=float(n.d()),
                tc_s=float(n.timeconstant()),
                order=int(n.order()),
                enable=int(n.enable()) == 1,
            )

        return self.hf2._read(f"plls/{pll}", read)

    def pll_status(self, pll: int) -> PLLStatus:
        """Lock flag, frequency shift from the centre and phase error (a retried read)."""

        def read() -> PLLStatus:
            n = self.device.plls[pll]
            return PLLStatus(
                locked=int(n.locked()) == 1,
                freq_delta_hz=float(n.freqdelta()),
                error_deg=float(n.error()),
            )

        return self.hf2._read(f"plls/{pll} status", read)

    def poll_status(
        self, plls: Sequence[int], inputs: Sequence[int] = ()
    ) -> tuple[list[PLLStatus], list[int]]:
        """Each PLL's :meth:`pll_status` and which of ``inputs`` clipped since their latched
        flags were last read (``status/flags/adcclip/<i>``, as :meth:`HF2LI.input_overloaded`),
        in one multi-node ``get`` (comma-separated leaf paths, ``flat=True``): one round trip
        for what a tracking poll reads, instead of three per PLL and one per input.

        A retried read, like each of the single reads it replaces. Returns the statuses in
        the order of ``plls`` and the clipping inputs in the order of ``inputs``.
        """
        hf2 = self.hf2
        pll_paths, clip_paths, query, what = self._status_query(tuple(plls), tuple(inputs))

        def read() -> tuple[list[PLLStatus], list[int]]:
            data = hf2.session.daq_server.get(query, flat=True)
            got = {str(k).lower(): v for k, v in data.items()}
            status = [
                PLLStatus(
                    locked=int(_leaf_value(got, lk)) == 1,
                    freq_delta_hz=float(_leaf_value(got, fd)),
                    error_deg=float(_leaf_value(got, er)),
                )
                for lk, fd, er in pll_paths
            ]
            over = [i for i, q in zip(inputs, clip_paths, strict=True) if int(_leaf_value(got, q))]
            return status, over

        return hf2._read(what, read)

    def _status_query(
        self, plls: tuple[int, ...], inputs: tuple[int, ...]
    ) -> tuple[list[list[str]], list[str], str, str]:
        """:meth:`poll_status`'s leaf paths, its query and its name for errors, made once per
        (serial, PLLs, inputs): a tracking poll asks for the same ones every time."""
        hf2 = self.hf2
        key = (hf2.serial, plls, inputs)
        got = self._status_queries.get(key)
        if got is None:
            for i in inputs:
                hf2._check_index("signal input", i, 2)  # the HF2's two inputs
            leaves = ("locked", "freqdelta", "error")
            pll_paths = [[hf2._path(f"plls/{p}/{leaf}") for leaf in leaves] for p in plls]
            clip_paths = [hf2._path(f"status/flags/adcclip/{i}") for i in inputs]
            query = ",".join([q for trio in pll_paths for q in trio] + clip_paths)
            what = ", ".join(
                [f"plls/{p} status" for p in plls] + [f"status/flags/adcclip/{i}" for i in inputs]
            )
            got = self._status_queries[key] = (pll_paths, clip_paths, query, what)
        return got

    def pll_off(self, pll: int) -> None:
        """Stop a PLL (its oscillator keeps its last frequency)."""
        with self.hf2._errors(f"plls/{pll}/enable"):
            self.device.plls[pll].enable(0)

    def check_oscillator_free(self, osc: int) -> None:
        """Raise if a running PLL drives oscillator ``osc`` (PLL n drives oscillator n)."""
        if osc in range(N_PLLS) and "PLL" in self.hf2.options:
            running = self.hf2._read(
                f"plls/{osc}/enable", lambda: int(self.device.plls[osc].enable()) == 1
            )
            if running:
                raise InstrumentError(
                    self.hf2.name,
                    f"oscs/{osc}/freq",
                    f"oscillator {osc} is driven by PLL {osc}; stop the PLL to set it",
                )

    # ------------------------------------------------------------------ PID
    def configure_pid(
        self,
        pid: int,
        *,
        input: str,
        input_channel: int,
        output: str,
        output_channel: int,
        setpoint: float,
        p: float,
        i: float,
        center: float,
        range: float,
        d: float = 0.0,
        enable: bool = True,
    ) -> PIDSettings:
        """Configure a PID (e.g. AGC: input ``r`` of a demodulator, output a signal output's
        amplitude, centred on the present amplitude with a bounded range)."""
        self._require("PID")
        if pid not in range_(N_PIDS):
            raise ValueError(f"PID index must be 0..{N_PIDS - 1}, got {pid}")
        if input not in PID_INPUTS:
            raise ValueError(f"PID input must be one of {sorted(PID_INPUTS)}, got {input!r}")
        if output not in PID_OUTPUTS:
            raise ValueError(f"PID output must be one of {sorted(PID_OUTPUTS)}, got {output!r}")
        if not 0 <= input_channel < 6:
            raise ValueError(f"PID input channel (demodulator) must be 0..5, got {input_channel}")
        if not (range > 0 and all(math.isfinite(v) for v in (setpoint, p, i, d, center))):
            raise ValueError("PID setpoint, gains and centre must be finite and range > 0")
        node = self.device.pids[pid]
        with self.hf2._errors(f"pids/{pid}"), self.device.set_transaction():
            node.enable(0)
            node.input(PID_INPUTS[input])
            node.inputchannel(input_channel)
            node.output(PID_OUTPUTS[output])
            node.outputchannel(output_channel)
            node.setpoint(setpoint)
            node.p(p)
            node.i(i)
            node.d(d)
            node.center(center)
            node.range(range)
            node.enable(int(enable))
        return self.pid_settings(pid)

    def pid_settings(self, pid: int) -> PIDSettings:
        """Read a PID back."""
        inputs = {v: k for k, v in PID_INPUTS.items()}
        outputs = {v: k for k, v in PID_OUTPUTS.items()}

        def read() -> PIDSettings:
            n = self.device.pids[pid]
            return PIDSettings(
                pid=pid,
                input=inputs.get(int(n.input()), str(int(n.input()))),
                input_channel=int(n.inputchannel()),
                output=outputs.get(int(n.output()), str(int(n.output()))),
                output_channel=int(n.outputchannel()),
                setpoint=float(n.setpoint()),
                p=float(n.p()),
                i=float(n.i()),
                d=float(n.d()),
                center=float(n.center()),
                range=float(n.range()),
                enable=int(n.enable()) == 1,
            )

        return self.hf2._read(f"pids/{pid}", read)

    def pid_status(self, pid: int) -> PIDStatus:
        """Error and output shift (a retried read)."""

        def read() -> PIDStatus:
            n = self.device.pids[pid]
            return PIDStatus(error=float(n.error()), shift=float(n.shift()))

        return self.hf2._read(f"pids/{pid} status", read)

    def pid_off(self, pid: int) -> None:
        """Stop a PID."""
        with self.hf2._errors(f"pids/{pid}/enable"):
            self.device.pids[pid].enable(0)


range_ = range  # the PID's ``range`` argument shadows the builtin inside configure_pid


def _leaf_value(data: dict[str, Any], path: str) -> Any:
    """The value of leaf ``path`` in a flat ``get`` answer: ``[v]`` (an HF2 server sends no
    timestamps), a ``{"value": [...]}`` dict (newer servers), or the bare value."""
    if path not in data:
        raise RuntimeError(f"ZIAPINotFoundException: {path} missing from the get answer")
    v = data[path]
    if isinstance(v, dict):
        v = v["value"]
    arr = np.asarray(v).ravel()
    if arr.size == 0:
        raise RuntimeError(f"ZIAPIException: {path} has no value in the get answer")
    return arr[-1]
