"""The thesis protocols, written against driver interfaces and :mod:`labgyro.run`."""

from procedures._characterize import CharacterizeConfig, CharacterizeOutcome, run_characterize
from procedures._rate_table import (
    DEFAULT_RATES_DPS,
    RateTableConfig,
    RateTableError,
    RateTableOutcome,
    cyclic_rates,
    operating_biases,
    run_rate_table,
)
from procedures._ringdown import RingdownConfig, RingdownOutcome, analyze_ringdown, run_ringdown
from procedures._softening import (
    SofteningConfig,
    SofteningOutcome,
    analyze_softening,
    fit_softening,
    run_softening,
    softened_frequency_hz,
)
from procedures._spectrum import (
    SpectrumConfig,
    SpectrumOutcome,
    analyze_spectrum,
    run_spectrum,
)
from procedures._sweep import SweepConfig, SweepOutcome, analyze_sweep, run_sweep
from procedures._thermal import (
    DEFAULT_PLATEAUS_C,
    PlateauNotReachedError,
    ThermalConfig,
    ThermalOutcome,
    analyze_thermal_run,
    run_thermal,
)
from procedures._three_omega import (
    ThreeOmegaConfig,
    ThreeOmegaOutcome,
    analyze_three_omega,
    run_three_omega,
)
from procedures._track import TrackConfig, TrackOutcome, run_track
from procedures._zero_rate import ZeroRateConfig, ZeroRateOutcome, run_zero_rate
from procedures.blocks import CircularDrive, CircularDriveError

__all__ = [
    "DEFAULT_PLATEAUS_C",
    "DEFAULT_RATES_DPS",
    "CharacterizeConfig",
    "CharacterizeOutcome",
    "CircularDrive",
    "CircularDriveError",
    "PlateauNotReachedError",
    "RateTableConfig",
    "RateTableError",
    "RateTableOutcome",
    "RingdownConfig",
    "RingdownOutcome",
    "SofteningConfig",
    "SofteningOutcome",
    "SpectrumConfig",
    "SpectrumOutcome",
    "SweepConfig",
    "SweepOutcome",
    "ThermalConfig",
    "ThermalOutcome",
    "ThreeOmegaConfig",
    "ThreeOmegaOutcome",
    "TrackConfig",
    "TrackOutcome",
    "ZeroRateConfig",
    "ZeroRateOutcome",
    "analyze_ringdown",
    "analyze_softening",
    "analyze_spectrum",
    "analyze_sweep",
    "analyze_thermal_run",
    "analyze_three_omega",
    "cyclic_rates",
    "fit_softening",
    "operating_biases",
    "run_characterize",
    "run_rate_table",
    "run_ringdown",
    "run_softening",
    "run_spectrum",
    "run_sweep",
    "run_thermal",
    "run_three_omega",
    "run_track",
    "run_zero_rate",
    "softened_frequency_hz",
]
