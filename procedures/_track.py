"""Frequency tracking: lock the HF2 PLL on a mode and record the tracked frequency.

Each tracked mode is located and fitted (DC-bias 1ω method, the sweep core), its PLL designed
from the fit (:func:`labgyro.analysis.design_pll`: Q, the measured phase slope, the target
bandwidth), started at the fitted f0 with the setpoint at the phase the fit predicts there;
once locked, a PID holds the detected amplitude (AGC: demodulator R → the output's amplitude,
its range capped so the die voltage can never pass the interlock's limit). The PLLs'
detectors are streamed: their samples carry the oscillator frequencies, i.e. the tracked
resonances, and the amplitudes. With ``dual`` the sense mode (sidewall electrode, PLL 1) is
tracked too, on the same input and the same time base. The locks are watched throughout; a
loss of lock is recorded and reported, never silent.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.analysis import ResonanceFit
from labgyro.catalog import DeviceSpec
from labgyro.run import DataStream, Field, Result, Run
from labgyro.station import Station
from procedures._shared_options import shared
from procedures.blocks import (
    HeldRows,
    Lock,
    LockGuard,
    Probe,
    Progress,
    TrackedMode,
    TrackedRecording,
    check_suspend_settings,
    comb_3w_drive,
    configure_detection,
    dc_bias_probe,
    default_bias_v,
    feedthrough_input_range_v,
    fit_model_results,
    locate,
    lock_mode,
    loop_settle_s,
    open_run,
    progress_or_silent,
    start_agc,
    sweep_stream,
)

__all__ = ["TrackConfig", "TrackOutcome", "run_track"]

_TRACK_FIELDS = [
    Field("time", "s", long_name="time since lock"),
    Field("frequency", "Hz", long_name="tracked frequency (PLL oscillator)"),
    Field("amplitude", "V", long_name="detector magnitude R (rms)"),
    Field("locked", "1", dtype="i1", long_name="PLL lock flag at the sample's poll"),
]
_SENSE_FIELDS = [
    Field("frequency_sense", "Hz", long_name="tracked sense-mode frequency (PLL 1)"),
    Field("amplitude_sense", "V", long_name="sense detector magnitude R (rms)"),
    Field("locked_sense", "1", dtype="i1", long_name="PLL 1 lock flag at the sample's poll"),
]


@dataclass(frozen=True)
class TrackConfig:
    """Settings of a tracking run (voltages at the die).

    ``sense_vdc_v`` defaults to 75 % of the sidewall electrode's interlock limit: the
    sidewall transduces weakly, and its bias must make the motional current stand out of
    the feedthrough for a PLL to find a phase slope.

    ``suspend`` (default on): a poll that ends with a PLL unlocked or an input clipping is
    written, flagged and left out of the results; the run suspends, relocking the PLL from
    its locating fit every ``relock_interval_s``, resumes once the loops have held
    ``resume_after_s`` (default: the loop settle time) and records until ``duration_s`` of
    good polls are in; a condition out of band for ``suspend_timeout_s`` fails the run
    (``SuspendTimeout``, status ``failed``, exit 4) naming the PLL. Off: the loss is
    recorded (``locked`` false, ``unlocked_s``) and warned about, the run completes.
    """

    device: str = shared("--device")
    duration_s: float = shared("--duration-s", 2.0)
    bandwidth_hz: float = shared("--bandwidth-hz", 10.0)
    vdc_v: float | None = shared("--vdc", None)
    drive_vpp: float = shared("--drive-vpp", 0.001)
    range_linewidths: float = shared("--range-linewidths", 5.0)
    lock_timeout_s: float | None = shared(
        "--lock-timeout-s",
        None,
        help="fail when the PLL has not locked in this time (default: from the loop design)",
    )
    poll_s: float = shared(
        "--poll-s",
        0.5,
        help="poll period of the PLL records and of their lock and overload checks (a lost "
        "lock is seen within one poll; the demodulator records do not depend on it)",
    )
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    agc: bool = shared("--no-agc", True)
    dual: bool = shared(
        "--dual", False, help="track the sense mode too (PLL 1, sidewall electrode)"
    )
    sense_vdc_v: float | None = shared("--sense-vdc", None)
    suspend: bool = shared(
        "--no-suspend",
        True,
        help="do not suspend while a PLL is unlocked or an input clips (the run then "
        "completes with the loss recorded and a warning)",
    )
    suspend_timeout_s: float = shared("--suspend-timeout-s", 10.0)
    resume_after_s: float | None = shared("--resume-after-s", None)
    relock_interval_s: float | None = shared("--relock-interval-s", None)

    def __post_init__(self) -> None:
        check_suspend_settings(self.suspend_timeout_s, self.resume_after_s, self.relock_interval_s)
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")
        if not 0 < self.bandwidth_hz <= 100:
            raise ValueError(f"bandwidth_hz must be in (0, 100], got {self.bandwidth_hz}")
        if not self.range_linewidths > 0:
            raise ValueError("range_linewidths must be > 0")
        if not self.poll_s > 0:
            raise ValueError("poll_s must be > 0")


@dataclass(frozen=True)
class TrackOutcome:
    """Results, the tracked series and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""
    time_s: np.ndarray
    freq_hz: np.ndarray
    freq_sense_hz: np.ndarray | None = None


