"""Section ``instruments.hotplate``: the IKA hot plate on the NAMUR serial protocol."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from labgyro.station._config._fields import (
    Frozen,
    PositiveFloat,
    RetryCount,
    StrictStr,
    check_serial_url,
)

__all__ = ["HotPlateConfig"]


class HotPlateConfig(Frozen):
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

    url: StrictStr
    baudrate: Annotated[int, Field(strict=True, gt=0)] = 9600
    bytesize: Literal[5, 6, 7, 8] = 7
    parity: Literal["N", "E", "O", "M", "S"] = "E"
    stopbits: Annotated[float, Field(strict=False, allow_inf_nan=False)] = 1
    timeout_s: PositiveFloat = 1.0
    retries: RetryCount = 2
    max_temp_c: PositiveFloat = 120.0
    safe_temp_c: Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)] = 30.0

    @field_validator("url")
    @classmethod
    def _url(cls, value: str) -> str:
        return check_serial_url(value)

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
