"""A thin adapter over one pyvisa resource (the N9010A's SCPI session).

pyvisa (with the pyvisa-py backend) stays the VISA layer: this class only opens and closes
the session, applies a per-exchange timeout and turns pyvisa's failures into the shared
:class:`~drivers.transport.LinkError`, :class:`~drivers.transport.ReplyError` and
:class:`~drivers.transport.TransportTimeout`. It speaks text lines (pyvisa adds and strips the
terminations), the same shape as :class:`~drivers.transport.LineTransport` one level up.
"""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable
from typing import Any, TypeVar

from drivers.transport._errors import LinkError, ReplyError, TransportTimeout

__all__ = ["VisaTransport"]

T = TypeVar("T")


class VisaTransport:
    """One VISA session, opened on demand.

    Parameters
    ----------
    resource : str
        VISA resource name (``"TCPIP0::192.168.1.30::5025::SOCKET"``).
    name : str
        Station name of the instrument, in error messages.
    timeout_s : float
        Default reply timeout (wall time).
    connect_timeout_s : float
        Timeout of opening the session.
    visa_library : str
        pyvisa backend (``"@py"``: pyvisa-py).
    resource_manager : pyvisa.ResourceManager, optional
        Shared manager (else the transport opens its own, closed by ``close(release=True)``).
    termination : str
        Read and write termination.
    """

    def __init__(
        self,
        resource: str,
        *,
        name: str,
        timeout_s: float,
        connect_timeout_s: float,
        visa_library: str = "@py",
        resource_manager: Any = None,
        termination: str = "\n",
    ) -> None:
        self.resource = resource
        self.name = name
        self.timeout_s = float(timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.visa_library = visa_library
        self.termination = termination
        self.description = f"visa {resource}"
        self._rm: Any = resource_manager
        self._own_rm = resource_manager is None
        self._res: Any = None

    @property
    def is_open(self) -> bool:
        """True while the VISA session is open."""
        return self._res is not None

    def open(self) -> None:
        """Open the session (no-op when open); LinkError when it cannot be opened."""
        if self._res is not None:
            return
        import pyvisa  # imported here: stations without an analyzer do not pay for it

        try:
            if self._rm is None:
                self._rm = pyvisa.ResourceManager(self.visa_library)
            self._res = self._rm.open_resource(
                self.resource,
                read_termination=self.termination,
                write_termination=self.termination,
                timeout=round(self.timeout_s * 1000),
                open_timeout=round(self.connect_timeout_s * 1000),
            )
        except (pyvisa.errors.Error, OSError, ValueError) as exc:
            self._res = None
            raise LinkError(self.name, f"open {self.resource}", str(exc)) from exc
        if self.resource.upper().endswith("::SOCKET"):
            # no Nagle delay: a setting followed by a query would otherwise wait for the
            # peer's delayed ACK (40 ms on Linux) at every exchange
            self._no_delay()

    def _no_delay(self) -> None:
        """Set TCP_NODELAY on a socket session (an optimisation: failures are ignored)."""
        import pyvisa

        try:
            self._res.set_visa_attribute(pyvisa.constants.VI_ATTR_TCPIP_NODELAY, True)
            return
        except Exception:  # pyvisa-py 0.8 wires this attribute's setter to a stub that raises
            pass
        try:  # the pyvisa-py session's own socket
            sock = self._rm.visalib.sessions[self._res.session].interface
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except Exception:  # another backend: keep its defaults
            pass

    def close(self, *, release: bool = False) -> None:
        """Close the session; with ``release`` also the resource manager it opened."""
        res, self._res = self._res, None
        if res is not None:
            with contextlib.suppress(Exception):  # a broken session may fail to close
                res.close()
        if release and self._own_rm and self._rm is not None:
            rm, self._rm = self._rm, None
            with contextlib.suppress(Exception):  # a manager of broken sessions may fail
                rm.close()

    def exchange(self, command: str, call: Callable[[Any], T], *, timeout_s: float | None) -> T:
        """Run ``call(resource)`` (opening the session first) and map pyvisa's failures.

        After any failure the session is closed (a late reply must not answer the next
        command); the next exchange re-opens it. ``timeout_s`` (when given) applies to this
        exchange only.
        """
        import pyvisa

        self.open()
        res = self._res
        wait_s = self.timeout_s if timeout_s is None else timeout_s
        if timeout_s is not None:
            res.timeout = round(wait_s * 1000)
        try:
            return call(res)
        except pyvisa.errors.VisaIOError as exc:
            self.close()
            if exc.error_code == pyvisa.constants.StatusCode.error_timeout:
                raise TransportTimeout(
                    self.name, command, f"no complete reply within {wait_s:g} s"
                ) from exc
            raise LinkError(self.name, command, f"VISA I/O error: {exc}") from exc
        except (pyvisa.errors.InvalidBinaryFormat, ValueError) as exc:  # bad block or bytes
            self.close()
            raise ReplyError(self.name, command, f"unreadable reply: {exc}") from exc
        except (pyvisa.errors.InvalidSession, OSError) as exc:
            self.close()
            raise LinkError(self.name, command, f"link failed: {exc}") from exc
        finally:
            if timeout_s is not None and self._res is not None:
                self._res.timeout = round(self.timeout_s * 1000)

    def write_line(self, command: str) -> None:
        """Send one command line (pyvisa appends the termination)."""
        self.exchange(command, lambda r: r.write(command), timeout_s=None)

    def read_line(self, timeout_s: float | None = None) -> str:
        """One reply line, termination stripped."""
        reply: str = self.exchange("read line", lambda r: r.read(), timeout_s=timeout_s)
        return reply

    def query_block(self, command: str, timeout_s: float | None = None) -> bytes:
        """Send ``command`` and read its reply, an IEEE 488.2 definite-length block
        (``#<n><length><bytes>`` then the termination); the block's bytes (not retried).

        The block is read by its length: the header with the termination character
        enabled (a reply that is a plain line, or starts otherwise, is a ReplyError), the
        bytes and the termination after them with it disabled — pyvisa's own
        ``read_binary_values`` reads them with it enabled, and pyvisa-py then returns at
        every LF byte among the data (~1 read call per 30 bytes of a float32 trace).
        """
        return self.exchange(
            command, lambda r: _read_block(r, command, self.termination), timeout_s=timeout_s
        )

    def query(self, command: str, timeout_s: float | None = None) -> str:
        """Send ``command`` and read its reply line (not retried)."""
        reply: str = self.exchange(command, lambda r: r.query(command), timeout_s=timeout_s)
        return reply


def _read_block(res: Any, command: str, termination: str) -> bytes:
    """``res.write(command)`` then one definite-length block read by its header's length
    (ValueError when the reply is not such a block or the termination does not follow)."""
    res.write(command)
    head = bytes(res.read_bytes(2, break_on_termchar=True))
    if len(head) != 2 or head[:1] != b"#" or head[1:2] not in b"123456789":
        raise ValueError(f"reply starts {head!r}: not an IEEE 488.2 definite-length block")
    digits = bytes(res.read_bytes(int(head[1:2]), break_on_termchar=True))
    if not digits.isdigit():
        raise ValueError(f"block header {head + digits!r} has no length")
    length = int(digits)
    term = termination.encode("ascii")
    kept = res.read_termination
    res.read_termination = None  # the data may hold LF bytes: read by count
    try:
        body = bytes(res.read_bytes(length + len(term)))
    finally:
        res.read_termination = kept
    if body[length:] != term:
        raise ValueError(f"block of {length} bytes not followed by {termination!r}")
    return body[:length]
