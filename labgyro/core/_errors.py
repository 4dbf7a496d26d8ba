"""Exceptions shared by every layer. Each names what failed, so a scientist can act on it."""

from __future__ import annotations

__all__ = [
    "InstrumentError",
    "InterlockError",
    "LabgyroError",
    "StationConfigError",
]


class LabgyroError(Exception):
    """Base class of every labgyro error."""


class StationConfigError(LabgyroError):
    """A station file is invalid: the message names the file, the key and the reason."""

    def __init__(self, file: str, key: str, reason: str) -> None:
        self.file = file
        self.key = key
        self.reason = reason
        super().__init__(f"{file}: {key}: {reason}")


class InterlockError(LabgyroError):
    """A requested setting would exceed a safety limit; nothing was sent."""


class InstrumentError(LabgyroError):
    """An instrument refused, failed or did not answer a command.

    Parameters
    ----------
    instrument : str
        Station name of the instrument (e.g. ``"hf2li"``).
    command : str
        The command, node or call that failed.
    reason : str
        What went wrong.
    """

    def __init__(self, instrument: str, command: str, reason: str) -> None:
        self.instrument = instrument
        self.command = command
        self.reason = reason
        super().__init__(f"{instrument}: {command}: {reason}")
