"""Ring-down Q: drive a mode at resonance, switch the AC drive off, fit the free decay.

The resonance is located first (coarse search and fine sweep, the sweep procedure's core;
its Q is reported beside the ring-down's). The die is then driven at the fitted f0 with the
DC-bias 1ω method until steady; the AC drive is switched off while the bias stays (so the
motion still produces a 1ω current, ``C' Vdc ẋ``, and the feedthrough has vanished), and a
demodulator with a time constant of a thirtieth of the decay time records ``record_taus``
decay times. :func:`labgyro.analysis.fit_ringdown` gives τ and the free-oscillation frequency
(the damped one, ``f0 sqrt(1 − 1/(4Q²))``, from which the natural f0 follows).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.analysis import ResonanceFit, fit_ringdown
from labgyro.catalog import DeviceSpec
from labgyro.run import DataStream, Field, Result, Run, RunFile
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    Probe,
    Progress,
    append_sweep,
    configure_decay_filter,
    configure_detection,
    dc_bias_probe,
    default_bias_v,
    fit_model_results,
    gap_fraction_1w,
    locate_mode,
    open_run,
    plain_results,
    progress_or_silent,
    record_free_decay,
    sweep_stream,
)

__all__ = ["RingdownConfig", "RingdownOutcome", "analyze_ringdown", "run_ringdown"]

_DECAY_FIELDS = [
    Field("time", "s", long_name="time since the AC drive was switched off"),
    Field("x", "V", long_name="demodulator X (rms)"),
    Field("y", "V", long_name="demodulator Y (rms)"),
    Field("r", "V", long_name="demodulator magnitude R (rms)"),
]


@dataclass(frozen=True)
class RingdownConfig:
    """Settings of a ring-down (voltages at the die)."""

    device: str = shared("--device")
    mode: str = shared("--mode", "drive")
    vdc_v: float | None = shared("--vdc", None, help="DC bias at the die (default 5 % of pull-in)")
    drive_vpp: float = shared(
        "--drive-vpp", 0.02, help="AC drive of the locating sweep, peak-to-peak"
    )
    record_taus: float = field(
        default=5.0, metadata=param("--record-taus", "", "decay times recorded")
    )
    target_gap_fraction: float = shared("--target-gap-fraction", 0.01)
    repeats: int = field(default=3, metadata=param("--repeats", "", "ring-downs averaged"))
    q_guess: float | None = shared("--q-guess", None)
    points: int = shared("--points", 121, help="points of the locating sweep")
    current_gain_v_per_a: float = shared("--current-gain", 1e6)

    def __post_init__(self) -> None:
        if self.mode not in ("drive", "sense"):
            raise ValueError(f"mode must be 'drive' or 'sense', got {self.mode!r}")
        if not self.drive_vpp > 0:
            raise ValueError(f"drive_vpp must be > 0, got {self.drive_vpp}")
        if not 2.0 <= self.record_taus <= 20.0:
            raise ValueError(f"record_taus must be in [2, 20], got {self.record_taus}")
        if not 0 < self.target_gap_fraction <= 0.05:
            raise ValueError(
                f"target_gap_fraction must be in (0, 0.05], got {self.target_gap_fraction}"
            )
        if not 1 <= self.repeats <= 50:
            raise ValueError(f"repeats must be 1..50, got {self.repeats}")


@dataclass(frozen=True)
class RingdownOutcome:
    """Results and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""


def _results(
    t: np.ndarray,
    z: np.ndarray,
    f_ref_hz: float,
    fit_start_s: float,
    tc_s: float,
    repeat: int | None = None,
) -> dict[str, Result]:
    # one sample per two filter time constants: the demodulator correlates neighbouring
    # samples, and a fit that took them as independent would under-state its errors
    step = max(1, round(2.0 * tc_s / float(np.median(np.diff(t)))))
    sel = np.flatnonzero(t >= fit_start_s)[::step]
    rd = fit_ringdown(t[sel], z[sel], f_ref_hz)
    q = rd.q
    f_nat = rd.f0_hz / math.sqrt(1.0 - 1.0 / (4.0 * q * q))
    out = {
        "q": Result(q, "1", rd.q_err),
        "tau_s": Result(rd.tau_s, "s", rd.tau_err_s),
        "f0_hz": Result(f_nat, "Hz", rd.freq_offset_err_hz),
        "f_damped_hz": Result(rd.f0_hz, "Hz", rd.freq_offset_err_hz),
        "fit_start_s": Result(fit_start_s, "s"),
        "filter_tc_s": Result(tc_s, "s"),
    }
    if repeat is not None:  # the fitted decay of this repeat, for drawing it
        p = f"model_ringdown{repeat}_"
        out |= {
            f"{p}t0_s": Result(float(t[sel[0]]), "s"),
            f"{p}tau_s": Result(rd.tau_s, "s", rd.tau_err_s),
            f"{p}q": Result(q, "1", rd.q_err),
            f"{p}freq_offset_hz": Result(rd.freq_offset_hz, "Hz", rd.freq_offset_err_hz),
            f"{p}amplitude_re_v": Result(rd.amplitude.real, "V"),
            f"{p}amplitude_im_v": Result(rd.amplitude.imag, "V"),
            f"{p}offset_re_v": Result(rd.offset.real, "V"),
            f"{p}offset_im_v": Result(rd.offset.imag, "V"),
        }
    return out