# ------------------------------------------------------------------------------- prepare
@dataclass(frozen=True)
class _Plan:
    """The probes and drives, accepted by the interlock before anything is touched."""

    spec: DeviceSpec
    probe: Probe
    vdc_v: float
    vac_pk_v: float
    sense_probe: Probe | None
    sense_vdc_v: float


def _prepare(station: Station, cfg: TrackConfig) -> _Plan:
    spec = station.device_spec(cfg.device)
    # a strong bias makes the motion, not the feedthrough, carry the detected phase (a
    # unique lock point); a small AC keeps the motion (and its amplitude spring) small
    vdc = default_bias_v(spec, 0.2) if cfg.vdc_v is None else float(cfg.vdc_v)
    vac = cfg.drive_vpp / 2.0
    comb3w = comb_3w_drive(station, cfg.device) if not cfg.dual and cfg.vdc_v is None else None
    if comb3w is not None:  # a comb drive mode: pure AC at f0/2, 3ω (no feedthrough there)
        vdc, (vac, probe) = 0.0, comb3w
    else:
        probe = dc_bias_probe(station, cfg.device, "bottom", vdc_v=vdc, vac_pk_v=vac)
    sense_probe: Probe | None = None
    vdc_s = 0.0
    if cfg.dual:
        lim = station.die_voltage_limit_v(cfg.device, "side")
        vdc_s = 0.75 * lim if cfg.sense_vdc_v is None else float(cfg.sense_vdc_v)
        sense_probe = dc_bias_probe(station, cfg.device, "side", vdc_v=vdc_s, vac_pk_v=vac)
    return _Plan(spec, probe, vdc, vac, sense_probe, vdc_s)


# ------------------------------------------------------------------------------- execute
def _locate_sense(
    station: Station, run: Run, cfg: TrackConfig, plan: _Plan, sense_probe: Probe
) -> ResonanceFit:
    """The sense mode first, with no loop running and the drive mode's tone off (its current
    would beat with the sweep); the bias stays, as it softens the mode."""
    sweep_s = sweep_stream(run, "sweep_sense", "locating sweep (sense mode)")
    vdc, vac, vdc_s = plan.vdc_v, plan.vac_pk_v, plan.sense_vdc_v
    station.set_drive(cfg.device, vdc_v=vdc, vac_pk_v=0.0)
    station.hf2.set_oscillator(sense_probe.osc, plan.spec.mode("sense").f0_hz)
    station.set_drive(cfg.device, vdc_v=vdc_s, vac_pk_v=vac, electrode="side")
    fit_sense = locate(station, sense_probe, plan.spec, "sense", sweep=sweep_s)
    station.hf2.set_oscillator(sense_probe.osc, fit_sense.f0_hz)
    station.set_drive(cfg.device, vdc_v=vdc_s, vac_pk_v=0.0, electrode="side")
    station.set_drive(cfg.device, vdc_v=vdc, vac_pk_v=vac)
    return fit_sense


