"""The bottom layer: time, errors, retries, strict JSON and progress, shared by every package.

Nothing here imports another labgyro package; everything above may import these names (and
only these: the ``_x`` modules are private).
"""

from __future__ import annotations

from labgyro.core._clock import Clock, SimClock, WallClock
from labgyro.core._errors import (
    InstrumentError,
    InterlockError,
    LabgyroError,
    StationConfigError,
)
from labgyro.core._json import dumps_strict, finite
from labgyro.core._progress import ProgressReporter, format_duration
from labgyro.core._retry import DEFAULT_RETRY_ON, retry

__all__ = [
    "DEFAULT_RETRY_ON",
    "Clock",
    "InstrumentError",
    "InterlockError",
    "LabgyroError",
    "ProgressReporter",
    "SimClock",
    "StationConfigError",
    "WallClock",
    "dumps_strict",
    "finite",
    "format_duration",
    "retry",
]