def _combine(each: list[dict[str, Result]]) -> dict[str, Result]:
    """Weighted mean of repeated ring-downs (errors combined as independent)."""
    out = dict(each[0])
    for e in each[1:]:  # every repeat's fitted decay (``model_ringdown<k>_*``)
        out |= {k: v for k, v in e.items() if k.startswith("model_ringdown")}
    for key in ("q", "tau_s", "f0_hz", "f_damped_hz"):
        vals = np.array([float(e[key].value) for e in each])
        errs = np.array([float(e[key].error or 0.0) for e in each])
        w = 1.0 / np.maximum(errs, 1e-300) ** 2
        mean = float(np.sum(w * vals) / np.sum(w))
        err = float(1.0 / math.sqrt(np.sum(w)))
        if len(each) > 2:  # and never below the scatter of the repeats
            err = max(err, float(np.std(vals, ddof=1) / math.sqrt(len(each))))
        out[key] = Result(mean, each[0][key].units, err)
    return out


# ------------------------------------------------------------------------------- prepare
@dataclass(frozen=True)
class _Plan:
    """The probe and the locating drive, accepted by the interlock before anything is
    touched."""

    spec: DeviceSpec
    electrode: str
    probe: Probe
    vdc_v: float
    vac_pk_v: float
    q_guess: float


def _prepare(station: Station, cfg: RingdownConfig) -> _Plan:
    spec = station.device_spec(cfg.device)
    mode = spec.mode(cfg.mode)
    electrode = "bottom" if cfg.mode == "drive" else "side"
    vdc = default_bias_v(spec, 0.05, electrode) if cfg.vdc_v is None else float(cfg.vdc_v)
    vac = cfg.drive_vpp / 2.0
    probe = dc_bias_probe(station, cfg.device, electrode, vdc_v=vdc, vac_pk_v=vac)
    q_guess = mode.q_initial if cfg.q_guess is None else float(cfg.q_guess)
    return _Plan(spec, electrode, probe, vdc, vac, q_guess)


# ------------------------------------------------------------------------------- execute
def _locate(
    station: Station, cfg: RingdownConfig, plan: _Plan, sweep: DataStream, report: Progress
) -> ResonanceFit:
    """Detection, the locating drive, coarse search and fine sweep: the fitted mode."""
    probe = plan.probe
    f_cat = plan.spec.mode(cfg.mode).f0_hz
    configure_detection(station, probe, cfg.current_gain_v_per_a)
    station.hf2.set_oscillator(probe.osc, f_cat)
    station.set_drive(
        cfg.device, vdc_v=plan.vdc_v, vac_pk_v=plan.vac_pk_v, electrode=plan.electrode
    )
    report(0.0, "locating the resonance")
    fit, res = locate_mode(
        station,
        probe,
        plan.spec.sweep_hz,
        f_cat,
        plan.q_guess,
        points=cfg.points,
        where=cfg.device,
    )
    append_sweep(sweep, res[probe.demod], probe)
    return fit


