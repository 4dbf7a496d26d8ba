"""Section ``instruments.soloist``: the Aerotech Soloist HLe controller of the rate table."""

from __future__ import annotations

import re
from typing import Annotated, Any

from pydantic import Field, ValidationInfo, field_validator, model_validator

from drivers.aerotech import SoloistCommands
from labgyro.station._config._fields import (
    Frozen,
    PositiveFloat,
    RetryCount,
    StrictStr,
    TcpPort,
    check_host,
    check_serial_url,
)

__all__ = ["SoloistCommandsConfig", "SoloistConfig"]


class SoloistCommandsConfig(Frozen):
    """Command and reply spellings of the Soloist firmware (fields of
    :class:`drivers.aerotech.SoloistCommands`); a key left out keeps the driver's default.

    ``freerun`` takes ``{rate}``, ``set_parameter`` ``{number}`` and ``{value}``,
    ``get_parameter`` ``{number}`` (:meth:`str.format` templates); ``stop`` null sends
    ``freerun`` at 0 °/s.
    """

    enable: StrictStr | None = None
    disable: StrictStr | None = None
    home: StrictStr | None = None
    abort: StrictStr | None = None
    freerun: StrictStr | None = None
    stop: StrictStr | None = None
    position_query: StrictStr | None = None
    velocity_query: StrictStr | None = None
    status_query: StrictStr | None = None
    fault_query: StrictStr | None = None
    acknowledge: StrictStr | None = None
    set_parameter: StrictStr | None = None
    get_parameter: StrictStr | None = None
    ramp_rate_parameter: Annotated[int, Field(strict=True, ge=0)] | None = None
    success_char: StrictStr | None = None
    invalid_char: StrictStr | None = None
    fault_char: StrictStr | None = None
    timeout_char: StrictStr | None = None
    terminator: StrictStr | None = None

    @model_validator(mode="after")
    def _driver_accepts(self) -> SoloistCommandsConfig:
        try:
            SoloistCommands(**self.given())  # the driver's own checks
        except ValueError as exc:
            raise ValueError(re.sub(r"^SoloistCommands[.:]?\s*", "", str(exc))) from None
        return self

    def given(self) -> dict[str, Any]:
        """The keys the file sets to a value (driver defaults apply to the others).

        Returns
        -------
        dict
            Field name -> value, for the fields that are not None.
        """
        return self.model_dump(exclude_none=True)


class SoloistConfig(Frozen):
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

    host: StrictStr | None = None
    port: TcpPort = 8000
    serial_url: StrictStr | None = None
    baudrate: Annotated[int, Field(strict=True, gt=0)] = 115200
    timeout_s: PositiveFloat = 2.0
    max_rate_dps: PositiveFloat = 1500.0
    max_accel_dps2: PositiveFloat = 1000.0
    accel_dps2: PositiveFloat | None = None
    query_retries: RetryCount = 2
    commands: SoloistCommandsConfig = SoloistCommandsConfig()

    @field_validator("host")
    @classmethod
    def _host(cls, value: str | None) -> str | None:
        return None if value is None else check_host(value)

    @field_validator("serial_url")
    @classmethod
    def _serial_url(cls, value: str | None) -> str | None:
        return None if value is None else check_serial_url(value)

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
