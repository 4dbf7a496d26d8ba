"""Single-port 3ω characterization (thesis 2.4.2.1, 5.2.1) of the drive and sense modes.

A pure AC voltage at ``f_a = f0/2`` on an electrode pulls with ``V²``, i.e. at ``2 f_a = f0``:
the mode resonates, and the motion modulates the electrode capacitance, so the current has
a component at ``3 f_a`` proportional to the motion, while the 1ω current is the
feedthrough of ``Cp + C0`` — no DC bias, no electrostatic spring beyond ``⟨V²⟩ = A²/2``. The
HF2's demodulator at harmonic 3 of the drive oscillator reads the motion; a second one at
harmonic 1 reads the feedthrough at the same points (port capacitance).

Safe amplitude. A high-Q die driven at the thesis's test voltage (15 Vpp on cantilever 1)
would swing through half its gap: the procedure first searches at a probe amplitude, estimates
the motion from the 3ω current (small-motion formula ``|i(3ω)| = (3/2) A ω_a C0 D``, with C0
taken from the geometric plate capacitance, an upper bound that makes D an under-estimate —
so the target is set well below the limit) and raises the drive only up to the amplitude that
gives ``target_gap_fraction`` of motion, never above the catalog test voltage nor the
interlock limit.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from drivers.zurich import SweepResult
from labgyro.analysis import ResonanceFit, fit_resonance
from labgyro.catalog import DeviceSpec
from labgyro.run import DataStream, Result, Run, RunFile
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    MODE_ELECTRODES,
    DriveTarget,
    FineSweep,
    Probe,
    Progress,
    append_sweep,
    capacitance_from_1w,
    configure_detection,
    fit_model_results,
    fit_results,
    gap_fraction_3w,
    mech_freq,
    open_run,
    plain_results,
    progress_or_silent,
    scaled_progress,
    search_3w,
    search_range_hz,
    sweep_fit,
    sweep_stream,
    wiring_probe,
    working_amplitude,
)

__all__ = [
    "ThreeOmegaConfig",
    "ThreeOmegaOutcome",
    "analyze_three_omega",
    "mode_results",
    "run_three_omega",
]


@dataclass(frozen=True)
class ThreeOmegaConfig:
    """Settings of a 3ω characterization (voltages at the die).

    Attributes
    ----------
    drive_vpp : float or None
        Maximum AC drive, peak to peak; None takes the catalog's test voltage.
    probe_fraction : float
        The search runs at this fraction of the maximum amplitude.
    target_gap_fraction : float
        Motion amplitude (of the gap) the fine sweep aims at.
    modes : tuple of str
        Which modes to measure (``drive`` through the bottom electrode, ``sense`` through the
        sidewall electrode).
    """

    device: str = shared("--device")
    drive_vpp: float | None = shared(
        "--drive-vpp",
        None,
        help=(
            "largest AC drive at the die, peak-to-peak (default: catalog test "
            "voltage); the procedure lowers it to keep the motion small"
        ),
    )
    probe_fraction: float = shared("--probe-fraction", 0.1)
    target_gap_fraction: float = shared(
        "--target-gap-fraction", 0.03, help="motion amplitude to aim at, as a fraction of the gap"
    )
    modes: tuple[str, ...] = field(
        default=("drive", "sense"),
        metadata=param(
            "--modes",
            "",
            "modes to measure (drive: bottom electrode, sense: sidewall)",
            choices=("drive", "sense"),
        ),
    )
    points: int = shared("--points", 201)
    span_linewidths: float = shared("--span-linewidths", 10.0)
    q_guess: float | None = shared("--q-guess", None)
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    input_range_v: float = shared("--input-range-v", 1.0)
    settle_inaccuracy: float = shared("--settle-inaccuracy", 1e-3)
    avg_tc: float = shared("--avg-tc", 30.0)
    max_refinements: int = shared("--max-refinements", 2)

    def __post_init__(self) -> None:
        if self.drive_vpp is not None and not self.drive_vpp > 0:
            raise ValueError(f"drive_vpp must be > 0, got {self.drive_vpp}")
        if not 0 < self.probe_fraction <= 1:
            raise ValueError(f"probe_fraction must be in (0, 1], got {self.probe_fraction}")
        if not 0 < self.target_gap_fraction <= 0.1:
            raise ValueError(
                f"target_gap_fraction must be in (0, 0.1] (linear regime), "
                f"got {self.target_gap_fraction}"
            )
        bad = [m for m in self.modes if m not in MODE_ELECTRODES]
        if bad or not self.modes:
            raise ValueError(f"modes must be among {sorted(MODE_ELECTRODES)}, got {self.modes}")
        if self.points < 21:
            raise ValueError(f"a resonance sweep needs at least 21 points, got {self.points}")


@dataclass(frozen=True)
class ThreeOmegaOutcome:
    """Results and the file: each mode's results named ``<mode>_<name>`` (``drive_f0_hz``),
    as the file stores them."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""


