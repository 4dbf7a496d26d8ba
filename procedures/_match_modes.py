"""Electrostatic mode matching, measured: tune a DC bias, measure the split, iterate.

A circular drive needs the two modes within a fraction of a linewidth (the catalog's
cantilever is 9 Hz = 0.4 linewidth apart, the crab leg 12 Hz = 2 linewidths). A real bench
cannot set the mismatch (``--mismatch-hz`` is the simulator's); it can soften the *higher*
mode with a DC bias on that mode's electrode (the sidewall for the sense mode, the bottom
electrode for the drive mode): ``Δf ≈ −f0 ε0 A V² / (2 k g³)``, linear in ``V²``.

Protocol. Each mode is located alone with the thesis's pure-AC 3ω probe (``probe_vpk`` at
f0/2 on its own electrode, the tuning bias held on the tuned electrode). The modes are
matched where the circular drive will run them: the sidewall probe's amplitude is the one
that balances the motion of both axes (:func:`procedures.blocks.balance_ratio` of the fits,
as the circular drive sets it), because the AC's own ⟨V²⟩ spring softens each mode too (at
equal probes the cantilever's split moved by ~1 Hz once the side ran at its balanced
amplitude: 0.05 linewidth, enough to bend the orbit's line by 4 % FS). The probes start at
``probe_vpk`` and are lowered while either mode moves more than ``max_motion_gap_fraction``
of its gap (measured from the fit's 3ω current, :func:`procedures.blocks.gap_fraction_3w`):
at 0.8 V the crab leg moved ~0.6 gap, its resonances bent and its located frequencies
scattered by ±0.3 Hz (fit errors 0.15 Hz against a 0.058 Hz tolerance); the circular drive
then runs at the same amplitude (``characterize`` passes ``probe_vpk``). The first tuning
voltage comes from the catalog's softening law; each next one from a weighted least-squares
line of the measured split against ``V²`` through the last three points (the catalog slope
while that line is not significant). Within ten tolerances of the match, while the split's
error exceeds a quarter of the tolerance, the locates average ``fine_avg_tc`` filter time
constants per point (the circular drive's own precision). It
stops when ``|split| <= tolerance_linewidths`` linewidths *and* the split's error is below
half of that (a split inside the tolerance but not resolved is measured again), records
every iteration (``/entry/iterations``, with the split's error and the averaging) and the
tuning voltage, and refuses (before setting it) a voltage above the electrode's interlock
limit less the probe amplitude. Nothing in it assumes an electrode law beyond the first
step's catalog estimate: the slope it goes on with is the measured one.

The fits resolve ~6 mHz (cantilever-1, 40 tc) and carry a few mHz of bias, while a circular
orbit's line bends by ~55 ppm FS per mHz of split. With the HF2 MF option the match then
goes on where the orbit runs (:func:`_phase_split`): both electrodes on the bottom probe's
oscillator, each mode alone at the orbit's amplitude, one demodulator at the untuned mode's
frequency; the phase difference of the two readings over the fits' phase slopes is the
split (sensitivity 1, ±0.4 mHz in 60 s per mode on cantilever-1). The tuning voltage is
iterated on a least-squares line in V² through those splits alone, until ``|split| <=
orbit_tolerance_hz`` (2 mHz) with its error below half of it; the final ``split_hz`` is
that split, the fits' is kept as ``fit_split_hz``. Without the MF option the split stays
the fits' and a warning says so. docs/physics.md, "matching on the orbit".

A comb electrode (catalog ``electrodes``) does not soften its mode: when the higher mode's
electrode is a comb the modes cannot be matched electrostatically. The run then records the
measured split, does not iterate, and completes with ``converged`` false and a warning
saying why (crab-leg-2: both electrodes are combs).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from labgyro.analysis import ResonanceFit
from labgyro.catalog import EPSILON_0_F_PER_M, DeviceSpec
from labgyro.core import StationConfigError
from labgyro.run import DataStream, Field, Result
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    Probe,
    Progress,
    balance_ratio,
    block_phase,
    configure_detection,
    gap_fraction_3w,
    locate,
    open_run,
    overload_context,
    sweep_stream,
    timing,
    warning_results,
    wiring_probe,
)

__all__ = ["MatchModesConfig", "MatchModesOutcome", "run_match_modes"]

_ITER_FIELDS = [
    Field("iteration", "1", dtype="i8", long_name="iteration (0: no tuning bias)"),
    Field("tune_vdc", "V", long_name="DC bias on the tuned electrode (at the die)"),
    Field("f_drive", "Hz", long_name="located drive-mode frequency (3ω, bottom electrode)"),
    Field("f_sense", "Hz", long_name="located sense-mode frequency (3ω, sidewall electrode)"),
    Field("split", "Hz", long_name="f_sense - f_drive"),
    Field("split_err", "Hz", long_name="1-sigma error of the split (the two fits' f0 errors)"),
    Field("avg_tc", "1", long_name="filter time constants averaged per sweep point"),
    Field(
        "criterion",
        "1",
        dtype="i8",
        long_name="0: the two fits' f0; 1: the two modes' 3ω phases at one frequency",
    ),
]


@dataclass(frozen=True)
class MatchModesConfig:
    """Settings of a mode-matching run (voltages at the die)."""

    device: str = shared("--device")
    probe_vpk: float = field(
        default=0.8,
        metadata=param(
            "--probe-vpk", "V", "3ω probe: pure AC at f0/2 on each electrode (V peak)", metavar="V"
        ),
    )
    tolerance_linewidths: float = field(
        default=0.01,
        metadata=param("--tolerance-linewidths", "", "stop when |split| is below this"),
    )
    max_iterations: int = field(
        default=10, metadata=param("--max-iterations", "", "tuning steps at most")
    )
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    avg_tc: float = shared("--avg-tc", 40.0)
    max_motion_gap_fraction: float = field(
        default=0.1,
        metadata=param(
            "--max-motion-gap-fraction",
            "",
            "the probes are lowered until neither mode moves more than this fraction of its "
            "gap (measured from the 3ω current): a larger motion bends the resonance",
        ),
    )
    fine_avg_tc: float = field(
        default=400.0,
        metadata=param(
            "--fine-avg-tc",
            "",
            "averaging per sweep point within 10 tolerances of the match while the split's "
            "error exceeds a quarter of the tolerance (the circular drive's precision)",
        ),
    )

    orbit_tolerance_hz: float = field(
        default=0.002,
        metadata=param(
            "--orbit-tolerance-hz",
            "Hz",
            "after the fits, match on the two modes' 3ω phases at the orbit's frequency (one "
            "oscillator, the orbit's amplitudes) until |split| is below this and its error "
            "below half of it; 0: the fits only",
        ),
    )
    phase_record_s: float = field(
        default=60.0,
        metadata=param(
            "--phase-record-s",
            "s",
            "recording per mode of each phase measurement (its error goes as 1/sqrt of it)",
        ),
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.orbit_tolerance_hz) and self.orbit_tolerance_hz >= 0):
            raise ValueError(f"orbit_tolerance_hz must be >= 0, got {self.orbit_tolerance_hz}")
        if not (math.isfinite(self.phase_record_s) and self.phase_record_s > 0):
            raise ValueError(f"phase_record_s must be finite and > 0, got {self.phase_record_s}")
        if not (math.isfinite(self.probe_vpk) and self.probe_vpk > 0):
            raise ValueError(f"probe_vpk must be finite and > 0, got {self.probe_vpk}")
        if not 0 < self.tolerance_linewidths < 1:
            raise ValueError("tolerance_linewidths must be in (0, 1)")
        if not 1 <= self.max_iterations <= 20:
            raise ValueError("max_iterations must be in [1, 20]")
        if not 0 < self.max_motion_gap_fraction <= 0.3:
            raise ValueError("max_motion_gap_fraction must be in (0, 0.3]")
        if not self.avg_tc > 0 or not self.fine_avg_tc >= self.avg_tc:
            raise ValueError("avg_tc must be > 0 and fine_avg_tc >= avg_tc")


@dataclass(frozen=True)
class MatchModesOutcome:
    """Results and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""


