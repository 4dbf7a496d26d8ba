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

from __future__ import annotations

import difflib
import ipaddress
import os
import re
from collections.abc import Hashable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, Literal, NoReturn, TypeAlias

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from labgyro.core import StationConfigError

__all__ = [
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
    "load_station_config",
    "parse_station_config",
]

# Key shown for problems that concern the whole file or the whole document.
_FILE_KEY = "<file>"
_ROOT_KEY = "<root>"

# pydantic error type used by the cross-field checks of StationConfig itself; parse_station_config
# reports those checks itself, with precise keys, and drops the model-level duplicate.
_CROSS_CHECK_ERROR = "station_cross_check"

_Loc: TypeAlias = tuple[str | int, ...]


# --------------------------------------------------------------------------------------
# Field types
# --------------------------------------------------------------------------------------


def _check_hf2_channel(value: int) -> int:
    if value not in (0, 1):
        raise ValueError(f"must be 0 or 1 (HF2 channel index), got {value!r}")
    return value


# HF2 signal output / input / ZCtrl index. Strict: True, 1.0 and "1" are type errors.
HF2Channel = Annotated[int, Field(strict=True), AfterValidator(_check_hf2_channel)]

_PositiveFloat = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]
_StrictStr = Annotated[str, Field(strict=True)]

_HOSTNAME_LABEL = re.compile(r"^[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?$")
_SERIAL = re.compile(r"^dev[0-9]+$")
_DEVICE_ID = re.compile(r"^[a-z0-9-]+$")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def _check_host(host: str) -> str:
    """Accept a bare hostname, IPv4 or IPv6 address; reject URLs, ports and spaces."""
    if not host:
        raise ValueError("must not be empty")
    if any(ch.isspace() for ch in host):
        raise ValueError(f"must not contain spaces, got {host!r}")
    scheme = _SCHEME.match(host)
    if scheme:
        raise ValueError(
            f"must be a bare hostname or IP address, not a URL: remove {scheme.group(0)!r} "
            f"(got {host!r})"
        )
    if "/" in host or "@" in host or "?" in host or "#" in host:
        raise ValueError(f"must be a bare hostname or IP address, not a URL or path, got {host!r}")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        pass
    else:
        return host
    if host.startswith("[") or host.count(":") > 1:
        raise ValueError(f"is not a valid IPv6 address (write it without brackets), got {host!r}")
    if ":" in host:
        raise ValueError(f"must not include a port (set 'port' instead), got {host!r}")
    name = host[:-1] if host.endswith(".") else host
    labels = name.split(".")
    if len(name) > 253 or not all(_HOSTNAME_LABEL.match(label) for label in labels):
        raise ValueError(
            "must be a hostname (letters, digits and '-', dot-separated) or an IP address, "
            f"got {host!r}"
        )
    if all(label.isdigit() for label in labels):
        raise ValueError(f"is not a valid IPv4 address, got {host!r}")
    return host


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


