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
    configure_detection,
    gap_fraction_3w,
    locate,
    open_run,
    sweep_stream,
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

    def __post_init__(self) -> None:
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


def _split(s: _Session, electrode: str, vdc: float, k: int, avg_tc: float) -> _Split:
    """Locate both modes alone with the tuning bias ``vdc`` on ``electrode``; the sidewall
    probe's amplitude then balances the two fits' motion (for the next locate)."""
    st, cfg, spec, dev = s.station, s.cfg, s.spec, s.spec.id
    fits = []
    motion = 0.0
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
        motion = max(motion, gap_fraction_3w(fit.amplitude, vpk, fit.f0_hz / 2, spec, el, gain))
        st.set_drive(dev, vdc_v=bias, vac_pk_v=0.0, electrode=el)
    side_used = s.side_vpk or s.probe_vpk
    ratio, _, _ = balance_ratio(fits[0], fits[1], bottom_vpk=s.probe_vpk, side_vpk=side_used)
    s.side_vpk = s.probe_vpk * ratio
    out = _Split(
        fits[0].f0_hz,
        fits[1].f0_hz,
        fits[1].f0_hz - fits[0].f0_hz,
        math.hypot(fits[0].f0_err_hz, fits[1].f0_err_hz),
        motion,
    )
    s.iterations.append(
        iteration=[k], tune_vdc=[vdc], f_drive=[out.f_drive_hz], f_sense=[out.f_sense_hz],
        split=[out.split_hz], split_err=[out.split_err_hz], avg_tc=[avg_tc],
    )  # fmt: skip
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


def _results(
    s: _Session,
    electrode: str,
    vdc: float,
    sp0: _Split,
    sp: _Split,
    lw: float,
    k: int,
    avg_tc: float,
    history: list[tuple[float, float, float]],
    slope0: float,
) -> dict[str, Result]:
    tol = s.cfg.tolerance_linewidths * lw
    # the measured softening: the line through every tuned point (the catalog's without one)
    x = np.array([h[0] for h in history])
    y = np.array([h[1] for h in history])
    slope = slope0
    if len(set(x.tolist())) >= 2 and np.all(np.isfinite(y)):
        slope = -float(np.polyfit(x, y, 1)[0]) * (1.0 if electrode == "side" else -1.0)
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
        for el in ("bottom", "side"):
            station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, electrode=el)
        results = _results(s, electrode, math.sqrt(v2), sp0, sp, lw, k, tc, history, slope0)
        if comb:
            results["softening_hz_per_v2"] = Result(0.0, "Hz/V^2")
            results.update(warning_results([_comb_note(spec.id, electrode, sp0.split_hz, lw)]))
        run.write_results(results)
        report(1.0, f"split {sp.split_hz:+.3g} Hz at {math.sqrt(v2):.4g} V on the {electrode}")
    return MatchModesOutcome(Path(out_path), run.results)
