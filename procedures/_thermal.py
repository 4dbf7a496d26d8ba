"""Temperature protocol: resonance of one or two dies on a hot plate, plateau by plateau.

The thesis protocol (5.4, Table 6.4): devices 1 and 2 on the hot plate, wired to the two
HF2 output/input pairs, plateaus 22, 30, 40, ..., 110 °C, 25 min dwell at each, then a
resonance sweep of each device; the TCF of each comes from f(T).

At each plateau:

1. ``heat_to`` (``START_1``, ``OUT_SP_1 n``, read-back), then the plate is polled every
   ``poll_s`` until it is within ``reach_tol_c`` of the setpoint; a plateau never reached
   within ``reach_timeout_s`` raises :class:`PlateauNotReachedError` (run ``failed``).
2. Dwell ``dwell_s`` (default 25 min), polling and logging the plate. With ``settle`` the
   dwell ends early once every die's frequency has stopped drifting: a short sweep of each
   die every ``settle_interval_s``; the drift between two estimates, in ppm/min, must stay
   below ``settle_drift_ppm_per_min`` (or below three times its own uncertainty: a drift
   the estimate cannot see) ``settle_consecutive`` times in a row. The time saved is
   recorded per plateau.
3. Each die in turn: its drive on its own HF2 output (pure AC at f0/2 by default), sweep
   across its resonance (coarse search at the first plateau, then centred on the previous
   plateau's f0), fit (complex Lorentzian), drive off. The other die's drive is off
   meanwhile.
4. One row per die into the ``plateaus`` NXdata table (``/entry/plateaus``): setpoint, plate
   and probe temperatures, f0, Q with errors, reach and dwell times, time saved, and the
   time the die's sweep ended (the simulated bench records its truth at each sweep itself,
   in ``/entry/sim_truth``).

At the end: ``analyze_thermal`` per die (TCF with its error, chord and quadratic TCF, Q(T),
hysteresis when the list goes back down) into ``/entry/results`` as ``<device>.<key>``; the
heater is switched off on every exit path (``STOP_1``, in a ``finally`` and again by the run's
safe state) and, after a normal end, the plate is left to cool below the station's
``safe_temp_c`` (logged; not a failure if it takes longer than ``cool_timeout_s``).

Drive (``scheme``). ``"3w"``, the default, is the thesis's Table 6.4 scheme: pure AC at
f0/2, no DC bias, the motion read at 3ω, open loop, at the catalog's thermal
``drive_v_peak`` (10 V pk on both thesis dies) unless ``drive_vpk`` is given. The interlock
checks that amplitude; the model's small-motion estimate at the catalog Q of ``q_state``
(:func:`procedures.blocks.pure_ac_drive`) must keep the motion within 0.1 of a plate's gap
or half a comb's travel, else the amplitude is lowered to the largest that does and the run
carries a warning (aged dies at 10 V pk: cantilever-1 0.054 gap, crab-leg-2 2.6 um of its 15
um: both at the thesis's drive). Each die is first located and fitted at the amplitude that
is safe at its highest catalog Q (the new die's: 1.21 V pk cantilever-1, 5.52 V pk
crab-leg-2), and its working amplitude is then set from the fitted Q and the motion its 3ω
current measured (the larger), once, at the first plateau. The drive's ``⟨V²⟩ = A²/2``
softens a parallel plate (cantilever-1 at 10 V pk: −147 Hz predicted, ``settings/drive``),
not a comb, and a plate's nonlinear ``C(x)`` moves its fitted 3ω peak by ``−(X/g)(f0/Q)/4``
more (−37 Hz, the same at every plateau): the absolute f(T) carries both, the TCF (a ratio
of differences) hardly does. ``"1w"`` is the DC-bias scheme: each die biased at
``vdc_fraction`` of its pull-in and driven with the AC amplitude that moves it
``motion_gap_fraction`` of its gap at resonance (parallel-plate estimate ``x/g = 8 Q Vdc Vac
/ (27 V_pi²)``), capped at ``max_vac_pk_v``. In either, if a fit shows a Q higher than
assumed (a motion above the limit), the drive is lowered and the sweep redone. The HF2TA
gain is the largest decade that keeps the predicted feedthrough (``2π f Cp Vac`` at the
drive frequency) within ``0.6 ×`` a 2 V input range.

Plate suspender (``plate_band_c``, default ±1.5 °C). Once a plateau is reached, and until
its sweeps are done, the run's checkpoints (every dwell poll, before each die's sweep and
after the last) hold it while ``|plate − setpoint| > plate_band_c``: the run waits, polling
(and logging) the plate every ``poll_s``, until the plate has been back within the band for
``plate_resume_after_s``, then goes on; the time suspended does not count as dwell. A
suspension during the sweeps voids them: the plateau's sweeps are redone once the plate is
back (at most ``plate_sweep_retries`` times). Out of band for ``plate_suspend_timeout_s``, the
run fails (:class:`~labgyro.run.SuspendTimeout`, status ``failed``, the heater off). Every
suspension is a row of ``/entry/suspensions`` (kept across a resume); ``suspensions`` and
``suspended_s`` are results.

Resume: ``resume=True`` with ``out_path`` an earlier run file of this procedure (completed
plateaus kept, e.g. a run killed or failed on plateau k) continues after its last completed
plateau *appending to the same file* (``Run(append=True)``): what the earlier sessions
recorded stays bit-identical (rows, sweeps, settling estimates, logs, suspensions, time axes,
``start_time``), the new times go on 1 s after the latest one; the rows of the interrupted
plateau stay in place, flagged partial (``/entry/partial_rows``), and the plateau is redone
after them; a copy is kept as ``FILE.h5.orig`` until the resumed run completes. The
devices and the plateau list must match; each die restarts from its last fitted f0, Q and
drive (no new coarse search). ``settings/resumed_from_plateau`` records where it resumed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.ika import HotPlate, HotPlateError
from labgyro import __version__
from labgyro.analysis import ResonanceFit, ThermalResult, analyze_thermal
from labgyro.core import StationConfigError
from labgyro.run import (
    DataStream,
    Field,
    Result,
    Resume,
    Run,
    RunFile,
)
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    CURRENT_GAINS_V_PER_A,
    SWEEP_FIELDS,
    DieDrive,
    DieSweep,
    PlateauNotReachedError,
    PlateLog,
    Progress,
    SweptDie,
    check_plate_limits,
    check_safety_dial,
    configure_die_input,
    cool_down,
    driven,
    dwell,
    generic_warnings,
    heater_off,
    measure_die,
    plate_band,
    quick_estimate,
    start_plate,
    swept_die,
    wait_reach,
    warning_results,
)

__all__ = [
    "DEFAULT_PLATEAUS_C",
    "PlateauNotReachedError",
    "ThermalConfig",
    "ThermalOutcome",
    "analyze_thermal_run",
    "run_thermal",
    "thermal_warnings",
]

#: The thesis plateaus (Table 6.4), °C.
DEFAULT_PLATEAUS_C: tuple[float, ...] = (22, 30, 40, 50, 60, 70, 80, 90, 100, 110)

_PLATEAU_FIELDS = [
    Field("plateau", "1", dtype="i8", long_name="plateau index (0-based)"),
    Field("device", "", dtype="str", long_name="catalog device id"),
    Field("direction", "1", dtype="i8", long_name="+1 heating, -1 cooling"),
    Field("setpoint_c", "degC", long_name="plate setpoint"),
    Field("temp_c", "degC", long_name="plateau temperature used by the analysis"),
    Field("plate_c", "degC", long_name="plate sensor (IN_PV_2), mean over the sweeps"),
    Field("probe_c", "degC", long_name="external probe (IN_PV_1), mean over the sweeps"),
    Field("f0_hz", "Hz", long_name="fitted resonance frequency"),
    Field("f0_err_hz", "Hz", long_name="1-sigma error of f0"),
    Field("q", "1", long_name="fitted quality factor"),
    Field("q_err", "1", long_name="1-sigma error of Q"),
    Field("vdc_v", "V", long_name="DC bias at the die"),
    Field("vac_pk_v", "V", long_name="AC drive at the die (peak)"),
    Field("reach_s", "s", long_name="time from heat_to until the plate was within tolerance"),
    Field("dwell_s", "s", long_name="dwell before the sweeps"),
    Field("time_saved_s", "s", long_name="dwell saved by the settling criterion"),
    Field("time", "s", long_name="end of the device's sweep, since the run started"),
]

_SETTLE_FIELDS = [
    Field("plateau", "1", dtype="i8"),
    Field("device", "", dtype="str"),
    Field("time", "s", long_name="since the run started"),
    Field("f0_hz", "Hz", long_name="quick estimate"),
    Field("f0_err_hz", "Hz"),
    Field("drift_ppm_per_min", "ppm/min", long_name="drift since the previous estimate"),
    Field("drift_err_ppm_per_min", "ppm/min"),
]

_SWEEP_PLATEAU_FIELDS = [*SWEEP_FIELDS, Field("plateau", "1", dtype="i8")]


@dataclass(frozen=True)
class ThermalConfig:
    """Settings of the temperature protocol (voltages at the die, temperatures in °C).

    Attributes
    ----------
    devices : tuple of str
        One or two wired dies (the thesis: ``cantilever-1`` and ``crab-leg-2``).
    temps_c : tuple of float
        Plateau setpoints, in order (integers: the plate takes whole degrees). A list that
        goes back down gives the up/down hysteresis.
    dwell_s : float
        Dwell at each plateau once the plate is there (default 25 min, as in the thesis).
    settle : bool
        End the dwell early once the dies' frequencies have stopped drifting.
    settle_drift_ppm_per_min, settle_interval_s, settle_consecutive
        The settling criterion: drift below the threshold (or below 3 sigma of its own
        estimate) at ``settle_consecutive`` successive estimates, one every interval.
    settle_points, settle_span_linewidths, settle_avg_s
        The quick sweep of a settling estimate.
    reach_tol_c, reach_timeout_s, poll_s
        A plateau is reached when the plate sensor is within ``reach_tol_c`` of the
        setpoint; it must be within ``reach_timeout_s``; the plate is polled (and logged)
        every ``poll_s``.
    scheme : {"3w", "1w"}
        Pure AC at f0/2 with 3ω detection (the thesis's, default) or the 1ω DC-bias scheme.
    drive_vpk : float or None
        ``"3w"``: AC amplitude at the die, V peak; None takes the catalog's thermal
        ``drive_v_peak`` (lowered, with a warning, when the model's motion is not safe).
    vdc_fraction : float
        ``"1w"``: DC bias as a fraction of the catalog pull-in voltage.
    motion_gap_fraction, max_vac_pk_v : float
        ``"1w"``: target motion at resonance (fraction of the gap) that sets the AC drive,
        and its cap.
    q_state : {"aged", "initial"}
        Which catalog Q the drive, spans and timing start from (Table 6.4: aged dies).
    points, span_linewidths, avg_s
        Fine sweep: points over ``span_linewidths`` linewidths, averaging per point (lab s)
        at the first plateau.
    f0_target_err_hz, min_avg_s, max_avg_s
        After each sweep a die's averaging is rescaled so that its f0 error comes out near
        the target (error ∝ 1/√averaging), within the bounds; None keeps ``avg_s``. The
        simulated aged cantilever (Q 14.7, a 2.7 kHz linewidth, Johnson-noise limited)
        settles near 2 s per point, the crab leg at the minimum.
    current_gain_v_per_a : float or None
        HF2TA gain; None chooses it from the predicted feedthrough.
    temperature_source : {"plate", "probe", "setpoint"}
        What ``temp_c`` (the analysis temperature) is: the plate sensor's mean over the
        sweeps, the external probe's (at the die), or the setpoint.
    watchdog_s : int or None
        Arm the plate's watchdog (mode 1: heater off after this many seconds without a
        command; 20..1500); None leaves it off. The plate is polled between the dies'
        sweeps, and a sweep's averaging is capped so that it lasts at most half of it.
    cool_down, cool_timeout_s
        After a normal end, wait (heater off) until the plate is below the station's
        ``safe_temp_c``, at most ``cool_timeout_s``.
    plate_band_c, plate_resume_after_s, plate_suspend_timeout_s, plate_sweep_retries
        The plate suspender (module docs): during a plateau's dwell and sweeps the run waits
        while ``|plate − setpoint| > plate_band_c`` (None: no suspender), resumes once back
        within it for ``plate_resume_after_s``, fails after ``plate_suspend_timeout_s``; a
        suspension during the sweeps redoes them, at most ``plate_sweep_retries`` times.
    """

    devices: tuple[str, ...] = shared(
        "--device",
        ("cantilever-1", "crab-leg-2"),
        help="catalog device id, once or twice (default: cantilever-1 and crab-leg-2)",
        append=True,
    )
    temps_c: tuple[float, ...] = field(
        default=DEFAULT_PLATEAUS_C,
        metadata=param(
            "--temps",
            "°C",
            "plateau setpoints in °C, whole degrees, in order (space or comma separated)",
            metavar="C",
        ),
    )
    dwell_s: float = field(
        default=25 * 60.0,
        metadata=param("--dwell-min", "min", "dwell per plateau (min)", metavar="M", scale=60.0),
    )
    settle: bool = field(
        default=False,
        metadata=param(
            "--settle", "", "end each dwell early once the dies' frequencies stop drifting"
        ),
    )
    settle_drift_ppm_per_min: float = field(
        default=0.2,
        metadata=param(
            "--settle-drift-ppm-per-min", "ppm/min", "drift threshold of --settle (ppm/min)"
        ),
    )
    settle_interval_s: float = field(
        default=60.0,
        metadata=param("--settle-interval-s", "s", "--settle: one drift estimate this often"),
    )
    settle_consecutive: int = field(
        default=2,
        metadata=param(
            "--settle-consecutive", "", "--settle: successive estimates below the threshold"
        ),
    )
    settle_points: int = field(
        default=31, metadata=param("--settle-points", "", "--settle: points of the quick sweep")
    )
    settle_span_linewidths: float = field(
        default=3.0,
        metadata=param(
            "--settle-span-linewidths", "", "--settle: span of the quick sweep in linewidths"
        ),
    )
    settle_avg_s: float = field(
        default=0.1,
        metadata=param("--settle-avg-s", "s", "--settle: averaging per point of the quick sweep"),
    )
    reach_tol_c: float = field(
        default=0.5,
        metadata=param("--reach-tol-c", "°C", "a plateau is reached within this of the setpoint"),
    )
    reach_timeout_s: float = field(
        default=1800.0,
        metadata=param(
            "--reach-timeout-min",
            "min",
            "fail when a plateau is not reached in this time (min)",
            scale=60.0,
        ),
    )
    poll_s: float = shared("--poll-s", 10.0, help="plate poll (and log) period")
    scheme: str = field(
        default="3w",
        metadata=param(
            "--scheme",
            "",
            "3w: pure AC at f0/2, 3rd harmonic detected (thesis Table 6.4); 1w: DC bias",
            choices=("3w", "1w"),
        ),
    )
    drive_vpk: float | None = field(
        default=None,
        metadata=param(
            "--drive-vpk",
            "V",
            "3w: AC drive at the die, V peak (default or 0: the catalog's thermal "
            "drive_v_peak, lowered with a warning if its motion is not safe)",
            metavar="V",
            zero_means_none=True,
        ),
    )
    vdc_fraction: float = field(
        default=0.25,
        metadata=param("--vdc-fraction", "", "1w: DC bias as a fraction of the catalog pull-in"),
    )
    motion_gap_fraction: float = field(
        default=0.002,
        metadata=param(
            "--motion-gap-fraction",
            "",
            "1w: target motion at resonance (fraction of the gap) that sets the AC drive",
        ),
    )
    max_vac_pk_v: float = field(
        default=0.1,
        metadata=param("--max-vac-pk", "V", "1w: cap of the AC drive (V peak)", metavar="V"),
    )
    q_state: str = field(
        default="aged",
        metadata=param(
            "--q-state",
            "",
            "catalog Q the drive starts from (and the simulated dies' state; the state of "
            "thesis Table 6.4 by default)",
            choices=("aged", "initial"),
        ),
    )
    points: int = shared("--points", 121)
    span_linewidths: float = shared("--span-linewidths", 6.0)
    avg_s: float = field(
        default=1.0, metadata=param("--avg-s", "s", "averaging per point at the first plateau")
    )
    f0_target_err_hz: float | None = field(
        default=0.04,
        metadata=param(
            "--f0-target-err-hz",
            "Hz",
            "rescale the averaging so that the f0 error comes out near this",
        ),
    )
    min_avg_s: float = field(
        default=0.25, metadata=param("--min-avg-s", "s", "least averaging per point")
    )
    max_avg_s: float = field(
        default=4.0, metadata=param("--max-avg-s", "s", "most averaging per point")
    )
    current_gain_v_per_a: float | None = shared(
        "--current-gain", None, help="HF2TA gain (default: chosen from the predicted feedthrough)"
    )
    temperature_source: str = field(
        default="plate",
        metadata=param(
            "--temperature-source",
            "",
            "temperature of a plateau for the analysis",
            choices=("plate", "probe", "setpoint"),
        ),
    )
    watchdog_s: int | None = field(
        default=600,
        metadata=param(
            "--watchdog-s",
            "s",
            "plate watchdog (heater off without a command for this long; 0: off)",
            zero_means_none=True,
        ),
    )
    cool_down: bool = field(
        default=True,
        metadata=param(
            "--no-cool-down", "", "do not wait for the plate to cool at the end", negate=True
        ),
    )
    cool_timeout_s: float = field(
        default=7200.0,
        metadata=param("--cool-timeout-s", "s", "wait for the plate to cool at most this long"),
    )
    plate_band_c: float | None = field(
        default=1.5,
        metadata=param(
            "--plate-band-c", "°C", "suspend while the plate is this far off the setpoint"
        ),
    )
    plate_resume_after_s: float = field(
        default=60.0,
        metadata=param(
            "--plate-resume-after-s", "s", "resume once the plate is back in band this long"
        ),
    )
    plate_suspend_timeout_s: float = field(
        default=1800.0,
        metadata=param("--plate-suspend-timeout-s", "s", "fail after a plate suspension this long"),
    )
    plate_sweep_retries: int = field(
        default=2,
        metadata=param("--plate-sweep-retries", "", "sweeps redone after a suspension, at most"),
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "devices", tuple(self.devices))
        object.__setattr__(self, "temps_c", tuple(float(t) for t in self.temps_c))
        _check_plateaus(self)
        _check_positive(self)
        _check_drive_and_sweeps(self)
        _check_plate_band(self)
        _check_choices(self)


def _check_plateaus(cfg: ThermalConfig) -> None:
    if not 1 <= len(cfg.devices) <= 2:
        raise ValueError(
            f"the HF2 has two output/input pairs: give one or two devices, got {list(cfg.devices)}"
        )
    if len(set(cfg.devices)) != len(cfg.devices):
        raise ValueError(f"a device is listed twice: {list(cfg.devices)}")
    if len(cfg.temps_c) < 1:
        raise ValueError("give at least one plateau temperature")
    for t in cfg.temps_c:
        if not math.isfinite(t):
            raise ValueError(f"plateau temperatures must be finite, got {t}")


def _check_positive(cfg: ThermalConfig) -> None:
    positive = {
        "dwell_s": cfg.dwell_s,
        "settle_interval_s": cfg.settle_interval_s,
        "settle_span_linewidths": cfg.settle_span_linewidths,
        "settle_avg_s": cfg.settle_avg_s,
        "reach_tol_c": cfg.reach_tol_c,
        "reach_timeout_s": cfg.reach_timeout_s,
        "poll_s": cfg.poll_s,
        "motion_gap_fraction": cfg.motion_gap_fraction,
        "max_vac_pk_v": cfg.max_vac_pk_v,
        "span_linewidths": cfg.span_linewidths,
        "avg_s": cfg.avg_s,
        "min_avg_s": cfg.min_avg_s,
        "max_avg_s": cfg.max_avg_s,
        "cool_timeout_s": cfg.cool_timeout_s,
        "settle_drift_ppm_per_min": cfg.settle_drift_ppm_per_min,
    }
    for key, val in positive.items():
        if key == "dwell_s" and val == 0:
            continue
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"{key} must be > 0, got {val}")


def _check_drive_and_sweeps(cfg: ThermalConfig) -> None:
    if not 0 < cfg.vdc_fraction < 0.8:
        raise ValueError(f"vdc_fraction must be in (0, 0.8), got {cfg.vdc_fraction}")
    if cfg.motion_gap_fraction > 0.05:
        raise ValueError(
            f"motion_gap_fraction must be <= 0.05 (linear regime), got {cfg.motion_gap_fraction}"
        )
    if cfg.f0_target_err_hz is not None and not cfg.f0_target_err_hz > 0:
        raise ValueError(f"f0_target_err_hz must be > 0, got {cfg.f0_target_err_hz}")
    if cfg.min_avg_s > cfg.max_avg_s:
        raise ValueError("min_avg_s must be <= max_avg_s")
    if cfg.points < 21 or cfg.settle_points < 11:
        raise ValueError("points must be >= 21 and settle_points >= 11")
    if cfg.settle_consecutive < 1:
        raise ValueError("settle_consecutive must be >= 1")


def _check_plate_band(cfg: ThermalConfig) -> None:
    if cfg.plate_band_c is not None:
        if not (math.isfinite(cfg.plate_band_c) and cfg.plate_band_c > 0):
            raise ValueError(f"plate_band_c must be > 0 or None, got {cfg.plate_band_c}")
        if cfg.plate_band_c < cfg.reach_tol_c:
            raise ValueError(
                f"plate_band_c ({cfg.plate_band_c:g} °C) must be >= reach_tol_c "
                f"({cfg.reach_tol_c:g} °C): a reached plateau would suspend at once"
            )
    if not (math.isfinite(cfg.plate_resume_after_s) and cfg.plate_resume_after_s >= 0):
        raise ValueError(f"plate_resume_after_s must be >= 0, got {cfg.plate_resume_after_s}")
    if not (
        math.isfinite(cfg.plate_suspend_timeout_s)
        and cfg.plate_suspend_timeout_s > cfg.plate_resume_after_s
    ):
        raise ValueError(
            f"plate_suspend_timeout_s ({cfg.plate_suspend_timeout_s}) must be finite and "
            f"above plate_resume_after_s ({cfg.plate_resume_after_s})"
        )
    if cfg.plate_sweep_retries < 0:
        raise ValueError("plate_sweep_retries must be >= 0")


def _check_choices(cfg: ThermalConfig) -> None:
    if cfg.scheme not in ("3w", "1w"):
        raise ValueError(f"scheme must be '3w' or '1w', got {cfg.scheme!r}")
    if cfg.drive_vpk is not None and not (math.isfinite(cfg.drive_vpk) and cfg.drive_vpk > 0):
        raise ValueError(f"drive_vpk must be > 0, got {cfg.drive_vpk}")
    if cfg.q_state not in ("aged", "initial"):
        raise ValueError(f"q_state must be 'aged' or 'initial', got {cfg.q_state!r}")
    if cfg.temperature_source not in ("plate", "probe", "setpoint"):
        raise ValueError(
            "temperature_source must be 'plate', 'probe' or 'setpoint', got "
            f"{cfg.temperature_source!r}"
        )
    if cfg.current_gain_v_per_a is not None and not any(
        math.isclose(cfg.current_gain_v_per_a, g) for g in CURRENT_GAINS_V_PER_A
    ):
        raise ValueError(
            f"current_gain_v_per_a must be a decade 1e2..1e8, got {cfg.current_gain_v_per_a}"
        )


@dataclass(frozen=True)
class ThermalOutcome:
    """What a thermal run produced.

    ``devices`` maps each device to its per-plateau arrays (``temp_c``, ``f0_hz``,
    ``f0_err_hz``, ``q``, ``q_err``, ``setpoint_c``, ``time_s``: when each sweep ended) and
    its analysis (``tcf_ppm_per_c``, ``tcf_err_ppm_per_c``, ...).
    """

    path: Path
    devices: dict[str, dict[str, Any]]
    plateaus: list[dict[str, Any]]
    time_saved_s: float
    lab_time_s: float
    resumed_from: int = 0
    analyses: dict[str, ThermalResult] = field(default_factory=dict, repr=False)
    #: everything in the file's ``/entry/results`` (``<die>.tcf_ppm_per_c`` ...), as
    #: :func:`labgyro.run.read_run` gives it
    results: dict[str, Result] = field(default_factory=dict)


# --------------------------------------------------------------------------------------
# State passed between the steps
# --------------------------------------------------------------------------------------


@dataclass
class _Prepared:
    """Everything checked before anything is touched."""

    plate: HotPlate
    dies: list[SweptDie]
    out_path: Path
    safe_temp_c: float
    previous: Resume | None

    @property
    def n_done(self) -> int:
        return self.previous.n_done if self.previous is not None else 0


@dataclass
class _Session:
    """What the plateaus share while the run file is open, and what they produced."""

    station: Station
    cfg: ThermalConfig
    run: Run
    log: PlateLog
    dies: list[SweptDie]
    streams: dict[str, DataStream]
    report: Progress
    rows: list[dict[str, Any]] = field(default_factory=list)
    time_saved_s: float = 0.0
    sweeps_redone: int = 0


@dataclass(frozen=True)
class _Plateau:
    """One plateau of the list: its index, setpoint, direction and progress label."""

    index: int
    setpoint_c: float
    direction: int
    where: str


@dataclass(frozen=True)
class _DieFit:
    """One die's fit at a plateau and when it ended (run s)."""

    die: SweptDie
    fit: ResonanceFit
    time_s: float


# --------------------------------------------------------------------------------------
# The procedure
# --------------------------------------------------------------------------------------


#: Share of the progress bar given to the cool-down at the end (when it is waited for): the
#: bar reaches 100 % only when the plate is below its safe temperature.
COOL_DOWN_SHARE = 0.1


def run_thermal(
    station: Station,
    cfg: ThermalConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
    resume: bool = False,
) -> ThermalOutcome:
    """Run the temperature protocol of ``cfg.devices`` on ``station`` into ``out_path``.

    Raises, before any instrument is touched: :class:`StationConfigError` (no hot plate,
    device not wired, resume file of another kind), :class:`InterlockError` (a setpoint above
    the station's ``max_temp_c``, a drive above a die's limit), :class:`ValueError` (a
    non-integral setpoint). Then (before the run file is made) the plate's safety dial is
    read: a plateau above it is refused (:class:`InterlockError`). During the run:
    :class:`PlateauNotReachedError`, :class:`~drivers.ika.HotPlateError` (the plate stopped
    answering: heating is stopped as far as the link allows, the run ends ``failed``).
    """
    prep = _prepare(station, cfg, Path(out_path), resume=resume)
    report = progress or (lambda frac, msg: None)
    # the cool-down is a phase of the bar: the plateaus fill it up to 1 - its share
    share = COOL_DOWN_SHARE if cfg.cool_down else 0.0
    lab0 = station.clock.now()
    completed = False
    with _open_run(station, cfg, prep, overwrite=overwrite) as run:
        s = _Session(
            station=station,
            cfg=cfg,
            run=run,
            log=PlateLog(run, prep.plate),
            dies=prep.dies,
            streams=_streams(run, prep.dies),
            report=lambda frac, msg: report(frac * (1.0 - share), msg),
        )
        if prep.previous is not None:
            _restore(s, prep.previous)
        try:
            _execute(s, prep)
            devices_out, analyses = _write_results(s)
            completed = True
        except HotPlateError as exc:
            run.write_results({"plate_fault": Result(f"{type(exc).__name__}: {exc}", None)})
            raise
        finally:
            heater_off(run, prep.plate)
        if completed and cfg.cool_down:

            def cooling(frac: float, msg: str) -> None:
                report(1.0 - share + share * frac, msg)

            cooling(0.0, f"heater off; cooling below {prep.safe_temp_c:g} °C")
            cool_down(
                s.log,
                prep.safe_temp_c,
                timeout_s=cfg.cool_timeout_s,
                poll_s=cfg.poll_s,
                progress=cooling,
            )
    if prep.previous is not None:
        prep.previous.finish()
    return ThermalOutcome(
        path=prep.out_path,
        devices=devices_out,
        plateaus=s.rows,
        time_saved_s=s.time_saved_s,
        lab_time_s=station.clock.now() - lab0,
        resumed_from=prep.n_done,
        analyses=analyses,
        results=run.results,
    )


# --------------------------------------------------------------------------------------
# Prepare: every check before anything is touched
# --------------------------------------------------------------------------------------


def _prepare(station: Station, cfg: ThermalConfig, out_path: Path, *, resume: bool) -> _Prepared:
    """Plate limits, wiring, drive interlocks, the resume file, then the plate's safety dial.

    Only the dial is read from an instrument (a query); the resume backup is made last.
    """
    plate = check_plate_limits(station, cfg.temps_c, cfg.watchdog_s)
    for d in cfg.devices:
        station.wiring(d)
    dies = _make_dies(station, cfg)
    previous = _open_previous(out_path, cfg) if resume else None
    check_safety_dial(plate, cfg.temps_c)  # a query, before anything is written
    if previous is not None:
        previous.backup()  # FILE.h5.orig, kept until the resumed run completes
    hp = station.config.instruments.hotplate
    safe_temp = hp.safe_temp_c if hp is not None else 30.0
    return _Prepared(plate, dies, out_path, safe_temp, previous)


def _make_dies(station: Station, cfg: ThermalConfig) -> list[SweptDie]:
    drive = DieDrive(
        q_state=cfg.q_state,
        vdc_fraction=cfg.vdc_fraction,
        motion_gap_fraction=cfg.motion_gap_fraction,
        max_vac_pk_v=cfg.max_vac_pk_v,
        current_gain_v_per_a=cfg.current_gain_v_per_a,
        avg_s=cfg.avg_s,
        scheme=cfg.scheme,
        drive_vpk=cfg.drive_vpk,
    )
    dies = [swept_die(station, d, drive) for d in cfg.devices]
    outputs = [die.probe.output for die in dies]
    inputs = [die.probe.input for die in dies]
    if len(set(outputs)) != len(outputs) or len(set(inputs)) != len(inputs):
        raise StationConfigError(
            station.source, "wiring", f"the devices {list(cfg.devices)} share an HF2 output/input"
        )
    return dies


def _open_run(station: Station, cfg: ThermalConfig, prep: _Prepared, *, overwrite: bool) -> Run:
    settings = {
        **asdict(cfg),
        "devices": list(cfg.devices),
        "temps_c": list(cfg.temps_c),
        "watchdog_s": cfg.watchdog_s if cfg.watchdog_s is not None else 0,
        "current_gain_v_per_a": cfg.current_gain_v_per_a or 0.0,
        "max_temp_c": prep.plate.max_temp_c,
        "safe_temp_c": prep.safe_temp_c,
        "resumed_from_plateau": prep.n_done,
        "drive_vpk": cfg.drive_vpk if cfg.drive_vpk is not None else 0.0,
        "drive": {d.device: _drive_settings(d) for d in prep.dies},
    }
    sample = {
        "name": "+".join(cfg.devices),
        "devices": {d.device: d.spec.summary() for d in prep.dies},
    }
    run = Run(
        prep.out_path,
        procedure="thermal",
        station=station,
        clock=station.clock,
        sample=sample,
        settings=settings,
        program_version=__version__,
        overwrite=overwrite and prep.previous is None,
        append=prep.previous is not None,
    )
    for subscriber in station.run_subscribers:
        run.subscribe(subscriber)
    return run


def _drive_settings(die: SweptDie) -> dict[str, Any]:
    """A die's drive as the run file records it (``settings/drive/<die>``)."""
    out: dict[str, Any] = {
        "scheme": "3w" if die.ac is not None else "1w",
        "vdc_v": die.vdc_v,
        "vac_pk_v": die.vac_pk_v,
        "gain_v_per_a": die.gain_v_per_a,
        "harmonic": die.probe.harmonic,
        "divisor": die.probe.divisor,
    }
    if die.ac is not None:  # before the first fit: the plan (vac_pk_v) and the search's
        out.update(
            vac_pk_v=die.ac.vac_pk_v,
            requested_vac_pk_v=die.ac.requested_pk_v,
            search_vac_pk_v=die.ac.search_pk_v,
            predicted_motion_m=die.ac.motion_m,
            measured_motion_m=die.ac.measured_motion_m,
            motion_limit_m=die.ac.limit_m,
            predicted_softening_hz=die.ac.softening_hz,
            predicted_detection_bias_hz=die.ac.detection_bias_hz,
            drive_warning=die.ac.warning or "",
        )
    return out


def _drive_entry(drive: dict[str, Any]) -> dict[str, Any]:
    """A die's drive conditions beside its analysis (from ``settings/drive/<die>``)."""
    keys = (
        "scheme",
        "vac_pk_v",
        "vdc_v",
        "predicted_softening_hz",
        "predicted_detection_bias_hz",
        "measured_motion_m",
        "drive_warning",
    )
    return {
        ("drive_" + k if not k.startswith("drive_") else k): drive[k] for k in keys if k in drive
    }


def _streams(run: Run, dies: Sequence[SweptDie]) -> dict[str, DataStream]:
    """The ``plateaus`` table, the ``settling`` estimates and one sweep group per die."""
    streams = {
        "plateaus": run.create_data(
            "plateaus", _PLATEAU_FIELDS, signal="f0_hz", axes=["temp_c"], title="f0 per plateau"
        ),
        "settling": run.create_data(
            "settling", _SETTLE_FIELDS, signal="f0_hz", axes=["time"], title="settling estimates"
        ),
    }
    for die in dies:
        streams[f"sweep_{die.device}"] = run.create_data(
            f"sweep_{die.device}",
            _SWEEP_PLATEAU_FIELDS,
            signal="r",
            axes=["frequency"],
            title=f"{die.device}: resonance sweeps, all plateaus",
        )
    return streams


# --------------------------------------------------------------------------------------
# Execute: a short loop over the plateaus
# --------------------------------------------------------------------------------------


def _execute(s: _Session, prep: _Prepared) -> None:
    start_plate(prep.plate, s.cfg.watchdog_s)
    for die in s.dies:
        configure_die_input(s.station, die)
    temps = s.cfg.temps_c
    for i in range(prep.n_done, len(temps)):
        prev = temps[i - 1] if i else None
        direction = 1 if prev is None or temps[i] >= prev else -1
        where = f"plateau {i + 1}/{len(temps)} ({temps[i]:g} °C)"
        _run_plateau(s, _Plateau(i, temps[i], direction, where))


def _run_plateau(s: _Session, p: _Plateau) -> None:
    """Heat, reach, dwell (or settle) and sweep the dies with the plate held in band; rows."""
    cfg, n = s.cfg, len(s.cfg.temps_c)
    s.report(p.index / n, f"{p.where}: heating")
    s.run.checkpoint(p.where)
    s.log.plate.heat_to(p.setpoint_c)
    reach = wait_reach(
        s.log,
        p.setpoint_c,
        tol_c=cfg.reach_tol_c,
        timeout_s=cfg.reach_timeout_s,
        poll_s=cfg.poll_s,
        where=p.where,
    )
    # from here until the sweeps are done the plate must stay in band
    with plate_band(
        s.log,
        p.setpoint_c,
        band_c=cfg.plate_band_c,
        timeout_s=cfg.plate_suspend_timeout_s,
        resume_after_s=cfg.plate_resume_after_s,
        poll_s=cfg.poll_s,
    ):
        s.report((p.index + 0.3) / n, f"{p.where}: reached in {reach:.0f} s, dwelling")
        dwell_s = _dwell(s, p)
        saved = cfg.dwell_s - dwell_s
        s.time_saved_s += saved
        s.report((p.index + 0.6) / n, f"{p.where}: sweeping ({saved:.0f} s of dwell saved)")
        fits = _sweep_dies(s, p)
    times = {"reach_s": reach, "dwell_s": dwell_s, "time_saved_s": saved}
    _record(s, p, fits, times)
    summary = ", ".join(f"{f.die.device} f0 {f.fit.f0_hz:.3f} Hz Q {f.fit.q:.1f}" for f in fits)
    s.report((p.index + 1) / n, f"{p.where}: {summary}")


def _dwell(s: _Session, p: _Plateau) -> float:
    """The plateau's dwell: fixed, or ended early by the settling criterion; its length."""
    cfg = s.cfg
    if cfg.settle and cfg.dwell_s > 0:
        return _settle(s, p)
    dwell(s.log, cfg.dwell_s, cfg.poll_s, p.where)
    return cfg.dwell_s


def _sweep_dies(s: _Session, p: _Plateau) -> list[_DieFit]:
    """Each die in turn; redone (at most ``plate_sweep_retries``) after a plate suspension."""
    run, attempt = s.run, 0
    while True:
        run.checkpoint(p.where)  # in band before the first sweep
        before = len(run.suspensions)
        s.log.reset()
        s.log.read(keep=True)
        fits = []
        for k, die in enumerate(s.dies):
            if k:
                run.checkpoint(p.where)
            fit = _measure(s, die, p.index)
            s.log.read(keep=True)
            fits.append(_DieFit(die, fit, run.elapsed_s()))
        run.checkpoint(p.where)  # an excursion during the last sweep
        if len(run.suspensions) == before or attempt >= s.cfg.plate_sweep_retries:
            return fits
        attempt += 1
        s.sweeps_redone += 1
        s.report(
            (p.index + 0.6) / len(s.cfg.temps_c),
            f"{p.where}: the plate left its band during the sweeps; sweeping "
            f"again ({attempt}/{s.cfg.plate_sweep_retries})",
        )


def _measure(s: _Session, die: SweptDie, plateau: int) -> ResonanceFit:
    """Sweep and fit one die at the present plateau (its drive on only meanwhile)."""
    cfg = s.cfg
    sweep = DieSweep(
        points=cfg.points,
        span_linewidths=cfg.span_linewidths,
        f0_target_err_hz=cfg.f0_target_err_hz,
        min_avg_s=cfg.min_avg_s,
        max_avg_s=cfg.max_avg_s,
        watchdog_s=cfg.watchdog_s,
    )
    with driven(s.station, die):
        return measure_die(
            s.station, die, sweep, stream=s.streams[f"sweep_{die.device}"], plateau=plateau
        )


def _settle(s: _Session, p: _Plateau) -> float:
    """Dwell until every die's drift is below threshold (at most ``dwell_s``); the dwell."""
    cfg, run = s.cfg, s.run
    clock = run.clock
    t0 = clock.now()
    last: dict[str, tuple[float, float, float]] = {}
    streak = 0
    while True:
        t, n = clock.now(), len(run.suspensions)
        run.checkpoint(p.where)
        if len(run.suspensions) > n:  # suspended: not dwell; the drift estimates start again
            t0 += clock.now() - t
            last.clear()
            streak = 0
        settled = [_settle_estimate(s, die, p.index, last) for die in s.dies]
        streak = streak + 1 if all(settled) else 0
        elapsed = clock.now() - t0
        if streak >= cfg.settle_consecutive or elapsed >= cfg.dwell_s:
            return min(elapsed, cfg.dwell_s)
        suspended = dwell(
            s.log, min(cfg.settle_interval_s, cfg.dwell_s - elapsed), cfg.poll_s, p.where
        )
        if suspended > 0:
            t0 += suspended
            last.clear()
            streak = 0


def _settle_estimate(
    s: _Session, die: SweptDie, plateau: int, last: dict[str, tuple[float, float, float]]
) -> bool:
    """One quick estimate of the die's f0 and its drift since ``last``: within the limit?"""
    cfg = s.cfg
    with driven(s.station, die):
        fit = quick_estimate(
            s.station,
            die,
            points=cfg.settle_points,
            span_linewidths=cfg.settle_span_linewidths,
            avg_s=cfg.settle_avg_s,
        )
    now = s.run.clock.now()
    drift = drift_err = math.nan
    settled = False
    if die.device in last:
        f_prev, e_prev, t_prev = last[die.device]
        minutes = max((now - t_prev) / 60.0, 1e-9)
        drift = (fit.f0_hz - f_prev) / f_prev * 1e6 / minutes
        drift_err = math.hypot(fit.f0_err_hz, e_prev) / f_prev * 1e6 / minutes
        settled = abs(drift) <= max(cfg.settle_drift_ppm_per_min, 3.0 * drift_err)
    last[die.device] = (fit.f0_hz, fit.f0_err_hz, now)
    die.f_guess_hz = fit.f0_hz
    s.streams["settling"].append(
        plateau=plateau,
        device=die.device,
        time=s.run.elapsed_s(),
        f0_hz=fit.f0_hz,
        f0_err_hz=fit.f0_err_hz,
        drift_ppm_per_min=drift,
        drift_err_ppm_per_min=drift_err,
    )
    return settled


def _plate_temp(rows: dict[str, list[float]], setpoint: float, src: str) -> float:
    vals = rows.get(src, [])
    if src == "setpoint" or not vals:
        return float(setpoint)
    return float(np.mean(vals))


def _record(s: _Session, p: _Plateau, fits: Sequence[_DieFit], times: dict[str, float]) -> None:
    """One row per die into the ``plateaus`` table (and the session's rows)."""
    log = s.log
    temps = {"plate": log.plate_c, "probe": log.probe_c}
    common: dict[str, Any] = {
        "direction": p.direction,
        "setpoint_c": p.setpoint_c,
        "temp_c": _plate_temp(temps, p.setpoint_c, s.cfg.temperature_source),
        "plate_c": float(np.mean(log.plate_c)),
        "probe_c": float(np.mean(log.probe_c)) if log.probe_c else math.nan,
    }
    for f in fits:
        row: dict[str, Any] = {
            "plateau": p.index,
            "device": f.die.device,
            **common,
            "f0_hz": f.fit.f0_hz,
            "f0_err_hz": f.fit.f0_err_hz,
            "q": f.fit.q,
            "q_err": f.fit.q_err,
            "vdc_v": f.die.vdc_v,
            "vac_pk_v": f.die.vac_pk_v,
            **times,
            "time": f.time_s,
        }
        s.streams["plateaus"].append(**row)
        s.rows.append(row)


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


def _write_results(
    s: _Session,
) -> tuple[dict[str, dict[str, Any]], dict[str, ThermalResult]]:
    """Per-device analyses and the run's suspension counts into ``/entry/results``."""
    run = s.run
    devices_out, analyses = _analyze_rows(s.rows, s.cfg.devices)
    run.write_results(_results(devices_out, s.time_saved_s))
    for die in s.dies:
        if die.device in devices_out:
            devices_out[die.device].update(_drive_entry(_drive_settings(die)))
    run.write_results(warning_results(thermal_warnings(devices_out)))
    suspended = [x.duration_s for x in run.suspensions if math.isfinite(x.end_s)]
    run.write_results(
        {
            "suspensions": Result(len(run.suspensions), None),
            "suspended_s": Result(float(sum(suspended)), "s"),
            "sweeps_redone": Result(s.sweeps_redone, None),
        }
    )
    return devices_out, analyses


def thermal_warnings(per_device: dict[str, dict[str, Any]]) -> list[str]:
    """The figures of each die's thermal analysis outside their validity: a drive lowered
    below the thesis's (``drive_warning``), the generic checks
    (:func:`procedures.generic_warnings`) and a TCF line that does not fit its plateaus
    (the error is then widened; the chord and quadratic TCF describe the curve), each
    prefixed with the die's id."""
    out: list[str] = []
    for dev, res in per_device.items():
        if res.get("drive_warning"):  # the thesis's amplitude lowered to a safe motion
            out.append(str(res["drive_warning"]))
        out += [f"{dev}: {w}" for w in generic_warnings(res) if "lack_of_fit" not in w]
        if res.get("linear_lack_of_fit"):
            chi2, dof = res.get("linear_chi2"), res.get("linear_dof")
            red = f" (chi2/dof = {chi2 / dof:.4g})" if chi2 is not None and dof else ""
            out.append(
                f"{dev}: the TCF line does not fit the plateaus{red}: f(T) is curved; its error "
                "is widened by the excess scatter, the chord and quadratic TCF describe it"
            )
    return out


# --------------------------------------------------------------------------------------
# Resume
# --------------------------------------------------------------------------------------


def _completed_plateaus(rf: RunFile, devices: Sequence[str]) -> int:
    """Number of leading plateaus with a row for every device."""
    table = rf.data.get("plateaus", {})
    if "plateau" not in table:
        return 0
    idx = np.asarray(table["plateau"], dtype=int)
    devs = [str(d) for d in table["device"]]
    n = 0
    while all(any(i == n and d == dev for i, d in zip(idx, devs, strict=True)) for dev in devices):
        n += 1
    return n


def _open_previous(path: Path, cfg: ThermalConfig) -> Resume:
    """The earlier run in ``path`` if ``cfg`` can resume it (every check before anything)."""
    previous = Resume.open(path, "thermal")
    previous.check_setting("devices", list(cfg.devices))
    previous.check_setting("temps_c", [float(t) for t in cfg.temps_c])
    n_done = _completed_plateaus(previous.file, cfg.devices)
    previous.set_done(n_done, len(cfg.temps_c), "plateau")
    return previous


def _flag_interrupted(previous: Resume, streams: dict[str, DataStream]) -> list[dict[str, Any]]:
    """Flag the rows of the plateaus not completed partial (they stay in the file); the
    completed plateaus' rows, as the file has them. Nothing recorded is rewritten."""
    n_done = previous.n_done
    why = f"of a plateau not completed ({n_done} were), redone after the resume"
    for stream in streams.values():
        if "plateau" in {f.name for f in stream.fields}:
            stream.flag_partial(np.asarray(stream.read("plateau"), dtype=int) < n_done, why)
    done = previous.column("plateaus", "plateau", int) < n_done
    return previous.rows("plateaus", _PLATEAU_FIELDS, done)


def _restore(s: _Session, previous: Resume) -> None:
    """The completed plateaus' rows (the others flagged partial); each die restarts from its
    last fit."""
    s.rows = _flag_interrupted(previous, s.streams)
    for die in s.dies:
        mine = [r for r in s.rows if r["device"] == die.device]
        if mine:
            die.located = die.sized = True  # its drive as the last plateau had it
            die.f_guess_hz, die.q_guess = mine[-1]["f0_hz"], mine[-1]["q"]
            die.vac_pk_v = float(mine[-1]["vac_pk_v"])
    s.time_saved_s = float(sum(r["time_saved_s"] for r in s.rows) / max(1, len(s.dies)))


# --------------------------------------------------------------------------------------
# Analysis
# --------------------------------------------------------------------------------------

_ANALYSIS_KEYS = (
    "tcf_ppm_per_c",
    "tcf_err_ppm_per_c",
    "tcf_chord_ppm_per_c",
    "tcf_quad_ppm_per_c",
    "tcf_quad_err_ppm_per_c",
    "quad_coeff_ppb_per_c2",
    "f_ref_hz",
    "f_ref_err_hz",
    "slope_hz_per_c",
    "slope_err_hz_per_c",
    "q_ref",
    "tcq_pct_per_c",
    "tcq_err_pct_per_c",
    "hysteresis_hz",
    "hysteresis_ppm",
    "reference_temp_c",
    "linear_chi2",  # the lack of fit of the TCF line (issue 16: chi2/dof reported)
    "linear_dof",
    "linear_lack_of_fit",
    "linear_excess_sigma_hz",
)

_UNITS = {
    "tcf_ppm_per_c": "ppm/degC",
    "tcf_err_ppm_per_c": "ppm/degC",
    "tcf_chord_ppm_per_c": "ppm/degC",
    "tcf_quad_ppm_per_c": "ppm/degC",
    "tcf_quad_err_ppm_per_c": "ppm/degC",
    "quad_coeff_ppb_per_c2": "ppb/degC^2",
    "f_ref_hz": "Hz",
    "f_ref_err_hz": "Hz",
    "slope_hz_per_c": "Hz/degC",
    "slope_err_hz_per_c": "Hz/degC",
    "tcq_pct_per_c": "%/degC",
    "tcq_err_pct_per_c": "%/degC",
    "hysteresis_hz": "Hz",
    "hysteresis_ppm": "ppm",
    "reference_temp_c": "degC",
}


def _table_rows(table: dict[str, Any], indices: Sequence[int] | np.ndarray) -> list[dict[str, Any]]:
    """Rows ``indices`` of a ``plateaus`` table as plain dicts (str, int or float values)."""
    rows = []
    for k in indices:
        row: dict[str, Any] = {}
        for f in _PLATEAU_FIELDS:
            v = table[f.name][k]
            row[f.name] = str(v) if f.dtype == "str" else (int(v) if f.dtype == "i8" else float(v))
        rows.append(row)
    return rows


def _analyze_rows(
    rows: Sequence[dict[str, Any]], devices: Sequence[str]
) -> tuple[dict[str, dict[str, Any]], dict[str, ThermalResult]]:
    out: dict[str, dict[str, Any]] = {}
    analyses: dict[str, ThermalResult] = {}
    for dev in devices:
        mine = [r for r in rows if r["device"] == dev]
        arrays: dict[str, Any] = {
            key: [float(r[key]) for r in mine]
            for key in ("setpoint_c", "temp_c", "f0_hz", "f0_err_hz", "q", "q_err", "probe_c")
        }
        arrays["direction"] = [int(r["direction"]) for r in mine]
        arrays["time_s"] = [float(r["time"]) for r in mine]  # each sweep's end (run s)
        entry: dict[str, Any] = dict(arrays)
        if len({round(t, 3) for t in arrays["temp_c"]}) >= 2 and len(mine) >= 3:
            dirs = arrays["direction"]
            res = analyze_thermal(
                arrays["temp_c"],
                arrays["f0_hz"],
                arrays["q"],
                f0_err_hz=arrays["f0_err_hz"],
                q_err=arrays["q_err"],
                direction=dirs if len(set(dirs)) > 1 else None,
            )
            analyses[dev] = res
            full = res.to_dict()
            for key in _ANALYSIS_KEYS:
                entry[key] = full.get(key)
        else:
            entry["analysis_error"] = "a thermal analysis needs >= 3 plateaus at 2+ temperatures"
        out[dev] = entry
    return out, analyses


def _results(devices: dict[str, dict[str, Any]], time_saved_s: float) -> dict[str, Result]:
    res: dict[str, Result] = {"time_saved_s": Result(time_saved_s, "s")}
    for dev, entry in devices.items():
        for key in _ANALYSIS_KEYS:
            val = entry.get(key)
            if isinstance(val, int | float) and val is not None:
                res[f"{dev}.{key}"] = Result(float(val), _UNITS.get(key))
    return res


def analyze_thermal_run(run_file: RunFile) -> dict[str, Any]:
    """Re-analyze a thermal run file from its ``plateaus`` table (same numbers as the run).

    Returns ``{"devices": {id: {temp_c, f0_hz, q, tcf_ppm_per_c, ...}}, "plateaus_done":
    n}``; a run that stopped early is analyzed over the plateaus it completed.
    """
    table = run_file.data.get("plateaus")
    if not table or "f0_hz" not in table or len(table["f0_hz"]) == 0:
        raise ValueError(f"{run_file.path}: no completed plateau in the file")
    rows = _table_rows(table, range(len(table["f0_hz"])))
    devices = list(dict.fromkeys(r["device"] for r in rows))
    out, _ = _analyze_rows(rows, devices)
    drives = run_file.settings.get("drive", {})
    for dev, entry in out.items():
        if isinstance(drives, dict) and isinstance(drives.get(dev), dict):
            entry.update(_drive_entry(drives[dev]))
    return {"devices": out, "plateaus_done": len({r["plateau"] for r in rows})}