# --------------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------------


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class HF2Config(_Frozen):
    """Link to the Zurich Instruments HF2LI lock-in amplifier and its HF2TA.

    Attributes
    ----------
    host : str
        Host of the HF2 data server (hostname, IPv4 or IPv6 address; no scheme, no port).
    port : int
        Data server port, 1..65535 (default 8005, the HF2 data server's port).
    serial : str
        Device serial, ``dev`` followed by digits; stored lower-case (``DEV1234`` ->
        ``dev1234``).
    interface : {"USB", "1GbE"}
        How the HF2LI is connected to the data server's PC.
    options : tuple of str
        Options the procedures need (upper-case, unique); checked against the device when
        connecting. Default ``("PLL", "PID")``.
    hf2ta_zctrl : {0, 1} or None
        ZCtrl port of the HF2TA current amplifier, or None when there is none.
    timeout_s : float
        Timeout of a data server request, in seconds (> 0).
    """

    host: _StrictStr
    port: Annotated[int, Field(strict=True, ge=1, le=65535)] = 8005
    serial: _StrictStr
    interface: Literal["USB", "1GbE"] = "USB"
    options: tuple[_StrictStr, ...] = ("PLL", "PID")
    hf2ta_zctrl: HF2Channel | None = 0
    timeout_s: _PositiveFloat = 10.0

    @field_validator("host")
    @classmethod
    def _host(cls, value: str) -> str:
        return _check_host(value)

    @field_validator("serial")
    @classmethod
    def _serial(cls, value: str) -> str:
        serial = value.lower()
        if not _SERIAL.match(serial):
            raise ValueError(f"must be 'dev' followed by digits (e.g. 'dev1234'), got {value!r}")
        return serial

    @field_validator("options")
    @classmethod
    def _options(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        options = tuple(option.strip().upper() for option in value)
        for index, option in enumerate(options):
            if not option:
                raise ValueError(f"entry {index} is empty")
            if options.index(option) != index:
                raise ValueError(f"option {option!r} is listed twice")
        return options


class TaborConfig(_Frozen):
    """Tabor 9400 high-voltage amplifier: a passive stage after some HF2 outputs.

    It has no remote link; the station only needs its gain and output limit to compute
    and cap the voltage at the die.

    Attributes
    ----------
    gain_v_per_v : float
        Voltage gain, V/V (> 0), as set on the front panel.
    max_output_v : float
        Largest peak output magnitude allowed, in volts (> 0).
    hf2_outputs : tuple of {0, 1}
        HF2 signal outputs that feed the Tabor input (at least one, unique).
    """

    gain_v_per_v: _PositiveFloat
    max_output_v: _PositiveFloat
    hf2_outputs: Annotated[tuple[HF2Channel, ...], Field(min_length=1)]

    @field_validator("hf2_outputs")
    @classmethod
    def _unique_outputs(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        for index, output in enumerate(value):
            if value.index(output) != index:
                raise ValueError(f"HF2 output {output} is listed twice")
        return value


class SoloistCommandsConfig(_Frozen):
    """Command and reply spellings of the Soloist firmware (fields of
    :class:`drivers.aerotech.SoloistCommands`); a key left out keeps the driver's default.

    ``freerun`` takes ``{rate}``, ``set_parameter`` ``{number}`` and ``{value}``,
    ``get_parameter`` ``{number}`` (:meth:`str.format` templates); ``stop`` null sends
    ``freerun`` at 0 °/s.
    """

    enable: _StrictStr | None = None
    disable: _StrictStr | None = None
    home: _StrictStr | None = None
    abort: _StrictStr | None = None
    freerun: _StrictStr | None = None
    stop: _StrictStr | None = None
    position_query: _StrictStr | None = None
    velocity_query: _StrictStr | None = None
    status_query: _StrictStr | None = None
    fault_query: _StrictStr | None = None
    acknowledge: _StrictStr | None = None
    set_parameter: _StrictStr | None = None
    get_parameter: _StrictStr | None = None
    ramp_rate_parameter: Annotated[int, Field(strict=True, ge=0)] | None = None
    success_char: _StrictStr | None = None
    invalid_char: _StrictStr | None = None
    fault_char: _StrictStr | None = None
    timeout_char: _StrictStr | None = None
    terminator: _StrictStr | None = None

    @model_validator(mode="after")
    def _driver_accepts(self) -> SoloistCommandsConfig:
        from drivers.aerotech import SoloistCommands  # the driver's own checks

        try:
            SoloistCommands(**self.given())
        except ValueError as exc:
            raise ValueError(re.sub(r"^SoloistCommands[.:]?\s*", "", str(exc))) from None
        return self

    def given(self) -> dict[str, Any]:
        """The keys the file sets to a value (driver defaults apply to the others)."""
        return self.model_dump(exclude_none=True)


class SoloistConfig(_Frozen):
    """Aerotech Soloist HLe controller of the rate table (ASCII interface).

    Attributes
    ----------
    host : str or None
        Controller's Ethernet address (hostname or IP; no scheme, no port); give either
        ``host`` (with ``port``) or ``serial_url``.
    port : int
        TCP port of the ASCII interface (default 8000).
    serial_url : str or None
        RS-232 port or pyserial URL (``/dev/ttyUSB0``, ``COM3``, ``socket://host:port``).
    baudrate : int
        Serial links only (default 115200).
    timeout_s : float
        Reply timeout of a command, seconds (> 0).
    max_rate_dps : float
        Largest |rate| the station may command, °/s (default 1500, the ARMS-200's).
    max_accel_dps2 : float
        Largest ramp rate, °/s² (default 1000).
    accel_dps2 : float or None
        Ramp rate of the motions and of the safe-state deceleration (<= max_accel_dps2;
        default max_accel_dps2).
    query_retries : int
        Extra attempts of an idempotent query after link trouble (default 2).
    commands : SoloistCommandsConfig
        Firmware-dependent command spellings.
    """

    host: _StrictStr | None = None
    port: Annotated[int, Field(strict=True, ge=1, le=65535)] = 8000
    serial_url: _StrictStr | None = None
    baudrate: Annotated[int, Field(strict=True, gt=0)] = 115200
    timeout_s: _PositiveFloat = 2.0
    max_rate_dps: _PositiveFloat = 1500.0
    max_accel_dps2: _PositiveFloat = 1000.0
    accel_dps2: _PositiveFloat | None = None
    query_retries: Annotated[int, Field(strict=True, ge=0, le=10)] = 2
    commands: SoloistCommandsConfig = SoloistCommandsConfig()

    @field_validator("host")
    @classmethod
    def _host(cls, value: str | None) -> str | None:
        return None if value is None else _check_host(value)

    @field_validator("serial_url")
    @classmethod
    def _serial_url(cls, value: str | None) -> str | None:
        if value is not None and (not value.strip() or any(c.isspace() for c in value)):
            raise ValueError(f"must be a port name or pyserial URL without spaces, got {value!r}")
        return value

    @field_validator("accel_dps2")
    @classmethod
    def _accel(cls, value: float | None, info: ValidationInfo) -> float | None:
        top = info.data.get("max_accel_dps2")
        if value is not None and isinstance(top, float) and value > top:
            raise ValueError(f"must be at most max_accel_dps2 ({top:g} °/s²), got {value:g}")
        return value

    @model_validator(mode="after")
    def _one_link(self) -> SoloistConfig:
        if (self.host is None) == (self.serial_url is None):
            raise ValueError(
                "give either 'host' (Ethernet, with 'port') or 'serial_url' (RS-232), "
                + ("not both" if self.host is not None else "none is set")
            )
        return self

    @property
    def address(self) -> tuple[str, int] | str:
        """``(host, port)`` or the serial URL, as the driver takes it."""
        return (self.host, self.port) if self.host is not None else str(self.serial_url)


class HotPlateConfig(_Frozen):
    """IKA hot plate on the NAMUR serial protocol (:class:`drivers.ika.HotPlate`).

    Attributes
    ----------
    url : str
        Serial port or pyserial URL (``/dev/ttyUSB0``, ``COM3``, ``socket://host:port``,
        ``loop://``).
    baudrate : int
        Default 9600 (NAMUR).
    bytesize : {5, 6, 7, 8}
        Data bits, default 7 (NAMUR 7E1; a Linux pseudo-terminal needs 8).
    parity : {"N", "E", "O", "M", "S"}
        Parity, default ``"E"`` (even).
    stopbits : {1, 1.5, 2}
        Stop bits, default 1.
    timeout_s : float
        Reply timeout of one query attempt, wall seconds (> 0, default 1).
    retries : int
        Extra attempts of a query after a timeout or a garbled reply (0..10, default 2).
    max_temp_c : float
        The station's temperature limit, °C (> 0, default 120): no setpoint above it is
        ever sent (checked before anything is touched).
    safe_temp_c : float
        Temperature the plate is considered safe (to touch, to end a run) below, °C
        (default 30, below ``max_temp_c``). The safe state itself is always *heater off*
        (``STOP_1``): a plate left regulating is not safe if the link is then lost.
    """

    url: _StrictStr
    baudrate: Annotated[int, Field(strict=True, gt=0)] = 9600
    bytesize: Literal[5, 6, 7, 8] = 7
    parity: Literal["N", "E", "O", "M", "S"] = "E"
    stopbits: Annotated[float, Field(strict=False, allow_inf_nan=False)] = 1
    timeout_s: _PositiveFloat = 1.0
    retries: Annotated[int, Field(strict=True, ge=0, le=10)] = 2
    max_temp_c: _PositiveFloat = 120.0
    safe_temp_c: Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)] = 30.0

    @field_validator("url")
    @classmethod
    def _url(cls, value: str) -> str:
        if not value.strip() or any(c.isspace() for c in value):
            raise ValueError(f"must be a port name or pyserial URL without spaces, got {value!r}")
        return value

    @field_validator("stopbits", mode="before")
    @classmethod
    def _stopbits(cls, value: object) -> object:
        if isinstance(value, bool) or value not in (1, 1.5, 2):
            raise ValueError(f"must be 1, 1.5 or 2, got {value!r}")
        return value

    @model_validator(mode="after")
    def _safe_below_max(self) -> HotPlateConfig:
        if self.safe_temp_c >= self.max_temp_c:
            raise ValueError(
                f"safe_temp_c ({self.safe_temp_c:g} °C) must be below max_temp_c "
                f"({self.max_temp_c:g} °C)"
            )
        return self


