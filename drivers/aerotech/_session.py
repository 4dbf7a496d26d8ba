"""One ASCII session with a Soloist: link, transactions, reply parsing, query retries.

:class:`SoloistSession` sends a command line and turns its reply line into the data after the
success character or into an exception: ``!`` → :class:`SoloistCommandError`, ``#`` →
:class:`SoloistFaultError` (after reading AXISFAULT once, to name the flags), ``$`` or no reply
→ :class:`SoloistTimeoutError`, an unknown status character → :class:`SoloistProtocolError`, a
dropped link → :class:`SoloistLinkError`. After a lost, garbled or undecodable reply it closes
the link, which the next command re-opens: a late reply must never answer the next command.
The link is a :mod:`drivers.transport` line transport (TCP, or pyserial for a serial port or
URL). Only ``SoloistSession._query`` retries, through :func:`drivers.transport.retry_query`
(bounded, exponential back-off on the clock).
"""

from __future__ import annotations

import math
from types import TracebackType
from typing import Any, Self

from drivers.aerotech._protocol import (
    SoloistCommandError,
    SoloistCommands,
    SoloistError,
    SoloistFaultError,
    SoloistLinkError,
    SoloistProtocolError,
    SoloistTimeoutError,
)
from drivers.aerotech._status import AxisFault, flag_names
from drivers.transport import (
    LineTransport,
    LinkError,
    SerialTransport,
    TcpTransport,
    TransportTimeout,
    retry_query,
)
from labgyro.core import Clock

__all__ = ["SoloistSession", "parse_int"]


def parse_int(data: str) -> int:
    """Decimal (or ``0x`` hex, or integral float) reply data as an int."""
    text = data.strip()
    try:
        return int(text, 0) if text.lower().startswith("0x") else int(text)
    except ValueError:
        value = float(text)  # "1.0000" from firmware that prints every number as a double
        if not value.is_integer():
            raise
        return int(value)