def softening_hz_per_v2(spec: DeviceSpec, electrode: str) -> float:
    """Catalog estimate of ``−df/d(V²)`` of the mode an electrode acts on (Hz/V²)."""
    geo = spec.geometry
    mode = "drive" if electrode == "bottom" else "sense"
    area = (
        spec.effective_electrode_area_m2
        if electrode == "bottom"
        else geo["thickness_m"] * geo["plate_length_m"]
    )
    f0 = spec.mode(mode).f0_hz
    k = spec.modal_mass_kg * (2.0 * math.pi * f0) ** 2
    return f0 * EPSILON_0_F_PER_M * area / (2.0 * k * geo["gap_m"] ** 3)


@dataclass
class _Session:
    station: Station
    cfg: MatchModesConfig
    spec: DeviceSpec
    bottom: Probe
    side: Probe
    sweeps: tuple[DataStream, DataStream]
    iterations: DataStream
    probe_vpk: float = 0.0  # the bottom probe (lowered when it moves the die too far)
    side_vpk: float = 0.0  # the sidewall probe: the balanced amplitude once it is known


@dataclass(frozen=True)
class _Split:
    """One measured split: the located modes, its error, the largest motion of the two."""

    f_drive_hz: float
    f_sense_hz: float
    split_hz: float
    split_err_hz: float
    motion_gap_fraction: float
    fits: tuple[ResonanceFit, ResonanceFit] | None = None  # (drive, sense) when located
    gaps: tuple[float, float] = (0.0, 0.0)  # each fit's motion, fraction of its gap (3ω)


