"""Plateau-sweep block: one die driven open loop, swept across its resonance.

A :class:`SweptDie` is one die's state across a run (bias, drive, the last f0 and Q, its
averaging). Inside :func:`driven` (its drive on, off again on every exit path) the protocol calls
:func:`measure_die` (coarse search the first time, a fine sweep re-centred up to three times,
the drive lowered when the fit shows more motion than wanted, averaging rescaled toward an f0
error target) or :func:`quick_estimate` (a short sweep, e.g. for a settling criterion).

Drive, two schemes (:class:`DieDrive` ``scheme``):

* ``"3w"`` (the thesis's Table 6.4 scheme, the default): pure AC at ``f0/2`` on the bottom
  electrode, no DC bias, the motion read at the 3rd harmonic of the drive oscillator. The
  amplitude is the catalog's thermal ``drive_v_peak`` (10 V pk, thesis Table 6.4) unless
  given, accepted by the interlock first; the model's own small-motion estimate
  (:func:`labgyro.analysis.half_frequency_drive`, at the catalog Q of the run's state) must
  keep the motion within ``max_plate_gap_fraction`` of a plate's gap or
  ``max_comb_travel_fraction`` of a comb's travel, else the amplitude is lowered to the
  largest that does (motion ∝ A²) and the die carries a warning saying so.
* ``"1w"``: bias at a fraction of the pull-in voltage and the AC amplitude that moves the die
  a fraction of its gap at resonance (parallel-plate estimate ``x/g = 8 Q Vdc Vac /
  (27 V_pi²)``), capped.

The HF2TA gain is the largest decade that keeps the predicted feedthrough (``2π f Cp Vac``,
``f`` the drive frequency) within ``0.6 ×`` a 2 V input range.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from drivers.zurich import SweepResult, SweepSettings
from labgyro.analysis import ResonanceFit, fit_resonance, half_frequency_drive
from labgyro.catalog import DeviceSpec
from labgyro.run import DataStream
from labgyro.station import Station
from procedures.blocks._overload import overload_context
from procedures.blocks._probe import (
    Probe,
    dc_bias_probe,
    gap_fraction_3w,
    half_frequency_probe,
    mech_freq,
)
from procedures.blocks._sweeps import edge_background, search_range_hz

__all__ = [
    "CURRENT_GAINS_V_PER_A",
    "DieDrive",
    "DieSweep",
    "PureAcDrive",
    "SweptDie",
    "configure_die_input",
    "driven",
    "measure_die",
    "pure_ac_drive",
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
    scheme : {"3w", "1w"}
        Pure AC at f0/2 with 3ω detection (the thesis's Table 6.4 scheme), or the 1ω DC-bias
        scheme (``vdc_fraction``, ``motion_gap_fraction``, ``max_vac_pk_v``).
    drive_vpk : float or None
        ``"3w"``: the AC amplitude at the die (V peak); None takes the catalog's thermal
        ``drive_v_peak`` (else half its test drive, peak to peak).
    max_plate_gap_fraction, max_comb_travel_fraction : float
        ``"3w"``: the largest motion at resonance the drive may cause by the model's estimate,
        of a plate's gap and of a comb's travel; above it the amplitude is lowered (warned).
    """

    q_state: str
    vdc_fraction: float
    motion_gap_fraction: float
    max_vac_pk_v: float
    current_gain_v_per_a: float | None
    avg_s: float
    scheme: str = "3w"
    drive_vpk: float | None = None
    max_plate_gap_fraction: float = 0.1
    max_comb_travel_fraction: float = 0.5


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


