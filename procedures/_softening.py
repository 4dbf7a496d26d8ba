"""Electrostatic softening: resonance vs DC bias, and a pull-in estimate that never pulls in.

With a DC bias V on the gap-closing electrode the static deflection ``u`` solves
``k u (g − u)² = ε0 A V² / 2`` and the electrostatic spring is ``ε0 A V² / (g − u)³``. In units
of the pull-in voltage ``V_pi = sqrt(8 k g³ / (27 ε0 A))`` and of the gap (``ν = u/g``) this is
the one-parameter law

    ν (1 − ν)² = (4/27) (V/V_pi)²,      f(V) = f0 · sqrt(1 − 2ν / (1 − ν)),

exact for a parallel-plate electrode (f → 0 at V = V_pi, ν = 1/3). The procedure measures
the resonance (1ω DC-bias method) at bias steps up to ``max_fraction`` of the catalog's
pull-in (0.6 by default — the interlock forbids anything above the station margin, 0.8), fits
``f0`` and ``V_pi`` by least squares and reports the pull-in estimate with its uncertainty.
Each step is centred on the law fitted to the steps before it, so the sweeps follow the
softening without a coarse search.

A die whose drive electrode the catalog calls a comb (``electrodes.bottom.law: comb``) has no
such law: the comb's force does not depend on the position, so there is no electrostatic
softening and no pull-in. The procedure then measures the same ladder, centres each step on
the one before, fits a straight line ``f = f0 + s·⟨V²⟩`` (the shift ``s`` with its
uncertainty, which a comb predicts to be zero) and reports no pull-in estimate (NaN) with a
warning saying why.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.analysis import ResonanceFit
from labgyro.catalog import DeviceSpec
from labgyro.run import DataStream, Field, Result, RunFile
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    DriveLadder,
    FineSweep,
    Probe,
    Progress,
    append_sweep,
    coarse_search,
    configure_detection,
    open_run,
    progress_or_silent,
    search_range_hz,
    sweep_fit,
    sweep_stream,
    warning_results,
    wiring_probe,
)

__all__ = [
    "SofteningConfig",
    "SofteningOutcome",
    "analyze_softening",
    "fit_linear_shift",
    "fit_softening",
    "run_softening",
    "softened_frequency_hz",
]


def _nu(v_ratio: np.ndarray) -> np.ndarray:
    """Stable root ν ∈ [0, 1/3] of ν (1 − ν)² = (4/27) r² (vectorised bisection)."""
    rhs = (4.0 / 27.0) * np.minimum(np.asarray(v_ratio, dtype=float) ** 2, 1.0)
    lo = np.zeros_like(rhs)
    hi = np.full_like(rhs, 1.0 / 3.0)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = mid * (1 - mid) ** 2 < rhs
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def softened_frequency_hz(
    v_rms_v: np.ndarray | float, f0_hz: float, pull_in_v: float
) -> np.ndarray:
    """Parallel-plate softening law ``f(V)`` (V: the rms voltage, sqrt(⟨V²⟩))."""
    nu = _nu(np.asarray(v_rms_v, dtype=float) / pull_in_v)
    return np.asarray(f0_hz * np.sqrt(np.clip(1 - 2 * nu / (1 - nu), 0.0, None)))


def fit_softening(
    v_rms_v: np.ndarray, f_hz: np.ndarray, f_err_hz: np.ndarray, pull_in_guess_v: float
) -> tuple[float, float, float, float]:
    """Weighted fit of the softening law: (f0_hz, f0_err_hz, pull_in_v, pull_in_err_v)."""
    from scipy.optimize import least_squares  # on first use (scipy: ~0.4 s of a report's start-up)

    v = np.asarray(v_rms_v, dtype=float)
    f = np.asarray(f_hz, dtype=float)
    w = 1.0 / np.maximum(np.asarray(f_err_hz, dtype=float), 1e-9)
    if v.size < 3:
        raise ValueError("the softening fit needs at least 3 bias steps")

    def resid(p: np.ndarray) -> np.ndarray:
        return np.asarray((softened_frequency_hz(v, p[0], p[1]) - f) * w)

    p0 = np.array([f[np.argmin(v)], pull_in_guess_v])
    sol = least_squares(resid, p0, x_scale=np.array([1.0, pull_in_guess_v * 0.1]))
    dof = max(1, v.size - 2)
    s2 = max(1.0, float(np.sum(sol.fun**2)) / dof)  # inflate by the reduced chi² if > 1
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * s2
    return (
        float(sol.x[0]),
        float(math.sqrt(cov[0, 0])),
        float(sol.x[1]),
        float(math.sqrt(cov[1, 1])),
    )


def fit_linear_shift(
    v_rms_v: np.ndarray, f_hz: np.ndarray, f_err_hz: np.ndarray
) -> tuple[float, float, float, float]:
    """Weighted straight line ``f = f0 + s V²``: (f0_hz, f0_err_hz, s_hz_per_v2, s_err), the
    errors inflated by the reduced χ² when it exceeds 1 (a comb axis's softening check)."""
    v2 = np.asarray(v_rms_v, dtype=float) ** 2
    f = np.asarray(f_hz, dtype=float)
    w = 1.0 / np.maximum(np.asarray(f_err_hz, dtype=float), 1e-9)
    if v2.size < 3:
        raise ValueError("the shift fit needs at least 3 bias steps")
    a = np.column_stack([np.ones_like(v2), v2]) * w[:, None]
    coef, *_ = np.linalg.lstsq(a, f * w, rcond=None)
    resid = f * w - a @ coef
    s2 = max(1.0, float(resid @ resid) / max(1, v2.size - 2))
    cov = np.linalg.inv(a.T @ a) * s2
    return float(coef[0]), float(math.sqrt(cov[0, 0])), float(coef[1]), float(math.sqrt(cov[1, 1]))


def comb_warning(device_id: str, shift: tuple[float, float], v_top: float) -> str:
    """Why a comb axis's softening run reports no pull-in."""
    return (
        f"{device_id}: the drive electrode is a comb (catalog): its force does not depend on "
        "the position, so there is no electrostatic softening and no pull-in to estimate; "
        f"measured shift {shift[0]:.3g} ± {shift[1]:.2g} Hz/V² up to {v_top:.3g} V"
    )


@dataclass(frozen=True)
class SofteningConfig:
    """Settings of a softening run (voltages at the die).

    Attributes
    ----------
    max_fraction : float
        Largest bias as a fraction of the catalog pull-in (must stay below the station's
        die-voltage margin; the interlock checks it before anything is touched).
    steps : int
        Number of bias steps from ``min_vdc_v`` to the largest.
    drive_vpp : float
        AC drive at the first (lowest) bias step; later steps scale it as 1/Vdc so that the
        force 2·Vdc·Vac, hence the motion, stays the same — the amplitude-dependent
        electrostatic spring grows with the bias and would otherwise bend the resonance.
    """

    device: str = shared("--device")
    max_fraction: float = field(
        default=0.6,
        metadata=param("--max-fraction", "", "largest bias as a fraction of the catalog pull-in"),
    )
    min_vdc_v: float | None = field(
        default=None,
        metadata=param(
            "--vdc-min", "V", "lowest bias (default: the procedure's choice)", metavar="V"
        ),
    )
    steps: int = field(default=6, metadata=param("--steps", "", "bias steps"))
    drive_vpp: float = shared(
        "--drive-vpp", 0.02, help="AC drive at the lowest bias, peak-to-peak (scaled as 1/Vdc)"
    )
    points: int = shared("--points", 121, help="points of each sweep")
    span_linewidths: float = shared("--span-linewidths", 10.0, help="sweep span in linewidths")
    q_guess: float | None = shared("--q-guess", None)
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    settle_inaccuracy: float = shared("--settle-inaccuracy", 1e-3)
    avg_tc: float = shared("--avg-tc", 10.0)

    def __post_init__(self) -> None:
        if not 0 < self.max_fraction < 1:
            raise ValueError(f"max_fraction must be in (0, 1), got {self.max_fraction}")
        if self.steps < 3:
            raise ValueError(f"the softening fit needs at least 3 steps, got {self.steps}")
        if not self.drive_vpp > 0:
            raise ValueError(f"drive_vpp must be > 0, got {self.drive_vpp}")


@dataclass(frozen=True)
class SofteningOutcome:
    """The fitted law (results), the per-step frequencies and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""
    f0_vs_vdc: dict[str, Any]
    """The steps: ``vdc_v``, ``f0_hz``, ``f0_err_hz``, ``q`` (lists, also the file's
    ``softening`` table)."""


_STEP_FIELDS = [
    Field("vdc", "V", long_name="DC bias at the die"),
    Field("f0", "Hz", long_name="fitted resonance"),
    Field("f0_err", "Hz", long_name="1-sigma uncertainty of f0"),
    Field("q", "1", long_name="fitted quality factor"),
    Field("f_model", "Hz", long_name="softening law at the fitted f0 and pull-in"),
]


# ------------------------------------------------------------------------------- prepare
@dataclass(frozen=True)
class _Plan:
    """Everything decided (and checked) before anything is touched."""

    spec: DeviceSpec
    ladder: DriveLadder
    probe: Probe
    q_guess: float
    fine: FineSweep
    comb: bool = False


def _prepare(station: Station, cfg: SofteningConfig) -> _Plan:
    """The bias ladder, its interlock check on every step, and the probe."""
    spec = station.device_spec(cfg.device)
    v_max = cfg.max_fraction * spec.pull_in_v
    v_min = 0.05 * spec.pull_in_v if cfg.min_vdc_v is None else cfg.min_vdc_v
    if not 0 < v_min < v_max:
        raise ValueError(f"min_vdc_v must be in (0, {v_max:.3g}) V, got {v_min}")
    # constant force: the motion does not grow with the bias
    ladder = DriveLadder.constant_force(v_min, v_max, cfg.steps, cfg.drive_vpp / 2.0)
    ladder.check(station, cfg.device)  # the interlock, before anything
    probe = wiring_probe(station, cfg.device, "bottom", harmonic=1, divisor=1, feedthrough=False)
    assert probe is not None
    mode = spec.mode("drive")
    return _Plan(
        spec=spec,
        ladder=ladder,
        probe=probe,
        q_guess=mode.q_initial if cfg.q_guess is None else cfg.q_guess,
        fine=FineSweep(
            points=cfg.points,
            span_linewidths=cfg.span_linewidths,
            inaccuracy=cfg.settle_inaccuracy,
            avg_tc=cfg.avg_tc,
            max_refinements=2,
        ),
        comb=spec.electrode("bottom").is_comb,
    )


# ------------------------------------------------------------------------------- execute
@dataclass
class _Steps:
    """The fitted resonance of every step done so far."""

    vdc_v: list[float] = field(default_factory=list)
    f0_hz: list[float] = field(default_factory=list)
    f0_err_hz: list[float] = field(default_factory=list)
    q: list[float] = field(default_factory=list)

    def add(self, vdc_v: float, fit: ResonanceFit) -> None:
        self.vdc_v.append(vdc_v)
        self.f0_hz.append(fit.f0_hz)
        self.f0_err_hz.append(fit.f0_err_hz)
        self.q.append(fit.q)


def _predicted_center_hz(plan: _Plan, done: _Steps, i: int) -> float:
    """Step ``i``'s resonance by the law: fitted once three steps exist, before that through
    the first step with the catalog's pull-in."""
    pull_in = plan.spec.pull_in_v
    n = len(done.vdc_v)
    if plan.comb:  # no softening law: the step before is the best centre
        return done.f0_hz[-1]
    if n >= 3:
        f0_fit, _, vpi_fit, _ = fit_softening(
            plan.ladder.v_rms_v(n), np.array(done.f0_hz), np.array(done.f0_err_hz), pull_in
        )
    else:
        vpi_fit = pull_in
        ratio0 = float(softened_frequency_hz(float(plan.ladder.v_rms_v(1)[0]), 1.0, vpi_fit))
        f0_fit = done.f0_hz[0] / ratio0
    return float(softened_frequency_hz(float(plan.ladder.v_rms_v(i + 1)[i]), f0_fit, vpi_fit))


def _execute(
    station: Station, cfg: SofteningConfig, plan: _Plan, sweeps: DataStream, report: Progress
) -> _Steps:
    """One fine sweep per bias step, each centred by the law fitted to the steps before."""
    probe, ladder = plan.probe, plan.ladder
    configure_detection(station, probe, cfg.current_gain_v_per_a)
    done = _Steps()
    q_guess = plan.q_guess
    for i in range(len(ladder)):
        frac = i / len(ladder)
        vdc, vac = ladder.step(i)
        station.set_drive(cfg.device, vdc_v=vdc, vac_pk_v=vac)
        if i == 0:
            f_cat = plan.spec.mode("drive").f0_hz
            lo, hi = search_range_hz(plan.spec.sweep_hz, f_cat, q_guess)
            report(frac, f"search at Vdc = {vdc:.3g} V")
            _, center = coarse_search(station, probe, lo, hi, q_guess)
        else:
            center = _predicted_center_hz(plan, done, i)
        report(frac, f"Vdc = {vdc:.3g} V: sweep around {center:.2f} Hz")
        where = f"{cfg.device} at {vdc:.3g} V"
        fit, res = sweep_fit(station, probe, center, q_guess, plan.fine, where=where)
        append_sweep(sweeps, res[probe.demod], probe)
        done.add(vdc, fit)
        q_guess = fit.q
    station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, on=False)
    return done