def _lock(
    station: Station, run: Run, cfg: TrackConfig, plan: _Plan, report: Progress
) -> list[TrackedMode]:
    """Locate and lock the drive mode (and the sense mode when dual): one mode per lock,
    with the fit it was locked from (a relock starts from it)."""
    sweep = sweep_stream(run, "sweep", "locating sweep")
    f_osc = plan.spec.mode("drive").f0_hz / plan.probe.divisor
    in_range = feedthrough_input_range_v(plan.spec, plan.vac_pk_v, f_osc, cfg.current_gain_v_per_a)
    configure_detection(station, plan.probe, cfg.current_gain_v_per_a, input_range_v=in_range)
    station.hf2.set_oscillator(plan.probe.osc, f_osc)
    station.set_drive(cfg.device, vdc_v=plan.vdc_v, vac_pk_v=plan.vac_pk_v)
    sense = plan.sense_probe
    fit_sense: ResonanceFit | None = None
    if sense is not None:
        report(0.0, "locating the sense mode")
        fit_sense = _locate_sense(station, run, cfg, plan, sense)
    report(0.2, "locating the drive mode")

    def lock(probe: Probe, mode_name: str, **where: Any) -> Lock:
        return lock_mode(
            station,
            probe,
            plan.spec,
            mode_name,
            bandwidth_hz=cfg.bandwidth_hz,
            range_linewidths=cfg.range_linewidths,
            lock_timeout_s=cfg.lock_timeout_s,
            **where,
        )

    fit = locate(station, plan.probe, plan.spec, "drive", sweep=sweep)
    vdc, vac = plan.vdc_v, plan.vac_pk_v
    pid = 0 if cfg.agc else None
    modes = [TrackedMode(lock(plan.probe, "drive", fit=fit), fit, "drive", "bottom", vdc, vac, pid)]
    if sense is not None and fit_sense is not None:
        station.set_drive(cfg.device, vdc_v=plan.sense_vdc_v, vac_pk_v=vac, electrode="side")
        lk = lock(sense, "sense", fit=fit_sense)
        pid_s = 1 if cfg.agc else None
        modes.append(TrackedMode(lk, fit_sense, "sense", "side", plan.sense_vdc_v, vac, pid_s))
    return modes


def _start_agcs(
    station: Station, cfg: TrackConfig, plan: _Plan, locks: list[Lock]
) -> list[dict[str, float]]:
    """One amplitude loop per lock (PID k on lock k), when ``cfg.agc``."""
    if not cfg.agc:
        return []
    return [
        start_agc(
            station,
            cfg.device,
            lk,
            "bottom" if k == 0 else "side",
            vdc_v=plan.vdc_v if k == 0 else plan.sense_vdc_v,
            pid=k,
        )
        for k, lk in enumerate(locks)
    ]


@dataclass(frozen=True)
class _Series:
    """The tracked series of each lock and the time any lock was lost."""

    t: list[np.ndarray]
    f: list[np.ndarray]
    unlocked_s: float


def _guard(station: Station, cfg: TrackConfig, plan: _Plan, modes: list[TrackedMode]) -> LockGuard:
    """The suspenders of the recording: each PLL's lock and the input overload."""
    design = modes[0].lock.design
    settle = loop_settle_s(design, cfg.agc) if cfg.resume_after_s is None else cfg.resume_after_s
    return LockGuard(
        station,
        cfg.device,
        plan.spec,
        modes,
        bandwidth_hz=cfg.bandwidth_hz,
        range_linewidths=cfg.range_linewidths,
        lock_timeout_s=cfg.lock_timeout_s,
        timeout_s=cfg.suspend_timeout_s,
        resume_after_s=settle,
        poll_s=min(cfg.poll_s, 0.1),
        relock_interval_s=cfg.relock_interval_s,
    )


def _record(
    station: Station,
    run: Run,
    track: DataStream,
    locks: list[Lock],
    guard: LockGuard | None,
    cfg: TrackConfig,
) -> _Series:
    """Stream the PLL detectors until ``cfg.duration_s`` is in (of good polls with a guard,
    whose checkpoint after every poll suspends the run while a lock is lost)."""
    hf2_name = station.hf2.name

    def flag_error(flagged_s: float) -> RuntimeError:
        return RuntimeError(
            f"{hf2_name}: {flagged_s:.3g} s of polls unlocked or clipping (more than "
            f"suspend_timeout_s = {cfg.suspend_timeout_s:g} s) although every checkpoint "
            "found the loops in band: an intermittent lock or input"
        )

    with TrackedRecording(
        station, run, locks, guard, duration_s=cfg.duration_s, poll_s=cfg.poll_s,
        suspend_timeout_s=cfg.suspend_timeout_s, flag_error=flag_error,
    ) as rec:  # fmt: skip
        times: list[list[np.ndarray]] = [[] for _ in locks]
        freqs: list[list[np.ndarray]] = [[] for _ in locks]
        sfx = ["", "_sense"][: len(locks)]
        held = HeldRows(station.clock)  # a few polls per append on a fast simulated bench
        with guard.installed(run) if guard is not None else contextlib.nullcontext():
            try:
                while not rec.finished():
                    chunk = rec.record()
                    rec.account(chunk)
                    row = chunk.columns(locks, rec.t_begin_s, sfx)
                    held.add(track, **{k: v for k, v in row.items() if k != "overload"})
                    if chunk.good:
                        for k in range(len(locks)):
                            times[k].append(row["time"])
                            freqs[k].append(row["frequency" + sfx[k]])
                    if rec.checkpoint(f"tracking, {rec.done_s():.3g} s of {cfg.duration_s:g} s"):
                        held.flush()
                    held.poll_done()
            except BaseException:
                with contextlib.suppress(Exception):  # the recording's error is reported
                    held.flush()
                raise
            held.flush()
    return _Series(
        [np.concatenate(x) if x else np.zeros(0) for x in times],
        [np.concatenate(x) if x else np.zeros(0) for x in freqs],
        rec.unlocked_s,
    )


