"""Section ``instruments.hf2li``: the Zurich Instruments HF2LI lock-in and its HF2TA."""

from __future__ import annotations

import re
from typing import Literal

from pydantic import field_validator

from labgyro.station._config._fields import (
    Frozen,
    HF2Channel,
    PositiveFloat,
    StrictStr,
    TcpPort,
    check_host,
)

__all__ = ["HF2Config"]

_SERIAL = re.compile(r"^dev[0-9]+$")


class HF2Config(Frozen):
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

    host: StrictStr
    port: TcpPort = 8005
    serial: StrictStr
    interface: Literal["USB", "1GbE"] = "USB"
    options: tuple[StrictStr, ...] = ("PLL", "PID")
    hf2ta_zctrl: HF2Channel | None = 0
    timeout_s: PositiveFloat = 10.0

    @field_validator("host")
    @classmethod
    def _host(cls, value: str) -> str:
        return check_host(value)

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