# ------------------------------------------------------------------------------- results
@dataclass(frozen=True)
class _Law:
    """The softening law fitted to every step."""

    f0_hz: float
    f0_err_hz: float
    pull_in_v: float
    pull_in_err_v: float
    shift_hz_per_v2: float = math.nan
    shift_err_hz_per_v2: float = math.nan

    def model_hz(self, v_rms_v: np.ndarray) -> np.ndarray:
        """The fitted law at ``v_rms_v`` (the straight line on a comb axis)."""
        if math.isnan(self.pull_in_v):
            return np.asarray(self.f0_hz + self.shift_hz_per_v2 * np.asarray(v_rms_v) ** 2)
        return softened_frequency_hz(v_rms_v, self.f0_hz, self.pull_in_v)


def _fit_law(plan: _Plan, done: _Steps) -> _Law:
    if plan.comb:
        f0, f0_err, s, s_err = fit_linear_shift(
            plan.ladder.v_rms_v(), np.array(done.f0_hz), np.array(done.f0_err_hz)
        )
        return _Law(f0, f0_err, math.nan, math.nan, s, s_err)
    return _Law(
        *fit_softening(
            plan.ladder.v_rms_v(),
            np.array(done.f0_hz),
            np.array(done.f0_err_hz),
            plan.spec.pull_in_v,
        )
    )