def _split(s: _Session, electrode: str, vdc: float, k: int, avg_tc: float) -> _Split:
    """Locate both modes alone with the tuning bias ``vdc`` on ``electrode``; the sidewall
    probe's amplitude then balances the two fits' motion (for the next locate)."""
    st, cfg, spec, dev = s.station, s.cfg, s.spec, s.spec.id
    fits = []
    gaps = []
    for name, probe, el, sweep, vpk in (
        ("drive", s.bottom, "bottom", s.sweeps[0], s.probe_vpk),
        ("sense", s.side, "side", s.sweeps[1], s.side_vpk or s.probe_vpk),
    ):
        other = "side" if el == "bottom" else "bottom"
        st.set_drive(dev, vdc_v=vdc if other == electrode else 0.0, vac_pk_v=0.0, electrode=other)
        bias = vdc if el == electrode else 0.0
        st.check_drive(dev, vdc_v=bias, vac_pk_v=vpk, electrode=el)
        st.set_drive(dev, vdc_v=bias, vac_pk_v=vpk, electrode=el)
        st.hf2.set_oscillator(probe.osc, spec.mode(name).f0_hz / probe.divisor)
        fit = locate(st, probe, spec, name, sweep=sweep, avg_tc=avg_tc)
        fits.append(fit)
        gain = cfg.current_gain_v_per_a
        gaps.append(gap_fraction_3w(fit.amplitude, vpk, fit.f0_hz / 2, spec, el, gain))
        st.set_drive(dev, vdc_v=bias, vac_pk_v=0.0, electrode=el)
    side_used = s.side_vpk or s.probe_vpk
    ratio, _, _ = balance_ratio(fits[0], fits[1], bottom_vpk=s.probe_vpk, side_vpk=side_used)
    s.side_vpk = s.probe_vpk * ratio
    out = _Split(
        fits[0].f0_hz,
        fits[1].f0_hz,
        fits[1].f0_hz - fits[0].f0_hz,
        math.hypot(fits[0].f0_err_hz, fits[1].f0_err_hz),
        max(gaps),
        (fits[0], fits[1]),
        (gaps[0], gaps[1]),
    )
    _record(s, k, vdc, out, avg_tc, 0)
    return out


def _record(s: _Session, k: int, vdc: float, sp: _Split, avg_tc: float, criterion: int) -> None:
    s.iterations.append(
        iteration=[k], tune_vdc=[vdc], f_drive=[sp.f_drive_hz], f_sense=[sp.f_sense_hz],
        split=[sp.split_hz], split_err=[sp.split_err_hz], avg_tc=[avg_tc],
        criterion=[criterion],
    )  # fmt: skip


def _phase_slope_rad_per_hz(fit: ResonanceFit, f_hz: float) -> float:
    """The slope of a fitted mode's detected phase at ``f_hz`` (rad per mechanical Hz)."""
    df = fit.f0_hz / fit.q / 100.0
    zz = fit.model(np.array([f_hz - df, f_hz + df]))
    return float(np.angle(zz[1] / zz[0])) / (2.0 * df)