def mode_results(
    fit_low: ResonanceFit,
    a_low: float,
    fit: ResonanceFit,
    a_pk: float,
    z_1w_v: np.ndarray,
    f_drive_hz: np.ndarray,
    transimpedance_v_per_a: float,
) -> dict[str, Result]:
    """Results of one mode from its two 3ω fits and the 1ω feedthrough at the working drive.

    ``f(A²) = f0 + s A²`` through the two fits extrapolates to the unbiased mode: the
    electrostatic spring of ``⟨V²⟩ = A²/2`` and the X² detection term both scale as A².
    """
    slope = (fit.f0_hz - fit_low.f0_hz) / (a_pk**2 - a_low**2)
    f0_zero = fit_low.f0_hz - slope * a_low**2
    w1, w2 = a_pk**2 / (a_pk**2 - a_low**2), a_low**2 / (a_pk**2 - a_low**2)
    f0_zero_err = math.hypot(w1 * fit_low.f0_err_hz, w2 * fit.f0_err_hz)
    cp_each = [
        capacitance_from_1w(complex(z), float(f), a_pk, transimpedance_v_per_a)
        for z, f in zip(z_1w_v, f_drive_hz, strict=True)
    ]
    r = fit_results(fit, vac_pk_v=None, transimpedance_v_per_a=transimpedance_v_per_a)
    r["f0_at_drive_hz"] = r.pop("f0_hz")
    r["f0_hz"] = Result(f0_zero, "Hz", f0_zero_err)
    slope_err = math.hypot(fit_low.f0_err_hz, fit.f0_err_hz) / (a_pk**2 - a_low**2)
    r["softening_hz_per_v2"] = Result(slope, "Hz/V^2", slope_err)
    r["cp_f"] = Result(
        float(np.mean(cp_each)), "F", float(np.std(cp_each) / math.sqrt(len(cp_each)))
    )
    r["drive_vpp"] = Result(2 * a_pk, "V")
    r["drive_low_vpp"] = Result(2 * a_low, "V")
    return r


def analyze_three_omega(run_file: RunFile) -> dict[str, Any]:
    """Refit the 3ω sweeps stored in a run file: the same numbers as the run."""
    out: dict[str, Any] = {}
    for mode in MODE_ELECTRODES:
        if f"{mode}_3w" not in run_file.data or run_file.data[f"{mode}_3w"]["frequency"].size < 10:
            continue
        res = run_file.results
        a_pk = float(res[f"{mode}_drive_vpp"].value) / 2
        a_low = float(res[f"{mode}_drive_low_vpp"].value) / 2
        gain = float(res[f"{mode}_transimpedance_v_per_a"].value)
        fits = []
        for name in (f"{mode}_3w_low", f"{mode}_3w"):
            d = run_file.data[name]
            fits.append(fit_resonance(d["frequency"], d["x"] + 1j * d["y"]))
        feed = run_file.data[f"{mode}_1w"]
        r = mode_results(
            fits[0], a_low, fits[1], a_pk, feed["x"] + 1j * feed["y"], feed["frequency"] / 2, gain
        )
        mg = res.get(f"{mode}_motion_gap_fraction")
        if mg is not None:
            r["motion_gap_fraction"] = Result(float(mg.value), "1")
        out[mode] = plain_results(r)
    if not out:
        raise ValueError(f"{run_file.path}: no complete 3ω sweep in the file")
    return out