def _append_steps(stream: DataStream, plan: _Plan, done: _Steps, law: _Law) -> None:
    """The per-step table, with the fitted law beside."""
    stream.append(
        vdc=np.array(done.vdc_v),
        f0=np.array(done.f0_hz),
        f0_err=np.array(done.f0_err_hz),
        q=np.array(done.q),
        f_model=law.model_hz(plan.ladder.v_rms_v()),
    )


def _results(plan: _Plan, law: _Law) -> dict[str, Result]:
    v_top = float(plan.ladder.vdc_v[-1])
    out = {
        "pull_in_estimate_v": Result(law.pull_in_v, "V", law.pull_in_err_v),
        "f0_unbiased_hz": Result(law.f0_hz, "Hz", law.f0_err_hz),
        "max_vdc_v": Result(v_top, "V"),
        "max_fraction_of_estimate": Result(v_top / law.pull_in_v, "1"),
    }
    if plan.comb:
        shift = (law.shift_hz_per_v2, law.shift_err_hz_per_v2)
        out["softening_hz_per_v2"] = Result(shift[0], "Hz/V^2", shift[1])
        out.update(warning_results([comb_warning(plan.spec.id, shift, v_top)]))
    return out


def _steps_summary(done: _Steps) -> dict[str, Any]:
    """The outcome's per-step series (plain values)."""
    return {"vdc_v": done.vdc_v, "f0_hz": done.f0_hz, "f0_err_hz": done.f0_err_hz, "q": done.q}


