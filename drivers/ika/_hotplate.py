"""Driver of an IKA hot plate over the NAMUR serial protocol (pyserial).

The link is opened with :func:`serial.serial_for_url`, so a real port (``/dev/ttyUSB0``,
``COM3``), a TCP bridge or the simulated plate (``socket://127.0.0.1:PORT``) and pyserial's
``loop://`` all work. Facts of the protocol (reference/instruments.md, "Hot plate"):

* 9600 baud, 7 data bits, even parity, 1 stop bit (constructor arguments: a Linux
  pseudo-terminal rejects 7E1, so the tests use 8N1 there).
* Upper-case commands, a space before a parameter, every line ends with space + CR + LF
  (``"OUT_SP_1 80 \\r\\n"``), 80 characters at most.
* Queries answer ``"<value> <channel>"`` (``IN_PV_2`` -> ``"25.3 2"``); ``IN_NAME`` answers the
  bare name. Writes (``OUT_SP_1 n``, ``START_1``, ``STOP_1``, ``RESET``, ``OUT_WD1@t``) get no
  reply, and the driver does not wait for one.
* Setpoints are integers. ``START_1`` may reset the setpoint, so :meth:`HotPlate.heat_to`
  sends ``START_1``, then ``OUT_SP_1``, then reads ``IN_SP_1`` back.

Decisions of this driver:

* **Integer rule: refuse, never round.** :meth:`HotPlate.set_setpoint_c` accepts only integral
  values (``80`` or ``80.0``); ``80.4`` raises :class:`ValueError` before anything is sent. A
  silent rounding would put the plate up to 0.5 K away from what the procedure recorded.
* **Limits before the wire.** NaN/inf, a negative setpoint or one above ``max_temp_c`` (the
  station limit) raise :class:`~labgyro.core.InterlockError` with nothing sent; the plate's
  safety temperature (``IN_SP_3``, a dial on the instrument that anyone may turn) is read
  before *every* setpoint, and a setpoint above it is refused before any write.
* **Read-back.** After ``OUT_SP_1`` the setpoint is read back; a difference raises
  :class:`HotPlateSetpointError` and, when the driver had started heating, ``STOP_1`` is sent
  first (the plate would otherwise regulate to a value nobody asked for).
* **Stale input is discarded before every query** (a late reply to a timed-out query, or the
  watchdog-time echo some firmware sends after ``OUT_WD1@t``), a line that arrives late anyway
  is skipped (up to ``MAX_SKIPPED_LINES``, within the timeout), and the reply's channel number
  must match the query's, so an answer is never taken for another query's. (A stale reply to
  the *same* query cannot be told from a fresh one: NAMUR replies carry no sequence number.)
* Queries are retried (``retries`` extra attempts, backoff ``backoff_s * 2**k`` waited on the
  station clock, :func:`drivers.transport.retry_query`; a dropped link is reopened between
  attempts). Writes are never retried except ``STOP_1`` by :meth:`HotPlate.safe_state`:
  without an acknowledgement a repeat cannot be told from a first try, and ``START_1`` is
  not idempotent (it may reset the setpoint).

The link is a :class:`drivers.transport.SerialTransport`.
"""

from __future__ import annotations

import contextlib
import math
import numbers
import threading
from collections.abc import Callable
from types import TracebackType
from typing import Any

import serial

from drivers.transport import (
    LinkError,
    PortFactory,
    ReplyError,
    SerialPort,
    SerialTransport,
    TransportTimeout,
    retry_query,
)
from labgyro.core import Clock, InstrumentError, InterlockError, WallClock, retry

__all__ = [
    "HotPlate",
    "HotPlateError",
    "HotPlateLinkError",
    "HotPlateProtocolError",
    "HotPlateSetpointError",
    "HotPlateTimeoutError",
]

