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
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from labgyro.run import Field, Result, RunFile
from labgyro.station import Station
from procedures._registry import param
from procedures.blocks import (
    Progress,
    append_sweep,
    coarse_search,
    configure_detection,
    fine_sweep,
    open_run,
    sweep_stream,
    wiring_probe,
)

__all__ = [
    "SofteningConfig",
    "SofteningOutcome",
    "analyze_softening",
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

    device: str = field(metadata=param("--device", "", "catalog device id (see 'labgyro devices')"))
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
    drive_vpp: float = field(
        default=0.02,
        metadata=param(
            "--drive-vpp",
            "V",
            "AC drive at the lowest bias, peak-to-peak (scaled as 1/Vdc)",
            metavar="V",
        ),
    )
    points: int = field(default=121, metadata=param("--points", "", "points of each sweep"))
    span_linewidths: float = field(
        default=10.0, metadata=param("--span-linewidths", "", "sweep span in linewidths")
    )
    q_guess: float | None = field(
        default=None,
        metadata=param(
            "--q-guess", "", "expected Q (default: the catalog's initial Q; give it for aged dies)"
        ),
    )
    current_gain_v_per_a: float = field(
        default=1e6,
        metadata=param("--current-gain", "V/A", "HF2TA current gain (a decade)", metavar="V/A"),
    )
    settle_inaccuracy: float = field(
        default=1e-3,
        metadata=param(
            "--settle-inaccuracy", "", "residual transient allowed before a point is averaged"
        ),
    )
    avg_tc: float = field(
        default=10.0,
        metadata=param("--avg-tc", "", "averaging per point, in filter time constants"),
    )

    def __post_init__(self) -> None:
        if not 0 < self.max_fraction < 1:
            raise ValueError(f"max_fraction must be in (0, 1), got {self.max_fraction}")
        if self.steps < 3:
            raise ValueError(f"the softening fit needs at least 3 steps, got {self.steps}")
        if not self.drive_vpp > 0:
            raise ValueError(f"drive_vpp must be > 0, got {self.drive_vpp}")


@dataclass(frozen=True)
class SofteningOutcome:
    """Per-step frequencies, the fitted law and the file."""

    path: Path
    results: dict[str, Any]


_STEP_FIELDS = [
    Field("vdc", "V", long_name="DC bias at the die"),
    Field("f0", "Hz", long_name="fitted resonance"),
    Field("f0_err", "Hz", long_name="1-sigma uncertainty of f0"),
    Field("q", "1", long_name="fitted quality factor"),
    Field("f_model", "Hz", long_name="softening law at the fitted f0 and pull-in"),
]


def run_softening(
    station: Station,
    cfg: SofteningConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> SofteningOutcome:
    """Resonance vs DC bias on the drive mode of ``cfg.device``; pull-in estimate."""
    spec = station.device_spec(cfg.device)
    mode = spec.mode("drive")
    report = progress or (lambda frac, msg: None)
    vac0 = cfg.drive_vpp / 2.0
    v_max = cfg.max_fraction * spec.pull_in_v
    v_min = 0.05 * spec.pull_in_v if cfg.min_vdc_v is None else cfg.min_vdc_v
    if not 0 < v_min < v_max:
        raise ValueError(f"min_vdc_v must be in (0, {v_max:.3g}) V, got {v_min}")
    # equal steps in V² (the softening is ~ quadratic in V)
    biases = np.sqrt(np.linspace(v_min**2, v_max**2, cfg.steps))
    vacs = vac0 * biases[0] / biases  # constant force: the motion does not grow with the bias
    for vdc_i, vac_i in zip(biases, vacs, strict=True):  # the interlock, before anything
        station.check_drive(cfg.device, vdc_v=float(vdc_i), vac_pk_v=float(vac_i))
    probe = wiring_probe(station, cfg.device, "bottom", harmonic=1, divisor=1, feedthrough=False)
    assert probe is not None
    q_guess = mode.q_initial if cfg.q_guess is None else cfg.q_guess
    settings = {**asdict(cfg), "vdc_list_v": biases.tolist(), "vac_list_pk_v": vacs.tolist()}
    with open_run(station, "softening", cfg.device, settings, out_path, overwrite) as run:
        steps = run.create_data(
            "softening", _STEP_FIELDS, signal="f0", axes=["vdc"], title="resonance vs DC bias"
        )
        sweeps = sweep_stream(run, "sweeps", "all step sweeps")
        configure_detection(station, probe, cfg.current_gain_v_per_a)
        v_done: list[float] = []
        f_done: list[float] = []
        e_done: list[float] = []
        q_done: list[float] = []
        for i, vdc in enumerate(biases):
            frac = i / len(biases)
            vac = float(vacs[i])
            station.set_drive(cfg.device, vdc_v=float(vdc), vac_pk_v=vac)
            v_rms = math.sqrt(vdc**2 + 0.5 * vac**2)
            if i == 0:
                lw = mode.f0_hz / q_guess
                lo = max(1.0, min(spec.sweep_hz[0], mode.f0_hz - 5 * lw))
                hi = max(spec.sweep_hz[1], mode.f0_hz + 5 * lw)
                report(frac, f"search at Vdc = {vdc:.3g} V")
                _, center = coarse_search(station, probe, lo, hi, q_guess)
            else:
                # predict with the law: fitted once three steps exist, before that through the
                # first step with the catalog's pull-in
                if len(v_done) >= 3:
                    f0_fit, _, vpi_fit, _ = fit_softening(
                        np.sqrt(np.array(v_done) ** 2 + 0.5 * vacs[: len(v_done)] ** 2),
                        np.array(f_done),
                        np.array(e_done),
                        spec.pull_in_v,
                    )
                else:
                    vpi_fit = spec.pull_in_v
                    v0 = math.sqrt(v_done[0] ** 2 + 0.5 * vacs[0] ** 2)
                    ratio0 = float(softened_frequency_hz(v0, 1.0, vpi_fit))
                    f0_fit = f_done[0] / ratio0
                center = float(softened_frequency_hz(v_rms, f0_fit, vpi_fit))
            report(frac, f"Vdc = {vdc:.3g} V: sweep around {center:.2f} Hz")
            fit, res = fine_sweep(
                station,
                probe,
                center,
                q_guess,
                points=cfg.points,
                span_linewidths=cfg.span_linewidths,
                inaccuracy=cfg.settle_inaccuracy,
                avg_tc=cfg.avg_tc,
                max_refinements=2,
                where=f"{cfg.device} at {vdc:.3g} V",
            )
            append_sweep(sweeps, res[probe.demod], probe)
            v_done.append(float(vdc))
            f_done.append(fit.f0_hz)
            e_done.append(fit.f0_err_hz)
            q_done.append(fit.q)
            q_guess = fit.q
        station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, on=False)
        v_rms_all = np.sqrt(np.array(v_done) ** 2 + 0.5 * vacs**2)
        f0, f0_err, vpi, vpi_err = fit_softening(
            v_rms_all, np.array(f_done), np.array(e_done), spec.pull_in_v
        )
        steps.append(
            vdc=np.array(v_done),
            f0=np.array(f_done),
            f0_err=np.array(e_done),
            q=np.array(q_done),
            f_model=softened_frequency_hz(v_rms_all, f0, vpi),
        )
        results = {
            "pull_in_estimate_v": Result(vpi, "V", vpi_err),
            "f0_unbiased_hz": Result(f0, "Hz", f0_err),
            "max_vdc_v": Result(float(biases[-1]), "V"),
            "max_fraction_of_estimate": Result(float(biases[-1]) / vpi, "1"),
        }
        run.write_results(results)
        report(1.0, f"pull-in estimate {vpi:.2f} ± {vpi_err:.2f} V")
    out: dict[str, Any] = {
        "pull_in_estimate_v": vpi,
        "pull_in_estimate_err_v": vpi_err,
        "f0_unbiased_hz": f0,
        "f0_unbiased_err_hz": f0_err,
        "f0_vs_vdc": {"vdc_v": v_done, "f0_hz": f_done, "f0_err_hz": e_done, "q": q_done},
        "max_vdc_v": float(biases[-1]),
    }
    return SofteningOutcome(path=Path(out_path), results=out)


def analyze_softening(run_file: RunFile) -> dict[str, Any]:
    """Refit the softening law to the per-step resonances stored in a run file."""
    d = run_file.data.get("softening")
    if d is None or d["vdc"].size < 3:
        raise ValueError(f"{run_file.path}: fewer than 3 completed bias steps in the file")
    vacs = np.asarray(run_file.settings["vac_list_pk_v"], dtype=float)[: d["vdc"].size]
    v_rms = np.sqrt(d["vdc"] ** 2 + 0.5 * vacs**2)
    guess = float(run_file.sample.get("pull_in_v", 2 * float(np.max(d["vdc"]))))
    f0, f0_err, vpi, vpi_err = fit_softening(v_rms, d["f0"], d["f0_err"], guess)
    return {
        "pull_in_estimate_v": vpi,
        "pull_in_estimate_err_v": vpi_err,
        "f0_unbiased_hz": f0,
        "f0_unbiased_err_hz": f0_err,
        "f0_vs_vdc": {"vdc_v": d["vdc"].tolist(), "f0_hz": d["f0"].tolist()},
    }
