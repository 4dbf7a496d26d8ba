"""The narrow interface of a line transport, and the query every implementation shares."""

from __future__ import annotations

from typing import Protocol

__all__ = ["LineTransport", "query_line"]


class LineTransport(Protocol):
    """What a line-protocol driver needs of its link (TCP socket, pyserial port, pty).

    A transport moves bytes: the driver formats every command line (terminator included)
    and decodes every reply. Failures are :class:`~drivers.transport.LinkError` (cannot
    open, not open, write or read failed, peer closed) and
    :class:`~drivers.transport.TransportTimeout` (no complete line in time; what came is
    its ``partial``). A transport never retries and never closes itself on trouble: that
    policy is the driver's.
    """

    name: str
    """Station name of the instrument, in error messages."""
    description: str
    """``tcp host:port``, ``serial URL``."""
    terminator: bytes
    """End of a reply line."""

    @property
    def is_open(self) -> bool:
        """True while the link is open."""
        ...

    def open(self) -> None:
        """Open the link (no-op when open); nothing is sent."""
        ...

    def close(self) -> None:
        """Close the link (idempotent; never raises for a broken link)."""
        ...

    def write_line(self, line: bytes) -> None:
        """Send one complete command line, terminator included."""
        ...

    def read_line(self, timeout_s: float | None = None) -> bytes:
        """One reply line, terminator included, within ``timeout_s`` (None: the default)."""
        ...

    def discard_input(self) -> None:
        """Drop whatever was received and not read yet (a late reply, an echo)."""
        ...


def query_line(link: LineTransport, line: bytes, timeout_s: float | None = None) -> bytes:
    """Send ``line`` and read one reply line (not retried: see :func:`retry_query`)."""
    link.write_line(line)
    return link.read_line(timeout_s)