def _ringdown_drive_pk_v(
    station: Station, cfg: RingdownConfig, plan: _Plan, fit: ResonanceFit
) -> float:
    """The AC amplitude that makes the motion ``target_gap_fraction`` of the gap (estimated
    from the sweep's motional amplitude with the geometric plate capacitance, which
    over-states C' and so under-states the motion: conservative target), within the
    interlock."""
    hf2ta = station.hf2ta
    gain = hf2ta.transimpedance_v_per_a(plan.probe.input) if hf2ta else 1.0
    d_now = gap_fraction_1w(fit, plan.spec, plan.electrode, plan.vdc_v, gain)
    vac = plan.vac_pk_v
    vac_rd = min(vac * cfg.target_gap_fraction / max(d_now, 1e-12), 5.0 * vac * 20)
    limit = station.die_voltage_limit_v(cfg.device, plan.electrode) - abs(plan.vdc_v)
    return float(min(vac_rd, 0.9 * limit))


def _execute(
    station: Station, run: Run, cfg: RingdownConfig, plan: _Plan, report: Progress
) -> tuple[ResonanceFit, float, list[dict[str, Result]]]:
    """Locate, then ``cfg.repeats`` ring-downs at the ring-down drive: (sweep fit, drive,
    the results of each ring-down)."""
    decay = run.create_data(
        "ringdown", _DECAY_FIELDS, signal="r", axes=["time"], title="free decay"
    )
    sweep = sweep_stream(run, "sweep", "locating sweep")
    fit = _locate(station, cfg, plan, sweep, report)
    vac_rd = _ringdown_drive_pk_v(station, cfg, plan, fit)
    tau = fit.q / (math.pi * fit.f0_hz)
    tc = configure_decay_filter(station, plan.probe, fit.f0_hz, fit.q)
    fit_start = 15.0 * tc  # after the demodulator's own transient
    each: list[dict[str, Result]] = []
    for k in range(cfg.repeats):
        station.set_drive(cfg.device, vdc_v=plan.vdc_v, vac_pk_v=vac_rd, electrode=plan.electrode)
        station.clock.sleep(10 * tau)
        report(0.6 + 0.4 * k / cfg.repeats, f"ring-down {k + 1}/{cfg.repeats}")
        rec = record_free_decay(
            station,
            cfg.device,
            plan.probe,
            plan.electrode,
            vdc_v=plan.vdc_v,
            duration_s=cfg.record_taus * tau,
        )
        z = rec.z_v
        decay.append(time=rec.time_s, x=rec.x_v, y=rec.y_v, r=np.abs(z))
        each.append(_results(rec.time_s, z, fit.f0_hz, fit_start, tc, repeat=k + 1))
    return fit, vac_rd, each


def run_ringdown(
    station: Station,
    cfg: RingdownConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> RingdownOutcome:
    """Measure Q (and f0) of a mode of ``cfg.device`` from its free decay."""
    plan = _prepare(station, cfg)
    report = progress_or_silent(progress)
    settings = {
        **asdict(cfg),
        "vdc_v": plan.vdc_v,
        "vac_pk_v": plan.vac_pk_v,
        "electrode": plan.electrode,
    }
    with open_run(station, "ringdown", cfg.device, settings, out_path, overwrite) as run:
        fit, vac_rd, each = _execute(station, run, cfg, plan, report)
        results = _combine(each)
        results["ringdown_vac_pk_v"] = Result(vac_rd, "V")
        results["repeats"] = Result(cfg.repeats, "1")
        results["q_sweep"] = Result(fit.q, "1", fit.q_err)
        results["f0_sweep_hz"] = Result(fit.f0_hz, "Hz", fit.f0_err_hz)
        results["f_ref_hz"] = Result(fit.f0_hz, "Hz")
        results |= fit_model_results(fit, "sweep")
        run.write_results(results)
        report(1.0, f"Q = {results['q'].value:.1f}")
    return RingdownOutcome(path=Path(out_path), results=run.results)


def analyze_ringdown(run_file: RunFile) -> dict[str, Any]:
    """Refit the decay stored in a run file."""
    d = run_file.data.get("ringdown")
    if d is None or d["time"].size < 20:
        raise ValueError(f"{run_file.path}: no complete ring-down in the file")
    res = run_file.results
    t = d["time"]
    starts = [0, *(np.flatnonzero(np.diff(t) < 0) + 1).tolist(), t.size]
    z = d["x"] + 1j * d["y"]
    each = [
        _results(
            t[a:b],
            z[a:b],
            float(res["f_ref_hz"].value),
            float(res["fit_start_s"].value),
            float(res["filter_tc_s"].value),
        )
        for a, b in itertools.pairwise(starts)
    ]
    r = _combine(each)
    for k in ("q_sweep", "f0_sweep_hz"):
        if k in res:
            r[k] = res[k]
    return plain_results(r)