@dataclass(frozen=True)
class PureAcDrive:
    """A die's pure-AC (3ω) amplitude and what the model predicts of it.

    Attributes
    ----------
    requested_pk_v : float
        The amplitude asked for (the catalog's thermal ``drive_v_peak`` by default).
    vac_pk_v : float
        The amplitude used: the requested one, or the largest safe one below it.
    motion_m : float
        Predicted motion amplitude at resonance at ``vac_pk_v`` (small-motion model).
    limit_m : float
        The largest motion allowed (a fraction of the gap, or of a comb's travel).
    softening_hz : float
        Predicted shift of the resonance by the drive's ``⟨V²⟩ = A²/2`` (a plate's
        electrostatic spring, ``−f0 · 2 A² / (27 V_pi²)``; 0 on a comb).
    detection_bias_hz : float
        Predicted offset of the fitted 3ω peak from that resonance: a plate's ``C(x)`` is
        not linear, its ``x²/g²`` term adds ``(X/2g) L²`` to the 3ω line ``L`` (phase 2φ),
        which moves a Lorentzian fit by ``−(X/g) (f0/Q) / 4`` (cantilever-1 aged at 10 V pk:
        −37 Hz, nearly the same at every plateau since ``X ∝ Q``); 0 on a comb (linear C).
    warning : str or None
        Why the amplitude is below the requested one, if it is.
    search_pk_v : float
        The amplitude of the first (coarse) search: the smaller of ``vac_pk_v`` and the one
        the model allows at the highest Q the catalog gives the die (a die in another state
        than assumed is not driven into contact while it is located).
    measured_motion_m : float
        The motion at ``vac_pk_v`` from the search's 3ω current (NaN before the search).
    """

    requested_pk_v: float
    vac_pk_v: float
    motion_m: float
    limit_m: float
    softening_hz: float
    detection_bias_hz: float = 0.0
    warning: str | None = None
    search_pk_v: float = 0.0
    measured_motion_m: float = math.nan


def _motion_m(spec: DeviceSpec, q: float, vac_pk_v: float) -> float:
    """The model's motion at resonance of a pure-AC drive on the bottom electrode."""
    el = spec.electrode("bottom")
    return half_frequency_drive(
        vac_pk_v=vac_pk_v,
        mass_kg=spec.modal_mass_kg,
        f0_hz=spec.mode("drive").f0_hz,
        q=q,
        gap_m=spec.geometry["gap_m"],
        area_m2=spec.effective_electrode_area_m2,
        dcdx_f_per_m=el.dcdx_f_per_m if el.is_comb else None,
    ).motion_m


def pure_ac_drive(spec: DeviceSpec, q: float, drive: DieDrive) -> PureAcDrive:
    """The pure-AC amplitude of ``drive`` on die ``spec`` at quality factor ``q``.

    The requested amplitude (``drive.drive_vpk``, else the catalog's thermal
    ``drive_v_peak``, else half the test drive) if the model's motion at resonance stays
    within the limit (``max_plate_gap_fraction`` of the gap, ``max_comb_travel_fraction``
    of a comb's travel); else the largest amplitude that does, with a warning.
    """
    thermal = spec.thermal
    requested = drive.drive_vpk
    if requested is None and thermal is not None and thermal.drive_v_peak is not None:
        requested = float(thermal.drive_v_peak)
    if requested is None:
        requested = 0.5 * spec.test_drive_vpp
    el = spec.electrode("bottom")
    gap = spec.geometry["gap_m"]
    if el.is_comb:
        limit, what = drive.max_comb_travel_fraction * float(el.travel_m or 0.0), "comb travel"
    else:
        limit, what = drive.max_plate_gap_fraction * gap, "gap"
    vac, motion = requested, _motion_m(spec, q, requested)
    warning = None
    if motion > limit:
        vac = requested * math.sqrt(limit / motion)
        vac = math.floor(vac * 100.0) / 100.0  # a round amplitude, below the limit
        warning = (
            f"{spec.id}: {requested:g} V pk pure AC would move its drive mode "
            f"{motion * 1e6:.3g} um at Q {q:g} (the model's estimate), above the "
            f"{limit * 1e6:.3g} um allowed ({what}): driven at {vac:g} V pk instead, so its "
            "absolute f(T) carries another drive's softening than the thesis's"
        )
        motion = _motion_m(spec, q, vac)
    softening = bias = 0.0
    if not el.is_comb:
        f0 = spec.mode("drive").f0_hz
        softening = -f0 * 2.0 * vac**2 / (27.0 * spec.pull_in_v**2)
        bias = -(motion / gap) * (f0 / q) / 4.0
    q_max = max(q, _catalog_q(spec, "initial"), _catalog_q(spec, "aged"))
    search = vac
    if _motion_m(spec, q_max, vac) > limit:
        search = math.floor(vac * math.sqrt(limit / _motion_m(spec, q_max, vac)) * 100.0) / 100.0
    return PureAcDrive(
        requested, vac, motion, limit, softening, bias, warning, search_pk_v=max(search, 0.01)
    )