# ------------------------------------------------------------------------------- prepare
@dataclass(frozen=True)
class _Plan:
    """Everything decided (and checked) before anything is touched."""

    spec: DeviceSpec
    probes: dict[str, Probe]
    target: DriveTarget
    fine: FineSweep


def _prepare(station: Station, cfg: ThreeOmegaConfig) -> _Plan:
    """Wiring of every requested mode and the interlock on the largest drive."""
    spec = station.device_spec(cfg.device)
    vmax_pk = (spec.test_drive_vpp if cfg.drive_vpp is None else cfg.drive_vpp) / 2.0
    probes: dict[str, Probe] = {}
    for mode in cfg.modes:
        p = wiring_probe(
            station, cfg.device, MODE_ELECTRODES[mode], harmonic=3, divisor=2, feedthrough=True
        )
        if p is None:
            raise ValueError(
                f"{cfg.device}: the {mode} mode needs its {MODE_ELECTRODES[mode]} electrode wired "
                "(station wiring sense_output)"
            )
        probes[mode] = p
        # interlock before anything is touched: the largest drive this run may use
        station.check_drive(
            cfg.device, vdc_v=0.0, vac_pk_v=vmax_pk, electrode=MODE_ELECTRODES[mode]
        )
    fine = FineSweep(
        points=cfg.points,
        span_linewidths=cfg.span_linewidths,
        inaccuracy=cfg.settle_inaccuracy,
        avg_tc=cfg.avg_tc,
        max_refinements=cfg.max_refinements,
    )
    return _Plan(
        spec, probes, DriveTarget(vmax_pk, cfg.probe_fraction, cfg.target_gap_fraction), fine
    )


# ------------------------------------------------------------------------------- execute
@dataclass(frozen=True)
class _ModeStreams:
    main: DataStream  # 3ω at the working amplitude
    low: DataStream  # 3ω at 1/√2 of it
    feed: DataStream  # 1ω feedthrough at the working amplitude
    search: DataStream

    @classmethod
    def create(cls, run: Run, m: str) -> _ModeStreams:
        return cls(
            sweep_stream(run, f"{m}_3w", f"{m} mode, 3ω current"),
            sweep_stream(run, f"{m}_3w_low", f"{m} mode, 3ω current at 1/√2 of the amplitude"),
            sweep_stream(run, f"{m}_1w", f"{m} mode, 1ω feedthrough"),
            sweep_stream(run, f"{m}_search", f"{m} mode, search at the probe amplitude"),
        )


@dataclass(frozen=True)
class _ModeStep:
    """One mode's measurement: where it reads and where its progress goes."""

    mode: str
    probe: Probe
    streams: _ModeStreams
    base: float  # progress at its start
    span: float  # its share of the progress

    @property
    def electrode(self) -> str:
        return MODE_ELECTRODES[self.mode]


def _amplitude_pair(
    station: Station,
    cfg: ThreeOmegaConfig,
    plan: _Plan,
    step: _ModeStep,
    a_work: float,
    start: tuple[float, float],
    report: Progress,
) -> tuple[list[tuple[float, ResonanceFit]], dict[int, SweepResult]]:
    """Fine sweeps at two amplitudes (mean-square ratio 2) from ``start`` = (centre, Q).

    The electrostatic spring of <V²> = A²/2 shifts f0 linearly in A², so the pair extrapolates
    to the unbiased mode. Returns [(amplitude, fit)] (low first) and the last sweep.
    """
    center, q_guess = start
    fits: list[tuple[float, ResonanceFit]] = []
    res: dict[int, SweepResult] = {}
    for j, a in enumerate((a_work / math.sqrt(2.0), a_work)):
        station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=a, electrode=step.electrode)
        at = step.base + (0.3 + 0.35 * j) * step.span
        report(at, f"{step.mode}: fine sweep at {2 * a:.3g} Vpp")
        # the lower amplitude has (1/√2)³ of the 3ω signal: average it 4× longer
        how = replace(plan.fine, avg_tc=plan.fine.avg_tc * (4.0 if j == 0 else 1.0))
        fit, res = sweep_fit(
            station,
            step.probe,
            center,
            q_guess,
            how,
            where=f"{cfg.device} {step.mode} mode",
            progress=scaled_progress(report, at, 0.35 * step.span, "fine"),
        )
        fits.append((a, fit))
        append_sweep(
            step.streams.low if j == 0 else step.streams.main, res[step.probe.demod], step.probe
        )
        center, q_guess = fit.f0_hz, fit.q
    return fits, res


