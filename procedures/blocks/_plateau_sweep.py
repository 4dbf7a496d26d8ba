"""Plateau-sweep block: one die biased and driven at a target motion, swept across its resonance.

A :class:`SweptDie` is one die's state across a run (bias, drive, the last f0 and Q, its
averaging). Inside :func:`driven` (its drive on, off again on every exit path) the protocol calls
:func:`measure_die` (coarse search the first time, a fine sweep re-centred up to three times,
the drive lowered when the fit shows more motion than wanted, averaging rescaled toward an f0
error target) or :func:`quick_estimate` (a short sweep, e.g. for a settling criterion).

Drive: bias at a fraction of the pull-in voltage and the AC amplitude that moves the die a
fraction of its gap at resonance (parallel-plate estimate ``x/g = 8 Q Vdc Vac / (27 V_pi²)``),
capped. The HF2TA gain is the largest decade that keeps the predicted feedthrough
(``2π f Cp Vac``) within ``0.6 ×`` a 2 V input range.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from drivers.zurich import SweepResult, SweepSettings
from labgyro.analysis import ResonanceFit, fit_resonance
from labgyro.catalog import DeviceSpec
from labgyro.run import DataStream
from labgyro.station import Station
from procedures.blocks._overload import overload_context
from procedures.blocks._probe import Probe, dc_bias_probe, mech_freq
from procedures.blocks._sweeps import edge_background, search_range_hz

__all__ = [
    "CURRENT_GAINS_V_PER_A",
    "DieDrive",
    "DieSweep",
    "SweptDie",
    "configure_die_input",
    "driven",
    "measure_die",
    "quick_estimate",
    "swept_die",
]

#: HF2TA current gains tried (decades, V/A), largest first.
CURRENT_GAINS_V_PER_A = (1e8, 1e7, 1e6, 1e5, 1e4, 1e3, 1e2)
#: HF2 input range of the sweeps, V (the instrument's largest).
_INPUT_RANGE_V = 2.0
#: Largest predicted |demodulator output| allowed, as a fraction of the input range.
_INPUT_HEADROOM = 0.6


@dataclass(frozen=True)
class DieDrive:
    """How a die is biased and driven.

    Attributes
    ----------
    q_state : {"aged", "initial"}
        Which catalog Q the drive, spans and timing start from.
    vdc_fraction : float
        DC bias as a fraction of the catalog pull-in voltage.
    motion_gap_fraction, max_vac_pk_v : float
        Target motion at resonance (fraction of the gap) that sets the AC drive, and its cap.
    current_gain_v_per_a : float or None
        HF2TA gain; None chooses it from the predicted feedthrough.
    avg_s : float
        Averaging per sweep point (lab s) at the first sweep.
    """

    q_state: str
    vdc_fraction: float
    motion_gap_fraction: float
    max_vac_pk_v: float
    current_gain_v_per_a: float | None
    avg_s: float


@dataclass(frozen=True)
class DieSweep:
    """A fine sweep of :func:`measure_die`.

    Attributes
    ----------
    points, span_linewidths
        Points over ``span_linewidths`` linewidths.
    f0_target_err_hz, min_avg_s, max_avg_s
        After each sweep the averaging is rescaled so that the f0 error comes out near the
        target (error ∝ 1/√averaging), within the bounds; None keeps it.
    watchdog_s : int or None
        A sweep lasts at most half of it (the plate hears nothing meanwhile).
    """

    points: int
    span_linewidths: float
    f0_target_err_hz: float | None
    min_avg_s: float
    max_avg_s: float
    watchdog_s: int | None


@dataclass
class SweptDie:
    """Per-device state during a run."""

    device: str
    spec: DeviceSpec
    probe: Probe
    vdc_v: float
    vac_pk_v: float
    q_guess: float
    f_guess_hz: float
    gain_v_per_a: float
    drive: DieDrive
    avg_s: float = 1.0
    transimpedance: float = 1.0
    located: bool = False


def _catalog_q(spec: DeviceSpec, q_state: str) -> float:
    mode = spec.mode("drive")
    if q_state == "aged" and mode.has_aged_q:
        return float(mode.q_aged)
    return float(mode.q_initial)


def _vac_for_motion(spec: DeviceSpec, q: float, vdc_v: float, drive: DieDrive) -> float:
    """AC amplitude (V peak) giving ``motion_gap_fraction`` at resonance, capped."""
    vpi = spec.pull_in_v
    vac = drive.motion_gap_fraction * 27.0 * vpi**2 / (8.0 * q * abs(vdc_v))
    return float(min(vac, drive.max_vac_pk_v))


def _motion_fraction(spec: DeviceSpec, q: float, vdc_v: float, vac_pk_v: float) -> float:
    return 8.0 * q * abs(vdc_v) * vac_pk_v / (27.0 * spec.pull_in_v**2)


def _choose_gain(spec: DeviceSpec, f_hz: float, vac_pk_v: float, given: float | None) -> float:
    if given is not None:
        return float(given)
    i_ft = 2 * math.pi * f_hz * spec.parasitic_capacitance_f * vac_pk_v / math.sqrt(2.0)
    for g in CURRENT_GAINS_V_PER_A:
        if i_ft * g <= _INPUT_HEADROOM * _INPUT_RANGE_V:
            return g
    return CURRENT_GAINS_V_PER_A[-1]


def swept_die(station: Station, device_id: str, drive: DieDrive) -> SweptDie:
    """A die's starting state from the catalog; its DC-bias probe checks the drive interlock."""
    spec = station.device_spec(device_id)
    q = _catalog_q(spec, drive.q_state)
    vdc = drive.vdc_fraction * spec.pull_in_v
    vac = _vac_for_motion(spec, q, vdc, drive)
    probe = dc_bias_probe(station, device_id, "bottom", vdc_v=vdc, vac_pk_v=vac)  # interlock
    f0 = spec.mode("drive").f0_hz
    gain = _choose_gain(spec, f0, vac, drive.current_gain_v_per_a)
    return SweptDie(device_id, spec, probe, vdc, vac, q, f0, gain, drive, avg_s=drive.avg_s)


