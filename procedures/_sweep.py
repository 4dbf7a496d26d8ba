"""Resonance sweep: find a mode, sweep across it, fit f0, Q and the port capacitance.

The protocol (thesis 5.2, done the way analysis.md recommends):

1. Interlock: the requested drive at the die is checked against the die's limit before any
   instrument is touched.
2. HF2TA channel, signal input and demodulator configured; the die is driven with a DC bias
   plus an AC drive at the oscillator frequency (the 1ω method: force 2·Vdc·Vac at ω, the
   1ω current carries the motional admittance on top of the feedthrough of Cp + C0).
3. Coarse sweep over the catalog's sweep range, spaced at half a nominal linewidth, to locate
   the resonance (the bias softens it, so the catalog f0 is only a guess).
4. Fine sweep over ``span_linewidths`` linewidths around it; every point waits for the
   mechanical transient (``τ = Q/(π f0)``) to decay to ``settle_inaccuracy`` and for the
   demodulator filter to settle, then averages ``avg_tc`` time constants. If the fitted
   linewidth disagrees with the assumed one by more than ×2, the span is redone with it.
5. Complex Lorentzian with complex background fitted to X + jY: f0, Q, amplitude, and Cp
   from the background at f0.

Every exit path leaves the outputs off (the :class:`~labgyro.run.Run` puts the station in
its safe state) and a run file with its status.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from labgyro.analysis import ResonanceFit, fit_resonance
from labgyro.catalog import DeviceSpec
from labgyro.run import Result, Run, RunFile
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    FineSweep,
    Probe,
    Progress,
    append_sweep,
    coarse_search,
    configure_detection,
    dc_bias_probe,
    default_bias_v,
    fit_model_results,
    fit_results,
    open_run,
    plain_results,
    progress_or_silent,
    search_range_hz,
    sweep_fit,
    sweep_stream,
)

__all__ = ["SweepConfig", "SweepOutcome", "analyze_sweep", "run_sweep"]


@dataclass(frozen=True)
class SweepConfig:
    """Settings of one resonance sweep (voltages are at the die).

    Attributes
    ----------
    device : str
        Catalog id of a die wired on the station.
    mode : str
        Which catalog mode to look for (its f0 and Q seed the sweep).
    vdc_v : float or None
        DC bias at the die; None gives 5 % of the catalog pull-in voltage.
    drive_vpp : float
        AC drive at the die, peak to peak.
    points : int
        Points of the fine sweep.
    span_linewidths : float
        Fine sweep span in linewidths (f0/Q).
    center_hz : float or None
        Centre of the fine sweep; None locates it with a coarse sweep.
    q_guess : float or None
        Expected Q (sets the span and the settling); None takes the catalog's initial Q.
        Pass the aged value for a die whose Q has fallen (thesis Table 6.4).
    current_gain_v_per_a : float
        HF2TA current gain (a decade).
    input_range_v : float
        HF2 signal input range.
    order : int
        Demodulator filter order.
    settle_inaccuracy : float
        Residual transient allowed before a point is averaged.
    avg_tc : float
        Averaging per point, in filter time constants.
    """

    device: str = shared("--device")
    mode: str = shared("--mode", "drive", help="catalog mode to look for")
    vdc_v: float | None = shared("--vdc", None, help="DC bias at the die (default 5 % of pull-in)")
    drive_vpp: float = shared("--drive-vpp", 0.02)
    points: int = shared("--points", 201)
    span_linewidths: float = shared("--span-linewidths", 10.0)
    center_hz: float | None = field(
        default=None,
        metadata=param(
            "--center-hz", "Hz", "skip the coarse search and centre the fine sweep here"
        ),
    )
    q_guess: float | None = shared("--q-guess", None)
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    input_range_v: float = shared("--input-range-v", 1.0)
    order: int = field(default=4, metadata=param("--order", "", "demodulator filter order"))
    settle_inaccuracy: float = shared("--settle-inaccuracy", 1e-3)
    avg_tc: float = shared("--avg-tc", 10.0)
    max_refinements: int = shared("--max-refinements", 2)

    def __post_init__(self) -> None:
        if self.drive_vpp <= 0 or not math.isfinite(self.drive_vpp):
            raise ValueError(f"drive_vpp must be > 0, got {self.drive_vpp}")
        if self.vdc_v is not None and not math.isfinite(self.vdc_v):
            raise ValueError(f"vdc_v must be finite, got {self.vdc_v}")
        if self.points < 21:
            raise ValueError(f"a resonance sweep needs at least 21 points, got {self.points}")
        if self.span_linewidths <= 1:
            raise ValueError(f"span_linewidths must be > 1, got {self.span_linewidths}")
        if self.q_guess is not None and not self.q_guess > 0.5:
            raise ValueError(f"q_guess must be > 0.5, got {self.q_guess}")
        if self.center_hz is not None and self.center_hz <= 0:
            raise ValueError(f"center_hz must be > 0, got {self.center_hz}")
        if not 0 < self.settle_inaccuracy < 0.5:
            raise ValueError(f"settle_inaccuracy must be in (0, 0.5), got {self.settle_inaccuracy}")
        if self.avg_tc <= 0:
            raise ValueError(f"avg_tc must be > 0, got {self.avg_tc}")


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep run produced."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""
    fit: ResonanceFit


# ------------------------------------------------------------------------------- prepare
@dataclass(frozen=True)
class _Plan:
    """The probe and drive, accepted by the interlock before anything is touched."""

    spec: DeviceSpec
    probe: Probe
    electrode: str
    vdc_v: float
    vac_pk_v: float
    q_guess: float
    f_guess_hz: float
    fine: FineSweep


def _prepare(station: Station, cfg: SweepConfig) -> _Plan:
    spec = station.device_spec(cfg.device)
    mode = spec.mode(cfg.mode)
    station.wiring(cfg.device)  # clear error when the device is not on the station
    electrode = "bottom" if cfg.mode == "drive" else "side"
    vdc = default_bias_v(spec, 0.05, electrode) if cfg.vdc_v is None else float(cfg.vdc_v)
    vac = cfg.drive_vpp / 2.0
    probe = dc_bias_probe(station, cfg.device, electrode, vdc_v=vdc, vac_pk_v=vac, order=cfg.order)
    return _Plan(
        spec=spec,
        probe=probe,
        electrode=electrode,
        vdc_v=vdc,
        vac_pk_v=vac,
        q_guess=mode.q_initial if cfg.q_guess is None else float(cfg.q_guess),
        f_guess_hz=mode.f0_hz if cfg.center_hz is None else cfg.center_hz,
        fine=FineSweep(
            points=cfg.points,
            span_linewidths=cfg.span_linewidths,
            inaccuracy=cfg.settle_inaccuracy,
            avg_tc=cfg.avg_tc,
            max_refinements=cfg.max_refinements,
        ),
    )


# ------------------------------------------------------------------------------- execute
def _execute(
    station: Station, run: Run, cfg: SweepConfig, plan: _Plan, report: Progress
) -> tuple[ResonanceFit, float]:
    """Detection, drive, coarse search (unless centred) and fine sweep: (fit, transimpedance)."""
    probe, q_guess = plan.probe, plan.q_guess
    fine = sweep_stream(run, "sweep", "resonance sweep")
    coarse = sweep_stream(run, "coarse_sweep", "coarse search")
    transimpedance = configure_detection(
        station, probe, cfg.current_gain_v_per_a, cfg.input_range_v
    )
    station.hf2.set_oscillator(probe.osc, plan.f_guess_hz)
    station.set_drive(
        cfg.device, vdc_v=plan.vdc_v, vac_pk_v=plan.vac_pk_v, electrode=plan.electrode
    )
    center = plan.f_guess_hz
    if cfg.center_hz is None:
        lo, hi = search_range_hz(plan.spec.sweep_hz, plan.f_guess_hz, q_guess)
        report(0.0, f"coarse search {lo:.0f}-{hi:.0f} Hz")
        res_c, center = coarse_search(
            station, probe, lo, hi, q_guess, progress=lambda f: report(0.3 * f, "coarse")
        )
        append_sweep(coarse, res_c[probe.demod], probe)
    report(0.3, f"fine sweep around {center:.2f} Hz")
    fit, res = sweep_fit(
        station,
        probe,
        center,
        q_guess,
        plan.fine,
        where=cfg.device,
        progress=lambda f: report(0.3 + 0.7 * f, "fine sweep"),
    )
    append_sweep(fine, res[probe.demod], probe)
    return fit, transimpedance


def run_sweep(
    station: Station,
    cfg: SweepConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> SweepOutcome:
    """Run a resonance sweep of ``cfg.device`` on ``station`` into the file ``out_path``.

    Raises
    ------
    InterlockError
        The drive exceeds the die's limit (raised before anything is touched).
    StationConfigError
        The device is not on the station.
    """
    plan = _prepare(station, cfg)
    report = progress_or_silent(progress)
    settings = {
        **asdict(cfg),
        "vdc_v": plan.vdc_v,
        "vac_pk_v": plan.vac_pk_v,
        "electrode": plan.electrode,
        "osc": plan.probe.osc,
        "demod": plan.probe.demod,
    }
    with open_run(station, "sweep", cfg.device, settings, out_path, overwrite) as run:
        fit, transimpedance = _execute(station, run, cfg, plan, report)
        results = fit_results(fit, vac_pk_v=plan.vac_pk_v, transimpedance_v_per_a=transimpedance)
        results["transimpedance_v_per_a"] = Result(transimpedance, "V/A")
        results |= fit_model_results(fit, "sweep")
        run.write_results(results)
        report(1.0, f"f0 = {fit.f0_hz:.4f} Hz, Q = {fit.q:.1f}")
    return SweepOutcome(path=Path(out_path), results=run.results, fit=fit)


def analyze_sweep(run_file: RunFile) -> dict[str, Any]:
    """Refit the fine sweep stored in a run file; the same numbers as the run itself."""
    if "sweep" not in run_file.data or run_file.data["sweep"]["frequency"].size < 10:
        raise ValueError(f"{run_file.path}: no complete fine sweep in the file")
    d = run_file.data["sweep"]
    fit = fit_resonance(d["frequency"], d["x"] + 1j * d["y"])
    s = run_file.settings
    trans = run_file.results.get("transimpedance_v_per_a")
    gain = float(trans.value) if trans is not None else float(s["current_gain_v_per_a"])
    results = fit_results(fit, vac_pk_v=float(s["vac_pk_v"]), transimpedance_v_per_a=gain)
    return plain_results(results)