def _phase_reading(
    s: _Session, el: str, vpk: float, electrode: str, vdc: float, settle_s: float
) -> tuple[complex, float]:
    """One mode alone (``el`` at ``vpk``, the tuning bias ``vdc`` on ``electrode``) read by
    the bottom probe's demodulator: its mean 3ω reading and the 1σ error of its phase."""
    st, dev, b = s.station, s.spec.id, s.bottom
    other = "side" if el == "bottom" else "bottom"
    st.set_drive(dev, vdc_v=vdc if other == electrode else 0.0, vac_pk_v=0.0, electrode=other)
    bias = vdc if el == electrode else 0.0
    st.check_drive(dev, vdc_v=bias, vac_pk_v=vpk, electrode=el)
    st.set_drive(dev, vdc_v=bias, vac_pk_v=vpk, electrode=el)
    st.clock.sleep(settle_s)
    output = b.output if el == "bottom" else s.side.output
    with overload_context(st, output, b.input):
        # polled in 1 s windows: the server buffers the stream, the window sets only the
        # round trips (0.1 s windows: 600 polls per 60 s reading, each one advance of the
        # simulated bench); the overload is judged over the whole record either way
        rec = st.hf2.record([b.demod], s.cfg.phase_record_s, poll_s=1.0)[b.demod]
    st.set_drive(dev, vdc_v=bias, vac_pk_v=0.0, electrode=el)
    return block_phase(rec.x_v, rec.y_v)


def _phase_split(s: _Session, electrode: str, vdc: float, k: int, ref: _Split) -> _Split:
    """The split from the two modes' 3ω phases at one frequency, where the orbit runs.

    Both electrodes on the bottom probe's oscillator (the orbit's, HF2 MF option) at phase
    0, each alone at the orbit's amplitude (the bottom probe, the balanced sidewall AC), the
    oscillator at the untuned mode (its fitted f0 corrected for the 3ω readout's bias), one
    demodulator: the chain's phase is common to both readings, so their difference ``Δφ``
    is the two resonances' offset, ``S = ((s_s − s_d)·e − Δφ) / s_t`` with the fits' phase
    slopes ``s`` (``s_t`` the tuned mode's) and ``e`` the oscillator's offset from the
    untuned mode (taken as zero; its error, the untuned fit's f0 error, enters through
    ``s_s − s_d``: 2.8 % of it on cantilever-1). docs/physics.md, "matching on the orbit".
    """
    assert ref.fits is not None
    st, b, side = s.station, s.bottom, s.side
    fit_d, fit_s = ref.fits
    untuned = fit_s if electrode == "bottom" else fit_d
    # the 3ω fit of a plate sits −(X/g)(f0/Q)/4 below its mode (docs/physics.md): the
    # oscillator at the untuned mode itself, where the slopes' difference does not count
    gap = ref.gaps[1] if electrode == "bottom" else ref.gaps[0]
    f = untuned.f0_hz + 0.25 * gap * untuned.f0_hz / untuned.q
    q = max(fit_d.q, fit_s.q)
    tc, _, rate = timing(f, q, 1e-3)
    st.hf2.route_output(side.output, osc=b.osc, phase_deg=0.0)
    try:
        st.hf2.set_oscillator(b.osc, f / b.divisor)
        st.hf2.configure_demod(
            b.demod, input=b.input, osc=b.osc, tc_s=tc, rate_hz=rate, harmonic=b.harmonic
        )
        settle = 10.0 * q / (math.pi * f) + 15.0 * tc
        z_b, e_b = _phase_reading(s, "bottom", s.probe_vpk, electrode, vdc, settle)
        z_s, e_s = _phase_reading(s, "side", s.side_vpk, electrode, vdc, settle)
    finally:
        st.hf2.route_output(side.output, osc=side.osc, phase_deg=0.0)
    dphi = float(np.angle(z_s / z_b))
    sl_d, sl_s = _phase_slope_rad_per_hz(fit_d, f), _phase_slope_rad_per_hz(fit_s, f)
    sl_t = sl_d if electrode == "bottom" else sl_s
    split = -dphi / sl_t  # e = 0: the oscillator at the untuned mode's fitted f0
    err = math.hypot(math.hypot(e_b, e_s) / abs(sl_t), (sl_s - sl_d) / sl_t * untuned.f0_err_hz)
    f_d = f if electrode == "side" else f - split
    out = _Split(f_d, f_d + split, split, err, ref.motion_gap_fraction, ref.fits)
    _record(s, k, vdc, out, s.cfg.phase_record_s / tc, 1)
    return out


