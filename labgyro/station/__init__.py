"""The station: what is on the bench, how it is linked and what it may do."""

from __future__ import annotations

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
from labgyro.station._station import Station

__all__ = [
    "HF2Config",
    "HotPlateConfig",
    "InstrumentsConfig",
    "LimitsConfig",
    "SoloistCommandsConfig",
    "SoloistConfig",
    "SpectrumAnalyzerConfig",
    "Station",
    "StationConfig",
    "TaborConfig",
    "WiringConfig",
    "dump_station_config",
    "instrument_sections",
    "load_station_config",
    "parse_station_config",
]