def _measure_mode(
    station: Station, cfg: ThreeOmegaConfig, plan: _Plan, step: _ModeStep, report: Progress
) -> dict[str, Result]:
    """Search at the probe amplitude, choose the working one, sweep the pair; the mode's
    results."""
    probe, electrode, spec = step.probe, step.electrode, plan.spec
    gain = configure_detection(station, probe, cfg.current_gain_v_per_a, cfg.input_range_v)
    m = spec.mode(step.mode)
    q_guess = m.q_initial if cfg.q_guess is None else cfg.q_guess
    a_probe = plan.target.probe_pk_v
    station.hf2.set_oscillator(probe.osc, m.f0_hz / 2)
    station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=a_probe, electrode=electrode)
    lo, hi = search_range_hz(spec.sweep_hz, m.f0_hz, q_guess)
    report(step.base, f"{step.mode} mode: search {lo:.0f}-{hi:.0f} Hz at {2 * a_probe:.3g} Vpp")
    found = search_3w(
        station,
        probe,
        lo,
        hi,
        q_guess,
        progress=scaled_progress(report, step.base, 0.3 * step.span, "search"),
    )
    append_sweep(step.streams.search, found.sweep[probe.demod], probe)
    a_work = working_amplitude(found.z3_v, found.center_hz, spec, electrode, gain, plan.target)
    station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=a_work, electrode=electrode)
    fits, res = _amplitude_pair(
        station, cfg, plan, step, a_work, (found.center_hz, q_guess), report
    )
    station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, on=False, electrode=electrode)
    assert probe.feedthrough_demod is not None
    feed = res[probe.feedthrough_demod]
    append_sweep(step.streams.feed, feed, probe)
    (a1, fit1), (a2, fit2) = fits
    r = mode_results(fit1, a1, fit2, a2, feed.z_v, feed.grid_hz, gain)
    main = res[probe.demod]
    i_f0 = int(np.argmin(np.abs(mech_freq(main, probe) - fit2.f0_hz)))
    r["motion_gap_fraction"] = Result(
        gap_fraction_3w(main.z_v[i_f0], a_work, fit2.f0_hz / 2, spec, electrode, gain), "1"
    )
    r["transimpedance_v_per_a"] = Result(gain, "V/A")
    r |= fit_model_results(fit1, "3w_low") | fit_model_results(fit2, "3w")  # for drawing
    return r


def run_three_omega(
    station: Station,
    cfg: ThreeOmegaConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> ThreeOmegaOutcome:
    """Measure f0, Q and Cp of each requested mode of ``cfg.device`` by 3ω detection."""
    plan = _prepare(station, cfg)
    report = progress_or_silent(progress)
    settings = {**asdict(cfg), "max_vac_pk_v": plan.target.max_pk_v}
    with open_run(station, "three-omega", cfg.device, settings, out_path, overwrite) as run:
        streams = {m: _ModeStreams.create(run, m) for m in cfg.modes}
        for k, mode in enumerate(cfg.modes):
            span = 1.0 / len(cfg.modes)
            step = _ModeStep(mode, plan.probes[mode], streams[mode], k * span, span)
            r = _measure_mode(station, cfg, plan, step, report)
            run.write_results({f"{mode}_{name}": v for name, v in r.items()})
        report(1.0, "done")
    return ThreeOmegaOutcome(path=Path(out_path), results=run.results)