@dataclass
class SweptDie:
    """Per-device state during a run (``ac``: the pure-AC drive of the ``"3w"`` scheme)."""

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
    ac: PureAcDrive | None = None
    #: the 3ω drive raised from its search amplitude after a fit measured the die's Q
    sized: bool = False

    @property
    def divisor(self) -> int:
        """Mechanical frequency / drive oscillator frequency (2 in the 3ω scheme)."""
        return self.probe.divisor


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
    """The HF2TA decade for the feedthrough of ``vac_pk_v`` at drive frequency ``f_hz``."""
    if given is not None:
        return float(given)
    i_ft = 2 * math.pi * f_hz * spec.parasitic_capacitance_f * vac_pk_v / math.sqrt(2.0)
    for g in CURRENT_GAINS_V_PER_A:
        if i_ft * g <= _INPUT_HEADROOM * _INPUT_RANGE_V:
            return g
    return CURRENT_GAINS_V_PER_A[-1]


def swept_die(station: Station, device_id: str, drive: DieDrive) -> SweptDie:
    """A die's starting state from the catalog; its probe checks the drive interlock.

    The ``"3w"`` scheme checks the requested amplitude first (a drive above the die's limit is
    refused, not lowered), then lowers it to the safe motion if it must (:func:`pure_ac_drive`).
    """
    spec = station.device_spec(device_id)
    q = _catalog_q(spec, drive.q_state)
    f0 = spec.mode("drive").f0_hz
    if drive.scheme == "3w":
        ac = pure_ac_drive(spec, q, drive)
        station.check_drive(device_id, vdc_v=0.0, vac_pk_v=ac.requested_pk_v)  # interlock
        probe = half_frequency_probe(station, device_id, "bottom", vac_pk_v=ac.vac_pk_v)
        gain = _choose_gain(spec, f0 / 2.0, ac.vac_pk_v, drive.current_gain_v_per_a)
        vac0 = ac.search_pk_v  # until the first fit has measured the die's Q
        return SweptDie(
            device_id, spec, probe, 0.0, vac0, q, f0, gain, drive, avg_s=drive.avg_s, ac=ac
        )
    vdc = drive.vdc_fraction * spec.pull_in_v
    vac = _vac_for_motion(spec, q, vdc, drive)
    probe = dc_bias_probe(station, device_id, "bottom", vdc_v=vdc, vac_pk_v=vac)  # interlock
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