def _next_v2(history: list[tuple[float, float, float]], sign: float, slope0: float) -> float:
    """The next ``V²``: the zero of a weighted least-squares line of the split against
    ``V²`` through the last (up to three) measured points, or of the catalog slope
    ``slope0`` (−df/dV² of the tuned mode) through the last point while the line is not
    defined or not significant (a noisy secant sent the crab leg back and forth)."""
    v2_last, split_last, _ = history[-1]
    pts = history[-3:]
    fallback = v2_last + sign * split_last / slope0
    if len({p[0] for p in pts}) < 2:
        return fallback
    x = np.array([p[0] for p in pts])
    y = np.array([p[1] for p in pts])
    w = 1.0 / np.maximum(np.array([p[2] for p in pts]), 1e-9) ** 2
    xm, ym = np.average(x, weights=w), np.average(y, weights=w)
    sxx = float(np.sum(w * (x - xm) ** 2))
    slope = float(np.sum(w * (x - xm) * (y - ym))) / sxx
    slope_err = 1.0 / math.sqrt(sxx)
    # the split moves the tuned mode down: its slope in V² has the sign of -sign
    if slope * sign >= 0 or abs(slope) < 3.0 * slope_err:
        return fallback
    return float(xm - ym / slope)


def _probes(station: Station, cfg: MatchModesConfig) -> tuple[Probe, Probe]:
    bottom = wiring_probe(station, cfg.device, "bottom", harmonic=3, divisor=2, feedthrough=False)
    side = wiring_probe(station, cfg.device, "side", harmonic=3, divisor=2, feedthrough=False)
    if bottom is None or side is None:
        raise StationConfigError(
            station.source,
            "wiring",
            f"{cfg.device}: mode matching needs the bottom and the sidewall electrode on HF2 "
            "outputs (drive_output and sense_output)",
        )
    for el in ("bottom", "side"):
        station.check_drive(cfg.device, vdc_v=0.0, vac_pk_v=cfg.probe_vpk, electrode=el)
    return bottom, side


def _next_voltage(s: _Session, electrode: str, v2: float) -> float:
    """``sqrt(v2)``, refused above the electrode's limit less the probe amplitude."""
    amp = s.side_vpk if electrode == "side" and s.side_vpk else s.probe_vpk
    lim = s.station.die_voltage_limit_v(s.spec.id, electrode) - amp
    v = math.sqrt(max(v2, 0.0))
    if v > lim:
        # not an InterlockError ("nothing was sent"): the probes have driven the die by now
        raise RuntimeError(
            f"{s.spec.id}: matching needs {v:.3g} V DC on the {electrode} electrode, above its "
            f"limit less the probe ({lim:.3g} V): that bias was not applied; the modes cannot "
            "be matched on this electrode within the die's voltage limit"
        )
    return v


def _comb_note(device_id: str, electrode: str, split_hz: float, lw_hz: float) -> str:
    return (
        f"{device_id}: the {electrode} electrode, which would tune the higher mode down, is a "
        "comb (catalog): its force does not depend on the position, so no DC bias softens "
        f"that mode; the modes stay {split_hz:+.3g} Hz ({split_hz / lw_hz:+.2g} linewidth) "
        "apart, not matched"
    )


def _initial_split(s: _Session) -> _Split:
    """Both modes without a tuning bias: equal probes (lowered while the die moves more than
    ``max_motion_gap_fraction`` of its gap, measured from the 3ω current), then the split at
    the balanced sidewall amplitude."""
    cfg = s.cfg
    for _ in range(4):
        s.side_vpk = 0.0
        sp = _split(s, "side", 0.0, 0, cfg.avg_tc)  # equal probes: the balanced amplitude
        if sp.motion_gap_fraction <= cfg.max_motion_gap_fraction:
            break
        # the motion goes as A² (V² forcing): aim at 80 % of the bound
        s.probe_vpk *= math.sqrt(0.8 * cfg.max_motion_gap_fraction / sp.motion_gap_fraction)
    return _split(s, "side", 0.0, 0, cfg.avg_tc)  # the split at the balanced amplitude


def _resolved(sp: _Split, tol_hz: float) -> bool:
    """Matched: the split within the tolerance and resolved by its own error."""
    return abs(sp.split_hz) <= tol_hz and sp.split_err_hz <= 0.5 * tol_hz


def _measured_slope(
    history: list[tuple[float, float, float]], electrode: str, slope0: float
) -> float:
    """The measured softening −df/dV² of the tuned mode: the line through every fitted
    point (the catalog's ``slope0`` without two distinct voltages)."""
    x = np.array([h[0] for h in history])
    y = np.array([h[1] for h in history])
    if len(set(x.tolist())) < 2 or not np.all(np.isfinite(y)):
        return slope0
    return -float(np.polyfit(x, y, 1)[0]) * (1.0 if electrode == "side" else -1.0)