def _timing(f0_hz: float, q: float, avg_s: float) -> tuple[float, float, float, float]:
    """(tc_s, rate_hz, settle_s, avg_tc) of a sweep point averaging ``avg_s``.

    The filter time constant is a quarter of the mode's decay time, but not shorter than
    10 ms (the points are averaged over ``avg_s`` anyway: a longer filter costs no
    precision, and its lower sample rate, four samples per time constant, far fewer
    samples), nor longer than ``avg_s/10``; the point waits for the mechanical transient to
    decay to 1e-3 (the sweeper adds the filter's own settling, about 9 time constants).
    """
    tau = q / (math.pi * f0_hz)
    tc = min(1.0, avg_s / 10.0, max(1e-5, tau / 4.0, 0.01))
    rate = min(230e3, max(10.0, 4.0 / tc))
    return tc, rate, tau * math.log(1e3), avg_s / tc


def configure_die_input(station: Station, die: SweptDie) -> None:
    """HF2TA gain and input range of a die's input (its drive is set by the sweeps)."""
    if station.hf2ta is not None:
        die.transimpedance = station.hf2ta.configure(
            die.probe.input, current_gain_v_per_a=die.gain_v_per_a
        ).transimpedance_v_per_a
    station.hf2.configure_input(die.probe.input, range_v=_INPUT_RANGE_V)


def _sweep(
    station: Station,
    die: SweptDie,
    center_hz: float,
    q: float,
    *,
    points: int,
    span_linewidths: float,
    avg_s: float,
) -> tuple[ResonanceFit, SweepResult]:
    """One sweep across the die's resonance (drive on) and its fit."""
    probe = die.probe
    lw = center_hz / q
    half = 0.5 * span_linewidths * lw
    tc, rate, settle, avg_tc = _timing(center_hz, q, avg_s)
    station.hf2.configure_demod(
        probe.demod, input=probe.input, osc=probe.osc, tc_s=tc, rate_hz=rate, order=probe.order
    )
    lo = max(1.0, center_hz - half)
    station.hf2.set_oscillator(probe.osc, lo)
    station.clock.sleep(settle + 10 * tc)
    res = station.hf2.sweep_multi(
        SweepSettings(
            lo,
            center_hz + half,
            points,
            demod=probe.demod,
            osc=probe.osc,
            settle_s=settle,
            settle_inaccuracy=1e-3,
            avg_samples=8,
            avg_tc=avg_tc,
        )
    )[probe.demod][0]
    try:
        fit = fit_resonance(mech_freq(res, probe), res.z_v)
    except ValueError as exc:
        raise ValueError(
            f"{die.device}: no resonance found around {center_hz:.1f} Hz ({exc}); check the "
            "wiring, the drive (vdc_fraction, motion_gap_fraction) or q_state"
        ) from exc
    return fit, res


@contextlib.contextmanager
def driven(station: Station, die: SweptDie) -> Iterator[None]:
    """The die's drive on (at its guess, bias and amplitude) inside, off on every exit path."""
    station.hf2.set_oscillator(die.probe.osc, die.f_guess_hz)
    station.set_drive(die.device, vdc_v=die.vdc_v, vac_pk_v=die.vac_pk_v)
    try:
        with overload_context(station, die.probe.output, die.probe.input):
            yield
    finally:
        station.hf2.configure_output(die.probe.output, amplitude_vpk=0.0, offset_v=0.0, on=False)