def _stop_loops(station: Station, cfg: TrackConfig, locks: list[Lock]) -> None:
    for k, lk in enumerate(locks):
        if cfg.agc:
            station.hf2.loops.pid_off(k)
        station.hf2.loops.pll_off(lk.pll)


def run_track(
    station: Station,
    cfg: TrackConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> TrackOutcome:
    """Lock on the drive mode of ``cfg.device`` (and its sense mode when ``cfg.dual``) and
    record ``duration_s`` of tracking."""
    plan = _prepare(station, cfg)
    report = progress_or_silent(progress)
    settings = {
        **asdict(cfg),
        "vdc_v": plan.vdc_v,
        "vac_pk_v": plan.vac_pk_v,
        "sense_vdc_v": plan.sense_vdc_v,
    }
    with open_run(station, "track", cfg.device, settings, out_path, overwrite) as run:
        fields = _TRACK_FIELDS + (_SENSE_FIELDS if cfg.dual else [])
        track = run.create_data(
            "track", fields, signal="frequency", axes=["time"], title="tracked frequency"
        )
        modes = _lock(station, run, cfg, plan, report)
        locks = [m.lock for m in modes]
        agc = _start_agcs(station, cfg, plan, locks)
        d = locks[0].design
        report(0.5, f"tracking: BW {d.bandwidth_hz:g} Hz, margin {d.phase_margin_deg:.0f}°")
        guard = _guard(station, cfg, plan, modes) if cfg.suspend else None
        series = _record(station, run, track, locks, guard, cfg)
        locks = [m.lock for m in modes]  # a relock replaces a mode's lock
        _stop_loops(station, cfg, locks)
        results = _results(cfg, locks, [m.fit for m in modes], series, agc)
        results["suspensions"] = Result(len(run.suspensions), None)
        results["relocks"] = Result(guard.relocks if guard is not None else 0, None)
        for group, mode in zip(("sweep", "sweep_sense"), modes, strict=False):
            results |= fit_model_results(mode.fit, group)  # the locating fits, for drawing
        run.write_results(results)
        if series.unlocked_s:
            run.log("lock_lost_s", series.unlocked_s, units="s")
        report(1.0, f"tracked {results['f_drive_hz'].value:.4f} Hz")
    return TrackOutcome(
        path=Path(out_path),
        results=run.results,
        time_s=series.t[0],
        freq_hz=series.f[0],
        freq_sense_hz=series.f[1] if cfg.dual else None,
    )


# ------------------------------------------------------------------------------- results
def _loop_results(
    cfg: TrackConfig, locks: list[Lock], series: _Series, agc: list[dict[str, float]]
) -> dict[str, Result]:
    """The designed loop, the lock's state and the amplitude loops' settings."""
    d = locks[0].design
    out = {
        "locked": Result(series.unlocked_s == 0.0, None),
        "unlocked_s": Result(series.unlocked_s, "s"),
        "lock_time_s": Result(max(lk.lock_time_s for lk in locks), "s"),
        "pll_bandwidth_hz": Result(d.bandwidth_hz, "Hz"),
        "phase_margin_deg": Result(d.phase_margin_deg, "deg"),
        # the designed loop's step response and closed-loop bandwidth (the crossover
        # above is where |L| = 1; a 60° margin loop rises in ~1.2/(2π BW))
        "pll_step_t63_s": Result(d.step_t63_s(), "s"),
        "pll_closed_loop_bw_hz": Result(d.closed_loop_bandwidth_hz(), "Hz"),
        "pll_p_hz_per_deg": Result(d.p_hz_per_deg, "Hz/deg"),
        "pll_i_hz2_per_deg": Result(d.i_hz2_per_deg, "Hz^2/deg"),
        "setpoint_deg": Result(locks[0].setpoint_deg, "deg"),
        "amplitude_v": Result(locks[0].amplitude_v, "V"),
        "agc": Result(cfg.agc, None),
    }
    for k, a in enumerate(agc):
        sfx = "" if k == 0 else "_sense"
        out[f"agc_setpoint{sfx}_v"] = Result(a["setpoint_v"], "V")
        out[f"agc_center{sfx}_v"] = Result(a["center_v"], "V")
        out[f"agc_range{sfx}_v"] = Result(a["range_v"], "V")
    return out


def _lock_point_err_hz(fit: ResonanceFit) -> float:
    """1-σ error of the frequency a PLL locked from ``fit`` holds (Hz, mechanical).

    The PLL holds the phase the fitted model has at its f0, ``φ_s = arg(a + b0 + b1 (f0 −
    f_ref))`` (the Lorentzian is 1 at its own f0, whatever f0 and Q), on the response's
    phase slope ``s = dφ/df`` (≈ 2Q/f0 rad/Hz). Where the true phase at the true resonance
    is not ``φ_s`` the lock point sits ``δφ_s / s`` off it: its error is the setpoint's,
    ``√(gᵀ C g) / |s|`` with ``g = ∂φ_s/∂θ`` and ``C`` the fit's covariance. Not the fit's f0
    error: f0 and the phase of ``a`` are correlated (moving f0 or rotating ``a`` change the
    phase near f0 alike), and the phase at a given frequency, which the lock needs, is
    better known than either (crab-leg-2 at 3ω: ~0.01 mHz where f0 is known to 0.025 mHz).
    """
    d = fit.f0_hz - fit.f_ref_hz
    z0 = fit.amplitude + fit.background + fit.background_slope_per_hz * d
    # d z0 / d [f0, q, Re a, Im a, Re b0, Im b0, Re b1, Im b1]; d arg z = Im(dz / z)
    dz = np.array([fit.background_slope_per_hz, 0.0, 1.0, 1j, 1.0, 1j, d, 1j * d])
    g = np.imag(dz / z0)
    var_phi = float(g @ np.asarray(fit.covariance) @ g)
    df = fit.f0_hz / fit.q / 100.0
    zz = fit.model(np.array([fit.f0_hz - df, fit.f0_hz + df]))
    slope_rad_per_hz = float(np.angle(zz[1] / zz[0])) / (2 * df)
    return math.sqrt(max(var_phi, 0.0)) / abs(slope_rad_per_hz)


def _results(
    cfg: TrackConfig,
    locks: list[Lock],
    fits: list[ResonanceFit],
    series: _Series,
    agc: list[dict[str, float]],
) -> dict[str, Result]:
    """The tracked means and their errors, the designed loop and the locks' state.

    ``f_<mode>_hz`` is the mean tracked frequency: the die's mean frequency over the record
    (its own frequency wanders, flicker and random-walk FM, by more than the error below
    between records; the record's time is the run's). Its error is the lock point's
    (:func:`_lock_point_err_hz`) ⊕ the tracked mean's, ``std / √(π BW T)`` (the loop
    correlates the samples over ~1/(2π BW)). That count takes every tracked fluctuation as
    white: it includes the die's own white FM, which the record's mean frequency contains,
    so against the die's frequency over the record it covers more than it needs.
    """
    n_eff = max(1.0, math.pi * cfg.bandwidth_hz * cfg.duration_s)
    out: dict[str, Result] = {}
    lock_errs: list[float] = []
    for k, (lk, fit) in enumerate(zip(locks, fits, strict=True)):
        f = series.f[k]
        name = "drive" if k == 0 else "sense"
        mean_err = float(np.std(f) / math.sqrt(n_eff))
        lock_err = _lock_point_err_hz(fit)
        lock_errs.append(lock_err)
        out[f"f_{name}_hz"] = Result(float(np.mean(f)), "Hz", math.hypot(lock_err, mean_err))
        out[f"f_{name}_std_hz"] = Result(float(np.std(f)), "Hz")
        out[f"f_{name}_mean_err_hz"] = Result(mean_err, "Hz")
        out[f"lock_point_{name}_err_hz"] = Result(lock_err, "Hz")
        out[f"f0_sweep_{name}_hz" if k else "f0_sweep_hz"] = Result(
            lk.f0_sweep_hz, "Hz", lk.f0_sweep_err_hz
        )
    if len(locks) == 2:
        split = series.f[1] - series.f[0]
        err = math.hypot(float(np.std(split) / math.sqrt(n_eff)), *lock_errs)
        out["split_hz"] = Result(float(np.mean(split)), "Hz", err)
    out.update(_loop_results(cfg, locks, series, agc))
    return out
