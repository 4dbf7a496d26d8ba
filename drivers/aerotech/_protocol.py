"""The Soloist ASCII protocol: command spellings (configurable) and the errors of the driver.

Every command is one line ending with the terminator (LF); every command gets exactly one
reply line: a status character, data, the terminator. The four status characters are
configurable on the controller, and so are they here. Command spellings that differ between
firmware versions (``FREERUN F30`` on the Soloist, ``FREERUN X 30`` on multi-axis firmware,
the velocity-feedback query, the acknowledge command) are fields of :class:`SoloistCommands`,
which the station file fills.
"""

from __future__ import annotations

import re
import string
from dataclasses import dataclass, fields

from drivers.aerotech._status import AxisFault
from drivers.transport import LinkError, ReplyError, TransportTimeout
from labgyro.core import InstrumentError

__all__ = [
    "SoloistCommandError",
    "SoloistCommands",
    "SoloistError",
    "SoloistFaultError",
    "SoloistLinkError",
    "SoloistProtocolError",
    "SoloistSafeStateError",
    "SoloistTimeoutError",
]


@dataclass(frozen=True)
class SoloistCommands:
    """Spellings of the commands and replies, per controller firmware.

    Templates are :meth:`str.format` strings: ``freerun`` takes ``rate`` (°/s),
    ``set_parameter`` takes ``number`` and ``value``, ``get_parameter`` takes ``number``.

    Parameters
    ----------
    enable, disable, home, abort : str
        Axis commands (Soloist: single axis, no axis name).
    freerun : str
        Constant-velocity command; ``"FREERUN F{rate:.6f}"`` (Soloist, the form of
        Aerotech's EPICS driver) or ``"FREERUN X {rate:.6f}"`` (multi-axis firmware).
    stop : str or None
        Command that decelerates to rest at the ramp rate; None sends ``freerun`` at 0 °/s.
    position_query, velocity_query : str
        Position feedback (deg) and velocity feedback (°/s) queries.
    status_query, fault_query : str
        Queries of the AXISSTATUS and AXISFAULT words (decimal integers).
    acknowledge : str
        Fault acknowledge (``ACKNOWLEDGEALL``; some firmware: ``FAULTACK``).
    set_parameter, get_parameter : str
        Parameter write and read templates.
    ramp_rate_parameter : int
        Number of the ramp-rate parameter (103 on the Soloist; speed is 102).
    success_char, invalid_char, fault_char, timeout_char : str
        Reply status characters (controller defaults ``%``, ``!``, ``#``, ``$``).
    terminator : str
        Line terminator of commands and replies (LF).
    """

    enable: str = "ENABLE"
    disable: str = "DISABLE"
    home: str = "HOME"
    abort: str = "ABORT"
    freerun: str = "FREERUN F{rate:.6f}"
    stop: str | None = None
    position_query: str = "PFBKPROG()"
    velocity_query: str = "VFBK"
    status_query: str = "AXISSTATUS()"
    fault_query: str = "AXISFAULT()"
    acknowledge: str = "ACKNOWLEDGEALL"
    set_parameter: str = "SETPARM {number}, {value:.6f}"
    get_parameter: str = "GETPARM({number})"
    ramp_rate_parameter: int = 103
    success_char: str = "%"
    invalid_char: str = "!"
    fault_char: str = "#"
    timeout_char: str = "$"
    terminator: str = "\n"

    def __post_init__(self) -> None:
        chars = (self.success_char, self.invalid_char, self.fault_char, self.timeout_char)
        for label in ("success_char", "invalid_char", "fault_char", "timeout_char"):
            c = getattr(self, label)
            if not isinstance(c, str) or len(c) != 1 or c.isspace():
                raise ValueError(
                    f"SoloistCommands.{label} must be one printable character, got {c!r}"
                )
        if len(set(chars)) != 4:
            raise ValueError(f"SoloistCommands: the four status characters must differ: {chars}")
        if not self.terminator:
            raise ValueError("SoloistCommands.terminator must not be empty")
        if isinstance(self.ramp_rate_parameter, bool) or not isinstance(
            self.ramp_rate_parameter, int
        ):
            raise ValueError(
                f"SoloistCommands.ramp_rate_parameter must be an integer, "
                f"got {self.ramp_rate_parameter!r}"
            )
        samples: dict[str, dict[str, float]] = {
            "freerun": {"rate": 1.0},
            "set_parameter": {"number": 1, "value": 1.0},
            "get_parameter": {"number": 1},
        }
        for fld in fields(self):
            key = fld.name
            value = getattr(self, key)
            if key in ("ramp_rate_parameter", "terminator") or key.endswith("_char"):
                continue
            if value is None and key == "stop":
                continue
            if not isinstance(value, str) or not value.strip():
                raise ValueError(f"SoloistCommands.{key} must be a non-empty string")
            sample = samples.get(key, {})
            _check_template(key, value, set(sample))
            try:
                text = value.format(**sample)
            except (KeyError, IndexError, ValueError) as exc:
                raise ValueError(
                    f"SoloistCommands.{key}: template {value!r} does not format "
                    f"with fields {sorted(sample)}: {exc}"
                ) from exc
            if self.terminator in text or "\r" in text or "\n" in text:
                raise ValueError(f"SoloistCommands.{key} must not contain a line break")

    def freerun_command(self, rate_dps: float) -> str:
        """The constant-velocity command for ``rate_dps``."""
        return self.freerun.format(rate=float(rate_dps))

    def stop_command(self) -> str:
        """The decelerate-to-rest command."""
        return self.stop if self.stop is not None else self.freerun_command(0.0)

    def set_parameter_command(self, number: int, value: float) -> str:
        """The parameter write for ``number``."""
        return self.set_parameter.format(number=int(number), value=float(value))

    def get_parameter_command(self, number: int) -> str:
        """The parameter read for ``number``."""
        return self.get_parameter.format(number=int(number))