def run_softening(
    station: Station,
    cfg: SofteningConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> SofteningOutcome:
    """Resonance vs DC bias on the drive mode of ``cfg.device``; pull-in estimate."""
    plan = _prepare(station, cfg)
    report = progress_or_silent(progress)
    settings = {
        **asdict(cfg),
        "vdc_list_v": plan.ladder.vdc_v.tolist(),
        "vac_list_pk_v": plan.ladder.vac_pk_v.tolist(),
    }
    with open_run(station, "softening", cfg.device, settings, out_path, overwrite) as run:
        steps = run.create_data(
            "softening", _STEP_FIELDS, signal="f0", axes=["vdc"], title="resonance vs DC bias"
        )
        sweeps = sweep_stream(run, "sweeps", "all step sweeps")
        done = _execute(station, cfg, plan, sweeps, report)
        law = _fit_law(plan, done)
        _append_steps(steps, plan, done, law)
        run.write_results(_results(plan, law))
        if plan.comb:
            report(1.0, f"comb axis: shift {law.shift_hz_per_v2:.3g} Hz/V², no pull-in")
        else:
            report(1.0, f"pull-in estimate {law.pull_in_v:.2f} ± {law.pull_in_err_v:.2f} V")
    return SofteningOutcome(
        path=Path(out_path), results=run.results, f0_vs_vdc=_steps_summary(done)
    )


def analyze_softening(run_file: RunFile) -> dict[str, Any]:
    """Refit the softening law to the per-step resonances stored in a run file."""
    d = run_file.data.get("softening")
    if d is None or d["vdc"].size < 3:
        raise ValueError(f"{run_file.path}: fewer than 3 completed bias steps in the file")
    vacs = np.asarray(run_file.settings["vac_list_pk_v"], dtype=float)[: d["vdc"].size]
    v_rms = np.sqrt(d["vdc"] ** 2 + 0.5 * vacs**2)
    laws = run_file.sample.get("electrode_laws") or {}
    if isinstance(laws, dict) and laws.get("bottom") == "comb":
        f0, f0_err, s, s_err = fit_linear_shift(v_rms, d["f0"], d["f0_err"])
        v_top = float(np.max(d["vdc"]))
        return {
            "pull_in_estimate_v": math.nan,
            "f0_unbiased_hz": f0,
            "f0_unbiased_err_hz": f0_err,
            "softening_hz_per_v2": s,
            "softening_hz_per_v2_err": s_err,  # json_error_key, as the run prints it
            "warnings": [comb_warning(str(run_file.sample.get("id", "")), (s, s_err), v_top)],
            "f0_vs_vdc": {"vdc_v": d["vdc"].tolist(), "f0_hz": d["f0"].tolist()},
        }
    guess = float(run_file.sample.get("pull_in_v", 2 * float(np.max(d["vdc"]))))
    f0, f0_err, vpi, vpi_err = fit_softening(v_rms, d["f0"], d["f0_err"], guess)
    return {
        "pull_in_estimate_v": vpi,
        "pull_in_estimate_err_v": vpi_err,
        "f0_unbiased_hz": f0,
        "f0_unbiased_err_hz": f0_err,
        "f0_vs_vdc": {"vdc_v": d["vdc"].tolist(), "f0_hz": d["f0"].tolist()},
    }
