"""A line transport over a pyserial port: RS-232/USB ports, ``socket://`` URLs, ptys.

The port is made by :func:`serial.serial_for_url` (or a factory of the same signature, for
tests), so ``/dev/ttyUSB0``, ``COM3``, ``socket://host:port``, ``loop://`` and a
pseudo-terminal's path all work. pyserial is imported when the first port is opened, so a
station without a serial instrument does not need it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Mapping
from typing import Any, Protocol

from drivers.transport._errors import LinkError, TransportTimeout

__all__ = ["PortFactory", "SerialPort", "SerialTransport"]


class SerialPort(Protocol):
    """What the transport uses of a pyserial port (``serial_for_url`` returns one)."""

    def write(self, data: bytes) -> int | None:
        """Write bytes."""
        ...

    def read_until(self, expected: bytes = ..., size: int | None = ...) -> bytes:
        """Read up to and including ``expected``, or what came before the timeout."""
        ...

    def reset_input_buffer(self) -> None:
        """Discard received, unread bytes."""
        ...

    def close(self) -> None:
        """Close the port."""
        ...


PortFactory = Callable[..., SerialPort]


def _serial_errors() -> tuple[type[Exception], ...]:
    import serial

    return (serial.SerialException, OSError)


class SerialTransport:
    """A pyserial port carrying terminated lines.

    Parameters
    ----------
    url : str
        Anything :func:`serial.serial_for_url` opens.
    name : str
        Station name of the instrument, in error messages.
    terminator : bytes
        End of a reply line.
    timeout_s : float
        Read and write timeout of the port (``timeout``, ``write_timeout``), wall seconds;
        the default reply timeout of :meth:`read_line`.
    settings : mapping, optional
        Further keyword arguments of the factory (``baudrate``, ``bytesize``, ``parity``,
        ``stopbits``).
    max_line_bytes : int, optional
        A reply line longer than this is cut there (and reported as incomplete).
    flush_writes : bool
        Wait until every byte is out after each write (``port.flush()``).
    discard_on_open : bool
        Drop whatever input the port holds right after opening it.
    port_factory : callable, optional
        ``port_factory(url, **settings, timeout=..., write_timeout=...)``; default
        :func:`serial.serial_for_url`.
    """

    def __init__(
        self,
        url: str,
        *,
        name: str,
        terminator: bytes,
        timeout_s: float,
        settings: Mapping[str, Any] | None = None,
        max_line_bytes: int | None = None,
        flush_writes: bool = False,
        discard_on_open: bool = False,
        port_factory: PortFactory | None = None,
    ) -> None:
        if not terminator:
            raise ValueError("terminator must not be empty")
        self.url = str(url)
        self.name = name
        self.terminator = bytes(terminator)
        self.timeout_s = float(timeout_s)
        self.settings = dict(settings or {})
        self.max_line_bytes = max_line_bytes
        self.flush_writes = flush_writes
        self.discard_on_open = discard_on_open
        self.description = f"serial {self.url}"
        self._factory = port_factory
        self._port: SerialPort | None = None

    @property
    def port(self) -> SerialPort | None:
        """The open pyserial port (None when closed)."""
        return self._port

    @property
    def is_open(self) -> bool:
        """True while the port is open."""
        return self._port is not None

    def open(self) -> None:
        """Open the port (no-op when open); LinkError when it cannot be opened."""
        if self._port is not None:
            return
        import serial

        factory = self._factory if self._factory is not None else serial.serial_for_url
        try:
            port = factory(
                self.url, **self.settings, timeout=self.timeout_s, write_timeout=self.timeout_s
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(self.name, f"open {self.url}", str(exc)) from exc
        if self.discard_on_open:
            with contextlib.suppress(serial.SerialException, OSError):
                port.reset_input_buffer()
        self._port = port

    def close(self) -> None:
        """Close the port (idempotent; a broken port's failure to close is ignored)."""
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(*_serial_errors()):
                port.close()

    def _require(self, what: str) -> SerialPort:
        if self._port is None:
            raise LinkError(self.name, what, "link not open (call open())")
        return self._port

    def write_line(self, line: bytes) -> None:
        """Send ``line`` (and flush it out when ``flush_writes``)."""
        what = line.decode("ascii", "replace").strip()
        port = self._require(what)
        try:
            port.write(line)
            if self.flush_writes:
                port.flush()  # type: ignore[attr-defined]
        except _serial_errors() as exc:
            raise LinkError(self.name, what, f"write failed: {exc}") from exc

    def read_line(self, timeout_s: float | None = None) -> bytes:
        """One line up to and including the terminator.

        The port's read timeout is ``timeout_s`` (None: the transport's ``timeout_s``).
        TransportTimeout when no complete line came (its ``partial`` holds what did),
        LinkError when the read failed.
        """
        port = self._require("read line")
        try:
            wanted_s = self.timeout_s if timeout_s is None else timeout_s
            if getattr(port, "timeout", wanted_s) != wanted_s:
                port.timeout = wanted_s  # type: ignore[attr-defined]
            raw = port.read_until(self.terminator, self.max_line_bytes)
        except _serial_errors() as exc:
            text = str(exc) or type(exc).__name__
            reason = text if text.startswith("read failed") else f"read failed: {text}"
            raise LinkError(self.name, "read line", reason) from exc
        raw = bytes(raw)
        if not raw.endswith(self.terminator):
            wait_s = self.timeout_s if timeout_s is None else timeout_s
            what = "no reply" if not raw else f"incomplete reply {raw!r}"
            raise TransportTimeout(
                self.name, "read line", f"{what} within {wait_s:g} s", partial=raw
            )
        return raw

    def discard_input(self) -> None:
        """Drop the port's received, unread bytes."""
        port = self._require("discard input")
        try:
            port.reset_input_buffer()
        except _serial_errors() as exc:
            raise LinkError(self.name, "discard input", str(exc)) from exc
