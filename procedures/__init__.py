"""The thesis protocols, written against driver interfaces and :mod:`labgyro.run`."""

from procedures._characterize import CharacterizeConfig, CharacterizeOutcome, run_characterize

from procedures._ringdown import RingdownConfig, RingdownOutcome, analyze_ringdown, run_ringdown
from procedures._softening import (
    SofteningConfig,
    SofteningOutcome,
    analyze_softening,
    fit_softening,
    run_softening,
    softened_frequency_hz,
)
from procedures._sweep import SweepConfig, SweepOutcome, analyze_sweep, run_sweep
from procedures._three_omega import (
    ThreeOmegaConfig,
    ThreeOmegaOutcome,
    analyze_three_omega,
    run_three_omega,
)
from procedures._track import TrackConfig, TrackOutcome, run_track
from procedures._zero_rate import ZeroRateConfig, ZeroRateOutcome, run_zero_rate

__all__ = [
    "CharacterizeConfig",
    "CharacterizeOutcome",
    "RingdownConfig",
    "RingdownOutcome",
    "SofteningConfig",
    "SofteningOutcome",
    "SweepConfig",
    "SweepOutcome",
    "ThreeOmegaConfig",
    "ThreeOmegaOutcome",
    "TrackConfig",
    "TrackOutcome",
    "ZeroRateConfig",
    "ZeroRateOutcome",
    "analyze_ringdown",
    "analyze_softening",
    "analyze_sweep",
    "analyze_three_omega",
    "fit_softening",
    "run_characterize",
    "run_ringdown",
    "run_softening",
    "run_sweep",
    "run_three_omega",
    "run_track",
    "run_zero_rate",
    "softened_frequency_hz",
]
