"""Building blocks of the protocols: probes and sweeps, locate and lock, AGC, the circular
drive, recording.

Blocks take explicit arguments (a station, a probe, numbers), not a protocol's whole config;
protocol modules compose them and never import each other.
"""

from __future__ import annotations

from procedures.blocks._agc import (
    start_agc,
)
from procedures.blocks._circular import (
    ORBITS,
    CircularDrive,
    CircularDriveError,
    balance_ratio,
    circular_probes,
    circular_results,
    lock_circular,
)
from procedures.blocks._decay import (
    Decay,
    configure_decay_filter,
    gap_fraction_1w,
    record_free_decay,
)
from procedures.blocks._drive_amplitude import (
    DriveTarget,
    Search3w,
    read_3w,
    search_3w,
    working_amplitude,
)
from procedures.blocks._fine import (
    FineSweep,
    sweep_fit,
)
from procedures.blocks._harmonics import (
    LOAD_OHM,
    SPECTRUM_FIELDS,
    LineReading,
    LineZoom,
    ZoomSettings,
    append_trace,
    dbm_to_w,
    hf2_harmonic_readout,
    line_reading,
    measure_line,
    measure_overview,
    spectrum_analyzer,
    w_to_dbm,
)
from procedures.blocks._ladder import (
    DriveLadder,
)
from procedures.blocks._lock import (
    Lock,
    LockGuard,
    TrackedMode,
    check_suspend_settings,
    locate,
    lock_mode,
    loop_settle_s,
)
from procedures.blocks._probe import (
    MODE_ELECTRODES,
    SWEEP_FIELDS,
    Probe,
    capacitance_from_1w,
    configure_detection,
    dc_bias_probe,
    gap_fraction_3w,
    mech_freq,
    wiring_probe,
)
from procedures.blocks._progress import (
    progress_or_silent,
    scaled_progress,
)
from procedures.blocks._recording import (
    Progress,
    open_run,
    plain_results,
)
from procedures.blocks._sweeps import (
    append_sweep,
    coarse_search,
    edge_background,
    fine_sweep,
    fit_results,
    locate_mode,
    mean_complex,
    search_range_hz,
    sweep_stream,
    timing,
)

__all__ = [
    "LOAD_OHM",
    "MODE_ELECTRODES",
    "ORBITS",
    "SPECTRUM_FIELDS",
    "SWEEP_FIELDS",
    "CircularDrive",
    "CircularDriveError",
    "Decay",
    "DriveLadder",
    "DriveTarget",
    "FineSweep",
    "LineReading",
    "LineZoom",
    "Lock",
    "LockGuard",
    "Probe",
    "Progress",
    "Search3w",
    "TrackedMode",
    "ZoomSettings",
    "append_sweep",
    "append_trace",
    "balance_ratio",
    "capacitance_from_1w",
    "check_suspend_settings",
    "circular_probes",
    "circular_results",
    "coarse_search",
    "configure_decay_filter",
    "configure_detection",
    "dbm_to_w",
    "dc_bias_probe",
    "edge_background",
    "fine_sweep",
    "fit_results",
    "gap_fraction_1w",
    "gap_fraction_3w",
    "hf2_harmonic_readout",
    "line_reading",
    "locate",
    "locate_mode",
    "lock_circular",
    "lock_mode",
    "loop_settle_s",
    "mean_complex",
    "measure_line",
    "measure_overview",
    "mech_freq",
    "open_run",
    "plain_results",
    "progress_or_silent",
    "read_3w",
    "record_free_decay",
    "scaled_progress",
    "search_3w",
    "search_range_hz",
    "spectrum_analyzer",
    "start_agc",
    "sweep_fit",
    "sweep_stream",
    "timing",
    "w_to_dbm",
    "wiring_probe",
    "working_amplitude",
]