class SpectrumAnalyzerConfig(_Frozen):
    """Agilent/Keysight N9010A EXA signal analyzer (:class:`drivers.keysight.N9010A`), optional.

    Attributes
    ----------
    resource : str
        VISA resource name, opened with pyvisa-py: ``TCPIP0::HOST::5025::SOCKET`` (raw
        SCPI socket) or ``TCPIP0::HOST::inst0::INSTR`` (VXI-11).
    timeout_s : float
        Reply timeout of a command, wall seconds (> 0, default 5).
    sweep_timeout_s : float
        Longest wait for the end of one sweep, wall seconds (> 0, default 60).
    hf2_input : {0, 1} or None
        The HF2 signal input whose signal the analyzer sees (a tee after the HF2TA); the
        spectrum procedure refuses a die sensed on another input. None: not checked.
    """

    resource: _StrictStr
    timeout_s: _PositiveFloat = 5.0
    sweep_timeout_s: _PositiveFloat = 60.0
    hf2_input: HF2Channel | None = None

    @field_validator("resource")
    @classmethod
    def _resource(cls, value: str) -> str:
        from pyvisa import rname  # the VISA grammar itself

        try:
            rname.parse_resource_name(value)
        except rname.InvalidResourceName:
            raise ValueError(
                f"is not a VISA resource name (e.g. 'TCPIP0::192.168.1.30::5025::SOCKET'), "
                f"got {value!r}"
            ) from None
        return value


