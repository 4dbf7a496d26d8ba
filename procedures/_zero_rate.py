"""Zero-rate noise: a long PLL recording at rest, streamed to HDF5, and its Allan analysis.

The drive mode (and the sense mode with ``dual``) is located, locked and held at constant
amplitude exactly as :func:`procedures.run_track` does; then the tracked frequency is
recorded for ``duration_s`` at the detector's rate. Every poll is appended to the file (the
datasets grow, flushed at least once a second), so a 3-hour run keeps only the poll in
memory; for the analysis the samples are also averaged in blocks of ``block_s`` on the fly
(the Allan deviation of block means at τ = m·block equals the raw series' at that τ, by
definition); blocks are 10 ms, lengthened for long records (never past 1/BW, where the
analysis starts) so that at most 2^17 are kept: 1 MB whatever the duration.

The frequency is converted to rate with the scale factor: given (e.g. from a rate-table
run), else the catalog's angular gain κ/360 Hz per °/s per mode. Both series are stored.
The Allan analysis (:func:`labgyro.analysis.allan`, overlapping, Greenhall EDF intervals,
IEEE 952 read-offs and fit) runs on the block means of the rate.

Suspenders (:class:`LockGuard`, with ``suspend``, the default). After every poll is written
the run passes a checkpoint where two conditions are evaluated: each PLL locked, and no HF2
signal input clipping (``status/flags/adcclip``; the driver's own overload error is off
meanwhile, the suspender takes its place). A poll that ended unlocked or clipping is still
written, flagged (``locked`` 0, ``overload`` 1), but kept out of the block means; the run
then waits (the suspension is recorded in ``/entry/suspensions``), relocking an unlocked PLL
every ``relock_interval_s`` from the fit it was locked from (its AGC restarted with the
same setpoint), until every condition has held for ``resume_after_s`` (by default the loops'
settling time), and the recording goes on. It records ``duration_s`` of good data in all:
the block means of the segments are joined (the analysis sees the gaps spliced out). A
condition out of band for ``suspend_timeout_s`` fails the run
(:class:`~labgyro.run.SuspendTimeout`, status ``failed``, the message names the PLL or the
input).

Resume: ``resume=True`` with ``out_path`` a zero-rate run file that did not complete (killed,
failed or aborted; same device, scheme, rates, drive and block length) continues the
recording *appending to the same file* (``Run(append=True)``): every earlier sample, block
mean, sweep, log and suspension stays bit-identical; the mode is located and locked again
(a new locating sweep; ``settings/resumed_sweep_rows`` rows come first in ``sweep``), and
what is missing of ``duration_s`` (its good time: earlier block means × block length) is
recorded. The new samples' ``time`` follows 1 s after the latest in the file (time since
this session's lock plus that offset). A recording has no step to redo: every earlier sample
stays in the series, and the sessions' block means are joined as across a suspension (the
last partial block of each session dropped; ``segments`` counts them). An analysis group
(``allan``, ``noise_budget``) left by an earlier session is flagged partial. The backup
``FILE.h5.orig`` is kept until the resumed run completes.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.analysis import (
    AllanResult,
    NoiseBudget,
    ReadoutChain,
    allan,
    noise_budget,
    zero_rate_warnings,
)
from labgyro.catalog import EPSILON_0_F_PER_M, DeviceSpec, die_noise_calibration
from labgyro.run import DataStream, Field, Result, Resume, Run
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    BlockMeans,
    HeldRows,
    Lock,
    LockGuard,
    Probe,
    Progress,
    TrackedMode,
    TrackedRecording,
    check_suspend_settings,
    configure_detection,
    dc_bias_probe,
    default_bias_v,
    feedthrough_input_range_v,
    gap_fraction_3w,
    half_frequency_probe,
    locate,
    lock_mode,
    loop_settle_s,
    open_run,
    start_agc,
    sweep_stream,
    warning_results,
)

__all__ = [
    "ZeroRateConfig",
    "ZeroRateOutcome",
    "run_zero_rate",
]

#: excitation/detection schemes: pure AC at f0/2 with 3ω detection (thesis), DC + AC at 1ω
SCHEMES = ("3w", "1w")

#: IEEE 952: a flicker floor's Allan minimum is sqrt(2 ln 2 / π) B = 0.664 B.
SIGMA_MIN_PER_B = math.sqrt(2.0 * math.log(2.0) / math.pi)

_FIELDS = [
    Field("time", "s", long_name="time since lock"),
    Field("frequency", "Hz", long_name="tracked drive-mode frequency (PLL oscillator)"),
    Field("rate", "deg/s", long_name="rate: (f - mean f) / scale factor"),
    Field("amplitude", "V", long_name="detector magnitude R (rms)"),
    Field("locked", "1", dtype="i1", long_name="PLL lock flag at the sample's poll"),
    Field("overload", "1", dtype="i1", long_name="HF2 input overload flag at the sample's poll"),
]
_BLOCK_FIELDS = [
    Field("time", "s", long_name="block start since lock"),
    Field("frequency", "Hz", long_name="block mean of the tracked frequency"),
]


@dataclass(frozen=True)
class ZeroRateConfig:
    """Settings of a zero-rate recording (voltages at the die).

    ``suspend`` (default on) pauses the recording while a PLL is unlocked or an HF2 input
    clips (see the module docs): it resumes once they have held for ``resume_after_s``
    (default: 5 × the slowest loop time constant, as the rate table's PLL settle), relocking
    an unlocked PLL every ``relock_interval_s`` (default ``max(1 s, 20 / bandwidth)``), and
    fails after ``suspend_timeout_s``. Off, an unlocked poll is recorded and counted (the
    ``locked`` result says so) and an overload fails the run at once (the driver's check).
    """

    device: str = shared(
        "--device",
        help="catalog device id (see 'labgyro devices'); required unless --resume",
        optional=True,
    )
    duration_s: float = shared("--duration-s", 3 * 3600.0, help="record (lab s)")
    rate_hz: float = field(
        default=1800.0, metadata=param("--rate-hz", "Hz", "detector sample rate")
    )
    bandwidth_hz: float = shared("--bandwidth-hz", 10.0)
    block_s: float | None = field(
        default=None,
        metadata=param(
            "--block-s", "s", "length of a streamed block (default: the procedure's choice)"
        ),
    )
    scheme: str | None = field(
        default=None,
        metadata=param(
            "--scheme",
            "",
            "3w: pure AC at f0/2, 3ω detection, no DC bias (the thesis's single-port scheme); "
            "1w: DC bias + AC at f0, 1ω detection (default: 3w, 1w when --vdc is given)",
            choices=SCHEMES,
        ),
    )
    drive_vpk: float | None = field(
        default=None,
        metadata=param(
            "--drive-vpk",
            "V",
            "3w: pure AC amplitude at the die (default: the catalog's noise operating point)",
            metavar="V",
        ),
    )
    vdc_v: float | None = shared(
        "--vdc",
        None,
        help="DC bias at the die: selects the 1w scheme (its default 20 % of pull-in)",
    )
    drive_vpp: float = shared("--drive-vpp", 0.001, help="1w: AC drive at the die, pk-pk")
    range_linewidths: float = shared("--range-linewidths", 5.0)
    poll_s: float = shared("--poll-s", 1.0, help="poll period of the lock checks")
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    scale_factor_hz_per_dps: float | None = field(
        default=None,
        metadata=param(
            "--scale-factor",
            "Hz/(deg/s)",
            "Hz per deg/s for the rate conversion (default: catalog angular gain / 360)",
            metavar="HZ_PER_DPS",
        ),
    )
    agc: bool = shared("--no-agc", True)
    agc_3w: bool = field(
        default=False,
        metadata=param(
            "--agc-3w",
            "",
            "3w: hold the amplitude with a PID too (off by default: at rest a pure-AC drive's "
            "amplitude is steady open loop; on the simulated bench the compiled stepper declines "
            "the AGC with 3w's two-factor current lines and the run is ~50x slower, decisions.md)",
        ),
    )
    suspend: bool = shared("--no-suspend", True)
    suspend_timeout_s: float = shared("--suspend-timeout-s", 60.0)
    resume_after_s: float | None = shared("--resume-after-s", None)
    relock_interval_s: float | None = shared("--relock-interval-s", None)
    scale_factor_source: str | None = field(
        default=None,
        metadata=param(
            "--scale-factor-source",
            "",
            "where --scale-factor comes from, recorded with the results (default 'given'; "
            "'measured ...' for one measured at this operating point: no warning)",
            metavar="TEXT",
        ),
    )

    @property
    def amplitude_loop(self) -> bool:
        """Whether a PID holds the drive amplitude: 1w unless ``--no-agc``; 3w only with
        ``--agc-3w`` (and not ``--no-agc``)."""
        return self.agc and (self.scheme == "1w" or self.agc_3w)

    def __post_init__(self) -> None:
        check_suspend_settings(self.suspend_timeout_s, self.resume_after_s, self.relock_interval_s)
        if self.scheme is None:
            object.__setattr__(self, "scheme", "3w" if self.vdc_v is None else "1w")
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES}, got {self.scheme!r}")
        if self.scheme == "3w" and self.vdc_v not in (None, 0.0):
            raise ValueError(
                f"the 3w scheme is pure AC (no DC bias): --vdc {self.vdc_v:g} needs --scheme 1w"
            )
        if self.drive_vpk is not None and not (
            math.isfinite(self.drive_vpk) and self.drive_vpk > 0
        ):
            raise ValueError(f"drive_vpk must be finite and > 0, got {self.drive_vpk}")
        if not self.duration_s > 0:
            raise ValueError(f"duration_s must be > 0, got {self.duration_s}")
        if not 0 < self.rate_hz <= 230e3:
            raise ValueError(f"rate_hz must be in (0, 230e3], got {self.rate_hz}")
        if not 0 < self.bandwidth_hz <= 100:
            raise ValueError(f"bandwidth_hz must be in (0, 100], got {self.bandwidth_hz}")
        if self.block_s is not None and not self.block_s >= 1.0 / self.rate_hz:
            raise ValueError("block_s must be at least one sample period")
        if self.duration_s < 32 * _block_period(self):
            raise ValueError("duration_s must hold at least 32 blocks for an Allan analysis")
        if not self.poll_s > 0:
            raise ValueError("poll_s must be > 0")
        if self.scale_factor_hz_per_dps is not None and not self.scale_factor_hz_per_dps > 0:
            raise ValueError("scale_factor_hz_per_dps must be > 0")


@dataclass(frozen=True)
class ZeroRateOutcome:
    """Results, the block-mean series and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""
    block_freq_hz: np.ndarray
    block_s: float
    allan: dict[str, Any]


@dataclass(frozen=True)
class _Plan:
    """Everything settled before any instrument is touched."""

    spec: DeviceSpec
    vdc_v: float
    vac_pk_v: float
    probe: Probe
    scale_factor_hz_per_dps: float
    scale_factor_source: str


def operating_drive_vpk(spec: DeviceSpec) -> float:
    """The catalog's pure-AC zero-rate drive (``noise.operating_drive_v_peak``), V peak."""
    noise = spec.noise or {}
    v = noise.get("operating_drive_v_peak")
    if v is None:
        raise ValueError(f"{spec.id}: the catalog gives no noise operating point; pass --drive-vpk")
    return float(v)


def _prepare(station: Station, cfg: ZeroRateConfig) -> _Plan:
    """The biases, the probe (its drive checked against the die's limits), the scale factor."""
    spec = station.device_spec(cfg.device)
    if cfg.scheme == "3w":
        vdc = 0.0
        vac = operating_drive_vpk(spec) if cfg.drive_vpk is None else float(cfg.drive_vpk)
        probe = half_frequency_probe(station, cfg.device, "bottom", vac_pk_v=vac)
    else:
        vdc = default_bias_v(spec, 0.2) if cfg.vdc_v is None else float(cfg.vdc_v)
        vac = cfg.drive_vpp / 2.0
        probe = dc_bias_probe(station, cfg.device, "bottom", vdc_v=vdc, vac_pk_v=vac)
    sf = cfg.scale_factor_hz_per_dps
    sf_source = cfg.scale_factor_source or "given"
    if sf is None:
        gain = spec.gyro.get("angular_gain")
        sf = (float(gain) if gain else 1.0) / 360.0
        sf_source = "catalog angular gain / 360" if gain else "ideal (angular gain 1) / 360"
    return _Plan(spec, vdc, vac, probe, sf, sf_source)


@dataclass(frozen=True)
class _Earlier:
    """What the earlier sessions of a resumed recording left (zeros for a fresh run)."""

    blocks_hz: np.ndarray
    n_samples: int = 0
    unlocked_s: float = 0.0
    flagged_s: float = 0.0
    segments: int = 0
    next_time_s: float = 0.0  # where the new samples' time axis starts
    done_s: float = 0.0  # good time recorded (block means × block length)


def _read_previous(path: Path, cfg: ZeroRateConfig, plan: _Plan) -> Resume:
    """The unfinished recording in ``path`` if ``cfg`` can continue it (every check before
    anything is touched)."""
    previous = Resume.open(path, "zero-rate", unfinished=True)
    previous.check_setting("device", cfg.device)
    previous.check_setting("scheme", str(cfg.scheme))
    for key, want in (
        ("rate_hz", cfg.rate_hz),
        ("bandwidth_hz", cfg.bandwidth_hz),
        ("duration_s", cfg.duration_s),
        ("vdc_v", plan.vdc_v),
        ("vac_pk_v", plan.vac_pk_v),
        ("scale_factor_used_hz_per_dps", plan.scale_factor_hz_per_dps),
    ):
        previous.check_setting(key, want)
    previous.require_data("zero_rate", "blocks")
    done_s = previous.n_rows("blocks") * _block_period(cfg)
    if done_s >= cfg.duration_s - 1e-9:
        raise previous.refuse(
            f"its recording is complete ({done_s:g} s of {cfg.duration_s:g} s): nothing to "
            "record; 'labgyro analyze' re-analyses it"
        )
    return previous


def _earlier(previous: Resume | None, cfg: ZeroRateConfig, run: Run) -> _Earlier:
    """The earlier sessions' block means and counts; their analysis groups flagged
    partial (redone at the end)."""
    if previous is None:
        return _Earlier(np.zeros(0))
    for name in ("allan", "noise_budget"):
        flagged = previous.file.partial.get(name, {})
        n = previous.n_rows(name) + (len(next(iter(flagged.values()))) if flagged else 0)
        if n:
            run.flag_partial(name, 0, n, "an earlier session's analysis, redone at the end")
    t_blk = _block_period(cfg)
    starts = previous.column("blocks", "time")
    locked = previous.column("zero_rate", "locked", int)
    bad = (locked == 0) | (previous.column("zero_rate", "overload", int) != 0)
    last = max(float(np.max(previous.column("zero_rate", "time"), initial=0.0)),
               float(np.max(starts, initial=0.0)) + t_blk)  # fmt: skip
    return _Earlier(
        blocks_hz=previous.column("blocks", "frequency"),
        n_samples=int(locked.size),
        unlocked_s=float(np.count_nonzero(locked == 0)) / cfg.rate_hz,
        flagged_s=float(np.count_nonzero(bad)) / cfg.rate_hz,
        segments=int(starts.size > 0) + int(np.count_nonzero(np.diff(starts) > 1.5 * t_blk)),
        next_time_s=last + 1.0,
        done_s=starts.size * t_blk,
    )


@dataclass(frozen=True)
class _Recorded:
    """What the recording gathered."""

    blocks: BlockMeans
    unlocked_s: float
    flagged_s: float
    n_samples: int
    suspended_s: float


def run_zero_rate(
    station: Station,
    cfg: ZeroRateConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
    resume: bool = False,
) -> ZeroRateOutcome:
    """Lock on the drive mode of ``cfg.device``, record ``duration_s`` at rest, analyse.

    ``resume`` continues the unfinished recording in ``out_path`` (module docs); its
    refusals (:class:`~labgyro.core.StationConfigError`) come before anything is touched.
    """
    plan = _prepare(station, cfg)
    previous = _read_previous(Path(out_path), cfg, plan) if resume else None
    report = progress or (lambda frac, msg: None)
    settings = {
        **asdict(cfg),
        "vdc_v": plan.vdc_v,
        "vac_pk_v": plan.vac_pk_v,
        "scale_factor_used_hz_per_dps": plan.scale_factor_hz_per_dps,
        "scale_factor_source": plan.scale_factor_source,
    }
    if previous is not None:
        settings["resumed_sweep_rows"] = previous.n_rows("sweep")
        settings["resumed_status"] = previous.status
        previous.backup()  # FILE.h5.orig, kept until the resumed run completes
    with open_run(
        station, "zero-rate", cfg.device, settings, out_path, overwrite, append=resume
    ) as run:
        stream = run.create_data(
            "zero_rate", _FIELDS, signal="frequency", axes=["time"], title="zero-rate frequency"
        )
        blocks_ds = run.create_data(
            "blocks", _BLOCK_FIELDS, signal="frequency", axes=["time"], title="block means"
        )
        earlier = _earlier(previous, cfg, run)
        sweep = sweep_stream(run, "sweep", "locating sweep")
        if previous is not None:
            report(0.0, f"resuming: {earlier.done_s:.0f} s of {cfg.duration_s:g} s recorded")
        lock, guard, transimpedance, motional_v = _lock(station, cfg, plan, sweep, report)
        with guard.installed(run) if guard is not None else contextlib.nullcontext():
            rec = _record(station, run, (stream, blocks_ds), lock, guard, cfg, plan, report,
                          earlier)  # fmt: skip
        if cfg.amplitude_loop:
            station.hf2.loops.pid_off(0)
        station.hf2.loops.pll_off(lock.pll)
        fb = np.concatenate([earlier.blocks_hz, rec.blocks.series()])
        res = _allan(fb, cfg, lock, plan.scale_factor_hz_per_dps)
        summary = res.to_dict()
        budget = operating_budget(station, cfg, plan, lock, transimpedance, motional_v)
        results: dict[str, Result] = {
            "f_drive_hz": Result(float(np.mean(fb)), "Hz"),
            "f_drive_std_hz": Result(float(np.std(fb)), "Hz"),
            **_allan_results(summary),
            **_run_results(run, lock, guard, rec, plan),
            "resumed_from_s": Result(earlier.done_s, "s"),
            **budget_results(budget, res, plan.spec.geometry["gap_m"]),
        }
        warnings = zero_rate_warnings(
            summary,
            duration_s=cfg.duration_s,
            scale_factor_hz_per_dps=plan.scale_factor_hz_per_dps,
            scale_factor_source=plan.scale_factor_source,
            unlocked_s=rec.unlocked_s,
        )
        if previous is not None and earlier.done_s > 0:
            warnings.append(
                f"resumed: {earlier.done_s:.0f} s recorded before and the rest after a relock "
                f"(status {previous.status!r}); the Allan deviation joins the sessions' block "
                "means as across a suspension (taus spanning the join mix two locks)"
            )
        results.update(warning_results(warnings))
        run.write_results(results)
        _write_allan(run, res)
        _write_budget(run, budget)
        report(1.0, _final_line(results, warnings))
    if previous is not None:
        previous.finish()
    return ZeroRateOutcome(
        path=Path(out_path),
        results=run.results,
        block_freq_hz=fb,
        block_s=_block_period(cfg),
        allan=summary,
    )


def _lock(
    station: Station, cfg: ZeroRateConfig, plan: _Plan, sweep: DataStream, report: Progress
) -> tuple[Lock, LockGuard | None, float, float]:
    """The drive mode located, locked and held (AGC); the detector at the recording rate;
    the suspenders' guard (``suspend``); the detection's transimpedance (V/A); the fitted
    motional amplitude at the detector (V rms, the feedthrough excluded)."""
    spec, probe, vdc, vac = plan.spec, plan.probe, plan.vdc_v, plan.vac_pk_v
    f_osc = spec.mode("drive").f0_hz / probe.divisor
    in_range = feedthrough_input_range_v(spec, vac, f_osc, cfg.current_gain_v_per_a)
    gain = configure_detection(station, probe, cfg.current_gain_v_per_a, input_range_v=in_range)
    station.hf2.set_oscillator(probe.osc, f_osc)
    station.set_drive(cfg.device, vdc_v=vdc, vac_pk_v=vac)
    report(0.0, "locating and locking the drive mode")
    fit = locate(station, probe, spec, "drive", sweep=sweep)
    lock = lock_mode(
        station,
        probe,
        spec,
        "drive",
        bandwidth_hz=cfg.bandwidth_hz,
        range_linewidths=cfg.range_linewidths,
        fit=fit,
    )
    if cfg.amplitude_loop:
        # 3w: the motion goes as A², near a quarter of the gap: the loop may move A by 10 %
        frac = 0.1 if cfg.scheme == "3w" else 1.0
        start_agc(station, cfg.device, lock, "bottom", vdc_v=vdc, pid=0, max_fraction=frac)

    def detector(m: TrackedMode | None = None) -> None:
        # the detector at the recording rate (its filter is the PLL's)
        station.hf2.configure_demod(
            lock.demod,
            input=probe.input,
            osc=probe.osc,
            tc_s=lock.design.tc_s,
            rate_hz=cfg.rate_hz,
            harmonic=probe.harmonic,
            order=lock.design.order,
        )
        station.clock.sleep(10 * lock.design.tc_s)

    detector()
    if not cfg.suspend:
        return lock, None, gain, abs(fit.amplitude)
    mode = TrackedMode(lock, fit, "drive", "bottom", vdc, vac, 0 if cfg.amplitude_loop else None)
    resume = cfg.resume_after_s
    guard = LockGuard(
        station,
        cfg.device,
        spec,
        [mode],
        bandwidth_hz=cfg.bandwidth_hz,
        range_linewidths=cfg.range_linewidths,
        lock_timeout_s=None,
        timeout_s=cfg.suspend_timeout_s,
        resume_after_s=loop_settle_s(lock.design, cfg.amplitude_loop) if resume is None else resume,
        poll_s=min(cfg.poll_s, 0.1),
        relock_interval_s=cfg.relock_interval_s,
        after_relock=detector,
    )
    return lock, guard, gain, abs(fit.amplitude)


def operating_budget(
    station: Station,
    cfg: ZeroRateConfig,
    plan: _Plan,
    lock: Lock,
    transimpedance_v_per_a: float,
    motional_v: float,
) -> NoiseBudget:
    """The noise budget at the locked operating point, from the measured motional signal.

    The signal is the fitted motional amplitude at the detector (``motional_v``, V rms; the
    1ω feedthrough excluded) over the transimpedance; the motion follows from it (3w: the
    small-motion 3ω formula; 1w: ``I = ω Vdc (C0/g) X``); the die's own levels are the
    catalog's calibration (:func:`labgyro.catalog.die_noise_calibration`).
    """
    spec = plan.spec
    f0 = lock.f0_sweep_hz
    q = math.pi * f0 * lock.design.tau_s
    i_rms = motional_v / transimpedance_v_per_a
    gap = spec.geometry["gap_m"]
    if cfg.scheme == "3w":
        motion = gap * gap_fraction_3w(
            complex(motional_v), plan.vac_pk_v, f0 / 2.0, spec, "bottom",
            transimpedance_v_per_a,
        )  # fmt: skip
        detect_hz = 1.5 * f0
    else:
        c1 = EPSILON_0_F_PER_M * spec.effective_electrode_area_m2 / gap**2
        motion = i_rms * math.sqrt(2.0) / (2.0 * math.pi * f0 * max(plan.vdc_v, 1e-12) * c1)
        detect_hz = f0
    w = station.wiring(cfg.device)
    n_el = 1 + int(w.sense_output is not None)
    chain = ReadoutChain(
        current_gain_v_per_a=cfg.current_gain_v_per_a,
        voltage_gain=transimpedance_v_per_a / cfg.current_gain_v_per_a,
        port_capacitance_f=n_el * spec.parasitic_capacitance_f,
        drive_capacitance_f=spec.parasitic_capacitance_f,
    )
    die = die_noise_calibration(spec, scale_factor_hz_per_dps=plan.scale_factor_hz_per_dps).die
    budget = noise_budget(
        f0_hz=f0, q=q, mass_kg=spec.modal_mass_kg, motion_m=motion, signal_rms_a=i_rms,
        detect_hz=detect_hz, chain=chain, scale_factor_hz_per_dps=plan.scale_factor_hz_per_dps,
        die=die, bandwidth_hz=lock.design.bandwidth_hz,
    )  # fmt: skip
    if cfg.scheme == "1w":
        budget.notes.append(
            "1w: the feedthrough at the detection frequency flattens the PLL's phase slope, "
            "which the budget leaves out: its readout term is a lower bound (cantilever-1 at "
            "0.1 gap: measured white level 1.3x the budget's)"
        )
    return budget


def budget_results(budget: NoiseBudget, res: AllanResult, gap_m: float) -> dict[str, Result]:
    """The budget's figures (scalars; the curves go to ``/entry/noise_budget``), and the
    measured curve against it (median ratio over the analysed τ)."""
    ratio = budget.compare(res.taus, res.dev * 3600.0)
    ok = np.isfinite(ratio)
    out: dict[str, Result] = {
        "budget_sigma_min_deg_per_h": Result(budget.sigma_min_deg_per_h, "deg/h"),
        "budget_tau_min_s": Result(budget.tau_min_s, "s"),
        "budget_limiting_term": Result(budget.limiting_term, None),
        "budget_motion_gap_fraction": Result(budget.conditions["motion_m"] / gap_m, None),
        "budget_signal_rms_a": Result(budget.conditions["signal_rms_a"], "A"),
        "measured_over_budget_median": Result(
            float(np.median(ratio[ok])) if ok.any() else math.nan, None
        ),
    }
    at = budget.at(budget.tau_min_s)
    for term in budget.terms_deg_per_h:
        out[f"budget_{term}_at_tau_min_deg_per_h"] = Result(at[term], "deg/h")
    for term, arw in budget.arw_deg_per_sqrt_h.items():
        out[f"budget_arw_{term}_deg_per_sqrt_h"] = Result(arw, "deg/sqrt(h)")
    for src, share in budget.readout_sources.items():
        out[f"budget_readout_share_{src}"] = Result(share, None)
    out["budget_notes"] = Result("; ".join(budget.notes), None)
    return out


def _write_budget(run: Run, budget: NoiseBudget) -> None:
    """Each term's Allan deviation and the total on the budget's τ grid, as NXdata."""
    terms = list(budget.terms_deg_per_h)
    ds = run.create_data(
        "noise_budget",
        [Field("tau", "s", long_name="averaging time")]
        + [Field(t, "deg/h", long_name=f"{t} Allan deviation") for t in terms]
        + [Field("total", "deg/h", long_name="root sum of squares")],
        signal="total",
        axes=["tau"],
        title=f"noise budget (limited by {budget.limiting_term})",
    )
    ds.append(tau=budget.tau_s, total=budget.total_deg_per_h, **budget.terms_deg_per_h)


def _allan(fb: np.ndarray, cfg: ZeroRateConfig, lock: Lock, sf: float) -> AllanResult:
    """The Allan analysis of the block means, from about 1/BW up."""
    # below about 1/BW the loop, not the gyro, shapes the tracked frequency: the
    # analysis starts there (octaves up to a fifth of the record)
    t_blk = _block_period(cfg)
    tau_min = max(t_blk, 1.0 / lock.design.bandwidth_hz)
    n_oct = math.floor(math.log2(max(2.0, fb.size * t_blk / 5.0 / tau_min)))
    taus = t_blk * np.unique(np.round(tau_min * 2.0 ** np.arange(n_oct + 1) / t_blk))
    return allan(fb, 1.0 / t_blk, taus=taus, units="hz", scale_factor_hz_per_dps=sf)


def _final_line(results: dict[str, Result], warnings: list[str]) -> str:
    """The progress line's result: sigma_min (what the thesis quotes) and B, each named."""
    sigma = results["bias_stability_sigma_min_deg_per_h"].value
    b = results["bias_instability_deg_per_h"].value
    tau = results["bias_instability_tau_s"].value
    edge = (
        " (upper bound: at the record's edge)" if results["bias_instability_at_edge"].value else ""
    )
    line = f"sigma_min = {sigma:.3g} °/h at {tau:.3g} s{edge}, B = sigma_min/0.664 = {b:.3g} °/h"
    return line + (f" — {len(warnings)} warning(s)" if warnings else "")


def _allan_results(summary: dict[str, Any]) -> dict[str, Result]:
    """The IEEE 952 read-offs (NaN where the curve gives none) and the Allan minimum."""
    results: dict[str, Result] = {}
    for key, units in (
        ("arw_deg_per_sqrt_h", "deg/sqrt(h)"),
        ("bias_instability_deg_per_h", "deg/h"),
        ("rrw_deg_per_h_per_sqrt_h", "deg/h/sqrt(h)"),
        ("quantization_deg", "deg"),
    ):
        v, e = summary[key], summary[f"{key}_err"]
        results[key] = Result(math.nan if v is None else v, units, e)
    tau_b = summary["bias_instability_tau_s"]
    results["bias_instability_tau_s"] = Result(math.nan if tau_b is None else tau_b, "s")
    at_edge = bool(summary["bias_instability_at_edge"])
    results["bias_instability_at_edge"] = Result(at_edge, None)
    # the thesis quotes the Allan minimum itself ("30 °/h at 100 s"): sigma_min, on
    # the fitted curve (= 0.664 B) and the raw minimum
    b = results["bias_instability_deg_per_h"].value
    results["bias_stability_sigma_min_deg_per_h"] = Result(
        float(b) * SIGMA_MIN_PER_B if b is not None else math.nan, "deg/h"
    )
    results["adev_min_deg_per_h"] = Result(_nan(summary["adev_min_deg_per_h"]), "deg/h")
    results["adev_min_tau_s"] = Result(_nan(summary["adev_min_tau_s"]), "s")
    return results


def _run_results(
    run: Run, lock: Lock, guard: LockGuard | None, rec: _Recorded, plan: _Plan
) -> dict[str, Result]:
    """How the recording went: the scale factor used, samples, lock, suspensions."""
    return {
        "scale_factor_hz_per_dps": Result(plan.scale_factor_hz_per_dps, "Hz/(deg/s)"),
        "scale_factor_source": Result(plan.scale_factor_source, None),
        "n_samples": Result(rec.n_samples, None),
        "locked": Result(rec.unlocked_s == 0.0, None),
        "unlocked_s": Result(rec.unlocked_s, "s"),
        "lock_time_s": Result(lock.lock_time_s, "s"),
        "pll_bandwidth_hz": Result(lock.design.bandwidth_hz, "Hz"),
        "flagged_s": Result(rec.flagged_s, "s"),
        "suspensions": Result(len(run.suspensions), None),
        "suspended_s": Result(rec.suspended_s, "s"),
        "segments": Result(rec.blocks.segments, None),
        "relocks": Result(guard.relocks if guard is not None else 0, None),
    }


def _nan(v: float | None) -> float:
    return math.nan if v is None else float(v)


#: at most this many block means are kept for the analysis (1 MB), whatever the duration
MAX_BLOCKS = 1 << 17


def _block_period(cfg: ZeroRateConfig) -> float:
    """Block length: ``block_s``, or by default 10 ms, lengthened for long records so that
    at most :data:`MAX_BLOCKS` are kept — never past 1/BW, where the analysis starts."""
    if cfg.block_s is not None:
        want = cfg.block_s
    else:
        want = min(1.0 / cfg.bandwidth_hz, max(0.01, cfg.duration_s / MAX_BLOCKS))
    return max(1, round(want * cfg.rate_hz)) / cfg.rate_hz


def _record(
    station: Station,
    run: Run,
    streams: tuple[DataStream, DataStream],
    lock: Lock,
    guard: LockGuard | None,
    cfg: ZeroRateConfig,
    plan: _Plan,
    report: Progress,
    earlier: _Earlier,
) -> _Recorded:
    """Stream the detector until ``cfg.duration_s`` of good data are in (what the earlier
    sessions recorded counted): every poll to the file (flagged when unlocked or clipping),
    block means of the good ones kept; with a guard, a checkpoint after every poll (where
    the run suspends)."""
    hf2_name = station.hf2.name
    stream, blocks_ds = streams

    def flag_error(flagged_s: float) -> RuntimeError:
        return RuntimeError(
            f"{hf2_name}: {flagged_s:.3g} s of polls unlocked or clipping "
            f"(more than suspend_timeout_s = {cfg.suspend_timeout_s:g} s) although "
            "every checkpoint found the loop in band: an intermittent lock or input"
        )

    blocks = BlockMeans(max(1, round(_block_period(cfg) * cfg.rate_hz)))
    with TrackedRecording(
        station, run, [lock], guard, duration_s=cfg.duration_s - earlier.done_s,
        poll_s=cfg.poll_s, suspend_timeout_s=cfg.suspend_timeout_s, flag_error=flag_error,
    ) as rec:  # fmt: skip
        t0_s = rec.t_begin_s - earlier.next_time_s
        sf, f_ref, last_report, n_samples = plan.scale_factor_hz_per_dps, math.nan, -math.inf, 0
        n_susp = len(run.suspensions)
        held = HeldRows(station.clock)  # a few polls per append on a fast simulated bench
        try:
            while not rec.finished():
                chunk = rec.record()
                rec.account(chunk)
                ok, d = chunk.locked[0], chunk.streams[0]
                row = chunk.columns([lock], t0_s, [""])
                f_mech = row["frequency"]  # the mode's (a 3ω detector runs at 1.5 f0)
                if math.isnan(f_ref) and f_mech.size and ok and not chunk.overload:
                    f_ref = float(f_mech[0])  # the rate's zero (the mean is removed later)
                held.add(stream, **row, rate=(f_mech - f_ref) / sf)
                if chunk.good:
                    means, starts = blocks.add(f_mech, row["time"])
                    if means.size:
                        held.add(blocks_ds, time=starts, frequency=means)
                else:
                    blocks.gap()
                n_samples += int(d.time_s.size)
                done_s = earlier.done_s + rec.done_s()
                if rec.checkpoint(f"recording, {done_s:.0f} s of {cfg.duration_s:g} s"):
                    blocks.gap()
                    held.flush()
                held.poll_done()
                done = done_s / cfg.duration_s
                if done - last_report >= 0.01:
                    report(done, f"recording: {done_s:.0f} s, locked {ok}")
                    last_report = done
        except BaseException:
            with contextlib.suppress(Exception):  # the recording's error is the one to report
                held.flush()
            raise
        held.flush()
    suspended = run.suspensions[n_susp:]
    blocks.segments += earlier.segments
    return _Recorded(
        blocks, rec.unlocked_s + earlier.unlocked_s, rec.flagged_s + earlier.flagged_s,
        n_samples + earlier.n_samples,
        float(sum(x.duration_s for x in suspended if math.isfinite(x.end_s))),
    )  # fmt: skip


def _write_allan(run: Run, res: AllanResult) -> None:
    """The deviation curve with its confidence bounds and the fitted model, as NXdata."""
    ds = run.create_data(
        "allan",
        [
            Field("tau", "s", long_name="averaging time"),
            Field("adev", "deg/s", long_name="overlapping Allan deviation"),
            Field("adev_lower", "deg/s", long_name=f"lower {res.confidence:.1%} bound"),
            Field("adev_upper", "deg/s", long_name=f"upper {res.confidence:.1%} bound"),
            Field("adev_fit", "deg/s", long_name="fitted IEEE 952 model"),
            Field("edf", "1", long_name="Greenhall equivalent degrees of freedom"),
        ],
        signal="adev",
        axes=["tau"],
        title="Allan deviation (one-sided PSD convention, IEEE 952)",
    )
    ds.append(
        tau=res.taus,
        adev=res.dev,
        adev_lower=res.lower,
        adev_upper=res.upper,
        adev_fit=res.fit.model(res.taus),
        edf=res.edf,
    )
