"""A line transport over a TCP socket (the Soloist's Ethernet ASCII interface)."""

from __future__ import annotations

import contextlib
import socket
import time

from drivers.transport._errors import LinkError, TransportTimeout

__all__ = ["TcpTransport"]


def _command_of(line: bytes) -> str:
    """A sent line as an error message names it."""
    return line.decode("ascii", "replace").strip()


class TcpTransport:
    """A TCP connection carrying terminated lines (``TCP_NODELAY`` set).

    Socket reads time out in wall time (this is I/O, not a wait of a procedure).

    Parameters
    ----------
    host : str
        Peer address.
    port : int
        Peer port.
    name : str
        Station name of the instrument, in error messages.
    terminator : bytes
        End of a reply line.
    connect_timeout_s : float
        Timeout of opening the connection.
    timeout_s : float
        Default reply timeout of :meth:`read_line`.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        name: str,
        terminator: bytes,
        connect_timeout_s: float,
        timeout_s: float = 2.0,
    ) -> None:
        if not terminator:
            raise ValueError("terminator must not be empty")
        self.host = str(host)
        self.port = int(port)
        self.name = name
        self.terminator = bytes(terminator)
        self.connect_timeout_s = float(connect_timeout_s)
        self.timeout_s = float(timeout_s)
        self.description = f"tcp {self.host}:{self.port}"
        self._sock: socket.socket | None = None
        self._buf = b""

    @property
    def is_open(self) -> bool:
        """True while the socket is open."""
        return self._sock is not None

    def open(self) -> None:
        """Connect (no-op when connected); LinkError when the peer cannot be reached."""
        if self._sock is not None:
            return
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout_s)
        except OSError as exc:
            raise LinkError(
                self.name,
                f"open {self.description}",
                f"cannot connect to {self.host}:{self.port}: {exc}",
            ) from exc
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock, self._buf = sock, b""

    def close(self) -> None:
        """Close the socket (idempotent)."""
        sock, self._sock = self._sock, None
        self._buf = b""
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()

    def _require(self, what: str) -> socket.socket:
        if self._sock is None:
            raise LinkError(self.name, what, "link not open (call open())")
        return self._sock

    def write_line(self, line: bytes) -> None:
        """Send every byte of ``line``."""
        sock = self._sock
        if sock is None:  # the line names the command in the error (decoded only then)
            sock = self._require(_command_of(line))
        try:
            sock.sendall(line)
        except OSError as exc:
            raise LinkError(self.name, _command_of(line), f"send failed: {exc}") from exc

    def read_line(self, timeout_s: float | None = None) -> bytes:
        """One line up to and including the terminator; TransportTimeout after ``timeout_s``."""
        sock = self._require("read line")
        wait_s = self.timeout_s if timeout_s is None else float(timeout_s)
        deadline = time.monotonic() + wait_s
        while self.terminator not in self._buf:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TransportTimeout(
                    self.name,
                    "read line",
                    f"no full reply line within {wait_s:g} s",
                    partial=self._buf,
                )
            sock.settimeout(remaining)
            try:
                chunk = sock.recv(4096)
            except TimeoutError:
                continue
            except OSError as exc:
                raise LinkError(self.name, "read line", f"receive failed: {exc}") from exc
            if not chunk:
                raise LinkError(self.name, "read line", "connection closed by the instrument")
            self._buf += chunk
        line, _, self._buf = self._buf.partition(self.terminator)
        return line + self.terminator

    def discard_input(self) -> None:
        """Drop buffered bytes and whatever the socket holds now (no wait)."""
        sock = self._require("discard input")
        self._buf = b""
        try:
            sock.setblocking(False)
            while sock.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            raise LinkError(self.name, "discard input", str(exc)) from exc
        finally:
            with contextlib.suppress(OSError):
                sock.setblocking(True)
