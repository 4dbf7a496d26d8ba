"""The station: what is on the bench, how it is linked and what it may do."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from labgyro.station._bench_instruments import DriverInstrument
from labgyro.station._instruments import (
    Instrument,
    InstrumentKind,
    OpenContext,
    SafeStateError,
    instrument_kinds,
    register_instrument,
    unregister_instrument,
)
from labgyro.station._station import Station

if TYPE_CHECKING:
    from labgyro.station._config import (
        HF2Config,
        HotPlateConfig,
        InstrumentsConfig,
        LimitsConfig,
        SoloistCommandsConfig,
        SoloistConfig,
        SpectrumAnalyzerConfig,
        StationConfig,
        TaborConfig,
        WiringConfig,
        dump_station_config,
        instrument_sections,
        load_station_config,
        parse_station_config,
    )

#: The station-file schema (pydantic models), imported on first use: ``labgyro report`` and
#: other readers of run files import the station without ever reading a station file.
_CONFIG_NAMES = frozenset(
    {
        "HF2Config",
        "HotPlateConfig",
        "InstrumentsConfig",
        "LimitsConfig",
        "SoloistCommandsConfig",
        "SoloistConfig",
        "SpectrumAnalyzerConfig",
        "StationConfig",
        "TaborConfig",
        "WiringConfig",
        "dump_station_config",
        "instrument_sections",
        "load_station_config",
        "parse_station_config",
    }
)


def __getattr__(name: str) -> Any:
    if name in _CONFIG_NAMES:
        from labgyro.station import _config

        value = getattr(_config, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DriverInstrument",
    "HF2Config",
    "HotPlateConfig",
    "Instrument",
    "InstrumentKind",
    "InstrumentsConfig",
    "LimitsConfig",
    "OpenContext",
    "SafeStateError",
    "SoloistCommandsConfig",
    "SoloistConfig",
    "SpectrumAnalyzerConfig",
    "Station",
    "StationConfig",
    "TaborConfig",
    "WiringConfig",
    "dump_station_config",
    "instrument_kinds",
    "instrument_sections",
    "load_station_config",
    "parse_station_config",
    "register_instrument",
    "unregister_instrument",
]
