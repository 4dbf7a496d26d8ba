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
    "MODE_ELECTRODES",
    "ORBITS",
    "SWEEP_FIELDS",
    "CircularDrive",
    "CircularDriveError",
    "Lock",
    "LockGuard",
    "Probe",
    "Progress",
    "TrackedMode",
    "append_sweep",
    "balance_ratio",
    "capacitance_from_1w",
    "check_suspend_settings",
    "circular_probes",
    "circular_results",
    "coarse_search",
    "configure_detection",
    "dc_bias_probe",
    "edge_background",
    "fine_sweep",
    "fit_results",
    "gap_fraction_3w",
    "locate",
    "locate_mode",
    "lock_circular",
    "lock_mode",
    "loop_settle_s",
    "mean_complex",
    "mech_freq",
    "open_run",
    "plain_results",
    "search_range_hz",
    "start_agc",
    "sweep_stream",
    "timing",
    "wiring_probe",
]