class SoloistSession:
    """The link and the transaction layer of the :class:`~drivers.aerotech.Soloist` driver.

    Parameters are those of the driver of the same name.
    """

    def __init__(
        self,
        address: tuple[str, int] | str,
        *,
        clock: Clock,
        commands: SoloistCommands | None,
        name: str,
        timeout_s: float,
        connect_timeout_s: float,
        query_retries: int,
        retry_backoff_s: float,
        baudrate: int,
    ) -> None:
        for label, value in (("timeout_s", timeout_s), ("connect_timeout_s", connect_timeout_s)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: {label} must be finite and > 0, got {value}")
        if not (math.isfinite(retry_backoff_s) and retry_backoff_s >= 0):
            raise ValueError(f"{name}: retry_backoff_s must be finite and >= 0")
        if query_retries < 0:
            raise ValueError(f"{name}: query_retries must be >= 0, got {query_retries}")
        if isinstance(address, tuple):
            host, port = address
            self.address: tuple[str, int] | str = (str(host), int(port))
        else:
            self.address = str(address)
        self.clock = clock
        self.name = name
        self.commands = commands if commands is not None else SoloistCommands()
        self.timeout_s = float(timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.query_retries = int(query_retries)
        self.retry_backoff_s = float(retry_backoff_s)
        self.baudrate = int(baudrate)
        self._link: LineTransport | None = None

    # ------------------------------------------------------------------ link
    @classmethod
    def open(cls, address: tuple[str, int] | str, **kwargs: Any) -> Self:
        """Make a driver (same arguments as the constructor) and connect it."""
        drv = cls(address, **kwargs)
        drv.connect()
        return drv

    @property
    def link_description(self) -> str:
        """``tcp host:port`` or ``serial URL``."""
        if isinstance(self.address, tuple):
            return f"tcp {self.address[0]}:{self.address[1]}"
        return f"serial {self.address}"

    @property
    def connected(self) -> bool:
        """True while the link is open."""
        return self._link is not None

    def _transport(self) -> LineTransport:
        """The line transport of ``address`` (not opened)."""
        term = self.commands.terminator.encode("ascii")
        if isinstance(self.address, tuple):
            host, port = self.address
            return TcpTransport(
                host,
                port,
                name=self.name,
                terminator=term,
                connect_timeout_s=self.connect_timeout_s,
            )
        return SerialTransport(
            self.address,
            name=self.name,
            terminator=term,
            timeout_s=self.connect_timeout_s,
            settings={"baudrate": self.baudrate},
            flush_writes=True,
            discard_on_open=True,
        )

    def connect(self) -> None:
        """Open the link (no-op when open); nothing is sent."""
        if self._link is not None:
            return
        link = self._transport()
        try:
            link.open()
        except LinkError as exc:
            reason = exc.reason
            if isinstance(self.address, str):
                reason = f"cannot open {self.address}: {reason}"
            raise SoloistLinkError(self.name, f"connect {self.link_description}", reason) from exc
        self._link = link

    def close(self) -> None:
        """Close the link (the table keeps its state: use :meth:`safe_state` first)."""
        link, self._link = self._link, None
        if link is not None:
            link.close()

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ protocol
    def _transact(
        self, command: str, *, timeout_s: float | None = None, _fault: bool = True
    ) -> str:
        """Send one command, read its reply line; the data after ``%`` or an exception."""
        self.connect()
        link = self._link
        assert link is not None
        term = self.commands.terminator.encode("ascii")
        wait_s = self.timeout_s if timeout_s is None else timeout_s
        try:
            link.write_line(command.encode("ascii") + term)
            raw = link.read_line(wait_s)
        except TransportTimeout as exc:
            self.close()  # a late reply must not answer the next command
            raise SoloistTimeoutError(
                self.name,
                command,
                f"no reply within {wait_s:g} s (link closed; the command may have been executed)",
            ) from exc
        except LinkError as exc:
            self.close()
            raise SoloistLinkError(
                self.name, command, f"{exc.reason} (the command may have been executed)"
            ) from exc
        return self._reply_data(command, raw, term, fault=_fault)

    def _reply_data(self, command: str, raw: bytes, term: bytes, *, fault: bool) -> str:
        """The data of a reply line after the success character, or the error it means."""
        c = self.commands
        try:
            line = raw[: -len(term)].decode("ascii").rstrip("\r")
        except UnicodeDecodeError as exc:
            self.close()
            raise SoloistProtocolError(self.name, command, f"non-ASCII reply {raw!r}") from exc
        status, data = line[:1], line[1:]
        if status == c.success_char:
            return data
        detail = f" ({data.strip()})" if data.strip() else ""
        if status == c.invalid_char:
            raise SoloistCommandError(
                self.name, command, f"controller refused the command as invalid{detail}"
            )
        if status == c.timeout_char:
            raise SoloistTimeoutError(
                self.name,
                command,
                f"controller reported a command timeout{detail}",
                controller=True,
            )
        if status == c.fault_char:
            word, text = self._fault_after_fault_reply(data) if fault else (None, "")
            raise SoloistFaultError(
                self.name,
                command,
                f"axis in fault{text or detail}; clear the cause, then acknowledge_faults()",
                word,
            )
        self.close()
        chars = f"{c.success_char} {c.invalid_char} {c.fault_char} {c.timeout_char}"
        raise SoloistProtocolError(
            self.name, command, f"garbled reply {raw!r} (status character not one of {chars})"
        )

    def _fault_after_fault_reply(self, data: str) -> tuple[AxisFault | None, str]:
        """Read AXISFAULT once after a ``#`` reply; the decoded word and a message part."""
        cmd = self.commands.fault_query
        try:
            word = parse_int(self._transact(cmd, _fault=False))
        except SoloistFaultError:
            try:  # some firmware answers queries with "#<data>" while faulted
                word = parse_int(data)
            except ValueError:
                return None, f" (fault flags unknown: {cmd} also answered a fault)"
        except (SoloistError, ValueError) as exc:
            return None, f" (fault flags unknown: {cmd} failed: {exc})"
        fault = AxisFault(word)
        names = ", ".join(flag_names(fault)) or "no flag set"
        return fault, f": {names} ({cmd}={word})"

    def _command(self, command: str, *, timeout_s: float | None = None) -> str:
        """A command that is never retried (motion, enable, parameter write)."""
        return self._transact(command, timeout_s=timeout_s)

    def _query(self, command: str) -> str:
        """An idempotent query: retried with back-off and reconnect on link trouble.

        Retried after a timeout (none or ``$``), a dropped link or a garbled reply; the
        last error's reason ends with ``(after N attempts)``.
        """
        return retry_query(
            lambda: self._transact(command),
            attempts=self.query_retries + 1,
            backoff_s=self.retry_backoff_s,
            clock=self.clock,
            what=f"{self.name} {command}",
            note="reason",
        )

    def _query_float(self, command: str, what: str) -> float:
        """A query whose reply is a finite number."""
        data = self._query(command)
        try:
            value = float(data)
        except ValueError as exc:
            raise SoloistProtocolError(
                self.name, command, f"{what} reply {data!r} is not a number"
            ) from exc
        if not math.isfinite(value):
            raise SoloistProtocolError(self.name, command, f"{what} reply {data!r} is not finite")
        return value

    def _query_int(self, command: str, what: str) -> int:
        """A query whose reply is an integer word."""
        data = self._query(command)
        try:
            return parse_int(data)
        except ValueError as exc:
            raise SoloistProtocolError(
                self.name, command, f"{what} reply {data!r} is not an integer"
            ) from exc
