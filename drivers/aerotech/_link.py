"""Byte links to the Soloist: a TCP socket, or any pyserial URL (RS-232, ``socket://``).

A link writes bytes and reads one terminated line within a timeout (wall time: this is I/O,
not a wait of the procedure). It raises :class:`TimeoutError` when no full line came in time
and :class:`ConnectionError` when the peer closed the link or the OS reported an error.
"""

from __future__ import annotations

import contextlib
import socket
import time
from typing import Any, Protocol

__all__ = ["Link", "SerialLink", "TcpLink"]


class Link(Protocol):
    """What the driver needs of a transport."""

    description: str

    def write(self, data: bytes) -> None:
        """Send every byte of ``data``."""
        ...

    def read_line(self, terminator: bytes, timeout_s: float) -> bytes:
        """One line up to and including ``terminator``."""
        ...

    def close(self) -> None:
        """Close the link (idempotent)."""
        ...


class TcpLink:
    """A TCP connection (the Soloist's Ethernet ASCII interface; port 8000 is common)."""

    def __init__(self, host: str, port: int, connect_timeout_s: float) -> None:
        self.description = f"tcp {host}:{port}"
        try:
            self._sock: socket.socket | None = socket.create_connection(
                (host, int(port)), timeout=connect_timeout_s
            )
        except OSError as exc:
            raise ConnectionError(f"cannot connect to {host}:{port}: {exc}") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buf = b""

    def write(self, data: bytes) -> None:
        """Send ``data`` (ConnectionError when the link is down)."""
        if self._sock is None:
            raise ConnectionError("link closed")
        try:
            self._sock.sendall(data)
        except OSError as exc:
            raise ConnectionError(f"send failed: {exc}") from exc

    def read_line(self, terminator: bytes, timeout_s: float) -> bytes:
        """Read one line; TimeoutError after ``timeout_s`` without a full line."""
        if self._sock is None:
            raise ConnectionError("link closed")
        deadline = time.monotonic() + timeout_s
        while terminator not in self._buf:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no full reply line within {timeout_s:g} s")
            self._sock.settimeout(remaining)
            try:
                chunk = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError as exc:
                raise ConnectionError(f"receive failed: {exc}") from exc
            if not chunk:
                raise ConnectionError("connection closed by the controller")
            self._buf += chunk
        line, _, self._buf = self._buf.partition(terminator)
        return line + terminator

    def close(self) -> None:
        """Close the socket."""
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None


class SerialLink:
    """A pyserial port or URL (``/dev/ttyUSB0``, ``COM3``, ``socket://host:port``, ``loop://``)."""

    def __init__(self, url: str, baudrate: int, connect_timeout_s: float) -> None:
        import serial  # pyserial: imported here so TCP-only stations do not need a port

        self.description = f"serial {url} ({baudrate} Bd)"
        try:
            self._port: Any = serial.serial_for_url(
                url, baudrate=baudrate, timeout=connect_timeout_s, write_timeout=connect_timeout_s
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise ConnectionError(f"cannot open {url}: {exc}") from exc
        self._serial_exc: type[Exception] = serial.SerialException
        self._buf = b""
        with contextlib.suppress(self._serial_exc, OSError):
            self._port.reset_input_buffer()

    def write(self, data: bytes) -> None:
        """Send ``data``."""
        if self._port is None:
            raise ConnectionError("link closed")
        try:
            self._port.write(data)
            self._port.flush()
        except (self._serial_exc, OSError) as exc:
            raise ConnectionError(f"write failed: {exc}") from exc

    def read_line(self, terminator: bytes, timeout_s: float) -> bytes:
        """Read one line; TimeoutError after ``timeout_s`` without a full line."""
        if self._port is None:
            raise ConnectionError("link closed")
        deadline = time.monotonic() + timeout_s
        while terminator not in self._buf:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no full reply line within {timeout_s:g} s")
            try:
                self._port.timeout = remaining
                waiting = int(getattr(self._port, "in_waiting", 0) or 0)
                chunk = self._port.read(max(1, waiting))
            except (self._serial_exc, OSError) as exc:
                raise ConnectionError(f"read failed: {exc}") from exc
            self._buf += bytes(chunk)
        line, _, self._buf = self._buf.partition(terminator)
        return line + terminator

    def close(self) -> None:
        """Close the port."""
        if self._port is not None:
            try:
                self._port.close()
            finally:
                self._port = None