@dataclass(frozen=True)
class _Orbit:
    """The matching on the phases: the last measured split, its voltage, the steps taken."""

    split: _Split
    vdc: float
    steps: int
    resolved: bool


def _match_on_phases(
    s: _Session, electrode: str, vdc: float, ref: _Split, sign: float, slope: float, k: int
) -> _Orbit:
    """Iterate the tuning voltage on the phase split (:func:`_phase_split`) from the fits'
    match: the least-squares line in V² through the phase splits alone (their offset from
    the fits' split is what this step measures), the measured softening ``slope`` while
    that line is not significant; up to ``max_iterations`` steps."""
    tol = s.cfg.orbit_tolerance_hz
    ps = _phase_split(s, electrode, vdc, k, ref)
    history = [(vdc**2, ps.split_hz, ps.split_err_hz)]
    steps = 0
    while not _resolved(ps, tol) and steps < s.cfg.max_iterations:
        steps += 1
        if abs(ps.split_hz) > tol:
            vdc = _next_voltage(s, electrode, _next_v2(history, sign, slope))
        ps = _phase_split(s, electrode, vdc, k + steps, ref)
        history.append((vdc**2, ps.split_hz, ps.split_err_hz))
    return _Orbit(ps, vdc, steps, _resolved(ps, tol))


def _orbit_results(
    results: dict[str, Result],
    orbit: _Orbit | None,
    cfg: MatchModesConfig,
    has_mf: bool,
    comb: bool,
) -> list[str]:
    """The phase matching's rows (the final ``split_hz`` becomes its split, the fits' kept
    as ``fit_split_hz``) and the warnings that say why it did not run or did not resolve."""
    results["split_criterion"] = Result("fits" if orbit is None else "phases", None)
    results["orbit_tolerance_hz"] = Result(cfg.orbit_tolerance_hz, "Hz")
    fit = results["split_hz"]
    results["fit_split_hz"] = Result(fit.value, "Hz", fit.error)
    results["phase_iterations"] = Result(0, None)
    results["orbit_matched"] = Result(False, None)
    if orbit is None:
        if comb or cfg.orbit_tolerance_hz == 0 or results["converged"].value is not True:
            return []
        if not has_mf:
            return [
                "the split is the two fits' (no HF2 MF option: the phase matching needs both "
                "electrodes on one oscillator); it can differ from the orbit's by several mHz"
            ]
        return []
    sp = orbit.split
    results["split_hz"] = Result(sp.split_hz, "Hz", sp.split_err_hz)
    results["split_err_hz"] = Result(sp.split_err_hz, "Hz")
    lw = float(results["linewidth_hz"].value)
    results["split_linewidths"] = Result(sp.split_hz / lw, None)
    results["phase_iterations"] = Result(orbit.steps, None)
    results["orbit_matched"] = Result(orbit.resolved, None)
    if orbit.resolved:
        return []
    return [
        f"the phase matching stopped after {orbit.steps} steps with the split at "
        f"{sp.split_hz * 1e3:+.2f} ± {sp.split_err_hz * 1e3:.2f} mHz, not within "
        f"{cfg.orbit_tolerance_hz * 1e3:g} mHz resolved by its error: the orbit's line bends "
        "by ~55 ppm FS per mHz of split (docs/physics.md)"
    ]


def _results(
    s: _Session,
    electrode: str,
    vdc: float,
    sp0: _Split,
    sp: _Split,
    lw: float,
    k: int,
    avg_tc: float,
    slope: float,
    slope0: float,
) -> dict[str, Result]:
    tol = s.cfg.tolerance_linewidths * lw
    return {
        "tuned_electrode": Result(electrode, None),
        "tune_vdc_v": Result(vdc, "V"),
        "split_hz": Result(sp.split_hz, "Hz", sp.split_err_hz),
        "split_err_hz": Result(sp.split_err_hz, "Hz"),
        "split_linewidths": Result(sp.split_hz / lw, None),
        "initial_split_hz": Result(sp0.split_hz, "Hz", sp0.split_err_hz),
        "f_drive_hz": Result(sp.f_drive_hz, "Hz"),
        "f_sense_hz": Result(sp.f_sense_hz, "Hz"),
        "linewidth_hz": Result(lw, "Hz"),
        "tolerance_hz": Result(tol, "Hz"),
        "iterations": Result(k, None),
        "converged": Result(_resolved(sp, tol), None),
        "softening_hz_per_v2": Result(slope, "Hz/V^2"),
        "catalog_softening_hz_per_v2": Result(slope0, "Hz/V^2"),
        "probe_vpk": Result(s.probe_vpk, "V"),
        "side_probe_vpk": Result(s.side_vpk, "V"),
        "motion_gap_fraction": Result(sp.motion_gap_fraction, None),
        "final_avg_tc": Result(avg_tc, None),
    }


