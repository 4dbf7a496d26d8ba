"""The thesis protocols, written against driver interfaces and :mod:`labgyro.run`.

Every procedure is declared once in the registry (:func:`registered_procedures`,
:func:`get_procedure`): its config (whose fields carry their command-line metadata),
run and analyze functions, instruments and result keys.
"""

from procedures._characterize import (
    ALL_STEPS,
    DEFAULT_STEPS,
    CharacterizeConfig,
    CharacterizeOutcome,
    read_characterize_index,
    run_characterize,
)
from procedures._match_modes import MatchModesConfig, MatchModesOutcome, run_match_modes
from procedures._rate_table import (
    DEFAULT_RATES_DPS,
    RateTableConfig,
    RateTableError,
    RateTableOutcome,
    cyclic_rates,
    operating_biases,
    run_rate_table,
)
from procedures._registry import (
    ConfigParam,
    Param,
    ProcedureSpec,
    config_params,
    get_procedure,
    param,
    register_procedure,
    registered_procedures,
    unregister_procedure,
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
from procedures._specs import analyze_rate_table_run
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
    thermal_warnings,
)
from procedures._three_omega import (
    ThreeOmegaConfig,
    ThreeOmegaOutcome,
    analyze_three_omega,
    run_three_omega,
)
from procedures._track import TrackConfig, TrackOutcome, run_track
from procedures._zero_rate import ZeroRateConfig, ZeroRateOutcome, run_zero_rate
from procedures.blocks import (
    CircularDrive,
    CircularDriveError,
    annotate_warnings,
    generic_warnings,
    warnings_list,
)

__all__ = [
    "ALL_STEPS",
    "DEFAULT_PLATEAUS_C",
    "DEFAULT_RATES_DPS",
    "DEFAULT_STEPS",
    "CharacterizeConfig",
    "CharacterizeOutcome",
    "CircularDrive",
    "CircularDriveError",
    "ConfigParam",
    "MatchModesConfig",
    "MatchModesOutcome",
    "Param",
    "PlateauNotReachedError",
    "ProcedureSpec",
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
    "analyze_rate_table_run",
    "analyze_ringdown",
    "analyze_softening",
    "analyze_spectrum",
    "analyze_sweep",
    "analyze_thermal_run",
    "analyze_three_omega",
    "annotate_warnings",
    "config_params",
    "cyclic_rates",
    "fit_softening",
    "generic_warnings",
    "get_procedure",
    "operating_biases",
    "param",
    "read_characterize_index",
    "register_procedure",
    "registered_procedures",
    "run_characterize",
    "run_match_modes",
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
    "thermal_warnings",
    "unregister_procedure",
    "warnings_list",
]
