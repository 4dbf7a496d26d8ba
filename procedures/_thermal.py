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
3. Each die in turn: DC bias + AC drive on its own HF2 output, sweep across its resonance
   (coarse search at the first plateau, then centred on the previous plateau's f0), fit
   (complex Lorentzian), drive off. The other die's drive is off meanwhile.
4. One row per die into the ``plateaus`` NXdata table (``/entry/plateaus``): setpoint, plate
   and probe temperatures, f0, Q with errors, reach and dwell times, time saved, and on the
   simulated bench the simulator's truth at the sweep.

At the end: ``analyze_thermal`` per die (TCF with its error, chord and quadratic TCF, Q(T),
hysteresis when the list goes back down) into ``/entry/results`` as ``<device>.<key>``; the
heater is switched off on every exit path (``STOP_1``, in a ``finally`` and again by the run's
safe state) and, after a normal end, the plate is left to cool below the station's
``safe_temp_c`` (logged; not a failure if it takes longer than ``cool_timeout_s``).

Drive. Each die is biased at ``vdc_fraction`` of its pull-in and driven with the AC
amplitude that moves it ``motion_gap_fraction`` of its gap at resonance (parallel-plate
estimate ``x/g = 8 Q Vdc Vac / (27 V_pi²)`` with the catalog Q of ``q_state``), capped at
``max_vac_pk_v``: on the simulated thesis dies a larger motion bends the resonance (the
cantilever's fitted f0 moves by about −0.9 Hz × Vac²/V², the crab leg's with its motion) and a
smaller one loses the 0.2 Hz precision to the HF2TA's Johnson noise. If a fit shows a Q higher
than assumed (a motion above twice the target), the drive is lowered and the sweep redone.
The HF2TA gain is the largest decade that keeps the predicted feedthrough (``2π f Cp Vac``)
within ``0.6 ×`` a 2 V input range.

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
plateau *into the same file*: the file is rewritten, the completed plateaus' rows, sweeps,
settling estimates and logs copied first (their times shifted to end 1 s before the new
session's start), the original kept as ``FILE.h5.orig`` until the new one is complete. The
devices and the plateau list must match; each die restarts from its last fitted f0, Q and
drive (no new coarse search). ``settings/resumed_from_plateau`` records where it resumed.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.ika import HotPlate, HotPlateError
from drivers.zurich import SweepResult, SweepSettings
from labgyro import __version__
from labgyro.analysis import ResonanceFit, ThermalResult, analyze_thermal, fit_resonance
from labgyro.catalog import DeviceSpec
from labgyro.core import InstrumentError, InterlockError, StationConfigError
from labgyro.run import (
    DataStream,
    Field,
    Result,
    Resume,
    Run,
    RunFile,
    Suspender,
)
from labgyro.station import Station
from procedures._registry import param
from procedures.blocks import (
    SWEEP_FIELDS,
    Probe,
    Progress,
    dc_bias_probe,
    edge_background,
    mech_freq,
    search_range_hz,
)

__all__ = [
    "DEFAULT_PLATEAUS_C",
    "PlateauNotReachedError",
    "ThermalConfig",
    "ThermalOutcome",
    "analyze_thermal_run",
    "run_thermal",
]

#: The thesis plateaus (Table 6.4), °C.
DEFAULT_PLATEAUS_C: tuple[float, ...] = (22, 30, 40, 50, 60, 70, 80, 90, 100, 110)

#: HF2TA current gains tried (decades, V/A), largest first.
_GAINS_V_PER_A = (1e8, 1e7, 1e6, 1e5, 1e4, 1e3, 1e2)
#: HF2 input range of the sweeps, V (the instrument's largest).
_INPUT_RANGE_V = 2.0
#: Largest predicted |demodulator output| allowed, as a fraction of the input range.
_INPUT_HEADROOM = 0.6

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
    Field("sim_f0_hz", "Hz", long_name="simulator truth: natural frequency (NaN on a real bench)"),
    Field("sim_q", "1", long_name="simulator truth: Q"),
    Field("sim_temp_c", "degC", long_name="simulator truth: die temperature"),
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


class PlateauNotReachedError(InstrumentError):
    """The plate did not reach a plateau's setpoint within the timeout."""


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
    vdc_fraction : float
        DC bias as a fraction of the catalog pull-in voltage.
    motion_gap_fraction, max_vac_pk_v : float
        Target motion at resonance (fraction of the gap) that sets the AC drive, and its cap.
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

    devices: tuple[str, ...] = field(
        default=("cantilever-1", "crab-leg-2"),
        metadata=param(
            "--device",
            "",
            "catalog device id, once or twice (default: cantilever-1 and crab-leg-2)",
            append=True,
        ),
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
    poll_s: float = field(
        default=10.0, metadata=param("--poll-s", "s", "plate poll (and log) period")
    )
    vdc_fraction: float = field(
        default=0.25,
        metadata=param("--vdc-fraction", "", "DC bias as a fraction of the catalog pull-in"),
    )
    motion_gap_fraction: float = field(
        default=0.002,
        metadata=param(
            "--motion-gap-fraction",
            "",
            "target motion at resonance (fraction of the gap) that sets the AC drive",
        ),
    )
    max_vac_pk_v: float = field(
        default=0.1,
        metadata=param("--max-vac-pk", "V", "cap of the AC drive (V peak)", metavar="V"),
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
    points: int = field(default=121, metadata=param("--points", "", "points of the fine sweep"))
    span_linewidths: float = field(
        default=6.0, metadata=param("--span-linewidths", "", "fine sweep span in linewidths")
    )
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
    current_gain_v_per_a: float | None = field(
        default=None,
        metadata=param(
            "--current-gain",
            "V/A",
            "HF2TA gain (default: chosen from the predicted feedthrough)",
            metavar="V/A",
        ),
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
        if not 1 <= len(self.devices) <= 2:
            raise ValueError(
                f"the HF2 has two output/input pairs: give one or two devices, got "
                f"{list(self.devices)}"
            )
        if len(set(self.devices)) != len(self.devices):
            raise ValueError(f"a device is listed twice: {list(self.devices)}")
        if len(self.temps_c) < 1:
            raise ValueError("give at least one plateau temperature")
        for t in self.temps_c:
            if not math.isfinite(t):
                raise ValueError(f"plateau temperatures must be finite, got {t}")
        positive = {
            "dwell_s": self.dwell_s,
            "settle_interval_s": self.settle_interval_s,
            "settle_span_linewidths": self.settle_span_linewidths,
            "settle_avg_s": self.settle_avg_s,
            "reach_tol_c": self.reach_tol_c,
            "reach_timeout_s": self.reach_timeout_s,
            "poll_s": self.poll_s,
            "motion_gap_fraction": self.motion_gap_fraction,
            "max_vac_pk_v": self.max_vac_pk_v,
            "span_linewidths": self.span_linewidths,
            "avg_s": self.avg_s,
            "min_avg_s": self.min_avg_s,
            "max_avg_s": self.max_avg_s,
            "cool_timeout_s": self.cool_timeout_s,
            "settle_drift_ppm_per_min": self.settle_drift_ppm_per_min,
        }
        for key, val in positive.items():
            if key == "dwell_s" and val == 0:
                continue
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"{key} must be > 0, got {val}")
        if not 0 < self.vdc_fraction < 0.8:
            raise ValueError(f"vdc_fraction must be in (0, 0.8), got {self.vdc_fraction}")
        if self.motion_gap_fraction > 0.05:
            raise ValueError(
                f"motion_gap_fraction must be <= 0.05 (linear regime), got "
                f"{self.motion_gap_fraction}"
            )
        if self.f0_target_err_hz is not None and not self.f0_target_err_hz > 0:
            raise ValueError(f"f0_target_err_hz must be > 0, got {self.f0_target_err_hz}")
        if self.min_avg_s > self.max_avg_s:
            raise ValueError("min_avg_s must be <= max_avg_s")
        if self.points < 21 or self.settle_points < 11:
            raise ValueError("points must be >= 21 and settle_points >= 11")
        if self.settle_consecutive < 1:
            raise ValueError("settle_consecutive must be >= 1")
        if self.plate_band_c is not None:
            if not (math.isfinite(self.plate_band_c) and self.plate_band_c > 0):
                raise ValueError(f"plate_band_c must be > 0 or None, got {self.plate_band_c}")
            if self.plate_band_c < self.reach_tol_c:
                raise ValueError(
                    f"plate_band_c ({self.plate_band_c:g} °C) must be >= reach_tol_c "
                    f"({self.reach_tol_c:g} °C): a reached plateau would suspend at once"
                )
        if not (math.isfinite(self.plate_resume_after_s) and self.plate_resume_after_s >= 0):
            raise ValueError(f"plate_resume_after_s must be >= 0, got {self.plate_resume_after_s}")
        if not (
            math.isfinite(self.plate_suspend_timeout_s)
            and self.plate_suspend_timeout_s > self.plate_resume_after_s
        ):
            raise ValueError(
                f"plate_suspend_timeout_s ({self.plate_suspend_timeout_s}) must be finite and "
                f"above plate_resume_after_s ({self.plate_resume_after_s})"
            )
        if self.plate_sweep_retries < 0:
            raise ValueError("plate_sweep_retries must be >= 0")
        if self.q_state not in ("aged", "initial"):
            raise ValueError(f"q_state must be 'aged' or 'initial', got {self.q_state!r}")
        if self.temperature_source not in ("plate", "probe", "setpoint"):
            raise ValueError(
                "temperature_source must be 'plate', 'probe' or 'setpoint', got "
                f"{self.temperature_source!r}"
            )
        if self.current_gain_v_per_a is not None and not any(
            math.isclose(self.current_gain_v_per_a, g) for g in _GAINS_V_PER_A
        ):
            raise ValueError(
                f"current_gain_v_per_a must be a decade 1e2..1e8, got {self.current_gain_v_per_a}"
            )


@dataclass(frozen=True)
class ThermalOutcome:
    """What a thermal run produced.

    ``devices`` maps each device to its per-plateau arrays (``temp_c``, ``f0_hz``,
    ``f0_err_hz``, ``q``, ``q_err``, ``setpoint_c``, and ``sim_f0_hz``/``sim_q`` on the
    simulated bench) and its analysis (``tcf_ppm_per_c``, ``tcf_err_ppm_per_c``, ...).
    """

    path: Path
    devices: dict[str, dict[str, Any]]
    plateaus: list[dict[str, Any]]
    time_saved_s: float
    lab_time_s: float
    resumed_from: int = 0
    analyses: dict[str, ThermalResult] = field(default_factory=dict, repr=False)

    @property
    def results(self) -> dict[str, Any]:
        """Plain results: ``time_saved_s``, ``lab_time_s``, one entry per device and, with a
        single device, that device's keys at the top level too."""
        out: dict[str, Any] = {"time_saved_s": self.time_saved_s, "lab_time_s": self.lab_time_s}
        out.update(self.devices)
        if len(self.devices) == 1:
            out.update(next(iter(self.devices.values())))
        return out


# --------------------------------------------------------------------------------------
# Drive, detection and sweeps
# --------------------------------------------------------------------------------------


@dataclass
class _Die:
    """Per-device state during a run."""

    device: str
    spec: DeviceSpec
    probe: Probe
    vdc_v: float
    vac_pk_v: float
    q_guess: float
    f_guess_hz: float
    gain_v_per_a: float
    avg_s: float = 1.0
    transimpedance: float = 1.0
    located: bool = False
    stream: DataStream | None = None


def _catalog_q(spec: DeviceSpec, q_state: str) -> float:
    mode = spec.mode("drive")
    if q_state == "aged" and mode.has_aged_q:
        return float(mode.q_aged)
    return float(mode.q_initial)


def _vac_for_motion(spec: DeviceSpec, q: float, vdc_v: float, cfg: ThermalConfig) -> float:
    """AC amplitude (V peak) giving ``motion_gap_fraction`` at resonance, capped."""
    vpi = spec.pull_in_v
    vac = cfg.motion_gap_fraction * 27.0 * vpi**2 / (8.0 * q * abs(vdc_v))
    return float(min(vac, cfg.max_vac_pk_v))


def _motion_fraction(spec: DeviceSpec, q: float, vdc_v: float, vac_pk_v: float) -> float:
    return 8.0 * q * abs(vdc_v) * vac_pk_v / (27.0 * spec.pull_in_v**2)


def _choose_gain(spec: DeviceSpec, f_hz: float, vac_pk_v: float, given: float | None) -> float:
    if given is not None:
        return float(given)
    i_ft = 2 * math.pi * f_hz * spec.parasitic_capacitance_f * vac_pk_v / math.sqrt(2.0)
    for g in _GAINS_V_PER_A:
        if i_ft * g <= _INPUT_HEADROOM * _INPUT_RANGE_V:
            return g
    return _GAINS_V_PER_A[-1]


def _timing(f0_hz: float, q: float, avg_s: float) -> tuple[float, float, float, float]:
    """(tc_s, rate_hz, settle_s, avg_tc) of a sweep point averaging ``avg_s``.

    The filter time constant is a quarter of the mode's decay time, but not shorter than
    10 ms (the points are averaged over ``avg_s`` anyway: a longer filter costs no
    precision, and its lower sample rate, four samples per time constant, far fewer
    samples), nor longer than ``avg_s/10``; the point waits for the mechanical transient to
    decay to 1e-3 (the sweeper adds the filter's own settling, about 9 time constants).
    """
    tau = q / (math.pi * f0_hz)
    tc = min(1.0, avg_s / 10.0, max(1e-5, tau / 4.0, 0.01))
    rate = min(230e3, max(10.0, 4.0 / tc))
    return tc, rate, tau * math.log(1e3), avg_s / tc


def _configure_die(station: Station, die: _Die) -> None:
    """HF2TA gain and input range of a die's input (its drive is set by the sweeps)."""
    if station.hf2ta is not None:
        die.transimpedance = station.hf2ta.configure(
            die.probe.input, current_gain_v_per_a=die.gain_v_per_a
        ).transimpedance_v_per_a
    station.hf2.configure_input(die.probe.input, range_v=_INPUT_RANGE_V)


def _sweep(
    station: Station,
    die: _Die,
    center_hz: float,
    q: float,
    *,
    points: int,
    span_linewidths: float,
    avg_s: float,
) -> tuple[ResonanceFit, SweepResult]:
    """One sweep across the die's resonance (drive on) and its fit."""
    probe = die.probe
    lw = center_hz / q
    half = 0.5 * span_linewidths * lw
    tc, rate, settle, avg_tc = _timing(center_hz, q, avg_s)
    station.hf2.configure_demod(
        probe.demod, input=probe.input, osc=probe.osc, tc_s=tc, rate_hz=rate, order=probe.order
    )
    lo = max(1.0, center_hz - half)
    station.hf2.set_oscillator(probe.osc, lo)
    station.clock.sleep(settle + 10 * tc)
    res = station.hf2.sweep_multi(
        SweepSettings(
            lo,
            center_hz + half,
            points,
            demod=probe.demod,
            osc=probe.osc,
            settle_s=settle,
            settle_inaccuracy=1e-3,
            avg_samples=8,
            avg_tc=avg_tc,
        )
    )[probe.demod][0]
    try:
        fit = fit_resonance(mech_freq(res, probe), res.z_v)
    except ValueError as exc:
        raise ValueError(
            f"{die.device}: no resonance found around {center_hz:.1f} Hz ({exc}); check the "
            "wiring, the drive (vdc_fraction, motion_gap_fraction) or q_state"
        ) from exc
    return fit, res


def _drive_on(station: Station, die: _Die) -> None:
    station.hf2.set_oscillator(die.probe.osc, die.f_guess_hz)
    station.set_drive(die.device, vdc_v=die.vdc_v, vac_pk_v=die.vac_pk_v)


def _drive_off(station: Station, die: _Die) -> None:
    station.hf2.configure_output(die.probe.output, amplitude_vpk=0.0, offset_v=0.0, on=False)


def _coarse(station: Station, die: _Die) -> float:
    """Locate the resonance over the catalog's sweep range (drive on); returns the peak."""
    mode = die.spec.mode("drive")
    lo, hi = search_range_hz(die.spec.sweep_hz, mode.f0_hz, die.q_guess)
    lw = 0.5 * (lo + hi) / die.q_guess
    n = int(min(2000, max(41, math.ceil((hi - lo) / (lw / 2)))))
    tau = die.q_guess / (math.pi * 0.5 * (lo + hi))
    # not below 1 ms: a broad (aged) mode's τ/4 of tens of µs gives averaging windows of a
    # few samples; at half a linewidth per point the search needs no fast filter
    tc = min(1.0, max(1e-3, tau / 4.0))
    rate = min(230e3, max(10.0, 4.0 / tc))
    p = die.probe
    station.hf2.configure_demod(
        p.demod, input=p.input, osc=p.osc, tc_s=tc, rate_hz=rate, order=p.order
    )
    station.hf2.set_oscillator(p.osc, lo)
    station.clock.sleep(3 * tau + 10 * tc)
    res = station.hf2.sweep_multi(
        SweepSettings(
            lo,
            hi,
            n,
            demod=p.demod,
            osc=p.osc,
            settle_s=3 * tau,
            settle_inaccuracy=0.05,
            avg_samples=4,
            avg_tc=2.0,
        )
    )[p.demod][0]
    f = mech_freq(res, p)
    motional = np.abs(res.z_v - edge_background(f, res.z_v))
    return float(f[int(np.argmax(motional))])


def _measure(
    station: Station, die: _Die, cfg: ThermalConfig, plateau: int
) -> tuple[ResonanceFit, dict[str, Any] | None]:
    """Sweep and fit one die at the present plateau (its drive on only meanwhile)."""
    _drive_on(station, die)
    try:
        if not die.located:
            die.f_guess_hz = _coarse(station, die)
        if cfg.watchdog_s is not None:  # the plate hears nothing during a sweep
            die.avg_s = min(die.avg_s, 0.5 * cfg.watchdog_s / cfg.points)
        fit: ResonanceFit | None = None
        res: SweepResult | None = None
        center, q = die.f_guess_hz, die.q_guess
        for _ in range(3):
            fit, res = _sweep(
                station,
                die,
                center,
                q,
                points=cfg.points,
                span_linewidths=cfg.span_linewidths,
                avg_s=die.avg_s,
            )
            motion = _motion_fraction(die.spec, fit.q, die.vdc_v, die.vac_pk_v)
            lw_ratio = (fit.f0_hz / fit.q) / (center / q)
            recentre = abs(fit.f0_hz - center) > 0.1 * cfg.span_linewidths * center / q
            too_much = motion > 2 * cfg.motion_gap_fraction
            if too_much:  # a higher Q than assumed: lower the drive before going on
                die.vac_pk_v = _vac_for_motion(die.spec, fit.q, die.vdc_v, cfg)
                station.set_drive(die.device, vdc_v=die.vdc_v, vac_pk_v=die.vac_pk_v)
            center, q = fit.f0_hz, fit.q
            if not (too_much or recentre or not 0.5 < lw_ratio < 2.0):
                break
        assert fit is not None and res is not None
        die.located = True
        die.f_guess_hz, die.q_guess = fit.f0_hz, fit.q
        if cfg.f0_target_err_hz is not None and fit.f0_err_hz > 0:
            scale = (fit.f0_err_hz / cfg.f0_target_err_hz) ** 2
            die.avg_s = float(np.clip(die.avg_s * scale, cfg.min_avg_s, cfg.max_avg_s))
        truth = station.simulation_truth(die.device)
        if die.stream is not None:
            n = len(res.grid_hz)
            die.stream.append(
                frequency=mech_freq(res, die.probe),
                r=res.r_v,
                x=res.x_v,
                y=res.y_v,
                phase=res.phase_rad,
                x_std=res.x_std_v,
                y_std=res.y_std_v,
                count=res.count,
                plateau=np.full(n, plateau),
            )
        return fit, truth
    finally:
        _drive_off(station, die)


def _quick_estimate(station: Station, die: _Die, cfg: ThermalConfig) -> ResonanceFit:
    _drive_on(station, die)
    try:
        if not die.located:
            die.f_guess_hz = _coarse(station, die)
            die.located = True
        fit, _ = _sweep(
            station,
            die,
            die.f_guess_hz,
            die.q_guess,
            points=cfg.settle_points,
            span_linewidths=cfg.settle_span_linewidths,
            avg_s=cfg.settle_avg_s,
        )
        return fit
    finally:
        _drive_off(station, die)


# --------------------------------------------------------------------------------------
# Plate
# --------------------------------------------------------------------------------------


class _PlateLog:
    """Plate readings: logged to the run, kept for the plateau's means."""

    def __init__(self, run: Run, plate: HotPlate, has_probe: bool = True) -> None:
        self.run = run
        self.plate = plate
        self.has_probe = has_probe
        self.plate_c: list[float] = []
        self.probe_c: list[float] = []
        self._fresh: float | None = None

    def latest(self) -> float:
        """The last reading if none was asked for since, else a new one (the suspender)."""
        temp = self.read() if self._fresh is None else self._fresh
        self._fresh = None
        return temp

    def read(self, *, keep: bool = False) -> float:
        temp = self.plate.plate_temp_c()
        self._fresh = temp
        self.run.log("plate_temp", temp, units="degC", long_name="plate sensor (IN_PV_2)")
        if keep:
            self.plate_c.append(temp)
            if self.has_probe:
                try:
                    probe = self.plate.probe_temp_c()
                except HotPlateError:
                    self.has_probe = False  # no probe plugged in: stop asking
                else:
                    self.probe_c.append(probe)
                    self.run.log("probe_temp", probe, units="degC", long_name="probe (IN_PV_1)")
        return temp

    def reset(self) -> None:
        self.plate_c.clear()
        self.probe_c.clear()


def _wait_reach(run: Run, log: _PlateLog, setpoint: float, cfg: ThermalConfig, where: str) -> float:
    """Poll until the plate is within tolerance; the time it took (clock s)."""
    clock = run.clock
    t0 = clock.now()
    history: list[tuple[float, float]] = []
    while True:
        run.checkpoint(where)
        temp = log.read()
        now = clock.now()
        history.append((now, temp))
        if abs(temp - setpoint) <= cfg.reach_tol_c:
            return now - t0
        if now - t0 >= cfg.reach_timeout_s:
            recent = [(t, v) for t, v in history if t >= now - 300.0]
            rate = (
                (recent[-1][1] - recent[0][1]) / (recent[-1][0] - recent[0][0]) * 60.0
                if len(recent) > 1 and recent[-1][0] > recent[0][0]
                else math.nan
            )
            dial = ""
            with contextlib.suppress(HotPlateError):
                dial = f", safety dial {log.plate.safety_temp_c():g} °C (IN_SP_3)"
            raise PlateauNotReachedError(
                log.plate.name,
                f"plateau {setpoint:g} °C",
                f"not reached within {cfg.reach_timeout_s:g} s: plate at {temp:.1f} °C "
                f"(tolerance ±{cfg.reach_tol_c:g} °C), changing {rate:+.2f} °C/min over the "
                f"last 5 min{dial}; check the heater, the safety dial and reach_timeout_s",
            )
        clock.sleep(cfg.poll_s)


#: Name of the plate suspender.
PLATE_SUSPENDER = "plate temperature"


def _plate_suspender(log: _PlateLog, setpoint: float, cfg: ThermalConfig) -> Suspender:
    """Holds while the plate is within ``plate_band_c`` of the plateau's setpoint."""
    band = float(cfg.plate_band_c or 0.0)

    def condition() -> tuple[bool, Any, str]:
        temp = log.latest()
        dev = temp - setpoint
        text = (
            f"{log.plate.name}: plate at {temp:.2f} °C, {dev:+.2f} °C from the {setpoint:g} °C "
            f"plateau (band ±{band:g} °C)"
        )
        return bool(abs(dev) <= band), temp, text

    return Suspender(
        PLATE_SUSPENDER,
        condition,
        timeout_s=cfg.plate_suspend_timeout_s,
        resume_after_s=cfg.plate_resume_after_s,
        poll_s=cfg.poll_s,
    )


def _dwell(run: Run, log: _PlateLog, duration_s: float, poll_s: float, where: str) -> float:
    """Dwell ``duration_s`` polling the plate; time suspended does not count (returned)."""
    clock = run.clock
    end = clock.now() + duration_s
    suspended = 0.0
    while end - clock.now() > 1e-9:
        t, n = clock.now(), len(run.suspensions)
        run.checkpoint(where)
        if len(run.suspensions) > n:
            waited = clock.now() - t
            suspended += waited
            end += waited
        clock.sleep(min(poll_s, end - clock.now()))
        log.read()
    return suspended


def _settle(
    run: Run,
    station: Station,
    log: _PlateLog,
    dies: Sequence[_Die],
    cfg: ThermalConfig,
    plateau: int,
    stream: DataStream,
    where: str,
) -> float:
    """Dwell until every die's drift is below threshold (at most ``dwell_s``); the dwell."""
    clock = run.clock
    t0 = clock.now()
    last: dict[str, tuple[float, float, float]] = {}
    streak = 0
    while True:
        t, n = clock.now(), len(run.suspensions)
        run.checkpoint(where)
        if len(run.suspensions) > n:  # suspended: not dwell; the drift estimates start again
            t0 += clock.now() - t
            last.clear()
            streak = 0
        settled_all = True
        for die in dies:
            fit = _quick_estimate(station, die, cfg)
            now = clock.now()
            drift = drift_err = math.nan
            if die.device in last:
                f_prev, e_prev, t_prev = last[die.device]
                minutes = max((now - t_prev) / 60.0, 1e-9)
                drift = (fit.f0_hz - f_prev) / f_prev * 1e6 / minutes
                drift_err = math.hypot(fit.f0_err_hz, e_prev) / f_prev * 1e6 / minutes
                limit = max(cfg.settle_drift_ppm_per_min, 3.0 * drift_err)
                settled_all = settled_all and abs(drift) <= limit
            else:
                settled_all = False
            last[die.device] = (fit.f0_hz, fit.f0_err_hz, now)
            die.f_guess_hz = fit.f0_hz
            stream.append(
                plateau=plateau,
                device=die.device,
                time=run.elapsed_s(),
                f0_hz=fit.f0_hz,
                f0_err_hz=fit.f0_err_hz,
                drift_ppm_per_min=drift,
                drift_err_ppm_per_min=drift_err,
            )
        streak = streak + 1 if settled_all else 0
        elapsed = clock.now() - t0
        if streak >= cfg.settle_consecutive or elapsed >= cfg.dwell_s:
            return min(elapsed, cfg.dwell_s)
        suspended = _dwell(
            run, log, min(cfg.settle_interval_s, cfg.dwell_s - elapsed), cfg.poll_s, where
        )
        if suspended > 0:
            t0 += suspended
            last.clear()
            streak = 0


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


def _copy_previous(
    run: Run, previous: Resume, streams: dict[str, DataStream]
) -> list[dict[str, Any]]:
    """Write the completed plateaus' rows, sweeps, estimates, logs and suspensions into the
    new file; returns the completed plateaus' rows (times as in the earlier file).

    Times (the ``time`` columns, the logs) are shifted so that the earlier sessions end
    1 s before this one starts: the time axes stay monotonic, earlier sessions negative.
    """
    n_done = previous.n_done
    done = previous.column("plateaus", "plateau", int) < n_done
    times = previous.column("plateaus", "time")
    previous.set_cutoff(float(np.max(times[done])) if done.any() else 0.0)
    for name, stream in streams.items():
        table = previous.file.data.get(name)
        if not table or "plateau" not in table:
            continue
        previous.copy_rows(stream, np.asarray(table["plateau"], dtype=int) < n_done)
    if done.any():
        previous.copy_logs(run)
        previous.copy_suspensions(run)
    return previous.rows("plateaus", _PLATEAU_FIELDS, done)


# --------------------------------------------------------------------------------------
# The procedure
# --------------------------------------------------------------------------------------


def _validate(station: Station, cfg: ThermalConfig) -> HotPlate:
    """Every check that needs no instrument: plate present, setpoints, wiring, drives."""
    plate = station.plate
    if plate is None:
        raise StationConfigError(
            station.source,
            "instruments.hotplate",
            "the thermal protocol needs a hot plate (section instruments.hotplate)",
        )
    for t in cfg.temps_c:
        plate.check_setpoint_c(t)  # InterlockError above max_temp_c, ValueError if not whole
    hp = station.config.instruments.hotplate
    if hp is not None and hp.safe_temp_c > plate.max_temp_c:
        raise InterlockError(f"safe_temp_c {hp.safe_temp_c} above max_temp_c")
    if cfg.watchdog_s is not None and not 20 <= cfg.watchdog_s <= 1500:
        raise ValueError(f"watchdog_s must be 20..1500 s, got {cfg.watchdog_s}")
    for d in cfg.devices:
        station.wiring(d)
    return plate


def _make_dies(station: Station, cfg: ThermalConfig) -> list[_Die]:
    dies = []
    for d in cfg.devices:
        spec = station.device_spec(d)
        q = _catalog_q(spec, cfg.q_state)
        vdc = cfg.vdc_fraction * spec.pull_in_v
        vac = _vac_for_motion(spec, q, vdc, cfg)
        probe = dc_bias_probe(station, d, "bottom", vdc_v=vdc, vac_pk_v=vac)  # interlock
        f0 = spec.mode("drive").f0_hz
        gain = _choose_gain(spec, f0, vac, cfg.current_gain_v_per_a)
        dies.append(_Die(d, spec, probe, vdc, vac, q, f0, gain, avg_s=cfg.avg_s))
    outputs = [die.probe.output for die in dies]
    inputs = [die.probe.input for die in dies]
    if len(set(outputs)) != len(outputs) or len(set(inputs)) != len(inputs):
        raise StationConfigError(
            station.source, "wiring", f"the devices {list(cfg.devices)} share an HF2 output/input"
        )
    return dies


def _plate_temp(rows: dict[str, list[float]], setpoint: float, src: str) -> float:
    vals = rows.get(src, [])
    if src == "setpoint" or not vals:
        return float(setpoint)
    return float(np.mean(vals))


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
    plate = _validate(station, cfg)
    dies = _make_dies(station, cfg)
    out_path = Path(out_path)
    report = progress or (lambda frac, msg: None)
    previous: Resume | None = None
    n_done = 0
    if resume:
        previous = _open_previous(out_path, cfg)
        n_done = previous.n_done
        overwrite = True
    # the dial (IN_SP_3) is a query: read once before anything is written
    dial = plate.safety_temp_c()
    top = max(cfg.temps_c)
    if top > dial:
        raise InterlockError(
            f"{plate.name}: plateau {top:g} °C is above the plate's safety temperature "
            f"({dial:g} °C, IN_SP_3); nothing was sent"
        )
    if previous is not None:
        previous.backup()  # FILE.h5.orig, kept until the resumed run completes
    hp = station.config.instruments.hotplate
    safe_temp = hp.safe_temp_c if hp is not None else 30.0
    settings = {
        **asdict(cfg),
        "devices": list(cfg.devices),
        "temps_c": list(cfg.temps_c),
        "watchdog_s": cfg.watchdog_s if cfg.watchdog_s is not None else 0,
        "current_gain_v_per_a": cfg.current_gain_v_per_a or 0.0,
        "max_temp_c": plate.max_temp_c,
        "safe_temp_c": safe_temp,
        "resumed_from_plateau": n_done,
        "drive": {
            d.device: {"vdc_v": d.vdc_v, "vac_pk_v": d.vac_pk_v, "gain_v_per_a": d.gain_v_per_a}
            for d in dies
        },
    }
    sample = {
        "name": "+".join(cfg.devices),
        "devices": {d.device: d.spec.summary() for d in dies},
    }
    lab0 = station.clock.now()
    rows_out: list[dict[str, Any]] = []
    time_saved = 0.0
    sweeps_redone = 0
    completed = False
    run = Run(
        out_path,
        procedure="thermal",
        station=station,
        clock=station.clock,
        sample=sample,
        settings=settings,
        program_version=__version__,
        overwrite=overwrite,
    )
    for subscriber in station.run_subscribers:
        run.subscribe(subscriber)
    with run:
        table = run.create_data(
            "plateaus", _PLATEAU_FIELDS, signal="f0_hz", axes=["temp_c"], title="f0 per plateau"
        )
        settle_stream = run.create_data(
            "settling", _SETTLE_FIELDS, signal="f0_hz", axes=["time"], title="settling estimates"
        )
        streams: dict[str, DataStream] = {"plateaus": table, "settling": settle_stream}
        for die in dies:
            die.stream = run.create_data(
                f"sweep_{die.device}",
                _SWEEP_PLATEAU_FIELDS,
                signal="r",
                axes=["frequency"],
                title=f"{die.device}: resonance sweeps, all plateaus",
            )
            streams[f"sweep_{die.device}"] = die.stream
        if previous is not None:
            rows_out = _copy_previous(run, previous, streams)
            for die in dies:
                mine = [r for r in rows_out if r["device"] == die.device]
                if mine:
                    die.located = True
                    die.f_guess_hz, die.q_guess = mine[-1]["f0_hz"], mine[-1]["q"]
                    die.vac_pk_v = float(mine[-1]["vac_pk_v"])
            time_saved = float(sum(r["time_saved_s"] for r in rows_out) / max(1, len(dies)))
        log = _PlateLog(run, plate)
        try:
            plate.reset()  # known state: heater off, watchdog off, a latched ER 2 cleared
            if cfg.watchdog_s is not None:
                plate.set_watchdog(int(cfg.watchdog_s))
            for die in dies:
                _configure_die(station, die)
            n = len(cfg.temps_c)
            prev_t = cfg.temps_c[n_done - 1] if n_done else None
            for i in range(n_done, n):
                setpoint = cfg.temps_c[i]
                direction = 1 if prev_t is None or setpoint >= prev_t else -1
                prev_t = setpoint
                where = f"plateau {i + 1}/{n} ({setpoint:g} °C)"
                report(i / n, f"{where}: heating")
                run.checkpoint(where)
                plate.heat_to(setpoint)
                reach = _wait_reach(run, log, setpoint, cfg, where)
                watch = cfg.plate_band_c is not None
                if watch:  # from here until the sweeps are done the plate must stay in band
                    run.add_suspender(_plate_suspender(log, setpoint, cfg))
                try:
                    report((i + 0.3) / n, f"{where}: reached in {reach:.0f} s, dwelling")
                    if cfg.settle and cfg.dwell_s > 0:
                        dwell = _settle(run, station, log, dies, cfg, i, settle_stream, where)
                    else:
                        _dwell(run, log, cfg.dwell_s, cfg.poll_s, where)
                        dwell = cfg.dwell_s
                    saved = cfg.dwell_s - dwell
                    time_saved += saved
                    report((i + 0.6) / n, f"{where}: sweeping ({saved:.0f} s of dwell saved)")
                    attempt = 0
                    while True:
                        run.checkpoint(where)  # in band before the first sweep
                        before = len(run.suspensions)
                        log.reset()
                        log.read(keep=True)
                        fits = []
                        for k, die in enumerate(dies):
                            if k:
                                run.checkpoint(where)
                            fit, truth = _measure(station, die, cfg, i)
                            log.read(keep=True)
                            fits.append((die, fit, truth, run.elapsed_s()))
                        run.checkpoint(where)  # an excursion during the last sweep
                        if len(run.suspensions) == before or attempt >= cfg.plate_sweep_retries:
                            break
                        attempt += 1
                        sweeps_redone += 1
                        report(
                            (i + 0.6) / n,
                            f"{where}: the plate left its band during the sweeps; sweeping "
                            f"again ({attempt}/{cfg.plate_sweep_retries})",
                        )
                finally:
                    if watch:
                        with contextlib.suppress(KeyError, RuntimeError):
                            run.remove_suspender(PLATE_SUSPENDER)
                temps = {"plate": log.plate_c, "probe": log.probe_c}
                plate_mean = float(np.mean(log.plate_c))
                probe_mean = float(np.mean(log.probe_c)) if log.probe_c else math.nan
                temp = _plate_temp(temps, setpoint, cfg.temperature_source)
                for die, fit, truth, t_end in fits:
                    row = {
                        "plateau": i,
                        "device": die.device,
                        "direction": direction,
                        "setpoint_c": setpoint,
                        "temp_c": temp,
                        "plate_c": plate_mean,
                        "probe_c": probe_mean,
                        "f0_hz": fit.f0_hz,
                        "f0_err_hz": fit.f0_err_hz,
                        "q": fit.q,
                        "q_err": fit.q_err,
                        "vdc_v": die.vdc_v,
                        "vac_pk_v": die.vac_pk_v,
                        "reach_s": reach,
                        "dwell_s": dwell,
                        "time_saved_s": saved,
                        "time": t_end,
                        "sim_f0_hz": truth["f0_hz"] if truth else math.nan,
                        "sim_q": truth["q"] if truth else math.nan,
                        "sim_temp_c": truth["temp_c"] if truth else math.nan,
                    }
                    table.append(**row)
                    rows_out.append(row)
                summary = ", ".join(
                    f"{d.device} f0 {f.f0_hz:.3f} Hz Q {f.q:.1f}" for d, f, *_ in fits
                )
                report((i + 1) / n, f"{where}: {summary}")
            devices_out, analyses = _analyze_rows(rows_out, cfg.devices)
            run.write_results(_results(devices_out, time_saved))
            suspended = [x.duration_s for x in run.suspensions if math.isfinite(x.end_s)]
            run.write_results(
                {
                    "suspensions": Result(len(run.suspensions), None),
                    "suspended_s": Result(float(sum(suspended)), "s"),
                    "sweeps_redone": Result(sweeps_redone, None),
                }
            )
            completed = True
        except HotPlateError as exc:
            run.write_results({"plate_fault": Result(f"{type(exc).__name__}: {exc}", None)})
            raise
        finally:
            _heater_off(run, plate)
        if completed and cfg.cool_down:
            report(1.0, f"heater off; cooling below {safe_temp:g} °C")
            _cool(run, log, safe_temp, cfg)
    if previous is not None:
        previous.finish()
    return ThermalOutcome(
        path=out_path,
        devices=devices_out,
        plateaus=rows_out,
        time_saved_s=time_saved,
        lab_time_s=station.clock.now() - lab0,
        resumed_from=n_done,
        analyses=analyses,
    )


def _heater_off(run: Run, plate: HotPlate) -> None:
    """STOP_1 on every exit path (the run's safe state repeats it); never raises."""
    try:
        plate.safe_state()
    except Exception as exc:
        with contextlib.suppress(Exception):
            run.write_results({"heater_off_error": Result(f"{type(exc).__name__}: {exc}", None)})
    with contextlib.suppress(Exception):
        plate.reset()  # disarm the watchdog (it would latch ER 2 after the run)


def _cool(run: Run, log: _PlateLog, safe_temp: float, cfg: ThermalConfig) -> None:
    clock = run.clock
    t0 = clock.now()
    temp = math.nan
    with contextlib.suppress(HotPlateError):
        while True:
            temp = log.read()
            if temp <= safe_temp or clock.now() - t0 >= cfg.cool_timeout_s:
                break
            clock.sleep(max(cfg.poll_s, 30.0))
    run.write_results(
        {
            "final_plate_temp_c": Result(temp, "degC"),
            "cool_down_s": Result(clock.now() - t0, "s"),
            "cooled": Result(bool(temp <= safe_temp), None),
        }
    )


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
        sim = [float(r["sim_f0_hz"]) for r in mine]
        if sim and all(math.isfinite(v) for v in sim):
            arrays["sim_f0_hz"] = sim
            arrays["sim_q"] = [float(r["sim_q"]) for r in mine]
            arrays["sim_temp_c"] = [float(r["sim_temp_c"]) for r in mine]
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
    rows = []
    for k in range(len(table["f0_hz"])):
        row: dict[str, Any] = {}
        for f in _PLATEAU_FIELDS:
            v = table[f.name][k]
            row[f.name] = str(v) if f.dtype == "str" else (int(v) if f.dtype == "i8" else float(v))
        rows.append(row)
    devices = list(dict.fromkeys(r["device"] for r in rows))
    out, _ = _analyze_rows(rows, devices)
    return {"devices": out, "plateaus_done": len({r["plateau"] for r in rows})}
