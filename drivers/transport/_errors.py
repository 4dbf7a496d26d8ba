"""The three failures every line-protocol link can have, shared by the vendor drivers.

Each is an :class:`~labgyro.core.InstrumentError` (instrument, command, reason). A vendor's
own classes subclass them (``SoloistLinkError(SoloistError, LinkError)``), so a caller may
catch either the vendor's name or the shared base.
"""

from __future__ import annotations

from labgyro.core import InstrumentError

__all__ = ["QUERY_RETRY_ON", "LinkError", "ReplyError", "TransportTimeout"]


class LinkError(InstrumentError):
    """The link could not be opened, is not open, or failed or dropped during an exchange."""


class ReplyError(InstrumentError):
    """A reply that is garbled, unreadable or not the one the command expects."""


class TransportTimeout(InstrumentError):  # noqa: N818 (the name the issue gives)
    """No (complete) reply within the timeout.

    Parameters
    ----------
    instrument, command, reason : str
        As :class:`~labgyro.core.InstrumentError`.
    partial : bytes
        What had arrived of the reply when the time ran out (``b""``: nothing).
    """

    def __init__(self, instrument: str, command: str, reason: str, *, partial: bytes = b"") -> None:
        super().__init__(instrument, command, reason)
        self.partial = partial


#: The failures after which an idempotent query may be sent again (never a command).
QUERY_RETRY_ON: tuple[type[Exception], ...] = (LinkError, ReplyError, TransportTimeout)