LINE_END = " \r\n"
"""Terminator of every command line (space, CR, LF)."""
REPLY_END = b"\r\n"
MAX_LINE_CHARS = 80
WATCHDOG_RANGE_S = (20, 1500)
"""Watchdog times the NAMUR ``OUT_WD1@t`` command accepts (IKA manuals), seconds."""
SETPOINT_READBACK_TOL_C = 0.05
MAX_SKIPPED_LINES = 3
"""Lines a query may skip (stale replies, echoes) before its own reply."""


class HotPlateError(InstrumentError):
    """A hot-plate command failed; names the instrument, the command and the reason."""


class HotPlateTimeoutError(HotPlateError, TransportTimeout):
    """A query got no (complete) reply within the timeout, after every retry."""


class HotPlateProtocolError(HotPlateError, ReplyError):
    """A reply could not be understood: not ASCII, wrong shape, or another channel's."""


class HotPlateLinkError(HotPlateError, LinkError):
    """The serial link itself failed: port not open, cannot open, write or read failed."""


class HotPlateSetpointError(HotPlateError):
    """The setpoint read back (``IN_SP_1``) is not the one written."""


class HotPlate:
    """An IKA hot plate (C-MAG HS, RCT, RET ...) on a NAMUR serial link.

    Parameters
    ----------
    url : str
        Anything :func:`serial.serial_for_url` opens: ``/dev/ttyUSB0``, ``COM3``,
        ``socket://host:port``, ``loop://``.
    max_temp_c : float
        The station's temperature limit: no setpoint above it is ever sent.
    baudrate, bytesize, parity, stopbits
        Serial settings; the NAMUR defaults are 9600 7E1 (use 8N1 on a pseudo-terminal).
    timeout_s : float
        Read (and write) timeout of one attempt, in wall seconds.
    retries : int
        Extra attempts of a query after a timeout, a garbled reply or a dropped link.
    backoff_s : float
        Wait before the first retry, doubled for each further one (on ``clock``).
    clock : Clock, optional
        The station clock every wait goes through (default: a :class:`WallClock`).
    name : str
        Station name of the instrument, used in error messages.
    port_factory : callable, optional
        Makes the port: ``port_factory(url, baudrate=..., bytesize=..., parity=...,
        stopbits=..., timeout=..., write_timeout=...)``; default
        :func:`serial.serial_for_url`. Tests pass a scripted fake.
    """

    def __init__(
        self,
        url: str,
        *,
        max_temp_c: float,
        baudrate: int = 9600,
        bytesize: int = serial.SEVENBITS,
        parity: str = serial.PARITY_EVEN,
        stopbits: float = serial.STOPBITS_ONE,
        timeout_s: float = 1.0,
        retries: int = 2,
        backoff_s: float = 0.1,
        clock: Clock | None = None,
        name: str = "hotplate",
        port_factory: PortFactory | None = None,
    ) -> None:
        if not (math.isfinite(max_temp_c) and max_temp_c > 0):
            raise ValueError(f"max_temp_c must be a positive finite number, got {max_temp_c}")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be positive, got {timeout_s}")
        if retries < 0 or backoff_s < 0:
            raise ValueError("retries and backoff_s must be >= 0")
        self.url = url
        self.max_temp_c = float(max_temp_c)
        self.baudrate = int(baudrate)
        self.bytesize = int(bytesize)
        self.parity = str(parity)
        self.stopbits = stopbits
        self.timeout_s = float(timeout_s)
        self.retries = int(retries)
        self.backoff_s = float(backoff_s)
        self.clock: Clock = clock if clock is not None else WallClock()
        self.name = name
        self._link = SerialTransport(
            url,
            name=name,
            terminator=REPLY_END,
            timeout_s=self.timeout_s,
            settings={
                "baudrate": self.baudrate,
                "bytesize": self.bytesize,
                "parity": self.parity,
                "stopbits": self.stopbits,
            },
            max_line_bytes=MAX_LINE_CHARS + 2,
            port_factory=port_factory,
        )
        self._lock = threading.RLock()
        self._heating: bool | None = None
        self._watchdog_s: int | None = None

    # ------------------------------------------------------------------ link
    def open(self) -> HotPlate:
        """Open the serial link (no-op when open); returns ``self``."""
        with self._lock:
            try:
                self._link.open()
            except LinkError as exc:
                raise HotPlateLinkError(self.name, exc.command, exc.reason) from exc
            return self

    def close(self) -> None:
        """Close the link (no-op when closed). Does not stop heating: see :meth:`safe_state`."""
        with self._lock:
            self._link.close()  # closing a broken link: nothing left to do

    @property
    def is_open(self) -> bool:
        """True while the link is open."""
        return self._link.is_open

    @property
    def _port(self) -> SerialPort | None:
        """The pyserial port of the link (None when closed)."""
        return self._link.port

    def __enter__(self) -> HotPlate:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _reopen(self) -> None:
        self.close()
        self.open()

    # ------------------------------------------------------------------ lines
    @staticmethod
    def format_line(command: str, parameter: str | None = None) -> bytes:
        """The exact bytes of one NAMUR command line.

        Parameters
        ----------
        command : str
            Upper-case command (``"IN_PV_2"``, ``"OUT_WD1@30"``).
        parameter : str, optional
            Parameter, sent after one space (``"80"`` for ``OUT_SP_1``).

        Returns
        -------
        bytes
            ASCII line terminated by space + CR + LF, e.g. ``b"OUT_SP_1 80 \\r\\n"``.
        """
        text = command if parameter is None else f"{command} {parameter}"
        if text != text.upper() or not text.isascii():
            raise ValueError(f"NAMUR commands are upper-case ASCII, got {text!r}")
        line = text + LINE_END
        if len(line) > MAX_LINE_CHARS:
            raise ValueError(f"NAMUR lines are at most {MAX_LINE_CHARS} characters: {text!r}")
        return line.encode("ascii")

    def _require_open(self, command: str) -> None:
        if not self._link.is_open:
            raise HotPlateLinkError(self.name, command, "link not open (call open())")

    def _send(self, command: str, parameter: str | None = None) -> None:
        line = self.format_line(command, parameter)
        try:
            self._link.write_line(line)
        except LinkError as exc:
            raise HotPlateLinkError(self.name, line.decode("ascii").strip(), exc.reason) from exc

    def _read_reply(self, command: str) -> str:
        try:
            raw = self._link.read_line()
        except LinkError as exc:
            raise HotPlateLinkError(self.name, command, exc.reason) from exc
        except TransportTimeout as exc:
            what = "no reply" if not exc.partial else f"incomplete reply {exc.partial!r}"
            raise HotPlateTimeoutError(
                self.name, command, f"{what} within {self.timeout_s:g} s"
            ) from None
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            raise HotPlateProtocolError(
                self.name, command, f"garbled (non-ASCII) reply {raw!r}"
            ) from None
        text = text.strip()
        if not text or not text.isprintable():
            raise HotPlateProtocolError(self.name, command, f"garbled reply {raw!r}")
        return text

    def _write(self, command: str, parameter: str | None = None) -> None:
        """Send one write; no reply is expected or waited for."""
        with self._lock:
            self._send(command, parameter)

    def _query(self, command: str, parse: Callable[[str], Any]) -> Any:
        """Send a query and parse its reply, retrying with backoff.

        ``parse`` raises :class:`HotPlateProtocolError` for a reply it cannot accept. A link
        that was never opened fails at once (retrying cannot help); after a link error the
        next attempt reopens it. Stale input is discarded before every attempt.
        """
        with self._lock:
            self._require_open(command)
            reopen = [False]

            def once() -> Any:
                if reopen[0]:
                    self._reopen()  # a dropped link: reconnect before trying again
                try:
                    self._link.discard_input()  # a late reply or an echo is not ours
                except LinkError as exc:
                    raise HotPlateLinkError(self.name, command, exc.reason) from exc
                self._send(command)
                return self._read_parsed(command, parse)

            def failed(attempt: int, exc: Exception, wait_s: float) -> None:
                reopen[0] = isinstance(exc, HotPlateLinkError)

            return retry_query(
                once,
                attempts=self.retries + 1,
                backoff_s=self.backoff_s,
                clock=self.clock,
                what=f"{self.name} {command}",
                on_retry=failed,
                note="reason_if_retried",
            )

    def _read_parsed(self, command: str, parse: Callable[[str], Any]) -> Any:
        """Read this query's reply, skipping up to ``MAX_SKIPPED_LINES`` lines that are not.

        A line that does not parse may be stale (a late reply, an echo) that arrived after the
        input was discarded; the reply to this query comes after it. When nothing valid follows
        within the timeout, the first bad line's error is raised (not a timeout).
        """
        first_bad: HotPlateProtocolError | None = None
        for _ in range(MAX_SKIPPED_LINES + 1):
            try:
                return parse(self._read_reply(command))
            except HotPlateProtocolError as exc:
                first_bad = first_bad or exc
            except HotPlateTimeoutError:
                if first_bad is not None:
                    raise first_bad from None
                raise
        assert first_bad is not None
        raise first_bad

    def _query_value(self, command: str, channel: int) -> float:
        def parse(text: str) -> float:
            parts = text.split()
            if len(parts) != 2:
                raise HotPlateProtocolError(
                    self.name, command, f"expected '<value> {channel}', got {text!r}"
                )
            try:
                value = float(parts[0])
                got_channel = int(parts[1])
            except ValueError:
                raise HotPlateProtocolError(
                    self.name, command, f"expected '<value> {channel}', got {text!r}"
                ) from None
            if got_channel != channel:
                raise HotPlateProtocolError(
                    self.name,
                    command,
                    f"reply {text!r} is for channel {got_channel}, not {channel}",
                )
            if not math.isfinite(value):
                raise HotPlateProtocolError(self.name, command, f"non-finite value {text!r}")
            return value

        result: float = self._query(command, parse)
        return result

    # ------------------------------------------------------------------ queries
    def identify(self) -> str:
        """Instrument name (``IN_NAME``), e.g. ``"C-MAG HS7"``."""

        def parse(text: str) -> str:
            parts = text.split()
            if len(parts) == 2 and parts[1].isdigit():
                with contextlib.suppress(ValueError):
                    float(parts[0])
                    raise HotPlateProtocolError(
                        self.name, "IN_NAME", f"{text!r} is a value reply, not a name"
                    )
            return text

        name: str = self._query("IN_NAME", parse)
        return name

    def plate_temp_c(self) -> float:
        """Plate (heater) temperature in °C (``IN_PV_2``)."""
        return self._query_value("IN_PV_2", 2)

    def probe_temp_c(self) -> float:
        """External probe (PT1000) temperature in °C (``IN_PV_1``)."""
        return self._query_value("IN_PV_1", 1)

    def setpoint_c(self) -> float:
        """Temperature setpoint in °C (``IN_SP_1``)."""
        return self._query_value("IN_SP_1", 1)

    def safety_temp_c(self) -> float:
        """The plate's safety temperature (its dial) in °C (``IN_SP_3``)."""
        return self._query_value("IN_SP_3", 3)

    # ------------------------------------------------------------------ limits
    def check_setpoint_c(self, temp_c: float) -> int:
        """Validate a setpoint against the integer rule and the station limit; no I/O.

        Parameters
        ----------
        temp_c : float
            Requested setpoint in °C.

        Returns
        -------
        int
            The setpoint as the integer that will be sent.

        Raises
        ------
        InterlockError
            NaN/inf, below 0 °C or above ``max_temp_c``.
        ValueError
            Not integral (e.g. ``80.5``): the plate takes integers and the driver does not round.
        """
        if isinstance(temp_c, bool) or not isinstance(temp_c, numbers.Real):
            raise TypeError(f"setpoint must be a number, got {type(temp_c).__name__}")
        value = float(temp_c)
        if not math.isfinite(value):
            raise InterlockError(f"{self.name}: setpoint {temp_c} °C is not finite; nothing sent")
        if value < 0 or value > self.max_temp_c:
            raise InterlockError(
                f"{self.name}: setpoint {temp_c:g} °C outside 0..{self.max_temp_c:g} °C "
                "(station limit); nothing sent"
            )
        if value != math.floor(value):
            raise ValueError(
                f"{self.name}: setpoints are integers (°C); got {temp_c!r} — round it "
                "explicitly (nothing sent)"
            )
        return int(value)

    def _check_against_safety(self, setpoint: int, command: str) -> None:
        safety = self.safety_temp_c()
        if setpoint > safety:
            raise InterlockError(
                f"{self.name}: {command} {setpoint} °C is above the plate's safety temperature "
                f"({safety:g} °C, IN_SP_3); nothing sent"
            )

    def _write_and_verify_setpoint(self, setpoint: int) -> None:
        """``OUT_SP_1 n`` then ``IN_SP_1``; on any failure stop heating if it was started."""
        command = f"OUT_SP_1 {setpoint}"
        try:
            self._write("OUT_SP_1", str(setpoint))
            back = self.setpoint_c()
            if abs(back - setpoint) > SETPOINT_READBACK_TOL_C:
                raise HotPlateSetpointError(
                    self.name, command, f"wrote {setpoint} °C, read back {back:g} °C (IN_SP_1)"
                )
        except HotPlateError as exc:
            if not self._heating:
                raise
            reason = exc.reason
            try:
                self.stop_heating()
                reason += "; heating stopped (STOP_1 sent)"
            except HotPlateError as stop_exc:
                reason += f"; STOP_1 could not be sent either: {stop_exc.reason}"
            raise type(exc)(self.name, exc.command, reason) from exc

    # ------------------------------------------------------------------ writes
    def set_setpoint_c(self, temp_c: float) -> int:
        """Set the temperature setpoint and verify it (``OUT_SP_1 n``, then ``IN_SP_1``).

        Checks, in order: the integer rule and the station limit (no I/O), the plate's safety
        temperature (``IN_SP_3`` is read; no write before it passes). Then writes and reads
        back. Does not start heating; note that a later ``START_1`` may reset the setpoint
        (use :meth:`heat_to`).

        Parameters
        ----------
        temp_c : float
            Setpoint in °C; must be integral.

        Returns
        -------
        int
            The setpoint now on the plate.

        Raises
        ------
        InterlockError
            Refused (nothing written): non-finite, outside 0..``max_temp_c``, or above the
            plate's safety temperature.
        ValueError
            Not integral (nothing sent).
        HotPlateSetpointError
            The read-back differs (heating is stopped first if the driver started it).
        """
        setpoint = self.check_setpoint_c(temp_c)
        with self._lock:
            self._check_against_safety(setpoint, "OUT_SP_1")
            self._write_and_verify_setpoint(setpoint)
        return setpoint

    def heat_to(self, temp_c: float) -> int:
        """Start heating towards ``temp_c``: ``START_1``, ``OUT_SP_1 n``, read back ``IN_SP_1``.

        ``START_1`` comes first because it may reset the setpoint. Every limit (see
        :meth:`set_setpoint_c`) is checked before ``START_1`` is sent; a read-back mismatch
        stops heating (``STOP_1``) and raises :class:`HotPlateSetpointError`.

        Parameters
        ----------
        temp_c : float
            Setpoint in °C; must be integral.

        Returns
        -------
        int
            The setpoint now on the plate.
        """
        setpoint = self.check_setpoint_c(temp_c)
        with self._lock:
            self._check_against_safety(setpoint, "OUT_SP_1")
            self.start_heating()
            self._write_and_verify_setpoint(setpoint)
        return setpoint

    def start_heating(self) -> None:
        """Switch the heater on (``START_1``, no reply).

        The plate may reset its setpoint on ``START_1``: prefer :meth:`heat_to`.
        """
        self._write("START_1")
        self._heating = True

    def stop_heating(self) -> None:
        """Switch the heater off (``STOP_1``, no reply)."""
        self._write("STOP_1")
        self._heating = False

    def reset(self) -> None:
        """Reset the plate to normal operation (``RESET``, no reply); heating is off after."""
        self._write("RESET")
        self._heating = False
        self._watchdog_s = None

    def set_watchdog(self, timeout_s: int) -> None:
        """Arm (or feed) watchdog mode 1 (``OUT_WD1@t``, no reply awaited).

        In mode 1 the plate switches heating off and shows ER 2 when no command arrives for
        ``timeout_s`` seconds. (IKA manuals say the command must be re-sent within the time;
        re-sending it is how to feed the watchdog whatever the firmware counts.)

        Parameters
        ----------
        timeout_s : int
            Watchdog time in whole seconds, 20..1500.
        """
        if isinstance(timeout_s, bool) or not isinstance(timeout_s, numbers.Real):
            raise TypeError(f"watchdog time must be a number, got {type(timeout_s).__name__}")
        lo, hi = WATCHDOG_RANGE_S
        value = float(timeout_s)
        if not (math.isfinite(value) and value == math.floor(value) and lo <= value <= hi):
            raise ValueError(
                f"{self.name}: watchdog time must be a whole number of seconds in {lo}..{hi}, "
                f"got {timeout_s!r} (nothing sent)"
            )
        self._write(f"OUT_WD1@{int(value)}")
        self._watchdog_s = int(value)

    # ------------------------------------------------------------------ safety and records
    @property
    def heating_commanded(self) -> bool | None:
        """What the driver last commanded (None: nothing yet). NAMUR has no status query."""
        return self._heating

    def safe_state(self) -> None:
        """Stop heating (``STOP_1``), trying hard even on a flaky link.

        The port is (re)opened if needed and ``STOP_1`` written up to ``retries + 1`` times
        until one write succeeds (backoff on the clock between attempts). NAMUR writes are not
        acknowledged, so "made safe" means "``STOP_1`` was written"; the plate's own watchdog
        (:meth:`set_watchdog`) is the protection for a link that is entirely gone.

        Raises
        ------
        HotPlateError
            ``STOP_1`` could not be written; the reason lists every attempt's failure.
        """
        with self._lock:
            failures: list[str] = []

            def once() -> None:
                try:
                    if not self.is_open or failures:
                        self._reopen()
                    self._send("STOP_1")
                except HotPlateError as exc:
                    failures.append(f"attempt {len(failures) + 1}: {exc.reason}")
                    raise

            try:
                # the one repeated write: STOP_1 twice is STOP_1 (see the module notes)
                retry(
                    once,
                    attempts=self.retries + 1,
                    backoff_s=self.backoff_s,
                    clock=self.clock,
                    retry_on=(HotPlateError,),
                    what=f"{self.name} safe state STOP_1",
                )
            except HotPlateError:
                raise HotPlateError(
                    self.name,
                    "safe state",
                    "heating NOT confirmed off: STOP_1 could not be written ("
                    + "; ".join(failures)
                    + ")",
                ) from None
            self._heating = False

    def snapshot(self) -> dict[str, Any]:
        """Identity, temperatures, setpoints and link settings, in plain types (run file)."""
        return {
            "url": self.url,
            "identity": self.identify(),
            "plate_temp_c": self.plate_temp_c(),
            "probe_temp_c": self.probe_temp_c(),
            "setpoint_c": self.setpoint_c(),
            "safety_temp_c": self.safety_temp_c(),
            "max_temp_c": self.max_temp_c,
            "heating_commanded": self._heating,
            "watchdog_s": self._watchdog_s,
            "serial": {
                "baudrate": self.baudrate,
                "bytesize": self.bytesize,
                "parity": self.parity,
                "stopbits": self.stopbits,
                "timeout_s": self.timeout_s,
            },
        }
