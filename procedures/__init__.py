"""The thesis protocols, written against driver interfaces and :mod:`labgyro.run`.

Every procedure is declared once in the registry (:func:`registered_procedures`,
:func:`get_procedure`): its config (whose fields carry their command-line metadata),
run and analyze functions, instruments and result keys.

The names are resolved on first use (PEP 562 ``__getattr__``): importing the package imports
no protocol module, and ``get_procedure(name)`` imports only that procedure's (a report of
one run file needs no other). Type checkers see the eager imports below.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from procedures._registry import (
    ConfigParam,
    Param,
    ProcedureSpec,
    config_params,
    declare_procedure,
    get_procedure,
    param,
    register_procedure,
    registered_procedures,
    unregister_procedure,
)

if TYPE_CHECKING:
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

#: The module of each lazily resolved public name.
_LAZY: dict[str, str] = {
    "ALL_STEPS": "procedures._characterize",
    "CharacterizeConfig": "procedures._characterize",
    "CharacterizeOutcome": "procedures._characterize",
    "CircularDrive": "procedures.blocks",
    "CircularDriveError": "procedures.blocks",
    "DEFAULT_PLATEAUS_C": "procedures._thermal",
    "DEFAULT_RATES_DPS": "procedures._rate_table",
    "DEFAULT_STEPS": "procedures._characterize",
    "MatchModesConfig": "procedures._match_modes",
    "MatchModesOutcome": "procedures._match_modes",
    "PlateauNotReachedError": "procedures._thermal",
    "RateTableConfig": "procedures._rate_table",
    "RateTableError": "procedures._rate_table",
    "RateTableOutcome": "procedures._rate_table",
    "RingdownConfig": "procedures._ringdown",
    "RingdownOutcome": "procedures._ringdown",
    "SofteningConfig": "procedures._softening",
    "SofteningOutcome": "procedures._softening",
    "SpectrumConfig": "procedures._spectrum",
    "SpectrumOutcome": "procedures._spectrum",
    "SweepConfig": "procedures._sweep",
    "SweepOutcome": "procedures._sweep",
    "ThermalConfig": "procedures._thermal",
    "ThermalOutcome": "procedures._thermal",
    "ThreeOmegaConfig": "procedures._three_omega",
    "ThreeOmegaOutcome": "procedures._three_omega",
    "TrackConfig": "procedures._track",
    "TrackOutcome": "procedures._track",
    "ZeroRateConfig": "procedures._zero_rate",
    "ZeroRateOutcome": "procedures._zero_rate",
    "analyze_rate_table_run": "procedures._specs",
    "analyze_ringdown": "procedures._ringdown",
    "analyze_softening": "procedures._softening",
    "analyze_spectrum": "procedures._spectrum",
    "analyze_sweep": "procedures._sweep",
    "analyze_thermal_run": "procedures._thermal",
    "analyze_three_omega": "procedures._three_omega",
    "annotate_warnings": "procedures.blocks",
    "cyclic_rates": "procedures._rate_table",
    "fit_softening": "procedures._softening",
    "generic_warnings": "procedures.blocks",
    "operating_biases": "procedures._rate_table",
    "read_characterize_index": "procedures._characterize",
    "run_characterize": "procedures._characterize",
    "run_match_modes": "procedures._match_modes",
    "run_rate_table": "procedures._rate_table",
    "run_ringdown": "procedures._ringdown",
    "run_softening": "procedures._softening",
    "run_spectrum": "procedures._spectrum",
    "run_sweep": "procedures._sweep",
    "run_thermal": "procedures._thermal",
    "run_three_omega": "procedures._three_omega",
    "run_track": "procedures._track",
    "run_zero_rate": "procedures._zero_rate",
    "softened_frequency_hz": "procedures._softening",
    "thermal_warnings": "procedures._thermal",
    "warnings_list": "procedures.blocks",
}


def __getattr__(name: str) -> object:
    """Import the module of the public ``name`` on first use (PEP 562)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names (resolved or not)."""
    return sorted(__all__)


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
    "declare_procedure",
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
