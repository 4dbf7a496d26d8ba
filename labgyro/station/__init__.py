"""The station: what is on the bench, how it is linked and what it may do."""

from __future__ import annotations

from labgyro.station._bench_instruments import DriverInstrument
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
