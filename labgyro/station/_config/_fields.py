"""Field types shared by the sections of a station file.

Every section model derives from :class:`Frozen` (unknown keys are errors, values are
immutable) and uses the strict field types below, so that YAML's loose typing (``yes``,
``1.0``, ``"1"``) never slips through as a channel index or a port.
"""

from __future__ import annotations

import ipaddress
import re
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

__all__ = [
    "DEVICE_ID",
    "Frozen",
    "HF2Channel",
    "PositiveFloat",
    "RetryCount",
    "StrictStr",
    "TcpPort",
    "check_host",
    "check_serial_url",
    "is_int",
]


def _check_hf2_channel(value: int) -> int:
    """Accept an HF2 channel index, 0 or 1."""
    if value not in (0, 1):
        raise ValueError(f"must be 0 or 1 (HF2 channel index), got {value!r}")
    return value


#: HF2 signal output / input / ZCtrl index. Strict: True, 1.0 and "1" are type errors.
HF2Channel = Annotated[int, Field(strict=True), AfterValidator(_check_hf2_channel)]

#: A finite number > 0 (strict: no strings, no booleans).
PositiveFloat = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]

#: A string (strict: a number is not silently turned into one).
StrictStr = Annotated[str, Field(strict=True)]

#: A TCP port, 1..65535.
TcpPort = Annotated[int, Field(strict=True, ge=1, le=65535)]

#: A count of extra attempts, 0..10.
RetryCount = Annotated[int, Field(strict=True, ge=0, le=10)]

#: A catalog device id: lower-case letters, digits and ``-``.
DEVICE_ID = re.compile(r"^[a-z0-9-]+$")

_HOSTNAME_LABEL = re.compile(r"^[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?$")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


class Frozen(BaseModel):
    """Base of every station file section: unknown keys are errors, values immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_not_url(host: str) -> None:
    """Reject empty hosts, spaces, URL schemes and paths."""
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


def _is_ip_address(host: str) -> bool:
    """Whether ``host`` parses as an IPv4 or IPv6 address."""
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def check_host(host: str) -> str:
    """Accept a bare hostname, IPv4 or IPv6 address; reject URLs, ports and spaces.

    Parameters
    ----------
    host : str
        The value of a ``host`` key.

    Returns
    -------
    str
        ``host`` unchanged.

    Raises
    ------
    ValueError
        With the reason, worded for the station file's error message.
    """
    _check_not_url(host)
    if _is_ip_address(host):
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


def check_serial_url(value: str) -> str:
    """Accept a serial port name or pyserial URL: non-empty, no spaces.

    Parameters
    ----------
    value : str
        ``/dev/ttyUSB0``, ``COM3``, ``socket://host:port``, ``loop://``...

    Returns
    -------
    str
        ``value`` unchanged.

    Raises
    ------
    ValueError
        If it is blank or contains whitespace.
    """
    if not value.strip() or any(c.isspace() for c in value):
        raise ValueError(f"must be a port name or pyserial URL without spaces, got {value!r}")
    return value


def is_int(value: object) -> bool:
    """Whether ``value`` is an integer and not a boolean."""
    return isinstance(value, int) and not isinstance(value, bool)
