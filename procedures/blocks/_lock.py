"""Lock blocks: locate a mode, design and lock a PLL on it, and guard the lock (suspenders
that relock a PLL while it is unlocked and watch the HF2 input overload) during a recording."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.zurich import PLLStatus
from labgyro.analysis import (
    PLLDesign,
    ResonanceFit,
    design_pll,
)
from labgyro.catalog import DeviceSpec
from labgyro.core import LabgyroError
from labgyro.run import DataStream, Run, Suspender
from labgyro.station import Station
from procedures.blocks._overload import overload_context
from procedures.blocks._probe import Probe
from procedures.blocks._sweeps import append_sweep, locate_mode

__all__ = [
    "Lock",
    "LockGuard",
    "TrackedMode",
    "block_phase",
    "check_suspend_settings",
    "locate",
    "lock_mode",
    "loop_settle_s",
]


@dataclass(frozen=True)
class Lock:
    """A PLL locked on one mode."""

    pll: int
    demod: int
    probe: Probe
    design: PLLDesign
    f0_sweep_hz: float
    f0_sweep_err_hz: float
    setpoint_deg: float
    amplitude_v: float
    lock_time_s: float
    #: where the setpoint's phase was taken (mechanical Hz): the fit's f0, or the
    #: frequency given to :func:`lock_mode` (``lock_at_hz``), where it was measured
    f_lock_hz: float = math.nan
    #: 1σ error of a measured setpoint (deg; 0 for the fit's phase at its f0)
    setpoint_err_deg: float = 0.0


def lock_mode(
    station: Station,
    probe: Probe,
    spec: DeviceSpec,
    mode_name: str,
    *,
    bandwidth_hz: float,
    range_linewidths: float,
    lock_timeout_s: float | None = None,
    sweep: DataStream | None = None,
    fit: ResonanceFit | None = None,
    lock_at_hz: float | None = None,
    setpoint_record_s: float = 20.0,
    setpoint_deg: float | None = None,
) -> Lock:
    """Locate ``mode_name`` with a sweep on ``probe`` (unless ``fit`` is given), design and
    start its PLL, wait for lock.

    The PLL's phase setpoint is the fit's phase at its f0, unless ``lock_at_hz`` (a
    mechanical frequency) is given: then the oscillator is held there and the detector's
    phase is *measured* (``setpoint_record_s`` of recording, its error from the scatter of
    20 block means), and the PLL holds that phase, i.e. locks at ``lock_at_hz`` (a fit
    whose f0 is biased, the 3ω readout's, still locks where the bench knows the mode is).
    ``setpoint_deg`` (a relock) reuses a setpoint as it is. The drive must already be on.
    Raises RuntimeError when the PLL does not lock in time.
    """
    where = f"{spec.id} {mode_name} mode"
    if fit is None:
        fit = locate(station, probe, spec, mode_name, sweep=sweep)
    z0 = fit.amplitude + fit.background_at(fit.f0_hz)
    # the detected phase's slope at f0, from the fitted model (feedthrough included); the
    # PLL moves the oscillator, i.e. the mechanical frequency / divisor (a 3ω probe: f0/2)
    div = probe.divisor
    df = fit.f0_hz / fit.q / 100.0
    zz = fit.model(np.array([fit.f0_hz - df, fit.f0_hz + df]))
    slope = math.degrees(float(np.angle(zz[1] / zz[0]))) / (2 * df)
    design = design_pll(
        fit.f0_hz,
        fit.q,
        bandwidth_hz=bandwidth_hz,
        motional_fraction=min(1.0, abs(fit.amplitude) / abs(z0)),
        plant_gain_deg_per_hz=-slope * div,
    )
    f_lock = fit.f0_hz if lock_at_hz is None else float(lock_at_hz)
    pll = probe.osc  # PLL n drives oscillator n
    detector = 0 if pll == 0 else 3  # the PLL's detector demodulator (demodselect)
    # settle at the lock point with the PLL's own detector filter first: the loop then
    # starts with no error, inside its linear range (far from resonance a feedthrough
    # flattens the phase and a loop that starts out there can wander off)
    station.hf2.set_oscillator(probe.osc, f_lock / div)
    station.hf2.configure_demod(
        detector,
        input=probe.input,
        osc=probe.osc,
        tc_s=design.tc_s,
        rate_hz=min(230e3, max(1800.0, 4.0 / design.tc_s)),
        harmonic=probe.harmonic,
        order=design.order,
    )
    station.clock.sleep(10.0 * design.tau_s + 20.0 * design.tc_s)
    if setpoint_deg is not None:
        setpoint, setpoint_err = float(setpoint_deg), 0.0
    elif lock_at_hz is None:
        setpoint, setpoint_err = math.degrees(math.atan2(z0.imag, z0.real)), 0.0
    else:
        setpoint, setpoint_err = _measured_phase_deg(station, probe, detector, setpoint_record_s)
    t_start = station.clock.now()
    station.hf2.loops.configure_pll(
        pll,
        input=probe.input,
        center_hz=f_lock / div,
        range_hz=range_linewidths * fit.f0_hz / fit.q / div,
        p_hz_per_deg=design.p_hz_per_deg,
        i_hz2_per_deg=design.i_hz2_per_deg,
        tc_s=design.tc_s,
        harmonic=probe.harmonic,
        order=design.order,
        setpoint_deg=setpoint,
    )
    timeout = lock_timeout_s if lock_timeout_s is not None else 20.0 / design.bandwidth_hz
    _wait_locked(station, probe, pll, t_start, timeout, where)
    return Lock(
        pll=pll,
        demod=detector,
        probe=probe,
        design=design,
        f0_sweep_hz=fit.f0_hz,
        f0_sweep_err_hz=fit.f0_err_hz,
        setpoint_deg=setpoint,
        amplitude_v=float(abs(z0)),
        lock_time_s=station.clock.now() - t_start,
        f_lock_hz=f_lock,
        setpoint_err_deg=setpoint_err,
    )


def _wait_locked(
    station: Station, probe: Probe, pll: int, t_start: float, timeout_s: float, where: str
) -> None:
    """Wait until ``pll`` locks (RuntimeError after ``timeout_s``); a clipped lock is none."""
    locked = False
    while not locked and station.clock.now() - t_start < timeout_s:
        station.clock.sleep(0.02)
        locked = station.hf2.loops.pll_status(pll).locked
    with overload_context(station, probe.output, probe.input):
        station.hf2.check_inputs([probe.input], f"while PLL {pll} was locking")
    if not locked:
        raise RuntimeError(
            f"{where}: the PLL did not lock within {timeout_s:.2g} s "
            f"(error {station.hf2.loops.pll_status(pll).error_deg:.1f}°)"
        )


def _measured_phase_deg(
    station: Station, probe: Probe, detector: int, record_s: float
) -> tuple[float, float]:
    """The detector's mean phase over ``record_s`` at the present oscillator, and its 1σ
    error (deg)."""
    with overload_context(station, probe.output, probe.input):
        rec = station.hf2.record([detector], record_s)[detector]
    zm, err_rad = block_phase(rec.x_v, rec.y_v)
    return math.degrees(math.atan2(zm.imag, zm.real)), math.degrees(err_rad)


def block_phase(x_v: np.ndarray, y_v: np.ndarray, blocks: int = 20) -> tuple[complex, float]:
    """The mean of a recorded demodulator and the 1σ error of its phase (rad), from the
    scatter of ``blocks`` block means (each many filter time constants long)."""
    z = np.asarray(x_v) + 1j * np.asarray(y_v)
    n = len(z) // blocks
    if n < 2:
        raise RuntimeError(f"a phase recording of {len(z)} samples is too short to average")
    means = z[: n * blocks].reshape(blocks, n).mean(axis=1)
    zm = complex(np.mean(means))
    phases = np.angle(means / zm)
    return zm, float(np.std(phases, ddof=1) / math.sqrt(blocks))


def locate(
    station: Station,
    probe: Probe,
    spec: DeviceSpec,
    mode_name: str,
    *,
    sweep: DataStream | None = None,
    avg_tc: float = 40.0,
) -> ResonanceFit:
    """Sweep-locate and fit a mode under the present drive.

    The sense mode is searched down to 5 % below its catalog frequency: the sidewall bias
    a sense-mode probe needs softens it by hundreds of hertz.
    """
    mode = spec.mode(mode_name)
    where = f"{spec.id} {mode_name} mode"
    rng = spec.sweep_hz
    if mode_name == "sense":
        rng = (min(rng[0], 0.95 * mode.f0_hz), rng[1])
    # the lock point is the fit's phase at its f0: its error is the fit's (about 11 mHz on
    # cantilever 1 with 10 tc of averaging per point; 40 tc halve it)
    fit, res = locate_mode(
        station, probe, rng, mode.f0_hz, mode.q_initial, where=where, avg_tc=avg_tc
    )
    if sweep is not None:
        append_sweep(sweep, res[probe.demod], probe)
    return fit


# ---------------------------------------------------------------------------------- suspenders
def check_suspend_settings(
    timeout_s: float, resume_after_s: float | None, relock_interval_s: float | None
) -> None:
    """The suspender settings of a PLL recording, checked before anything is touched."""
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"suspend_timeout_s must be finite and > 0, got {timeout_s}")
    if resume_after_s is not None:
        if not (math.isfinite(resume_after_s) and resume_after_s >= 0):
            raise ValueError(f"resume_after_s must be finite and >= 0, got {resume_after_s}")
        if resume_after_s >= timeout_s:
            raise ValueError(
                f"resume_after_s ({resume_after_s:g} s) must be below suspend_timeout_s "
                f"({timeout_s:g} s): no suspension could end"
            )
    if relock_interval_s is not None and not (
        math.isfinite(relock_interval_s) and relock_interval_s > 0
    ):
        raise ValueError(f"relock_interval_s must be finite and > 0, got {relock_interval_s}")


def loop_settle_s(design: PLLDesign, agc: bool, taus: float = 5.0) -> float:
    """``taus`` × the slowest of the PLL's closed-loop time constant 1/(2π BW), the mode's
    decay time and (with AGC) the amplitude loop's (4 decay times)."""
    agc_tau = 4.0 * design.tau_s if agc else 0.0
    return taus * max(1.0 / (2 * math.pi * design.bandwidth_hz), design.tau_s, agc_tau)


@dataclass
class TrackedMode:
    """A locked mode a recording depends on, and what it takes to lock it again."""

    lock: Lock
    fit: ResonanceFit
    mode: str  # "drive" or "sense"
    electrode: str  # "bottom" or "side"
    vdc_v: float
    vac_pk_v: float
    pid: int | None = None  # its AGC PID, if any


class LockGuard:
    """Suspenders of a PLL recording: one per PLL (relocking it while unlocked) and one for
    the HF2 input overload, with the per-poll flags they start from.

    The procedure calls :meth:`poll` after each recorded chunk (the flags it writes with
    the chunk), then :meth:`~labgyro.run.Run.checkpoint`: the suspenders use the flags of
    that poll rather than reading the instrument again, and read it afresh while the run
    is suspended. :meth:`installed` adds the suspenders to the run (and turns the driver's
    overload error off, the suspender taking its place) for the recording only.

    An unlocked PLL is relocked every ``relock_interval_s`` (not while an input clips): its
    AGC PID off, the drive back at its locking amplitude, :func:`~procedures.lock_mode` from
    the fit it was first locked from, then the PID restarted with its settings (same
    setpoint). ``after_relock(mode)`` is then called (e.g. to set the detector's rate again).
    """

    OVERLOAD = "HF2 input overload"

    def __init__(
        self,
        station: Station,
        device: str,
        spec: DeviceSpec,
        modes: Sequence[TrackedMode],
        *,
        bandwidth_hz: float,
        range_linewidths: float,
        lock_timeout_s: float | None,
        timeout_s: float,
        resume_after_s: float,
        poll_s: float,
        relock_interval_s: float | None = None,
        after_relock: Callable[[TrackedMode], None] | None = None,
    ) -> None:
        self.station = station
        self.device = device
        self.spec = spec
        self.modes = list(modes)
        self.bandwidth_hz = bandwidth_hz
        self.range_linewidths = range_linewidths
        self.lock_timeout_s = lock_timeout_s
        self.timeout_s = timeout_s
        self.resume_after_s = resume_after_s
        self.poll_s = poll_s
        self.relock_interval_s = (
            max(1.0, 20.0 / bandwidth_hz) if relock_interval_s is None else relock_interval_s
        )
        self.after_relock = after_relock
        loops = station.hf2.loops
        self._pid = {m.pid: loops.pid_settings(m.pid) for m in self.modes if m.pid is not None}
        self.inputs = sorted({m.lock.probe.input for m in self.modes})
        self._fresh_pll: dict[int, PLLStatus] = {}
        self._fresh_over: list[int] | None = None
        self._unlocked_since: dict[int, float] = {}
        self._last_try: dict[int, float] = {}
        #: relock attempts, and those that locked
        self.relock_attempts = 0
        self.relocks = 0

    @staticmethod
    def pll_name(m: TrackedMode) -> str:
        """The name of a mode's lock suspender."""
        return f"PLL {m.lock.pll} lock ({m.mode} mode)"

    def suspenders(self) -> list[Suspender]:
        """One suspender per PLL, then the overload one."""
        out = [
            Suspender(
                self.pll_name(m),
                self._pll_condition(m),
                timeout_s=self.timeout_s,
                resume_after_s=self.resume_after_s,
                poll_s=self.poll_s,
            )
            for m in self.modes
        ]
        out.append(
            Suspender(
                self.OVERLOAD,
                self._overload_condition,
                timeout_s=self.timeout_s,
                resume_after_s=self.resume_after_s,
                poll_s=self.poll_s,
            )
        )
        return out

    @contextlib.contextmanager
    def installed(self, run: Run) -> Iterator[LockGuard]:
        """The suspenders on ``run`` (and the driver's overload error off) meanwhile."""
        hf2 = self.station.hf2
        check = hf2.check_overload
        added: list[str] = []
        try:
            hf2.check_overload = False
            for s in self.suspenders():
                run.add_suspender(s)
                added.append(s.name)
            yield self
        finally:
            hf2.check_overload = check
            for name in added:
                with contextlib.suppress(KeyError, RuntimeError):
                    run.remove_suspender(name)

    # ------------------------------------------------------------------ readings
    def _overloaded(self) -> list[int]:
        hf2 = self.station.hf2
        return [i for i in self.inputs if hf2.input_overloaded(i)]

    def poll(self) -> tuple[list[bool], bool]:
        """Read the lock flags (one per mode) and whether an input clips, for this poll."""
        status, over = self.station.hf2.loops.poll_status(
            [m.lock.pll for m in self.modes], self.inputs
        )  # one round trip for the poll's flags
        self._fresh_pll = {m.lock.pll: s for m, s in zip(self.modes, status, strict=True)}
        self._fresh_over = over
        return [s.locked for s in status], bool(over)

    def _overload_condition(self) -> tuple[bool, Any, str]:
        over, self._fresh_over = self._fresh_over, None
        if over is None:
            over = self._overloaded()
        name = self.station.hf2.name
        if not over:
            return True, False, f"{name}: signal input(s) {self.inputs} not clipping"
        flags = ", ".join(f"status/flags/adcclip/{i} = 1" for i in over)
        return (
            False,
            True,
            f"{name}: input overload ({flags}) on signal input(s) {over}: samples from a "
            "clipping input are not data; lower the HF2TA gain or the drive, or raise the "
            "input range",
        )

    def _pll_condition(self, m: TrackedMode) -> Callable[[], tuple[bool, Any, str]]:
        pll = m.lock.pll
        where = f"{self.station.hf2.name}: PLL {pll} ({self.device} {m.mode} mode)"

        def condition() -> tuple[bool, Any, str]:
            s = self._fresh_pll.pop(pll, None)
            if s is None:
                s = self.station.hf2.loops.pll_status(pll)
            if s.locked:
                self._unlocked_since.pop(pll, None)
                self._last_try.pop(pll, None)
                return True, True, f"{where} locked"
            now = self.station.clock.now()
            since = self._unlocked_since.setdefault(pll, now)
            last = self._last_try.setdefault(pll, now)
            lasted = f" for {now - since:.3g} s" if now > since else ""
            text = (
                f"{where} unlocked{lasted}: phase error {s.error_deg:+.1f}°, "
                f"oscillator {s.freq_delta_hz:+.3g} Hz from the lock's centre"
            )
            if now - last >= self.relock_interval_s:
                self._last_try[pll] = now
                over = self._overloaded()
                if over:
                    text += f"; not relocked while signal input(s) {over} clip"
                else:
                    why = self._relock(m)
                    if why is None:
                        return True, True, f"{where} relocked"
                    text += f"; relock attempt {self.relock_attempts} failed: {why}"
            return False, False, text

        return condition

    def _relock(self, m: TrackedMode) -> str | None:
        """Lock ``m`` again from its fit; None on success, else why not."""
        st = self.station
        loops = st.hf2.loops
        self.relock_attempts += 1
        if m.pid is not None:
            loops.pid_off(m.pid)
        loops.pll_off(m.lock.pll)
        st.set_drive(self.device, vdc_v=m.vdc_v, vac_pk_v=m.vac_pk_v, electrode=m.electrode)
        try:
            m.lock = lock_mode(
                st,
                m.lock.probe,
                self.spec,
                m.mode,
                bandwidth_hz=self.bandwidth_hz,
                range_linewidths=self.range_linewidths,
                lock_timeout_s=self.lock_timeout_s,
                fit=m.fit,
                lock_at_hz=m.lock.f_lock_hz,  # where it was locked, at the same phase
                setpoint_deg=m.lock.setpoint_deg,
            )
        except RuntimeError as exc:
            if isinstance(exc, LabgyroError):
                raise
            return str(exc)
        if m.pid is not None:
            p = self._pid[m.pid]
            loops.configure_pid(
                m.pid,
                input=p.input,
                input_channel=p.input_channel,
                output=p.output,
                output_channel=p.output_channel,
                setpoint=p.setpoint,
                p=p.p,
                i=p.i,
                d=p.d,
                center=p.center,
                range=p.range,
            )
        self.relocks += 1
        if self.after_relock is not None:
            self.after_relock(m)
        return None