def _coarse(station: Station, die: SweptDie) -> float:
    """Locate the resonance over the catalog's sweep range (drive on); returns the peak."""
    mode = die.spec.mode("drive")
    lo, hi = search_range_hz(die.spec.sweep_hz, mode.f0_hz, die.q_guess)
    lw = 0.5 * (lo + hi) / die.q_guess
    n = int(min(2000, max(41, math.ceil((hi - lo) / (lw / 2)))))
    tau = die.q_guess / (math.pi * 0.5 * (lo + hi))
    # not below 1 ms: a broad (aged) mode's τ/4 of tens of µs gives averaging windows of a
    # few samples; at half a linewidth per point the search needs no fast filter
    tc = min(1.0, max(1e-3, tau / 4.0))
    rate = min(230e3, max(10.0, 4.0 / tc))
    p = die.probe
    station.hf2.configure_demod(
        p.demod, input=p.input, osc=p.osc, tc_s=tc, rate_hz=rate, order=p.order
    )
    station.hf2.set_oscillator(p.osc, lo)
    station.clock.sleep(3 * tau + 10 * tc)
    res = station.hf2.sweep_multi(
        SweepSettings(
            lo,
            hi,
            n,
            demod=p.demod,
            osc=p.osc,
            settle_s=3 * tau,
            settle_inaccuracy=0.05,
            avg_samples=4,
            avg_tc=2.0,
        )
    )[p.demod][0]
    f = mech_freq(res, p)
    motional = np.abs(res.z_v - edge_background(f, res.z_v))
    return float(f[int(np.argmax(motional))])


def _fit_centred(
    station: Station, die: SweptDie, sweep: DieSweep
) -> tuple[ResonanceFit, SweepResult]:
    """Sweep, re-centred (and the drive lowered on too much motion) up to three times."""
    drive = die.drive
    fit: ResonanceFit | None = None
    res: SweepResult | None = None
    center, q = die.f_guess_hz, die.q_guess
    for _ in range(3):
        fit, res = _sweep(
            station,
            die,
            center,
            q,
            points=sweep.points,
            span_linewidths=sweep.span_linewidths,
            avg_s=die.avg_s,
        )
        motion = _motion_fraction(die.spec, fit.q, die.vdc_v, die.vac_pk_v)
        lw_ratio = (fit.f0_hz / fit.q) / (center / q)
        recentre = abs(fit.f0_hz - center) > 0.1 * sweep.span_linewidths * center / q
        too_much = motion > 2 * drive.motion_gap_fraction
        if too_much:  # a higher Q than assumed: lower the drive before going on
            die.vac_pk_v = _vac_for_motion(die.spec, fit.q, die.vdc_v, drive)
            station.set_drive(die.device, vdc_v=die.vdc_v, vac_pk_v=die.vac_pk_v)
        center, q = fit.f0_hz, fit.q
        if not (too_much or recentre or not 0.5 < lw_ratio < 2.0):
            break
    assert fit is not None and res is not None
    return fit, res


def measure_die(
    station: Station,
    die: SweptDie,
    sweep: DieSweep,
    *,
    stream: DataStream | None = None,
    plateau: int = 0,
) -> ResonanceFit:
    """Sweep and fit the die (call inside :func:`driven`); the sweep into ``stream``.

    The die's guesses follow the fit and its averaging is rescaled toward the f0 target.
    """
    if not die.located:
        die.f_guess_hz = _coarse(station, die)
    if sweep.watchdog_s is not None:  # the plate hears nothing during a sweep
        die.avg_s = min(die.avg_s, 0.5 * sweep.watchdog_s / sweep.points)
    fit, res = _fit_centred(station, die, sweep)
    die.located = True
    die.f_guess_hz, die.q_guess = fit.f0_hz, fit.q
    if sweep.f0_target_err_hz is not None and fit.f0_err_hz > 0:
        scale = (fit.f0_err_hz / sweep.f0_target_err_hz) ** 2
        die.avg_s = float(np.clip(die.avg_s * scale, sweep.min_avg_s, sweep.max_avg_s))
    if stream is not None:
        n = len(res.grid_hz)
        stream.append(
            frequency=mech_freq(res, die.probe),
            r=res.r_v,
            x=res.x_v,
            y=res.y_v,
            phase=res.phase_rad,
            x_std=res.x_std_v,
            y_std=res.y_std_v,
            count=res.count,
            plateau=np.full(n, plateau),
        )
    return fit


def quick_estimate(
    station: Station, die: SweptDie, *, points: int, span_linewidths: float, avg_s: float
) -> ResonanceFit:
    """A short sweep around the die's guess (call inside :func:`driven`) and its fit."""
    if not die.located:
        die.f_guess_hz = _coarse(station, die)
        die.located = True
    fit, _ = _sweep(
        station,
        die,
        die.f_guess_hz,
        die.q_guess,
        points=points,
        span_linewidths=span_linewidths,
        avg_s=avg_s,
    )
    return fit
