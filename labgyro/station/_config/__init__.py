"""Station file: what is on the bench, how it is linked and what it may do.

A station file is a YAML document that describes one bench: the HF2LI lock-in (data
server host, port, serial, options, HF2TA), the optional Tabor 9400 high-voltage amplifier
after some HF2 outputs, which die sits on which HF2 output and input, and the limits that
protect the dies. It is validated in full, before anything connects to an instrument.

Every problem is reported through :class:`~labgyro.core.StationConfigError`, whose
message names the file, the dotted key path (``instruments.hf2li.port``,
``wiring[0].drive_output``) and the reason. When a file has several problems, a single
exception lists all of them, one per line; its ``key`` is the first problem's key.

YAML is read with :class:`yaml.SafeLoader` only (through a subclass that also rejects
duplicate keys and any tag other than the plain YAML types), so a station file can never
construct Python objects or run code.

Where each concern lives:

- ``_fields``: the strict field types and host / serial-URL checks every section uses;
- one module per instrument section: ``_hf2li`` (:class:`HF2Config`), ``_tabor``,
  ``_soloist``, ``_hotplate``, ``_spectrum_analyzer``;
- ``_schema``: :class:`StationConfig`, :class:`InstrumentsConfig` (which lists the
  instrument sections), wiring, limits and the cross-section checks;
- ``_messages``: validation, and pydantic's errors turned into one-line reasons;
- ``_yaml``: the safe YAML loader (:func:`load_station_config`) and the dumper.

Examples
--------
>>> cfg = parse_station_config(
...     {
...         "name": "lab-b203",
...         "instruments": {"hf2li": {"host": "192.168.1.20", "serial": "DEV1234"}},
...         "wiring": [{"device": "cantilever-1", "drive_output": 0, "sense_input": 0}],
...     }
... )
>>> cfg.instruments.hf2li.serial
'dev1234'
>>> cfg.limits.die_voltage_margin
0.8
"""

from labgyro.station._config._fields import HF2Channel, check_host
from labgyro.station._config._hf2li import HF2Config
from labgyro.station._config._hotplate import HotPlateConfig
from labgyro.station._config._messages import parse_station_config
from labgyro.station._config._schema import (
    InstrumentsConfig,
    LimitsConfig,
    StationConfig,
    WiringConfig,
    instrument_sections,
)
from labgyro.station._config._soloist import SoloistCommandsConfig, SoloistConfig
from labgyro.station._config._spectrum_analyzer import SpectrumAnalyzerConfig
from labgyro.station._config._tabor import TaborConfig
from labgyro.station._config._yaml import dump_station_config, load_station_config

__all__ = [
    "HF2Channel",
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
    "check_host",
    "dump_station_config",
    "instrument_sections",
    "load_station_config",
    "parse_station_config",
]