def run_match_modes(
    station: Station,
    cfg: MatchModesConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> MatchModesOutcome:
    """Tune the higher mode down onto the lower one (module docs); record the voltage."""
    spec = station.device_spec(cfg.device)
    bottom, side = _probes(station, cfg)
    report = progress or (lambda frac, msg: None)
    with open_run(station, "match-modes", cfg.device, asdict(cfg), out_path, overwrite) as run:
        s = _Session(
            station, cfg, spec, bottom, side,
            (sweep_stream(run, "sweep", "drive mode (3ω)"),
             sweep_stream(run, "sweep_sense", "sense mode (3ω)")),
            run.create_data("iterations", _ITER_FIELDS, signal="split", axes=["tune_vdc"]),
            probe_vpk=cfg.probe_vpk,
        )  # fmt: skip
        configure_detection(station, bottom, cfg.current_gain_v_per_a)
        report(0.0, "locating both modes without a tuning bias")
        sp0 = _initial_split(s)
        electrode = "side" if sp0.split_hz > 0 else "bottom"
        sign = 1.0 if sp0.split_hz > 0 else -1.0
        slope0 = softening_hz_per_v2(spec, electrode)  # of the tuned-down mode's frequency
        lw = min(sp0.f_drive_hz / spec.mode("drive").q_initial,
                 sp0.f_sense_hz / spec.mode("sense").q_initial)  # fmt: skip
        tol = cfg.tolerance_linewidths * lw
        history = [(0.0, sp0.split_hz, sp0.split_err_hz)]
        sp, v2, k, tc = sp0, 0.0, 0, cfg.avg_tc
        comb = spec.electrode(electrode).is_comb
        while not comb and not _resolved(sp, tol) and k < cfg.max_iterations:
            k += 1
            # within 10 tolerances the locate's own error matters: when it does not resolve
            # the tolerance, the circular drive's averaging; a split inside the tolerance
            # but not resolved is measured again
            close = abs(sp.split_hz) <= 10.0 * tol and sp.split_err_hz > 0.25 * tol
            tc = cfg.fine_avg_tc if close else cfg.avg_tc
            if abs(sp.split_hz) > tol:
                v2 = _next_v2(history, sign, slope0)
            vdc = _next_voltage(s, electrode, v2)
            report(k / (cfg.max_iterations + 1), f"iteration {k}: {electrode} at {vdc:.4g} V DC")
            sp = _split(s, electrode, vdc, k, tc)
            v2 = vdc**2
            history.append((v2, sp.split_hz, sp.split_err_hz))
        slope = _measured_slope(history, electrode, slope0)
        orbit: _Orbit | None = None
        if not comb and _resolved(sp, tol) and cfg.orbit_tolerance_hz > 0 and station.hf2.has_mf:
            report(0.9, "matching on the two modes' 3ω phases at the orbit's frequency")
            orbit = _match_on_phases(s, electrode, math.sqrt(v2), sp, sign, slope, k)
            v2 = orbit.vdc**2
        for el in ("bottom", "side"):
            station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, electrode=el)
        results = _results(s, electrode, math.sqrt(v2), sp0, sp, lw, k, tc, slope, slope0)
        notes = []
        if comb:
            results["softening_hz_per_v2"] = Result(0.0, "Hz/V^2")
            notes.append(_comb_note(spec.id, electrode, sp0.split_hz, lw))
        notes.extend(_orbit_results(results, orbit, cfg, station.hf2.has_mf, comb))
        if notes:
            results.update(warning_results(notes))
        run.write_results(results)
        report(1.0, f"split {sp.split_hz:+.3g} Hz at {math.sqrt(v2):.4g} V on the {electrode}")
    return MatchModesOutcome(Path(out_path), run.results)
