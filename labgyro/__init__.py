"""labgyro: characterization of FM MEMS gyroscopes on a real or a simulated bench."""

from labgyro.core import (
    Clock,
    InstrumentError,
    InterlockError,
    LabgyroError,
    SimClock,
    StationConfigError,
    WallClock,
)

__version__ = "0.1.0"

__all__ = [
    "Clock",
    "InstrumentError",
    "InterlockError",
    "LabgyroError",
    "SimClock",
    "StationConfigError",
    "WallClock",
    "__version__",
]
