"""Rate table: cyclic rate steps, tracked frequencies per step, scale factor and nonlinearity.

The die sits on the rate table (the station's Soloist, ``station.table``). At rest, the drive
mode (and with ``dual`` the sense mode) is located, locked and held at constant amplitude
exactly as :func:`procedures.run_track` does. Then, for each rate of the list (default: 0, up
to +1500 °/s in 250 °/s steps, back down to 0, down to −1500 °/s, back to 0):

1. the table is commanded to the rate (FREERUN at the configured ramp rate);
2. the velocity feedback must come within ``velocity_tol_dps`` of the rate and stay there
   ``hold_s`` (bounded by ``table_timeout_s``);
3. the PLL(s) settle for ``settle_s`` (default: ``settle_taus`` × the slowest of the PLL's
   closed-loop time constant 1/(2π BW), the mode's decay time Q/(πf) and the amplitude
   loop's time constant); through the ramp and the settle the table's velocity feedback
   and fault word are read every ``poll_s`` (a fault is seen within one poll) and their
   rows appended together, each with its time, at most ``hf2_poll_s`` after their poll
   (any error appends them first);
4. the tracked frequencies are recorded for ``dwell_s``: the HF2's stream is read every
   ``hf2_poll_s`` (default the larger of 1 s and ``poll_s``), with its lock and input
   overload state; the table's velocity feedback and fault word are read every ``poll_s``
   between and at those reads (its fault watch and its rows keep the table's cadence; the
   rows of the polls between two reads are appended with the read's own, each with its
   time; the stream keeps every sample between two reads: only the host's read is less
   often).

Series (one time base: seconds since the run started):

``/entry/rate_table`` (NXdata)
    Every PLL sample of the dwells: tracked frequency, detector amplitude, lock flag (and
    the sense mode's with ``dual``), commanded rate and step index.
``/entry/table`` (NXdata)
    Every poll of the table (ramps, settles, dwells, return to rest): velocity feedback,
    commanded rate, step index and phase (0 ramp, 1 settle, 2 dwell, 3 return to rest).
``/entry/steps`` (NXdata)
    One row per step: commanded rate, pass direction (+1 up, −1 down), per-step mean, std
    and standard error of each tracked frequency (and of the split), mean and std of the
    velocity feedback, lock fraction (the simulated bench records its own truth beside
    it, in ``/entry/sim_truth``).
``/entry/analysis`` (NXdata)
    Per step: the residuals of the straight-line fits (drive, sense, split) and of the
    split model.

The analysis is :func:`labgyro.analysis.analyze_rate_table` on the step means, weighted by
their standard errors (the loop correlates samples over 1/(2π BW): π·BW·dwell independent
ones per step).

At the end the table goes back to rest and is disabled. On every other exit path
(exception, table fault, dropped link, Ctrl-C) the station is put in its safe state at once —
table decelerated to rest and disabled, HF2 outputs off, PLLs and PIDs off — what happened is
written to the file (``failure_*`` and ``table_fault*`` results), and the run ends
``failed`` (``aborted`` for Ctrl-C) with a message naming the step. Every rate and the ramp
rate are checked against the station's table limits before any instrument is touched.

Suspenders (``suspend``, the default; :class:`procedures.LockGuard`, as the zero-rate
recording): every dwell poll of the HF2 (``hf2_poll_s``) is written, then a checkpoint
evaluates each PLL's lock and the HF2 input overload (the driver's own overload error is off
meanwhile). A poll that ended unlocked or clipping is kept in ``/entry/rate_table`` flagged
(``locked`` 0, ``overload`` 1) but out of the step's statistics; the run waits (the table
keeps its rate), relocking an unlocked PLL every ``relock_interval_s`` from its locating
fit, until the conditions have held for ``resume_after_s`` (default ``settle_s``), then the
dwell goes on until it holds ``dwell_s`` of good polls. A condition out of band for
``suspend_timeout_s`` fails the run (:class:`~labgyro.run.SuspendTimeout`, status
``failed``, safe state as above). Each suspension is a row of ``/entry/suspensions``; per
step, ``flagged_s`` and ``unlocked_s``.

Resume: ``resume=True`` with ``out_path`` an earlier rate-table run file that did not
complete (status ``running`` — killed —, ``failed`` or ``aborted``), of the same device,
rate list, ``dual`` and biases, continues from the first step missing from its ``steps``
table *appending to the same file* (``Run(append=True)``): what the earlier sessions
recorded stays bit-identical (rows, ``t_start``/``t_end``, samples and table polls with
their time axes, locating sweeps — ``settings/resumed_sweep_rows`` of them come first in
``sweep`` —, logs, suspensions, ``start_time``); the new session's times go on 1 s after
the latest one. The PLL samples and table polls after the last completed dwell (the
interrupted step's) stay in place, flagged partial (``/entry/partial_rows``), and the step
is redone after them. A copy of the file is kept as ``FILE.h5.orig`` until the resumed run
completes. The loops are switched off and the
table brought to rest, the mode(s) located and locked again (a new locating sweep), and the
steps go on; the analysis uses every step, old and new. ``settings/resumed_from_step``
records where it resumed (0 for a fresh run).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.aerotech import Soloist, SoloistError
from labgyro.analysis import (
    LINEAR_LIMIT_PPM_FS,
    RateTableResult,
    ResonanceFit,
    analyze_rate_table,
    rate_table_warnings,
)
from labgyro.catalog import EPSILON_0_F_PER_M, DeviceSpec
from labgyro.run import (
    DataStream,
    Field,
    Result,
    Resume,
    Run,
)
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    ORBITS,
    PHASE_DWELL,
    PHASE_RAMP,
    PHASE_RETURN,
    PHASE_SETTLE,
    TABLE_FIELDS,
    CircularDrive,
    Lock,
    LockGuard,
    Probe,
    Progress,
    RateTableError,
    TableMotion,
    TablePlan,
    TrackedMode,
    TrackedRecording,
    check_suspend_settings,
    check_table_idle,
    circular_probes,
    circular_results,
    comb_3w_drive,
    configure_detection,
    cyclic_rates,
    dc_bias_probe,
    default_bias_v,
    feedthrough_input_range_v,
    locate,
    lock_circular,
    lock_mode,
    loop_settle_s,
    open_run,
    pass_directions,
    plan_table,
    start_agc,
    sweep_stream,
    table_fault_results,
    table_safe_state,
    warning_results,
)

__all__ = [
    "DEFAULT_RATES_DPS",
    "RateTableConfig",
    "RateTableError",
    "RateTableOutcome",
    "cyclic_rates",
    "operating_biases",
    "run_rate_table",
]


#: 0, +250 … +1500, +1250 … 0, −250 … −1500, −1250 … 0 (°/s): 25 steps.
DEFAULT_RATES_DPS: tuple[float, ...] = cyclic_rates(250.0, 1500.0)

_SAMPLE_FIELDS = [
    Field("time", "s", long_name="time since the run started"),
    Field("frequency", "Hz", long_name="tracked drive-mode frequency (PLL 0 oscillator)"),
    Field("amplitude", "V", long_name="drive detector magnitude R (rms)"),
    Field("locked", "1", dtype="i1", long_name="PLL 0 lock flag at the sample's poll"),
]
_SAMPLE_SENSE_FIELDS = [
    Field("frequency_sense", "Hz", long_name="tracked sense-mode frequency (PLL 1 oscillator)"),
    Field("amplitude_sense", "V", long_name="sense detector magnitude R (rms)"),
    Field("locked_sense", "1", dtype="i1", long_name="PLL 1 lock flag at the sample's poll"),
]
_SAMPLE_TAIL_FIELDS = [
    Field("overload", "1", dtype="i1", long_name="HF2 input overload flag at the sample's poll"),
    Field("rate_cmd", "deg/s", long_name="commanded table rate"),
    Field("step", "1", dtype="i4", long_name="step index"),
]
#: column suffix of each tracked mode (drive, sense)
_SUFFIXES = ("", "_sense")


def _step_fields(dual: bool) -> list[Field]:
    out = [
        Field("rate", "deg/s", long_name="commanded rate"),
        Field("direction", "1", dtype="i1", long_name="pass: +1 up, -1 down"),
        Field("frequency", "Hz", long_name="mean tracked drive-mode frequency"),
        Field("frequency_std", "Hz", long_name="std of the drive-mode samples"),
        Field("frequency_err", "Hz", long_name="standard error of the mean"),
    ]
    if dual:
        out += [
            Field("frequency_sense", "Hz", long_name="mean tracked sense-mode frequency"),
            Field("frequency_sense_std", "Hz", long_name="std of the sense-mode samples"),
            Field("frequency_sense_err", "Hz", long_name="standard error of the mean"),
            Field("split", "Hz", long_name="mean of f_sense - f_drive"),
            Field("split_err", "Hz", long_name="standard error of the split mean"),
        ]
    out += [
        Field("velocity", "deg/s", long_name="mean table velocity feedback over the dwell"),
        Field("velocity_std", "deg/s", long_name="std of the velocity feedback"),
        Field("locked_fraction", "1", long_name="fraction of the dwell with every PLL locked"),
        Field("unlocked_s", "s", long_name="dwell polls with a PLL unlocked"),
        Field("flagged_s", "s", long_name="dwell polls left out: a PLL unlocked or an overload"),
        Field("samples", "1", dtype="i8", long_name="PLL samples averaged"),
        Field("t_start", "s", long_name="dwell start since the run started"),
        Field("t_end", "s", long_name="dwell end since the run started"),
    ]
    return out


@dataclass(frozen=True)
class RateTableConfig:
    """Settings of a rate-table run (voltages at the die, rates in °/s).

    Parameters
    ----------
    device : str
        Catalog id of the die on the table.
    rates_dps : sequence of float
        The steps, in order (default :data:`DEFAULT_RATES_DPS`); at least 3 distinct rates.
    dwell_s : float
        Recording time per step (station-clock seconds).
    bandwidth_hz : float
        Designed PLL bandwidth.
    dual : bool
        Track the sense mode too (PLL 1 on the sidewall electrode; the device must have a
        ``sense_output``): gives the split and its model (angular gain, mismatch).
    accel_dps2 : float or None
        Table ramp rate (default: the station's ``accel_dps2``); <= ``max_accel_dps2``.
    velocity_tol_dps, hold_s, table_timeout_s
        Table settle: |velocity − rate| <= tol for ``hold_s``; bounded by
        ``table_timeout_s`` (default 1.5 × |Δrate| / accel + 5 s).
    settle_s, settle_taus
        PLL settle after the table settled; default ``settle_taus`` × the slowest loop time
        constant (see the module docstring).
    vdc_v, drive_vpp, sense_vdc_v, range_linewidths, lock_timeout_s, current_gain_v_per_a,
    agc
        As :class:`procedures.TrackConfig`.
    poll_s : float
        Poll period of the table in ramps, settles and dwells: its fault watch (a fault is
        seen within one poll) and its rows (those of a step's ramp, settle and dwell held
        and appended together, each at most ``hf2_poll_s`` after its poll).
    hf2_poll_s : float or None
        A dwell's HF2 read period: the stream, the lock flags and the input overload are
        read every ``hf2_poll_s`` (a lost lock or a clipping input is seen within it, as in
        the zero-rate record's 1 s), the table every ``poll_s`` meanwhile. Default (None):
        the larger of 1 s and ``poll_s``; it must be >= ``poll_s``. Also the longest a
        table row is held before its append.
    min_rate_for_pct_dps : float
        ``nonlinearity_pct_output`` uses steps with |rate| above this (zero rate excluded).
    drive : {"linear", "circular"}
        ``linear`` (default): DC bias + AC on the bottom electrode (and the sidewall with
        ``dual``), 1ω detection, as :func:`procedures.run_track`. ``circular``: pure AC at
        f0/2 on both electrodes from one oscillator (HF2 MF option), 45° apart, amplitudes
        balanced by measurement, 3ω detection; PLL 1 tracks the one circular mode of
        ``orbit``, whose frequency moves by ``k·Ω/360`` (matched modes only; no AGC, no
        ``dual``). See :mod:`procedures.blocks` (circular drive).
    circular_vpk : float
        Circular drive: AC amplitude on the bottom electrode (V peak at the die); the side
        amplitude follows from the balance.
    orbit : {"ccw", "cw"}
        Circular drive: the sense of the orbit (the side's force 90° ahead or behind).
    suspend, suspend_timeout_s, resume_after_s, relock_interval_s
        Suspend the dwell while a PLL is unlocked or an input clips (module docs); resume
        once they have held ``resume_after_s`` (default ``settle_s``), relocking every
        ``relock_interval_s`` (default ``max(1 s, 20 / bandwidth_hz)``); fail after
        ``suspend_timeout_s``. Off: unlocked polls are recorded, flagged and averaged in,
        an overload fails the run at once (the driver's check).
    """

    device: str = shared(
        "--device",
        help="catalog device id (see 'labgyro devices'); required unless --resume",
        optional=True,
    )
    rates_dps: tuple[float, ...] = field(
        default=DEFAULT_RATES_DPS,
        metadata=param(
            "--rates",
            "deg/s",
            "the steps in °/s, in order (space or comma separated; default the cycle)",
            metavar="DPS",
        ),
    )
    dwell_s: float = field(
        default=2.0, metadata=param("--dwell-s", "s", "recording time per step (lab s)")
    )
    bandwidth_hz: float = shared("--bandwidth-hz", 10.0)
    dual: bool = shared("--dual", False)
    accel_dps2: float | None = field(
        default=None,
        metadata=param(
            "--accel-dps2", "deg/s^2", "table ramp rate (default the station's accel_dps2)"
        ),
    )
    velocity_tol_dps: float = field(
        default=0.5,
        metadata=param("--velocity-tol-dps", "deg/s", "table settle: velocity tolerance"),
    )
    hold_s: float = field(
        default=0.2,
        metadata=param("--hold-s", "s", "table settle: held within the tolerance this long"),
    )
    table_timeout_s: float | None = field(
        default=None,
        metadata=param(
            "--table-timeout-s", "s", "table settle bound (default 1.5 × |Δrate| / accel + 5 s)"
        ),
    )
    settle_s: float | None = field(
        default=None,
        metadata=param(
            "--settle-s",
            "s",
            "PLL settle after the table settled (default --settle-taus loop time constants)",
        ),
    )
    settle_taus: float = shared("--settle-taus", 5.0)
    vdc_v: float | None = shared("--vdc", None)
    drive_vpp: float = shared(
        "--drive-vpp", 0.01, help="linear drive: AC at the die (V peak-to-peak)"
    )
    sense_vdc_v: float | None = shared("--sense-vdc", None)
    range_linewidths: float = shared("--range-linewidths", 5.0)
    lock_timeout_s: float | None = shared("--lock-timeout-s", None)
    poll_s: float = shared(
        "--poll-s",
        0.5,
        help="poll period of the table in ramps, settles and dwells: its fault watch and its "
        "rows (a table fault is seen within one poll; a dwell's HF2 reads: --hf2-poll-s)",
    )
    hf2_poll_s: float | None = field(
        default=None,
        metadata=param(
            "--hf2-poll-s",
            "s",
            "a dwell's HF2 read period: the stream, the lock and the input overload are read "
            "this often (a lost lock or a clipping input is seen within it, as in the "
            "zero-rate record's 1 s), the table every --poll-s meanwhile; the stream keeps "
            "every sample (default: the larger of 1 s and --poll-s)",
        ),
    )
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    agc: bool = shared("--no-agc", True)
    min_rate_for_pct_dps: float = field(
        default=0.0,
        metadata=param(
            "--min-rate-for-pct-dps",
            "deg/s",
            "nonlinearity in % of output uses steps above this rate",
        ),
    )
    suspend: bool = shared("--no-suspend", True)
    suspend_timeout_s: float = shared("--suspend-timeout-s", 60.0)
    resume_after_s: float | None = shared("--resume-after-s", None)
    relock_interval_s: float | None = shared("--relock-interval-s", None)
    drive: str = field(
        default="linear",
        metadata=param(
            "--drive",
            "",
            "linear: DC bias + AC, 1ω; circular: pure AC at f0/2 on both electrodes 45° apart "
            "from one oscillator (HF2 MF option), 3ω detection, one circular mode tracked "
            "(matched modes)",
            choices=("linear", "circular"),
        ),
    )
    circular_vpk: float = field(
        default=0.8,
        metadata=param(
            "--circular-vpk",
            "V",
            "circular drive: AC amplitude on the bottom electrode (V peak at the die)",
            metavar="V",
        ),
    )
    orbit: str = field(
        default="ccw",
        metadata=param("--orbit", "", "circular drive: orbit sense", choices=("ccw", "cw")),
    )

    def __post_init__(self) -> None:
        if self.drive not in ("linear", "circular"):
            raise ValueError(f"drive must be 'linear' or 'circular', got {self.drive!r}")
        if self.orbit not in ORBITS:
            raise ValueError(f"orbit must be one of {sorted(ORBITS)}, got {self.orbit!r}")
        if not (math.isfinite(self.circular_vpk) and self.circular_vpk > 0):
            raise ValueError(f"circular_vpk must be finite and > 0, got {self.circular_vpk}")
        if self.drive == "circular" and self.dual:
            raise ValueError(
                "a circular drive tracks one orbit with one PLL: dual does not apply (use the "
                "other orbit in a second run for the other mode)"
            )
        check_suspend_settings(self.suspend_timeout_s, self.resume_after_s, self.relock_interval_s)
        rates = tuple(float(r) for r in self.rates_dps)
        object.__setattr__(self, "rates_dps", rates)
        if not rates or not all(math.isfinite(r) for r in rates):
            raise ValueError(f"rates_dps must be finite numbers, got {self.rates_dps}")
        if len(set(rates)) < 3:
            raise ValueError(
                f"a rate-table run needs >= 3 distinct rates (a line and its nonlinearity), "
                f"got {sorted(set(rates))}"
            )
        for label in ("dwell_s", "velocity_tol_dps", "poll_s", "settle_taus"):
            value = getattr(self, label)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be finite and > 0, got {value}")
        if self.hf2_poll_s is not None and not (
            math.isfinite(self.hf2_poll_s) and self.hf2_poll_s >= self.poll_s
        ):
            raise ValueError(
                f"hf2_poll_s must be finite and >= poll_s ({self.poll_s:g} s), "
                f"got {self.hf2_poll_s}"
            )
        if not (math.isfinite(self.hold_s) and self.hold_s >= 0):
            raise ValueError(f"hold_s must be finite and >= 0, got {self.hold_s}")
        for label in ("settle_s", "table_timeout_s"):
            value = getattr(self, label)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{label} must be finite and >= 0, got {value}")
        if not 0 < self.bandwidth_hz <= 100:
            raise ValueError(f"bandwidth_hz must be in (0, 100], got {self.bandwidth_hz}")
        if not self.range_linewidths > 0:
            raise ValueError("range_linewidths must be > 0")

    def directions(self) -> tuple[int, ...]:
        """Pass direction of each step: +1 reached from below (up), −1 from above (down).

        The first step counts as reached from rest (0 °/s); a repeated rate keeps the
        previous step's direction.
        """
        return pass_directions(self.rates_dps)

    def dwell_hf2_poll_s(self) -> float:
        """A dwell's HF2 read period: ``hf2_poll_s``, by default the larger of 1 s and
        ``poll_s``."""
        return max(1.0, self.poll_s) if self.hf2_poll_s is None else self.hf2_poll_s


@dataclass(frozen=True)
class RateTableOutcome:
    """The results, the per-step values, the analysis and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""
    rates_dps: np.ndarray
    f_drive_hz: np.ndarray
    f_drive_err_hz: np.ndarray
    analysis: RateTableResult
    f_sense_hz: np.ndarray | None = None
    resumed_from_step: int = 0


def operating_biases(station: Station, cfg: RateTableConfig) -> tuple[float, float]:
    """DC biases at the die of a run: (bottom electrode, sidewall electrode; 0 unless dual).

    Circular drive: ``vdc_v`` and ``sense_vdc_v`` are the tuning biases that matched the
    modes (``labgyro run match-modes``: ``tune_vdc_v`` on its ``tuned_electrode``), 0 when
    not given (pure AC). Linear drive: bottom ``vdc_v`` or 20 % of the catalog pull-in
    (``procedures.blocks.default_bias_v``: 60 % of the voltage limit on a comb);
    sidewall ``sense_vdc_v`` or 75 % of its interlock limit. With ``dual`` and defaults, the
    pair must leave the two biased modes at least :data:`MIN_BIASED_SPLIT_LINEWIDTHS` linewidths and
    :data:`MIN_BIASED_SPLIT_HZ` apart (:func:`biased_split_hz`): the largest sidewall
    fraction (75 % ... 40 %: below, its 1ω motional current drowns in the feedthrough) with
    the first bottom fraction of 20, 15, 10, 25, 30, 35 % that does. The cantilever keeps
    9 V / 27 V. On crab-leg-2, 3 V / 9 V put the sense mode 19 Hz (3.3 linewidths) below
    the biased drive mode: the drive mode's current beat in the sense PLL's detector and it
    never locked (issue 16); a weaker sidewall bias that avoids it leaves the sense mode's
    motional current at ~3 % of the feedthrough (no lock either), and 1.5 V / 9 V (84 Hz)
    still did not lock: the bottom bias goes up instead, 5.25 V / 9 V, 198 Hz apart.
    """
    spec = station.device_spec(cfg.device)
    if cfg.drive == "circular":
        # pure AC, plus the tuning bias of a mode-matching run (match-modes) if given
        return (
            0.0 if cfg.vdc_v is None else float(cfg.vdc_v),
            0.0 if cfg.sense_vdc_v is None else float(cfg.sense_vdc_v),
        )
    bottom_fracs = (0.2,) if cfg.vdc_v is not None else (0.2, 0.15, 0.1, 0.25, 0.3, 0.35)
    vdc = default_bias_v(spec, 0.2) if cfg.vdc_v is None else float(cfg.vdc_v)
    if not cfg.dual:
        return vdc, 0.0
    if cfg.sense_vdc_v is not None:
        return vdc, float(cfg.sense_vdc_v)
    lim = station.die_voltage_limit_v(cfg.device, "side")
    lw = spec.mode("sense").f0_hz / spec.mode("sense").q_initial
    need = max(MIN_BIASED_SPLIT_LINEWIDTHS * lw, MIN_BIASED_SPLIT_HZ)
    for side_frac in (0.75, 0.7, 0.65, 0.6, 0.55, 0.5, 0.45, 0.4):
        for bottom_frac in bottom_fracs:
            vb = bottom_frac * spec.pull_in_v if cfg.vdc_v is None else vdc
            if abs(biased_split_hz(spec, vb, side_frac * lim)) >= need:
                return vb, side_frac * lim
    return vdc, 0.75 * lim  # no pair keeps them apart: the old default (the lock may fail)


#: the biased modes of a dual run are kept at least this many (sense) linewidths apart ...
MIN_BIASED_SPLIT_LINEWIDTHS = 10.0
#: ... and this far (the other mode's current must fall well outside the PLL detector's
#: filter: 84 Hz on crab-leg-2 still kept its sense PLL from locking)
MIN_BIASED_SPLIT_HZ = 150.0


def linear_comb_3w(cfg: RateTableConfig) -> bool:
    """Whether a run may track a comb drive mode with the pure-AC 3ω scheme
    (``procedures.blocks.comb_3w_drive``): a linear single-mode run with no bias given."""
    return cfg.drive != "circular" and not cfg.dual and cfg.vdc_v is None


def biased_split_hz(spec: DeviceSpec, vdc_bottom_v: float, vdc_side_v: float) -> float:
    """``f_sense − f_drive`` under DC biases, small-deflection parallel-plate softening.

    ``f = f0 sqrt(1 − ε0 A V² / (k g³))`` per electrode (``A`` the effective bottom area or
    the sidewall's thickness × plate length, ``k = m ω0²``): an estimate for choosing a bias
    (the static deflection, ~5 % more softening at these biases, is neglected). A comb
    electrode does not soften its mode.
    """
    geo = spec.geometry
    gap, mass = geo["gap_m"], spec.modal_mass_kg

    def softened(mode: str, area_m2: float, v: float) -> float:
        f0 = spec.mode(mode).f0_hz
        if spec.electrode("bottom" if mode == "drive" else "side").is_comb:
            return f0
        k = mass * (2.0 * math.pi * f0) ** 2
        return f0 * math.sqrt(max(0.0, 1.0 - EPSILON_0_F_PER_M * area_m2 * v * v / (k * gap**3)))

    side_area = geo["thickness_m"] * geo["plate_length_m"]
    return softened("sense", side_area, vdc_side_v) - softened(
        "drive", spec.effective_electrode_area_m2, vdc_bottom_v
    )


# ---------------------------------------------------------------------------------- prepare
@dataclass(frozen=True)
class _Plan:
    """Everything checked before any instrument is touched."""

    spec: DeviceSpec
    table: TablePlan
    directions: tuple[int, ...]
    vdc_v: float
    vac_pk_v: float
    sense_vdc_v: float
    probe: Probe
    sense_probe: Probe | None
    circular: tuple[Probe, Probe] | None
    previous: Resume | None
    out_path: Path

    @property
    def rates_dps(self) -> tuple[float, ...]:
        return self.table.rates_dps

    @property
    def n_done(self) -> int:
        """Steps completed by the resumed run (0 for a fresh one)."""
        return self.previous.n_done if self.previous is not None else 0


def _prepare(station: Station, cfg: RateTableConfig, out_path: Path, resume: bool) -> _Plan:
    """Every check of ``run_rate_table`` (limits, biases, drives, the resumed file, the table
    not in fault), before any instrument is touched."""
    spec = station.device_spec(cfg.device)
    table = plan_table(station, cfg.rates_dps, cfg.accel_dps2)
    vdc, vdc_s = operating_biases(station, cfg)
    vac = cfg.drive_vpp / 2.0
    circular: tuple[Probe, Probe] | None = None
    comb3w = comb_3w_drive(station, cfg.device) if linear_comb_3w(cfg) else None
    if comb3w is not None:  # pure AC at f0/2 at the catalog's operating point, 3ω detection
        vdc, vac = 0.0, comb3w[0]
    if cfg.drive == "circular":
        vac = cfg.circular_vpk
        for electrode, bias in (("bottom", vdc), ("side", vdc_s)):
            station.check_drive(cfg.device, vdc_v=bias, vac_pk_v=vac, electrode=electrode)
        circular = circular_probes(station, cfg.device)
    if circular is not None:
        probe = circular[0]
    elif comb3w is not None:
        probe = comb3w[1]
    else:
        probe = dc_bias_probe(station, cfg.device, "bottom", vdc_v=vdc, vac_pk_v=vac)
    sense_probe: Probe | None = None
    if cfg.dual:
        sense_probe = dc_bias_probe(station, cfg.device, "side", vdc_v=vdc_s, vac_pk_v=vac)
    previous: Resume | None = None
    if resume:
        previous = _read_previous(out_path, cfg, table.rates_dps, vdc, vdc_s, vac)
    check_table_idle(table.table)
    return _Plan(
        spec, table, cfg.directions(), vdc, vac, vdc_s, probe, sense_probe, circular,
        previous, out_path,
    )  # fmt: skip


def _settings(cfg: RateTableConfig, plan: _Plan) -> dict[str, Any]:
    return {
        **asdict(cfg),
        "rates_dps": list(plan.rates_dps),
        "accel_dps2": plan.table.accel_dps2,
        "hf2_poll_s": cfg.dwell_hf2_poll_s(),
        "vdc_v": plan.vdc_v,
        "vac_pk_v": plan.vac_pk_v,
        "sense_vdc_v": plan.sense_vdc_v,
        "directions": list(plan.directions),
        "resumed_from_step": plan.n_done,
    }


@dataclass
class _State:
    """Where the run is (for the failure record) and the run's time origin."""

    t0: float
    step: int = -1
    rate_dps: float = 0.0
    phase: str = "locking the PLL(s) at rest"
    unlocked_s: float = 0.0


def run_rate_table(
    station: Station,
    cfg: RateTableConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
    resume: bool = False,
) -> RateTableOutcome:
    """Run the rate-table protocol of ``cfg`` on ``station`` and write ``out_path``.

    ``resume`` continues the unfinished run in ``out_path`` (module docs).

    Raises
    ------
    InterlockError
        A rate or the ramp rate exceeds the station's table limits, or a drive exceeds the
        die's limit: raised before any instrument is touched.
    StationConfigError
        No rate table on the station, or ``dual`` without a sidewall output; with
        ``resume``, a file of another procedure, device, rate list or bias, a completed run
        or one with every step done (before any instrument is touched).
    RateTableError
        The table failed mid-run (fault, dropped link, velocity not reached); the table was
        stopped and disabled, the drive turned off, the failure written to the file.
    SuspendTimeout
        A PLL stayed unlocked, or an input clipping, for ``suspend_timeout_s``; the station
        was made safe as for a table fault.
    """
    plan = _prepare(station, cfg, Path(out_path), resume)
    report = progress or (lambda frac, msg: None)
    settings = _settings(cfg, plan)
    _resume_backup(plan, settings)
    with open_run(
        station, "rate-table", cfg.device, settings, plan.out_path, overwrite, append=resume
    ) as run:
        st = _State(t0=station.clock.now() - run.elapsed_s())
        try:
            outcome = _execute(_Session(station, run, cfg, plan, st, report))
        except BaseException as exc:
            safe = _on_failure(station, run, plan.table.table, st, exc)
            if isinstance(exc, SoloistError):
                where = (
                    f"step {st.step + 1}/{len(plan.rates_dps)} ({st.rate_dps:+g} °/s), {st.phase}"
                    if st.step >= 0
                    else st.phase
                )
                raise RateTableError(plan.table.table.name, where, f"{exc}; {safe}") from exc
            raise
    _drop_backup(plan)
    return outcome


# ---------------------------------------------------------------------------------- execute
@dataclass(frozen=True)
class _Streams:
    """The run's data groups."""

    samples: DataStream
    table: DataStream
    steps: DataStream
    sweeps: dict[str, DataStream]


@dataclass(frozen=True)
class _Session:
    """A run in progress: the bench, the open file, its settings and plan, where it is."""

    station: Station
    run: Run
    cfg: RateTableConfig
    plan: _Plan
    st: _State
    report: Progress


@dataclass(frozen=True)
class _Tracking:
    """The locked mode(s) and what the steps need of them."""

    tracked: list[TrackedMode]
    agc: list[dict[str, float]]
    orbit: CircularDrive | None
    agc_on: bool
    settle_s: float
    guard: LockGuard | None

    @property
    def locks(self) -> list[Lock]:
        return [t.lock for t in self.tracked]


def _execute(s: _Session) -> RateTableOutcome:
    """Table enabled at rest, mode(s) locked, the steps, back to rest; the results."""
    station, run, cfg, plan, st = s.station, s.run, s.cfg, s.plan, s.st
    streams = _open_streams(run, plan)
    rows = _restore_previous(station, run, plan, streams)
    motion = TableMotion(
        station, plan.table.table, streams.table, t0_s=st.t0,
        velocity_tol_dps=cfg.velocity_tol_dps, hold_s=cfg.hold_s, poll_s=cfg.poll_s,
        max_hold_s=cfg.dwell_hf2_poll_s(),
    )  # fmt: skip
    _start_table(motion, plan, st)
    n = len(plan.rates_dps)
    if plan.previous is not None:
        s.report(0.0, f"resuming at step {plan.n_done + 1}/{n}: locking again at rest")
    trk = _lock(s, streams.sweeps)
    with trk.guard.installed(run) if trk.guard is not None else contextlib.nullcontext():
        for i in range(plan.n_done, n):
            rows.append(_step(s, trk, motion, streams, i))
    _return_to_rest(s, motion, trk)
    st.phase = "analysing"
    return _analyse(s, trk, rows)


def _open_streams(run: Run, plan: _Plan) -> _Streams:
    dual = plan.sense_probe is not None
    samples = run.create_data(
        "rate_table",
        _SAMPLE_FIELDS + (_SAMPLE_SENSE_FIELDS if dual else []) + _SAMPLE_TAIL_FIELDS,
        signal="frequency",
        axes=["time"],
        title="tracked frequencies during the dwells",
    )
    tbl = run.create_data(
        "table", TABLE_FIELDS, signal="velocity", axes=["time"], title="table feedback"
    )
    steps = run.create_data(
        "steps",
        _step_fields(dual),
        signal="frequency",
        axes=["rate"],
        title="per-step means",
    )
    sweeps = {"sweep": sweep_stream(run, "sweep", "locating sweep")}
    if dual or plan.circular is not None:
        sweeps["sweep_sense"] = sweep_stream(run, "sweep_sense", "locating sweep (sense mode)")
    if plan.circular is not None:
        sweeps["sweep_circular"] = sweep_stream(
            run, "sweep_circular", "locating sweep (circular orbit)"
        )
    return _Streams(samples, tbl, steps, sweeps)


def _start_table(motion: TableMotion, plan: _Plan, st: _State) -> None:
    """Ramp rate set, axis enabled, brought to rest if it was moving."""
    motion.enable(plan.table.accel_dps2)
    if not motion.at_rest():
        st.phase = "bringing the table to rest"
        motion.move(0.0, plan.table.rest_timeout_s(), PHASE_RETURN, -1)
        st.phase = "locking the PLL(s) at rest"


def _step(
    s: _Session, trk: _Tracking, motion: TableMotion, streams: _Streams, i: int
) -> dict[str, float]:
    """Step ``i``: ramp, table settle, PLL settle, dwell; its row written to ``steps``."""
    run, cfg, plan, st = s.run, s.cfg, s.plan, s.st
    rates = plan.rates_dps
    rate, n = rates[i], len(rates)
    if trk.guard is not None:  # the checkpoint's lock and overload flags: one HF2 round trip
        trk.guard.poll()  # (as a dwell's), not a read per PLL leaf and per input
    run.checkpoint(f"step {i + 1}/{n} ({rate:+g} °/s)")
    st.step, st.rate_dps = i, rate
    s.report(0.3 + 0.65 * i / n, f"step {i + 1}/{n}: {rate:+g} °/s")
    st.phase = "ramping the table"
    timeout = (
        cfg.table_timeout_s
        if cfg.table_timeout_s is not None
        else plan.table.ramp_timeout_s(motion.commanded_dps, rate)
    )
    # the ramp's and settle's rows held, appended at most hf2_poll_s after their polls (each
    # poll still reads the fault word): on the simulated bench an append is where the truth
    # recorder advances the HF2, so the ramp and settle advance it in a few pieces
    motion.move(rate, timeout, PHASE_RAMP, i, hold=True)
    st.phase = "settling the PLL(s)"
    motion.watch(trk.settle_s, PHASE_SETTLE, i, hold=True)
    st.phase = "recording the dwell"
    row = _dwell(s, trk, motion, streams.samples, i)
    row["rate"] = rate
    row["direction"] = plan.directions[i]
    n_eff = max(1.0, math.pi * trk.locks[0].design.bandwidth_hz * cfg.dwell_s)
    for key in ("frequency", "frequency_sense", "split"):
        if key in row:
            std = row.pop("_split_std") if key == "split" else row[f"{key}_std"]
            row[f"{key}_err"] = max(std, 1e-12) / math.sqrt(n_eff)
    streams.steps.append(**{k: np.atleast_1d(v) for k, v in row.items()})
    run.flush(force=True)  # a completed step is on disk: a resume starts after it
    return row


def _return_to_rest(s: _Session, motion: TableMotion, trk: _Tracking) -> None:
    """Table back to rest and disabled, loops off."""
    station, plan, st = s.station, s.plan, s.st
    st.step, st.rate_dps, st.phase = -1, 0.0, "returning the table to rest"
    s.report(0.96, "table back to rest")
    motion.move(0.0, plan.table.rest_timeout_s(), PHASE_RETURN, -1)
    plan.table.table.disable()
    for k, lk in enumerate(trk.locks):
        if trk.agc_on:
            station.hf2.loops.pid_off(k)
        station.hf2.loops.pll_off(lk.pll)


# ---------------------------------------------------------------------------------- locking
def _lock(s: _Session, sweeps: dict[str, DataStream]) -> _Tracking:
    """The mode(s) located and locked at rest (circular orbit, or linear with AGC); the loop
    settle time and the suspenders' guard."""
    station, cfg, plan, report = s.station, s.cfg, s.plan, s.report
    orbit: CircularDrive | None = None
    agc: list[dict[str, float]] = []
    if plan.circular is not None:
        tm, orbit = lock_circular(
            station, plan.spec, plan.circular[0], plan.circular[1],
            bottom_vpk=cfg.circular_vpk, orbit=cfg.orbit,
            bottom_vdc_v=plan.vdc_v, side_vdc_v=plan.sense_vdc_v,
            current_gain_v_per_a=cfg.current_gain_v_per_a, bandwidth_hz=cfg.bandwidth_hz,
            range_linewidths=cfg.range_linewidths, lock_timeout_s=cfg.lock_timeout_s,
            sweeps=sweeps, report=report,
        )  # fmt: skip
        tracked = [tm]
        report(
            0.3,
            f"locked on the {cfg.orbit} orbit at {orbit.f_lock_hz:.4f} Hz, the modes' centre "
            f"(the orbit's own 3ω fit: {orbit.f0_orbit_fit_hz:.4f} Hz): "
            f"BW {tm.lock.design.bandwidth_hz:g} Hz",
        )
    else:
        tracked, agc = _lock_linear(s, sweeps)
    d = tracked[0].lock.design
    agc_on = cfg.agc and plan.circular is None
    settle_s = loop_settle_s(d, agc_on, cfg.settle_taus) if cfg.settle_s is None else cfg.settle_s
    guard = _guard(station, cfg, plan.spec, tracked, settle_s) if cfg.suspend else None
    return _Tracking(tracked, agc, orbit, agc_on, settle_s, guard)


def _guard(
    station: Station,
    cfg: RateTableConfig,
    spec: DeviceSpec,
    tracked: list[TrackedMode],
    settle_s: float,
) -> LockGuard:
    return LockGuard(
        station,
        cfg.device,
        spec,
        tracked,
        bandwidth_hz=cfg.bandwidth_hz,
        range_linewidths=cfg.range_linewidths,
        lock_timeout_s=cfg.lock_timeout_s,
        timeout_s=cfg.suspend_timeout_s,
        resume_after_s=settle_s if cfg.resume_after_s is None else cfg.resume_after_s,
        poll_s=min(cfg.poll_s, 0.1),
        relock_interval_s=cfg.relock_interval_s,
    )


def _lock_linear(
    s: _Session, sweeps: dict[str, DataStream]
) -> tuple[list[TrackedMode], list[dict[str, float]]]:
    """Locate and lock the mode(s) at rest with AGC, in :func:`run_track`'s order."""
    station, cfg, plan, report = s.station, s.cfg, s.plan, s.report
    spec, probe, sense_probe = plan.spec, plan.probe, plan.sense_probe
    vdc, vac, vdc_s = plan.vdc_v, plan.vac_pk_v, plan.sense_vdc_v
    f_osc = spec.mode("drive").f0_hz / probe.divisor
    in_range = feedthrough_input_range_v(spec, vac, f_osc, cfg.current_gain_v_per_a)
    configure_detection(station, probe, cfg.current_gain_v_per_a, input_range_v=in_range)
    station.hf2.set_oscillator(probe.osc, f_osc)
    station.set_drive(cfg.device, vdc_v=vdc, vac_pk_v=vac)
    fit_sense: ResonanceFit | None = None
    if sense_probe is not None:
        # the sense mode first, with no loop running and the drive tone off
        report(0.0, "locating the sense mode")
        station.set_drive(cfg.device, vdc_v=vdc, vac_pk_v=0.0)
        station.hf2.set_oscillator(sense_probe.osc, spec.mode("sense").f0_hz)
        station.set_drive(cfg.device, vdc_v=vdc_s, vac_pk_v=vac, electrode="side")
        fit_sense = locate(station, sense_probe, spec, "sense", sweep=sweeps["sweep_sense"])
        station.hf2.set_oscillator(sense_probe.osc, fit_sense.f0_hz)
        station.set_drive(cfg.device, vdc_v=vdc_s, vac_pk_v=0.0, electrode="side")
        station.set_drive(cfg.device, vdc_v=vdc, vac_pk_v=vac)
    report(0.1, "locating the drive mode")
    fit = locate(station, probe, spec, "drive", sweep=sweeps["sweep"])
    kw: dict[str, Any] = {
        "bandwidth_hz": cfg.bandwidth_hz,
        "range_linewidths": cfg.range_linewidths,
        "lock_timeout_s": cfg.lock_timeout_s,
    }
    pid0 = 0 if cfg.agc else None
    tracked = [
        TrackedMode(
            lock_mode(station, probe, spec, "drive", fit=fit, **kw), fit, "drive", "bottom",
            vdc, vac, pid0,
        )
    ]  # fmt: skip
    if sense_probe is not None and fit_sense is not None:
        station.set_drive(cfg.device, vdc_v=vdc_s, vac_pk_v=vac, electrode="side")
        lk = lock_mode(station, sense_probe, spec, "sense", fit=fit_sense, **kw)
        tracked.append(
            TrackedMode(lk, fit_sense, "sense", "side", vdc_s, vac, 1 if cfg.agc else None)
        )
    agc: list[dict[str, float]] = []
    if cfg.agc:
        for k, t in enumerate(tracked):
            agc.append(start_agc(station, cfg.device, t.lock, t.electrode, vdc_v=t.vdc_v, pid=k))
    report(0.3, f"locked: BW {tracked[0].lock.design.bandwidth_hz:g} Hz")
    return tracked, agc


# ---------------------------------------------------------------------------------- dwell
def _dwell(
    s: _Session, trk: _Tracking, motion: TableMotion, samples: DataStream, step: int
) -> dict[str, float]:
    """Record ``dwell_s`` of the PLL detectors and the table; the step's statistics.

    The HF2 is read every ``hf2_poll_s`` and the table every ``poll_s`` between and after
    those reads (:meth:`TrackedRecording.record`'s ``between``): each HF2 chunk's samples
    are appended, then the table is polled and its row appended with those of the polls held
    since the last read (any error appends them first: a fault's rows are on file). With a
    guard, ``dwell_s`` of good chunks (every PLL locked, no input clipping): a flagged chunk
    is written but left out of the statistics, and the checkpoint after it suspends the run
    until the loops are back (or fails it).
    """
    station, cfg, st = s.station, s.cfg, s.st
    locks = trk.locks
    where = f"step {step + 1}/{len(s.plan.rates_dps)} ({st.rate_dps:+g} °/s), dwell"

    def flag_error(flagged_s: float) -> RateTableError:
        return RateTableError(
            station.hf2.name,
            where,
            f"{flagged_s:.3g} s of polls with a PLL unlocked or an input clipping "
            f"(more than suspend_timeout_s = {cfg.suspend_timeout_s:g} s) although "
            "every checkpoint found the loops in band: an intermittent lock or input",
        )

    with TrackedRecording(
        station, s.run, locks, trk.guard, duration_s=cfg.dwell_s,
        poll_s=cfg.dwell_hf2_poll_s(), suspend_timeout_s=cfg.suspend_timeout_s,
        flag_error=flag_error,
    ) as rec:  # fmt: skip
        good_f: list[list[np.ndarray]] = [[] for _ in locks]
        vel: list[float] = []

        def poll_table() -> None:  # between two HF2 reads: its row appended at the next
            vel.append(motion.poll(PHASE_DWELL, step, hold=True))

        try:
            while not rec.finished():
                chunk = rec.record(poll_table, cfg.poll_s)
                rec.account(chunk)
                m = chunk.size()
                if m > 0:
                    row = chunk.columns(locks, st.t0, _SUFFIXES)
                    if chunk.good:
                        for k, sfx in zip(range(len(locks)), _SUFFIXES, strict=False):
                            good_f[k].append(row["frequency" + sfx])
                    row["rate_cmd"] = np.full(m, st.rate_dps)
                    row["step"] = np.full(m, step, dtype=np.int32)
                    samples.append(**row)
                # at the HF2's read too (the chunk's samples first), appended with the held rows
                vel.append(motion.poll(PHASE_DWELL, step))
                rec.checkpoint(where)
        except BaseException:
            with contextlib.suppress(Exception):  # the dwell's error is the one to report
                motion.append_held()  # the table polls since the HF2's last read
            raise
    st.unlocked_s += rec.unlocked_s
    return _dwell_stats(rec, good_f, vel, st.t0)


def _dwell_stats(
    rec: TrackedRecording, good_f: list[list[np.ndarray]], vel: list[float], t0: float
) -> dict[str, float]:
    """Means and spreads of a dwell's good samples and of its velocity feedback."""
    fd = np.concatenate(good_f[0]) if good_f[0] else np.array([math.nan])
    out: dict[str, float] = {
        "frequency": float(np.mean(fd)),
        "frequency_std": float(np.std(fd)),
        "velocity": float(np.mean(vel)) if vel else math.nan,
        "velocity_std": float(np.std(vel)) if vel else math.nan,
        "locked_fraction": rec.locked_s / rec.total_s if rec.total_s > 0 else math.nan,
        "unlocked_s": rec.unlocked_s,
        "flagged_s": rec.flagged_s,
        "samples": int(fd.size),
        "t_start": rec.t_begin_s - t0,
        "t_end": rec.station.clock.now() - t0,
    }
    if len(good_f) == 2:
        fs = np.concatenate(good_f[1]) if good_f[1] else np.array([math.nan])
        split = fs - fd
        out.update(
            {
                "frequency_sense": float(np.mean(fs)),
                "frequency_sense_std": float(np.std(fs)),
                "split": float(np.mean(split)),
                "_split_std": float(np.std(split)),
            }
        )
    return out


# ---------------------------------------------------------------------------------- resume
def _read_previous(
    path: Path,
    cfg: RateTableConfig,
    rates: Sequence[float],
    vdc: float,
    vdc_s: float,
    vac: float,
) -> Resume:
    """The run in ``path`` if ``cfg`` can resume it (every check before any instrument)."""
    previous = Resume.open(path, "rate-table", unfinished=True)
    previous.check_setting("device", cfg.device)
    previous.check_setting("rates_dps", [float(r) for r in rates])
    previous.check_setting("dual", cfg.dual)
    for key, want in (("vdc_v", vdc), ("sense_vdc_v", vdc_s), ("vac_pk_v", vac)):
        previous.check_setting(key, want)
    done = [float(r) for r in previous.column("steps", "rate")]
    if done != [float(r) for r in rates[: len(done)]]:
        raise previous.refuse(f"its steps {done} do not follow its rate list {list(rates)}")
    previous.set_done(len(done), len(rates), "step")
    previous.require_data("rate_table", "table")
    return previous


def _flag_interrupted(previous: Resume, streams: _Streams) -> list[dict[str, float]]:
    """Flag the earlier sessions' samples and table polls after the last completed dwell
    partial (they stay in the file); the completed steps' rows, as the file has them.

    Nothing recorded is rewritten: the new samples follow on the same time axis.
    """
    n_done = previous.n_done
    t_end = previous.column("steps", "t_end")
    cutoff = float(t_end[n_done - 1]) if n_done else -math.inf
    why = f"recorded after the last completed step ({n_done}), redone after the resume"
    samples = streams.samples
    keep = np.asarray(samples.read("time"), dtype=float) <= cutoff
    samples.flag_partial(keep & (np.asarray(samples.read("step")) < n_done), why)
    streams.table.flag_partial(np.asarray(streams.table.read("time"), dtype=float) <= cutoff, why)
    return previous.rows("steps", streams.steps.fields, np.arange(n_done))


def _resume_backup(plan: _Plan, settings: dict[str, Any]) -> None:
    """Settings of a resumed run; the original kept as ``FILE.h5.orig`` until the resumed
    run completes (nothing for a fresh run)."""
    previous = plan.previous
    if previous is None:
        return
    settings["resumed_sweep_rows"] = previous.n_rows("sweep")
    settings["resumed_status"] = previous.status
    settings["resumed_abort_reason"] = previous.abort_reason
    previous.backup()


def _drop_backup(plan: _Plan) -> None:
    """The resumed run completed: its backup goes."""
    if plan.previous is not None:
        plan.previous.finish()


def _restore_previous(
    station: Station, run: Run, plan: _Plan, streams: _Streams
) -> list[dict[str, float]]:
    """A resumed run's completed steps (their rows returned, the interrupted step's samples
    flagged partial) and whatever the earlier session left running switched off (the table
    comes to rest next)."""
    previous = plan.previous
    if previous is None:
        return []
    rows = _flag_interrupted(previous, streams)
    run.flush(force=True)
    probes = [plan.probe] + ([plan.sense_probe] if plan.sense_probe is not None else [])
    for k, p in enumerate(probes):
        station.hf2.loops.pid_off(k)
        station.hf2.loops.pll_off(p.osc)
    return rows


# ---------------------------------------------------------------------------------- failure
def _on_failure(station: Station, run: Run, table: Soloist, st: _State, exc: BaseException) -> str:
    """Safe state at once, the failure written to the file; a sentence on the outcome.

    Never raises (but a second Ctrl-C): the run's own exit does the safe state again.
    """
    sentence, safe = table_safe_state(station, table)
    results: dict[str, Result] = {
        "failure": Result(f"{type(exc).__name__}: {exc}", None),
        "failure_step": Result(st.step, None),
        "failure_rate_dps": Result(st.rate_dps, "deg/s"),
        "failure_phase": Result(st.phase, None),
        "failure_time_s": Result(station.clock.now() - st.t0, "s"),
        **safe,
        **table_fault_results(exc),
    }
    with contextlib.suppress(Exception):  # the file may be what failed; the exit records it
        run.write_results(results)
    return sentence


# ---------------------------------------------------------------------------------- results
def _analyse(s: _Session, trk: _Tracking, rows: list[dict[str, float]]) -> RateTableOutcome:
    """The analysis of every step (old and new), the results written; the outcome."""
    run, cfg, plan, st = s.run, s.cfg, s.plan, s.st
    col = {k: np.array([r[k] for r in rows if k in r]) for k in rows[0]}
    res = analyze_rate_table(
        col["rate"],
        col["frequency"],
        col.get("frequency_sense"),
        f_drive_err_hz=col["frequency_err"],
        f_sense_err_hz=col.get("frequency_sense_err"),
        direction=col["direction"],
        min_rate_for_pct_dps=cfg.min_rate_for_pct_dps,
    )
    _write_analysis(run, res)
    n_done = plan.n_done
    unlocked_prev = float(np.nansum([r.get("unlocked_s", math.nan) for r in rows[:n_done]]))
    results = _results(res, trk.orbit)
    results.update(_run_results(cfg, trk, len(plan.rates_dps), st.unlocked_s + unlocked_prev))
    results["resumed_from_step"] = Result(n_done, None)
    results["suspensions"] = Result(len(run.suspensions), None)
    results["relocks"] = Result(trk.guard.relocks if trk.guard is not None else 0, None)
    warnings = _warnings(s, res, st.unlocked_s + unlocked_prev)
    results["linear_response"] = Result(
        res.drive.nonlinearity_ppm_fs <= LINEAR_LIMIT_PPM_FS, None
    )  # a linear scale factor describes the steps (else the warnings say what does)
    results.update(warning_results(warnings))
    run.write_results(results)
    s.report(
        1.0,
        f"scale factor {res.drive.scale_factor_hz_per_dps * 1e3:.4g} mHz/(°/s)"
        + (f" — {len(warnings)} warning(s)" if warnings else ""),
    )
    return RateTableOutcome(
        path=plan.out_path,
        results=run.results,
        rates_dps=col["rate"],
        f_drive_hz=col["frequency"],
        f_drive_err_hz=col["frequency_err"],
        analysis=res,
        f_sense_hz=col.get("frequency_sense"),
        resumed_from_step=n_done,
    )


def _warnings(s: _Session, res: RateTableResult, unlocked_s: float) -> list[str]:
    """The figures of ``res`` outside their validity (``analysis.rate_table_warnings``)."""
    spec = s.station.device_spec(s.cfg.device)
    mode = spec.mode("drive")
    gain = spec.gyro.get("angular_gain")
    return rate_table_warnings(
        res,
        drive=s.cfg.drive,
        linewidth_hz=mode.f0_hz / mode.q_initial,
        angular_gain=float(gain) if gain else None,
        unlocked_s=unlocked_s,
    )


def _write_analysis(run: Run, res: RateTableResult) -> None:
    fields = [
        Field("rate", "deg/s", long_name="commanded rate"),
        Field("residual", "Hz", long_name="drive: step mean - least-squares line"),
        Field("fit", "Hz", long_name="drive: least-squares line"),
    ]
    cols: dict[str, Any] = {
        "rate": res.rate_dps,
        "residual": res.drive.residuals_hz,
        "fit": [res.drive.bias_hz + res.drive.scale_factor_hz_per_dps * r for r in res.rate_dps],
    }
    if res.sense is not None and res.split is not None and res.split_model is not None:
        fields += [
            Field("residual_sense", "Hz", long_name="sense: step mean - line"),
            Field("residual_split", "Hz", long_name="split: step mean - line"),
            Field("split_model", "Hz", long_name="sqrt(df0^2 + (k rate/180)^2)"),
            Field("residual_split_model", "Hz", long_name="|split| - split model"),
        ]
        cols["residual_sense"] = res.sense.residuals_hz
        cols["residual_split"] = res.split.residuals_hz
        cols["split_model"] = res.split_model.model(np.array(res.rate_dps))
        cols["residual_split_model"] = res.split_model.residuals_hz
    data = run.create_data(
        "analysis", fields, signal="residual", axes=["rate"], title="rate-table residuals"
    )
    data.append(**{k: np.asarray(v, dtype=float) for k, v in cols.items()})


def _num(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _results(res: RateTableResult, orbit: CircularDrive | None) -> dict[str, Result]:
    """The analysis' results: the drive line, the angular gain, the sense line and split."""
    dr = res.drive
    out: dict[str, Result] = {
        "scale_factor_hz_per_dps": Result(
            dr.scale_factor_hz_per_dps, "Hz/(deg/s)", dr.scale_factor_err_hz_per_dps
        ),
        "bias_hz": Result(dr.bias_hz, "Hz", dr.bias_err_hz),
        "nonlinearity_ppm_fs": Result(dr.nonlinearity_ppm_fs, "ppm"),
        "nonlinearity_pct_output": Result(_num(dr.nonlinearity_pct_output), "%"),
        "asymmetry_ppm": Result(_num(dr.asymmetry_ppm), "ppm", _num(dr.asymmetry_err_ppm)),
        "hysteresis_hz": Result(_num(dr.hysteresis_hz), "Hz"),
        "hysteresis_pct_fs": Result(_num(dr.hysteresis_pct_fs), "%"),
        "shift_at_max_rate_hz": Result(dr.shift_at_max_rate_hz, "Hz", dr.shift_at_max_rate_err_hz),
        "residual_rms_hz": Result(dr.residual_rms_hz, "Hz"),
        "max_rate_dps": Result(res.max_rate_dps, "deg/s"),
        # the nonlinearity's budget: what the steps' own noise gives, and the line's fit
        "nonlinearity_noise_ppm_fs": Result(dr.noise_nonlinearity_ppm_fs, "ppm"),
        "line_chi2_reduced": Result(dr.chi2 / dr.dof if dr.dof > 0 else math.nan, None),
        "line_lack_of_fit": Result(dr.lack_of_fit, None),
        "line_excess_sigma_hz": Result(dr.excess_sigma_hz, "Hz"),
    }
    sm = res.split_model
    out["angular_gain"] = Result(
        _num(None if sm is None else sm.angular_gain),
        None,
        _num(None if sm is None else sm.angular_gain_err),
    )
    if orbit is not None:
        # one circular mode: f = f0 ± k·Ω/360, so k = 360·|K| (Ω in °/s)
        out["angular_gain"] = Result(
            360.0 * abs(dr.scale_factor_hz_per_dps), None, 360.0 * dr.scale_factor_err_hz_per_dps
        )
        out.update({k: Result(v, u) for k, (v, u) in circular_results(orbit).items()})
    out["mismatch_hz"] = Result(
        _num(None if sm is None else sm.mismatch_hz),
        "Hz",
        _num(None if sm is None else sm.mismatch_err_hz),
    )
    out.update(_sense_results(res))
    return out


def _sense_results(res: RateTableResult) -> dict[str, Result]:
    """The sense line and the split (``dual``); none otherwise."""
    se, sp, sm = res.sense, res.split, res.split_model
    if se is None or sp is None or sm is None:
        return {}
    return {
        "scale_factor_sense_hz_per_dps": Result(
            se.scale_factor_hz_per_dps, "Hz/(deg/s)", se.scale_factor_err_hz_per_dps
        ),
        "nonlinearity_sense_ppm_fs": Result(se.nonlinearity_ppm_fs, "ppm"),
        "shift_at_max_rate_sense_hz": Result(
            se.shift_at_max_rate_hz, "Hz", se.shift_at_max_rate_err_hz
        ),
        "split_scale_factor_hz_per_dps": Result(
            sp.scale_factor_hz_per_dps, "Hz/(deg/s)", sp.scale_factor_err_hz_per_dps
        ),
        "split_nonlinearity_ppm_fs": Result(sp.nonlinearity_ppm_fs, "ppm"),
        "split_at_max_rate_hz": Result(sm.split_at_max_rate_hz, "Hz"),
        "split_shift_at_max_rate_hz": Result(sm.shift_at_max_rate_hz, "Hz"),
        "split_model_chi2": Result(sm.chi2, None),
    }


def _run_results(
    cfg: RateTableConfig, trk: _Tracking, n_steps: int, unlocked_s: float
) -> dict[str, Result]:
    """How the run went: steps, times, the loops' design and lock, the AGC setpoints."""
    locks = trk.locks
    d = locks[0].design
    out = {
        "n_steps": Result(n_steps, None),
        "dwell_s": Result(cfg.dwell_s, "s"),
        "settle_s": Result(trk.settle_s, "s"),
        "dual": Result(cfg.dual, None),
        "locked": Result(unlocked_s == 0.0, None),
        "unlocked_s": Result(unlocked_s, "s"),
        "pll_bandwidth_hz": Result(d.bandwidth_hz, "Hz"),
        "phase_margin_deg": Result(d.phase_margin_deg, "deg"),
        "f0_sweep_hz": Result(locks[0].f0_sweep_hz, "Hz", locks[0].f0_sweep_err_hz),
        "agc": Result(cfg.agc and trk.orbit is None, None),
        "drive": Result(cfg.drive, None),
    }
    if len(locks) == 2:
        out["f0_sweep_sense_hz"] = Result(locks[1].f0_sweep_hz, "Hz", locks[1].f0_sweep_err_hz)
    for k, a in enumerate(trk.agc):
        sfx = "" if k == 0 else "_sense"
        out[f"agc_setpoint{sfx}_v"] = Result(a["setpoint_v"], "V")
    return out