def _configure_demod(station: Station, probe: Probe, tc_s: float, rate_hz: float) -> None:
    """The probe's demodulator at its harmonic of the drive oscillator."""
    station.hf2.configure_demod(
        probe.demod,
        input=probe.input,
        osc=probe.osc,
        tc_s=tc_s,
        rate_hz=rate_hz,
        harmonic=probe.harmonic,
        order=probe.order,
    )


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
    _configure_demod(station, probe, tc, rate)
    lo = max(1.0, center_hz - half)
    station.hf2.set_oscillator(probe.osc, lo / probe.divisor)
    station.clock.sleep(settle + 10 * tc)
    res = station.hf2.sweep_multi(
        SweepSettings(
            lo / probe.divisor,
            (center_hz + half) / probe.divisor,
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
            "wiring, the drive (scheme, drive_vpk; 1w: vdc_fraction, motion_gap_fraction) or "
            "q_state"
        ) from exc
    return fit, res


@contextlib.contextmanager
def driven(station: Station, die: SweptDie) -> Iterator[None]:
    """The die's drive on (at its guess, bias and amplitude) inside, off on every exit path."""
    station.hf2.set_oscillator(die.probe.osc, die.f_guess_hz / die.divisor)
    station.set_drive(die.device, vdc_v=die.vdc_v, vac_pk_v=die.vac_pk_v)
    try:
        with overload_context(station, die.probe.output, die.probe.input):
            yield
    finally:
        station.hf2.configure_output(die.probe.output, amplitude_vpk=0.0, offset_v=0.0, on=False)


def _coarse(station: Station, die: SweptDie) -> float:
    """Locate the resonance over the catalog's sweep range (drive on); returns the peak.

    The 3ω drive searches at its ``search_pk_v`` (safe at the highest catalog Q: the die's
    drive until the first fit, :func:`_drive_from_search`).
    """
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
    _configure_demod(station, p, tc, rate)
    station.hf2.set_oscillator(p.osc, lo / p.divisor)
    station.clock.sleep(3 * tau + 10 * tc)
    res = station.hf2.sweep_multi(
        SweepSettings(
            lo / p.divisor,
            hi / p.divisor,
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


def _drive_from_search(station: Station, die: SweptDie, fit: ResonanceFit) -> None:
    """The 3ω working drive after the first fine fit at the search amplitude: the larger of
    the model's motion at the fitted Q and the motion measured from the fitted 3ω peak
    (:func:`procedures.blocks.gap_fraction_3w`), scaled as A² to the requested amplitude;
    lowered (with a warning) when above the limit. The drive is then set."""
    ac = die.ac
    assert ac is not None
    spec, gap, a_s = die.spec, die.spec.geometry["gap_m"], ac.search_pk_v
    frac = gap_fraction_3w(fit.amplitude, a_s, fit.f0_hz / 2.0, spec, "bottom", die.transimpedance)
    measured_m = frac * gap * (ac.requested_pk_v / a_s) ** 2
    model = pure_ac_drive(spec, fit.q, replace(die.drive, drive_vpk=ac.requested_pk_v))
    vac, warning = model.vac_pk_v, model.warning
    if measured_m > ac.limit_m and measured_m > model.motion_m:
        vac = math.floor(a_s * math.sqrt(ac.limit_m / (frac * gap)) * 100.0) / 100.0
        warning = (
            f"{die.device}: {ac.requested_pk_v:g} V pk pure AC would move its drive mode "
            f"{measured_m * 1e6:.3g} um (measured from the 3w current at {a_s:g} V pk), "
            f"above the {ac.limit_m * 1e6:.3g} um allowed: driven at {vac:g} V pk instead, "
            "so its absolute f(T) carries another drive's softening than the thesis's"
        )
    vac = max(min(vac, ac.requested_pk_v), 0.01)
    die.ac = replace(
        model,
        vac_pk_v=vac,
        motion_m=_motion_m(spec, fit.q, vac),
        warning=warning,
        search_pk_v=a_s,
        measured_motion_m=frac * gap * (vac / a_s) ** 2,
    )
    die.vac_pk_v = vac
    station.set_drive(die.device, vdc_v=0.0, vac_pk_v=vac)


def _size_drive(station: Station, die: SweptDie, first: ResonanceFit) -> None:
    """The die's guesses from its first fit (at the search amplitude), then its working
    3ω drive (:func:`_drive_from_search`)."""
    die.f_guess_hz, die.q_guess = first.f0_hz, first.q
    _drive_from_search(station, die, first)
    die.sized = True


def _lower_if_too_much(station: Station, die: SweptDie, q_fit: float) -> bool:
    """A fitted Q higher than assumed: lower the drive (and say so) if the motion it now
    predicts is above the scheme's limit; whether it was lowered."""
    drive = die.drive
    if die.ac is None:  # 1ω: twice the target motion
        motion = _motion_fraction(die.spec, q_fit, die.vdc_v, die.vac_pk_v)
        if motion <= 2 * drive.motion_gap_fraction:
            return False
        die.vac_pk_v = _vac_for_motion(die.spec, q_fit, die.vdc_v, drive)
    else:
        if _motion_m(die.spec, q_fit, die.vac_pk_v) <= die.ac.limit_m * (1 + 1e-9):
            return False
        ac = pure_ac_drive(die.spec, q_fit, replace(drive, drive_vpk=die.ac.requested_pk_v))
        die.vac_pk_v = ac.vac_pk_v
        die.ac = replace(
            ac, search_pk_v=die.ac.search_pk_v, measured_motion_m=die.ac.measured_motion_m
        )
    station.set_drive(die.device, vdc_v=die.vdc_v, vac_pk_v=die.vac_pk_v)
    return True


def _fit_centred(
    station: Station, die: SweptDie, sweep: DieSweep
) -> tuple[ResonanceFit, SweepResult]:
    """Sweep, re-centred (and the drive lowered on too much motion) up to three times."""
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
        lw_ratio = (fit.f0_hz / fit.q) / (center / q)
        recentre = abs(fit.f0_hz - center) > 0.1 * sweep.span_linewidths * center / q
        too_much = _lower_if_too_much(station, die, fit.q)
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
    if sweep.watchdog_s is not None:  # the plate hears nothing during a sweep
        die.avg_s = min(die.avg_s, 0.5 * sweep.watchdog_s / sweep.points)
    if not die.located:
        die.f_guess_hz = _coarse(station, die)
        die.located = True
    if die.ac is not None and not die.sized:  # a fit at the search amplitude first
        first, _ = _fit_centred(station, die, sweep)
        _size_drive(station, die, first)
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

    def sweep() -> ResonanceFit:  # at the die's guess as it stands (sizing may move it)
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

    if die.ac is not None and not die.sized:  # a fit at the search amplitude first
        _size_drive(station, die, sweep())
    return sweep()