class InstrumentsConfig(_Frozen):
    """Instruments of the bench.

    Attributes
    ----------
    hf2li : HF2Config
        The HF2LI lock-in amplifier (required).
    tabor : TaborConfig or None
        The Tabor 9400 HV amplifier, or None when no output goes through one.
    soloist : SoloistConfig or None
        The rate table's Soloist controller, or None when there is no rate table.
    hotplate : HotPlateConfig or None
        The hot plate (thermal protocol), or None when there is none.
    spectrum_analyzer : SpectrumAnalyzerConfig or None
        The N9010A spectrum analyzer (spectrum procedure), or None when there is none.
    """

    hf2li: HF2Config
    tabor: TaborConfig | None = None
    soloist: SoloistConfig | None = None
    hotplate: HotPlateConfig | None = None
    spectrum_analyzer: SpectrumAnalyzerConfig | None = None


class WiringConfig(_Frozen):
    """One die on the bench: the HF2 output that drives it and the input that senses it.

    Attributes
    ----------
    device : str
        Catalog device id (lower-case letters, digits and ``-``).
    drive_output : {0, 1}
        HF2 signal output wired (directly or through the Tabor) to the drive electrode
        (the bottom electrode: out-of-plane drive mode).
    sense_input : {0, 1}
        HF2 signal input that reads the die's current (the proof mass, through the HF2TA
        channel of the same index when there is an HF2TA): single-port detection.
    sense_output : {0, 1} or None
        HF2 signal output wired to the sidewall electrode (in-plane sense mode), if any.
    """

    device: _StrictStr
    drive_output: HF2Channel
    sense_input: HF2Channel
    sense_output: HF2Channel | None = None

    @field_validator("device")
    @classmethod
    def _device(cls, value: str) -> str:
        if not _DEVICE_ID.match(value):
            raise ValueError(
                f"must be a catalog device id (lower-case letters, digits and '-'), got {value!r}"
            )
        return value


class LimitsConfig(_Frozen):
    """Limits that protect the dies.

    Attributes
    ----------
    die_voltage_margin : float
        Fraction of a device's pull-in voltage allowed at the die, 0 < m <= 1 (default 0.8).
    max_die_voltage_v : float or None
        Absolute cap on the die voltage, in volts (> 0), on top of the margin; None for no
        absolute cap.
    """

    die_voltage_margin: Annotated[float, Field(strict=True, gt=0, le=1, allow_inf_nan=False)] = 0.8
    max_die_voltage_v: _PositiveFloat | None = None