#: Largest width or precision a template's field may ask for (a bigger one is a memory bomb).
MAX_FORMAT_WIDTH = 32
_SPEC = re.compile(r"^(?:.?[<>=^])?[+\- ]?z?#?0?(\d*)[,_]?(?:\.(\d+))?[eEfFgGdn%]?$")


def _check_template(key: str, template: str, allowed: set[str]) -> None:
    """Refuse a command template that is more than plain text with the allowed fields.

    No control characters; each replacement field is one of ``allowed`` by name (no
    positional field, attribute or index access such as ``{rate.__class__}``, no conversion,
    no nested field), and its format spec is a plain number format with width and precision
    at most :data:`MAX_FORMAT_WIDTH`.
    """
    bad = sorted({c for c in template if ord(c) < 0x20 or ord(c) == 0x7F})
    if bad:
        raise ValueError(
            f"SoloistCommands.{key} must not contain a line break or control characters {bad!r}"
        )
    try:
        parts = list(string.Formatter().parse(template))
    except ValueError as exc:
        raise ValueError(f"SoloistCommands.{key}: template {template!r}: {exc}") from None
    for _, name, spec, conversion in parts:
        if name is None:
            continue
        if name not in allowed:
            raise ValueError(
                f"SoloistCommands.{key}: field {{{name}}} of {template!r} is not one of "
                f"{sorted(allowed)} (no attribute or index access)"
            )
        if conversion is not None:
            raise ValueError(f"SoloistCommands.{key}: no conversion (!{conversion}) allowed")
        match = _SPEC.match(spec or "")
        if match is None or "{" in (spec or ""):
            raise ValueError(f"SoloistCommands.{key}: format spec {spec!r} is not allowed")
        width, precision = (int(g) if g else 0 for g in match.groups())
        if max(width, precision) > MAX_FORMAT_WIDTH:
            raise ValueError(
                f"SoloistCommands.{key}: width/precision of {spec!r} exceeds {MAX_FORMAT_WIDTH}"
            )


class SoloistError(InstrumentError):
    """Base class of the Soloist driver's instrument errors."""


class SoloistCommandError(SoloistError):
    """The controller refused the command as invalid (reply ``!``)."""


class SoloistFaultError(SoloistError):
    """The axis is in fault (reply ``#``); ``fault`` holds the AXISFAULT word when read.

    Parameters
    ----------
    instrument, command, reason : str
        As :class:`~labgyro.core.InstrumentError`.
    fault : AxisFault or None
        The decoded fault word, None when it could not be read.
    """

    def __init__(
        self, instrument: str, command: str, reason: str, fault: AxisFault | None = None
    ) -> None:
        super().__init__(instrument, command, reason)
        self.fault = fault


class SoloistTimeoutError(SoloistError, TransportTimeout):
    """No reply in time, or the controller's own command timeout (reply ``$``).

    ``controller`` is True for the ``$`` reply, False when no reply came at all.
    """

    def __init__(
        self, instrument: str, command: str, reason: str, *, controller: bool = False
    ) -> None:
        super().__init__(instrument, command, reason)
        self.controller = controller


class SoloistProtocolError(SoloistError, ReplyError):
    """A reply that does not follow the protocol (unknown status character, bad data)."""


class SoloistLinkError(SoloistError, LinkError):
    """The link could not be opened, or it dropped during a command."""


class SoloistSafeStateError(SoloistError):
    """The table could not be confirmed at rest and disabled; ``problems`` says why.

    Parameters
    ----------
    instrument : str
        Station name of the controller.
    problems : list of str
        Every step that failed, and what the final check found.
    """

    def __init__(self, instrument: str, problems: list[str]) -> None:
        super().__init__(instrument, "safe state", "; ".join(problems))
        self.problems = list(problems)
