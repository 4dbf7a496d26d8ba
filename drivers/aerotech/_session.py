"""One ASCII session with a Soloist: link, transactions, reply parsing, query retries.

:class:`SoloistSession` sends a command line and turns its reply line into the data after the
success character or into an exception: ``!`` → :class:`SoloistCommandError`, ``#`` →
:class:`SoloistFaultError` (after reading AXISFAULT once, to name the flags), ``$`` or no reply
→ :class:`SoloistTimeoutError`, an unknown status character → :class:`SoloistProtocolError`, a
dropped link → :class:`SoloistLinkError`. After a lost, garbled or undecodable reply it closes
the link, which the next command re-opens: a late reply must never answer the next command.
Only ``SoloistSession._query`` retries (bounded, exponential back-off on the clock).
"""

from __future__ import annotations

import math
from types import TracebackType
from typing import Any, Self

from drivers.aerotech._link import Link, SerialLink, TcpLink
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
from labgyro.core import Clock

__all__ = ["SoloistSession", "parse_int"]

_RETRYABLE = (SoloistTimeoutError, SoloistLinkError, SoloistProtocolError)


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
        self._link: Link | None = None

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

    def connect(self) -> None:
        """Open the link (no-op when open); nothing is sent."""
        if self._link is not None:
            return
        try:
            if isinstance(self.address, tuple):
                self._link = TcpLink(self.address[0], self.address[1], self.connect_timeout_s)
            else:
                self._link = SerialLink(self.address, self.baudrate, self.connect_timeout_s)
        except ConnectionError as exc:
            raise SoloistLinkError(self.name, f"connect {self.link_description}", str(exc)) from exc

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
        c = self.commands
        self.connect()
        link = self._link
        assert link is not None
        term = c.terminator.encode("ascii")
        wait_s = self.timeout_s if timeout_s is None else timeout_s
        try:
            link.write(command.encode("ascii") + term)
            raw = link.read_line(term, wait_s)
        except TimeoutError as exc:
            self.close()  # a late reply must not answer the next command
            raise SoloistTimeoutError(
                self.name,
                command,
                f"no reply within {wait_s:g} s (link closed; the command may have been executed)",
            ) from exc
        except ConnectionError as exc:
            self.close()
            raise SoloistLinkError(
                self.name, command, f"{exc} (the command may have been executed)"
            ) from exc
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
            fault, text = self._fault_after_fault_reply(data) if _fault else (None, "")
            raise SoloistFaultError(
                self.name,
                command,
                f"axis in fault{text or detail}; clear the cause, then acknowledge_faults()",
                fault,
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
        """An idempotent query: retried with back-off and reconnect on link trouble."""
        attempts = self.query_retries + 1
        for i in range(attempts):
            try:
                return self._transact(command)
            except _RETRYABLE as exc:
                if i + 1 >= attempts:
                    exc.reason = f"{exc.reason} (after {attempts} attempts)"
                    exc.args = (f"{exc.instrument}: {exc.command}: {exc.reason}",)
                    raise
                self.clock.sleep(self.retry_backoff_s * 2**i)
        raise AssertionError("unreachable")  # pragma: no cover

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