class StationConfig(_Frozen):
    """A validated station file.

    Attributes
    ----------
    name : str
        Name of the station (non-empty), recorded in every run file.
    instruments : InstrumentsConfig
        The instruments and their links.
    wiring : tuple of WiringConfig
        Which die is on which HF2 output and input (at least one entry; no two entries
        share an output or an input).
    limits : LimitsConfig
        Safety limits (defaults apply when the section is absent).
    """

    name: _StrictStr
    instruments: InstrumentsConfig
    wiring: Annotated[tuple[WiringConfig, ...], Field(min_length=1)]
    limits: LimitsConfig = LimitsConfig()

    @field_validator("name")
    @classmethod
    def _name(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("must not be empty")
        return value

    @model_validator(mode="after")
    def _cross_checks(self) -> StationConfig:
        problems = list(_cross_check(self.model_dump(mode="python"), tabor_valid=True))
        if problems:
            text = "; ".join(f"{p.key}: {p.reason}" for p in problems)
            raise PydanticCustomError(_CROSS_CHECK_ERROR, "{text}", {"text": text})
        return self

    def drive_gain_v_per_v(self, hf2_output: int) -> float:
        """Gain from an HF2 output to the die: the Tabor's gain if it feeds it, else 1.

        Parameters
        ----------
        hf2_output : int
            HF2 signal output index (0 or 1).

        Returns
        -------
        float
            Voltage gain in V/V.
        """
        tabor = self.instruments.tabor
        if tabor is not None and hf2_output in tabor.hf2_outputs:
            return tabor.gain_v_per_v
        return 1.0


# --------------------------------------------------------------------------------------
# Cross-field checks (on raw data, so they run alongside the field errors)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Problem:
    key: str
    reason: str
    line: int | None = None


def _format_loc(loc: Sequence[str | int]) -> str:
    """``("wiring", 0, "drive_output")`` -> ``"wiring[0].drive_output"``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or _ROOT_KEY


def _get(data: object, *keys: str) -> object:
    for key in keys:
        if not isinstance(data, Mapping):
            return None
        data = data.get(key)
    return data


def _cross_check(data: object, *, tabor_valid: bool) -> Iterator[_Problem]:
    """Checks that involve several sections; tolerant of malformed input (skips it)."""
    wiring = _get(data, "wiring")
    if not isinstance(wiring, list | tuple):
        return
    tabor = _get(data, "instruments", "tabor")
    tabor_outputs = _get(tabor, "hf2_outputs")
    fed: set[int] = set()
    if isinstance(tabor_outputs, list | tuple):
        fed = {o for o in tabor_outputs if _is_int(o)}
    drivers: dict[int, tuple[int, str]] = {}
    sensors: dict[int, int] = {}
    for index, entry in enumerate(wiring):
        if not isinstance(entry, Mapping):
            continue
        where = f"wiring[{index}]"
        for key in ("drive_output", "sense_output"):
            out = entry.get(key)
            if not (isinstance(out, int) and not isinstance(out, bool) and out in (0, 1)):
                continue
            if out in fed and not tabor_valid:
                yield _Problem(
                    f"{where}.{key}",
                    f"HF2 output {out} feeds the Tabor (instruments.tabor.hf2_outputs), "
                    "which needs a valid instruments.tabor section (see its errors)",
                )
            if out in drivers:
                yield _Problem(
                    f"{where}.{key}",
                    f"HF2 output {out} already drives an electrode "
                    f"({drivers[out][1]} of wiring[{drivers[out][0]}]); an output drives one "
                    "electrode",
                )
            else:
                drivers[out] = (index, key)
        sense = entry.get("sense_input")
        if isinstance(sense, int) and not isinstance(sense, bool) and sense in (0, 1):
            if sense in sensors:
                yield _Problem(
                    f"{where}.sense_input",
                    f"HF2 input {sense} is already the sense input of "
                    f"wiring[{sensors[sense]}]; two dies cannot share an input",
                )
            else:
                sensors[sense] = index


# --------------------------------------------------------------------------------------
# pydantic errors -> plain reasons
# --------------------------------------------------------------------------------------

_MODELS_BY_KEY: dict[type[BaseModel], dict[str, type[BaseModel]]] = {
    StationConfig: {
        "instruments": InstrumentsConfig,
        "wiring": WiringConfig,
        "limits": LimitsConfig,
    },
    InstrumentsConfig: {
        "hf2li": HF2Config,
        "tabor": TaborConfig,
        "soloist": SoloistConfig,
        "hotplate": HotPlateConfig,
        "spectrum_analyzer": SpectrumAnalyzerConfig,
    },
    SoloistConfig: {"commands": SoloistCommandsConfig},
}

_TYPE_NAMES = {
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "float_type": "a number",
    "float_parsing": "a number",
    "string_type": "a string",
    "bool_type": "true or false",
    "tuple_type": "a list",
    "list_type": "a list",
    "dict_type": "a mapping of keys",
    "model_type": "a mapping of keys",
    "model_attributes_type": "a mapping of keys",
}

_YAML_TYPE_NAMES: dict[type, str] = {
    bool: "boolean",
    int: "integer",
    float: "number",
    str: "string",
    list: "list",
    tuple: "list",
    dict: "mapping",
    type(None): "null",
}


def _describe(value: object) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    kind = _YAML_TYPE_NAMES.get(type(value), type(value).__name__)
    if value is None:
        return "null"
    return f"{text} ({kind})"


def _model_at(loc: Sequence[str | int]) -> type[BaseModel] | None:
    model: type[BaseModel] | None = StationConfig
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None:
            return None
        model = _MODELS_BY_KEY.get(model, {}).get(part)
    return model


def _reason(error: Mapping[str, Any]) -> str:
    kind = str(error["type"])
    loc: _Loc = tuple(error["loc"])
    value = error.get("input")
    ctx = error.get("ctx") or {}
    if kind == "missing":
        return "required key is missing"
    if kind == "extra_forbidden":
        model = _model_at(loc[:-1])
        allowed = sorted(model.model_fields) if model else []
        name = str(loc[-1]) if loc else "?"
        hint = difflib.get_close_matches(name, allowed, n=1)
        reason = "unknown key"
        if hint:
            reason += f" (did you mean {hint[0]!r}?)"
        if allowed:
            reason += "; allowed keys: " + ", ".join(allowed)
        return reason
    if kind in _TYPE_NAMES:
        return f"expected {_TYPE_NAMES[kind]}, got {_describe(value)}"
    if kind == "value_error":
        message = str(ctx.get("error", error["msg"]))
        return message.removeprefix("Value error, ")
    if kind == "too_short":
        minimum = ctx.get("min_length", 1)
        plural = "entry" if minimum == 1 else "entries"
        return f"must have at least {minimum} {plural}"
    if kind == "finite_number":
        return f"must be a finite number, got {_describe(value)}"
    limits = {
        "greater_than": "greater than",
        "greater_than_equal": "at least",
        "less_than": "less than",
        "less_than_equal": "at most",
    }
    if kind in limits:
        bound = next(iter(ctx.values()), "?")
        return f"must be {limits[kind]} {bound}, got {value!r}"
    if kind == "literal_error":
        return f"must be {ctx.get('expected', '?')}, got {_describe(value)}"
    message = str(error["msg"]).replace("Input should be", "must be")
    return f"{message}, got {_describe(value)}"


def _problems_from(exc: ValidationError, lines: Mapping[_Loc, int]) -> list[_Problem]:
    problems = []
    for error in exc.errors():
        if error["type"] == _CROSS_CHECK_ERROR:
            continue  # reported by _cross_check with precise keys
        loc: _Loc = tuple(error["loc"])
        problems.append(_Problem(_format_loc(loc), _reason(error), _line_of(loc, lines)))
    return problems


def _line_of(loc: _Loc, lines: Mapping[_Loc, int]) -> int | None:
    for end in range(len(loc), 0, -1):
        if loc[:end] in lines:
            return lines[loc[:end]]
    return None


def _key_path(key: str) -> _Loc:
    """Inverse of :func:`_format_loc` for the keys built by :func:`_cross_check`."""
    parts: list[str | int] = []
    for token in re.findall(r"[^.\[\]]+|\[\d+\]", key):
        parts.append(int(token[1:-1]) if token.startswith("[") else token)
    return tuple(parts)


def _located(problems: Iterator[_Problem], lines: Mapping[_Loc, int]) -> list[_Problem]:
    """Attach YAML line numbers to problems found on raw data."""
    return [_Problem(p.key, p.reason, _line_of(_key_path(p.key), lines)) for p in problems]


def _non_string_keys(
    data: object, loc: _Loc = (), ancestors: frozenset[int] = frozenset()
) -> Iterator[_Problem]:
    if id(data) in ancestors:
        return  # recursive data: pydantic reports it
    ancestors = ancestors | {id(data)}
    if isinstance(data, Mapping):
        for key, value in data.items():
            if isinstance(key, str):
                yield from _non_string_keys(value, (*loc, key), ancestors)
            else:
                hint = ""
                if isinstance(key, bool) or key is None:
                    hint = " (YAML reads yes/no/on/off/true/false/null as values; quote the key)"
                yield _Problem(
                    _format_loc(loc),
                    f"keys must be strings, got key {_describe(key)}{hint}",
                )
    elif isinstance(data, list | tuple):
        for index, value in enumerate(data):
            yield from _non_string_keys(value, (*loc, index), ancestors)


def _raise(source: str, problems: Sequence[_Problem]) -> NoReturn:
    def text(problem: _Problem) -> str:
        return f"{problem.reason} (line {problem.line})" if problem.line else problem.reason

    first, rest = problems[0], problems[1:]
    reason = text(first) + "".join(f"\n{source}: {p.key}: {text(p)}" for p in rest)
    raise StationConfigError(source, first.key, reason)


def _parse(data: object, source: str, lines: Mapping[_Loc, int]) -> StationConfig:
    if not isinstance(data, Mapping):
        reason = f"the top level must be a mapping of keys, got {_describe(data)}"
        _raise(source, [_Problem(_ROOT_KEY, reason)])
    problems = _located(_non_string_keys(data), lines)
    if problems:
        _raise(source, problems)
    try:
        return StationConfig.model_validate(data)
    except ValidationError as exc:
        problems = _problems_from(exc, lines)
        fallback = _Problem(_ROOT_KEY, str(exc))
    tabor_valid = not any(p.key.startswith("instruments.tabor") for p in problems)
    problems += _located(_cross_check(data, tabor_valid=tabor_valid), lines)
    _raise(source, problems or [fallback])


def parse_station_config(data: object, source: str = "<station>") -> StationConfig:
    """Validate already-loaded station data (e.g. a dict from YAML or JSON).

    Parameters
    ----------
    data : object
        The station document; must be a mapping.
    source : str, optional
        Name used as the file in error messages.

    Returns
    -------
    StationConfig
        The validated, frozen configuration.

    Raises
    ------
    StationConfigError
        If anything is invalid; the message lists every problem, one per line, each as
        ``source: dotted.key: reason``.
    """
    return _parse(data, source, {})


# --------------------------------------------------------------------------------------
# YAML
# --------------------------------------------------------------------------------------


class _YamlProblemError(Exception):
    def __init__(self, loc: _Loc, reason: str) -> None:
        super().__init__(reason)
        self.loc = loc
        self.reason = reason


_MERGE_TAG = "tag:yaml.org,2002:merge"
_NULL_TAG = "tag:yaml.org,2002:null"


class _StationLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and non-standard tags, and records lines.

    Only the tags :class:`yaml.SafeLoader` can construct are accepted (plain scalars,
    lists, mappings, timestamps...); anything else, such as ``!!python/object``, is an
    error naming the key where it appears, before any construction.
    """

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.lines: dict[_Loc, int] = {}
        self._seen: set[int] = set()
        self._ancestors: list[int] = []

    def check_document(self, node: yaml.Node) -> None:
        """Walk the composed node tree: check tags and duplicate keys, record lines."""
        self._ancestors.clear()
        self._check(node, ())

    def _check(self, node: yaml.Node, loc: _Loc) -> None:
        if id(node) in self._ancestors:
            raise _YamlProblemError(
                loc,
                f"recursive alias (line {node.start_mark.line + 1}): an anchored value "
                "may not contain itself",
            )
        if id(node) in self._seen:  # alias to a node already checked
            return
        self._seen.add(id(node))
        self._ancestors.append(id(node))
        try:
            self._check_children(node, loc)
        finally:
            self._ancestors.pop()

    def _check_children(self, node: yaml.Node, loc: _Loc) -> None:
        if node.tag not in self.yaml_constructors or node.tag is None:
            raise _YamlProblemError(
                loc,
                f"YAML tag {node.tag!r} is not allowed (line {node.start_mark.line + 1}); "
                "station files hold plain values, lists and mappings only",
            )
        if isinstance(node, yaml.MappingNode):
            first_line: dict[object, int] = {}
            for key_node, value_node in node.value:
                if key_node.tag == _MERGE_TAG:
                    self._check(value_node, loc)
                    continue
                self._check(key_node, loc)
                line = key_node.start_mark.line + 1
                if isinstance(key_node, yaml.ScalarNode):
                    key = self.construct_object(key_node)
                    if isinstance(key, Hashable):
                        if key in first_line:
                            raise _YamlProblemError(
                                (*loc, str(key)),
                                f"duplicate key {key!r} at line {line} "
                                f"(first defined at line {first_line[key]})",
                            )
                        first_line[key] = line
                        child: _Loc = (*loc, key if isinstance(key, str) else str(key))
                        self.lines.setdefault(child, line)
                        self._check(value_node, child)
                        continue
                self._check(value_node, loc)
        elif isinstance(node, yaml.SequenceNode):
            for index, item in enumerate(node.value):
                child = (*loc, index)
                self.lines.setdefault(child, item.start_mark.line + 1)
                self._check(item, child)


def _load_yaml(text: str, source: str) -> tuple[object, dict[_Loc, int]]:
    loader = _StationLoader(text)
    try:
        node = loader.get_single_node()
        if node is None or (
            isinstance(node, yaml.ScalarNode) and node.tag == _NULL_TAG and not node.value
        ):
            raise StationConfigError(source, _FILE_KEY, "file is empty (no YAML document)")
        loader.check_document(node)
        data = loader.construct_document(node)
        return data, loader.lines
    except _YamlProblemError as exc:
        raise StationConfigError(source, _format_loc(exc.loc), exc.reason) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else _FILE_KEY
        what = ": ".join(str(part) for part in (exc.context, exc.problem) if part)
        raise StationConfigError(source, where, f"invalid YAML: {what}") from None
    except yaml.YAMLError as exc:
        raise StationConfigError(source, _FILE_KEY, f"invalid YAML: {exc}") from None
    except RecursionError:
        raise StationConfigError(source, _FILE_KEY, "YAML nested too deeply") from None
    finally:
        loader.dispose()


def load_station_config(path: str | os.PathLike[str]) -> StationConfig:
    """Read and validate a station file.

    Parameters
    ----------
    path : str or os.PathLike
        Path of the YAML station file.

    Returns
    -------
    StationConfig
        The validated, frozen configuration.

    Raises
    ------
    StationConfigError
        If the file is missing, unreadable, empty, not valid YAML, has duplicate keys or
        unsafe tags, or fails validation. The message names the file, the dotted key (or
        the line, for YAML syntax errors) and the reason; several problems are listed one
        per line.
    """
    source = os.fspath(path)
    if os.path.isdir(source):
        raise StationConfigError(source, _FILE_KEY, "is a directory, not a station file")
    try:
        with open(source, encoding="utf-8-sig") as stream:
            text = stream.read()
    except FileNotFoundError:
        raise StationConfigError(source, _FILE_KEY, "no such file") from None
    except UnicodeDecodeError as exc:
        raise StationConfigError(source, _FILE_KEY, f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise StationConfigError(source, _FILE_KEY, f"cannot read: {exc.strerror}") from None
    if not text.strip():
        raise StationConfigError(source, _FILE_KEY, "file is empty")
    data, lines = _load_yaml(text, source)
    return _parse(data, source, lines)


def dump_station_config(cfg: StationConfig) -> dict[str, Any]:
    """Plain, JSON-able snapshot of a configuration, defaults included.

    Parameters
    ----------
    cfg : StationConfig
        A validated configuration.

    Returns
    -------
    dict
        Nested dicts, lists, strings, numbers and None; ``parse_station_config`` of it
        gives back an equal configuration.
    """
    return cfg.model_dump(mode="json")
