"""Driver of the Agilent/Keysight N9010A EXA signal analyzer (SCPI over LAN, through pyvisa).

The analyzer is reached through pyvisa with the pure-Python pyvisa-py backend
(``ResourceManager("@py")``), as a raw SCPI socket (``TCPIP0::HOST::5025::SOCKET``) or a
VXI-11 instrument (``TCPIP0::HOST::inst0::INSTR``); every line ends with LF both ways.

Commands used (SCPI, short forms; reference/instruments.md)::

    *IDN?  *CLS  :SYST:ERR?
    :SENS:FREQ:CENT <Hz>   :SENS:FREQ:CENT?      centre frequency
    :SENS:FREQ:SPAN <Hz>   :SENS:FREQ:SPAN?      span
    :SENS:BAND:RES <Hz>    :SENS:BAND:RES?       resolution bandwidth
    :SENS:SWE:POIN <n>     :SENS:SWE:POIN?       trace points
    :UNIT:POW DBM                                trace and marker unit
    :INIT:CONT OFF|ON      :INIT:IMM;*OPC?       single sweep, wait for its end
    :CALC:MARK1:MAX  :CALC:MARK1:X?  :CALC:MARK1:Y?           marker 1 to the peak
    :FORM:DATA REAL,32  :FORM:BORD SWAP  :TRAC:DATA? TRACE1   trace as an IEEE 488.2
                                                               definite-length block

A measurement is seven exchanges, four of them round trips: commands that belong together
go in one program message (IEEE 488.2 compound messages, units separated by ``;``), and a
compound query's response units come back in one line, separated by ``;`` in order::

    *CLS;:UNIT:POW DBM;:SENS:FREQ:CENT <Hz>;:SENS:FREQ:SPAN <Hz>;:SENS:BAND:RES <Hz>;
        :SENS:SWE:POIN <n>            (one line)
    :SENS:FREQ:CENT?;:SENS:FREQ:SPAN?;:SENS:BAND:RES?;:SENS:SWE:POIN?;:SYST:ERR?
    :INIT:CONT OFF;:INIT:IMM;*OPC?
    :CALC:MARK1:MAX                then   :CALC:MARK1:X?;:CALC:MARK1:Y?
    :FORM:DATA REAL,32;:FORM:BORD SWAP    then   :TRAC:DATA? TRACE1

(the read-back of the settings serves the trace's frequency axis too: nothing between the
two changes it). The error reply is the last unit of its line, so a message holding ``;``
(``-221,"Settings conflict;..."``) is read whole.

Rules of the driver:

* every setting is validated before anything is sent (finite, span > 0, RBW within the
  instrument's range, centre within its frequency range, points 2..40001) and read back
  after it is sent: the analyzer snaps the RBW to its own steps, the read-back is what
  counts;
* only idempotent queries (``*IDN?``, the read-backs, marker and trace reads, the error
  queue) are retried — bounded, exponential back-off on the station clock
  (:func:`drivers.transport.retry_query`, on :func:`labgyro.core.retry`), after a timeout,
  a dropped link or an unreadable reply;
  settings and the sweep trigger are never repeated blindly;
* after a timeout or an unreadable reply the VISA session is closed (a late reply could
  otherwise answer the next query) and re-opened by the next command (the session is a
  :class:`drivers.transport.VisaTransport`, a thin adapter over the pyvisa resource);
* every failure is an :class:`~labgyro.core.InstrumentError` naming the instrument (the
  station's name, ``spectrum``), the SCPI command and the reason;
* the safe state puts the analyzer back in continuous sweep (its front-panel normal): a
  spectrum analyzer drives nothing, so there is nothing dangerous to undo.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import asdict, dataclass
from types import TracebackType
from typing import Any, Self, TypeVar

import numpy as np

from drivers.transport import (
    LinkError,
    ReplyError,
    TransportTimeout,
    VisaTransport,
    retry_query,
)
from labgyro.core import Clock, InstrumentError

__all__ = [
    "N9010A",
    "Identity",
    "MarkerReading",
    "SpectrumCommandError",
    "SpectrumError",
    "SpectrumLinkError",
    "SpectrumReplyError",
    "SpectrumSettings",
    "SpectrumTimeoutError",
    "SpectrumTrace",
    "format_number",
]

T = TypeVar("T")

#: Largest number of trace points of the EXA.
MAX_POINTS = 40001


class SpectrumError(InstrumentError):
    """The spectrum analyzer refused, failed or did not answer a command."""


class SpectrumTimeoutError(SpectrumError, TransportTimeout):
    """No (complete) reply within the timeout; the link was closed."""


class SpectrumLinkError(SpectrumError, LinkError):
    """The VISA session could not be opened or broke."""


class SpectrumReplyError(SpectrumError, ReplyError):
    """A reply that cannot be parsed (garbled number, bad block, wrong length)."""


class SpectrumCommandError(SpectrumError):
    """The analyzer reported an error (its error queue) or took a different setting."""

    def __init__(
        self, instrument: str, command: str, reason: str, errors: list[tuple[int, str]]
    ) -> None:
        super().__init__(instrument, command, reason)
        self.errors = errors


@dataclass(frozen=True)
class Identity:
    """The four fields of the ``*IDN?`` reply."""

    manufacturer: str
    model: str
    serial: str
    firmware: str

    @classmethod
    def parse(cls, text: str) -> Identity:
        """``"Agilent Technologies,N9010A,MY12345678,A.14.16"`` → Identity (ValueError if not
        four comma-separated fields)."""
        parts = [p.strip() for p in text.strip().split(",")]
        if len(parts) != 4 or not parts[0] or not parts[1]:
            raise ValueError(f"*IDN? reply {text!r} is not 'maker,model,serial,firmware'")
        return cls(*parts)


@dataclass(frozen=True)
class SpectrumSettings:
    """Frequency axis and resolution bandwidth as the analyzer reads them back."""

    center_hz: float
    span_hz: float
    rbw_hz: float
    points: int

    @property
    def start_hz(self) -> float:
        """Left edge of the trace."""
        return self.center_hz - 0.5 * self.span_hz

    @property
    def stop_hz(self) -> float:
        """Right edge of the trace."""
        return self.center_hz + 0.5 * self.span_hz

    def frequency_axis(self) -> np.ndarray:
        """Frequency of every trace point: ``points`` evenly from start to stop (Hz)."""
        return np.linspace(self.start_hz, self.stop_hz, self.points)


@dataclass(frozen=True)
class SpectrumTrace:
    """One trace: frequency of every point (Hz) and the power there (dBm)."""

    frequency_hz: np.ndarray
    power_dbm: np.ndarray
    settings: SpectrumSettings

    def peak(self) -> MarkerReading:
        """The highest point of the trace."""
        i = int(np.argmax(self.power_dbm))
        return MarkerReading(float(self.frequency_hz[i]), float(self.power_dbm[i]))


@dataclass(frozen=True)
class MarkerReading:
    """Marker position: frequency (Hz) and power (dBm)."""

    freq_hz: float
    power_dbm: float


def format_number(value: float) -> str:
    """A number as sent in a SCPI setting: up to 12 significant digits, no unit (Hz)."""
    return format(float(value), ".12g")


_ERROR_REPLY = re.compile(r'^\s*([+-]?\d+)\s*,\s*"?(.*?)"?\s*$')


def parse_error(text: str) -> tuple[int, str]:
    """``'-222,"Data out of range"'`` → ``(-222, "Data out of range")`` (ValueError if not)."""
    m = _ERROR_REPLY.match(text)
    if m is None:
        raise ValueError(f"error-queue reply {text!r} is not 'code,\"message\"'")
    return int(m.group(1)), m.group(2)


def parse_number(text: str) -> float:
    """A finite number reply (NR1/NR2/NR3: ``+1.00000000E+04``) (ValueError if not)."""
    value = float(text.strip())
    if not math.isfinite(value):
        raise ValueError(f"reply {text!r} is not a finite number")
    return value


def parse_int(text: str) -> int:
    """An integer reply (an integral NR3 such as ``+1.001E+03`` is accepted)."""
    value = parse_number(text)
    if not value.is_integer():
        raise ValueError(f"reply {text!r} is not an integer")
    return int(value)


#: The compound query of the four settings that make a trace's frequency axis.
SETTINGS_QUERY = ":SENS:FREQ:CENT?;:SENS:FREQ:SPAN?;:SENS:BAND:RES?;:SENS:SWE:POIN?"


def _response_units(text: str, count: int) -> list[str]:
    """The ``count`` units of a compound query's response (``;``-separated); the last unit
    keeps any further ``;`` (an error message may hold one). ValueError if fewer."""
    units = text.strip().split(";", count - 1)
    if len(units) != count:
        raise ValueError(f"{len(units)} response units, expected {count}")
    return units


def parse_settings(text: str) -> SpectrumSettings:
    """The reply of :data:`SETTINGS_QUERY`: centre, span, RBW (NR3) and points."""
    center, span, rbw, points = _response_units(text, 4)
    return SpectrumSettings(
        parse_number(center), parse_number(span), parse_number(rbw), parse_int(points)
    )


def parse_settings_and_error(text: str) -> tuple[SpectrumSettings, tuple[int, str]]:
    """The reply of :data:`SETTINGS_QUERY` followed by ``:SYST:ERR?`` (the last unit)."""
    *settings, error = _response_units(text, 5)
    return parse_settings(";".join(settings)), parse_error(error)


def _parse_marker(text: str) -> MarkerReading:
    """The reply of ``:CALC:MARK1:X?;:CALC:MARK1:Y?``."""
    x, y = _response_units(text, 2)
    return MarkerReading(parse_number(x), parse_number(y))


class N9010A:
    """An Agilent/Keysight N9010A EXA signal analyzer over pyvisa (pyvisa-py backend).

    Parameters
    ----------
    resource : str
        VISA resource name, e.g. ``"TCPIP0::192.168.1.30::5025::SOCKET"``.
    clock : Clock
        The station clock: the retry back-off waits on it.
    name : str
        Station name of the instrument (``spectrum``), used in error messages.
    timeout_s : float
        Reply timeout of a command (wall time).
    sweep_timeout_s : float
        Reply timeout of ``:INIT:IMM;*OPC?`` (the end of a single sweep).
    connect_timeout_s : float
        Timeout of opening the VISA session.
    query_retries : int
        Extra attempts of an idempotent query after a timeout, a dropped link or an
        unreadable reply (0: none).
    retry_backoff_s : float
        Wait before the first retry (doubled at each further one), clock time.
    rbw_range_hz : (float, float)
        Resolution bandwidths the instrument accepts (EXA: 1 Hz to 8 MHz).
    freq_range_hz : (float, float)
        Centre frequencies the instrument accepts (EXA: 10 Hz up to 44 GHz by option; the
        upper bound is the span's too).
    visa_library : str
        pyvisa backend (``"@py"``: pyvisa-py).
    resource_manager : pyvisa.ResourceManager, optional
        Shared resource manager (else the driver opens and closes its own).
    """

    def __init__(
        self,
        resource: str,
        *,
        clock: Clock,
        name: str = "spectrum",
        timeout_s: float = 5.0,
        sweep_timeout_s: float = 60.0,
        connect_timeout_s: float = 5.0,
        query_retries: int = 2,
        retry_backoff_s: float = 0.1,
        rbw_range_hz: tuple[float, float] = (1.0, 8e6),
        freq_range_hz: tuple[float, float] = (10.0, 44e9),
        visa_library: str = "@py",
        resource_manager: Any = None,
    ) -> None:
        for label, value in (
            ("timeout_s", timeout_s),
            ("sweep_timeout_s", sweep_timeout_s),
            ("connect_timeout_s", connect_timeout_s),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: {label} must be finite and > 0, got {value}")
        if not (math.isfinite(retry_backoff_s) and retry_backoff_s >= 0):
            raise ValueError(f"{name}: retry_backoff_s must be finite and >= 0")
        if query_retries < 0:
            raise ValueError(f"{name}: query_retries must be >= 0, got {query_retries}")
        for label, (lo, hi) in (("rbw_range_hz", rbw_range_hz), ("freq_range_hz", freq_range_hz)):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"{name}: {label} must be 0 < low < high, got {(lo, hi)}")
        if not isinstance(resource, str) or not resource.strip():
            raise ValueError(f"{name}: resource must be a VISA resource name, got {resource!r}")
        self.resource = resource
        self.clock = clock
        self.name = name
        self.timeout_s = float(timeout_s)
        self.sweep_timeout_s = float(sweep_timeout_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.query_retries = int(query_retries)
        self.retry_backoff_s = float(retry_backoff_s)
        self.rbw_range_hz = (float(rbw_range_hz[0]), float(rbw_range_hz[1]))
        self.freq_range_hz = (float(freq_range_hz[0]), float(freq_range_hz[1]))
        self.visa_library = visa_library
        self._visa = VisaTransport(
            resource,
            name=name,
            timeout_s=self.timeout_s,
            connect_timeout_s=self.connect_timeout_s,
            visa_library=visa_library,
            resource_manager=resource_manager,
        )
        self._identity: Identity | None = None
        self._settings: SpectrumSettings | None = None  # last read-back

    # ------------------------------------------------------------------ session
    @classmethod
    def open(cls, resource: str, **kwargs: Any) -> Self:
        """Make a driver (constructor arguments) and open its VISA session (nothing is sent)."""
        drv = cls(resource, **kwargs)
        drv.connect()
        return drv

    @property
    def connected(self) -> bool:
        """True while the VISA session is open."""
        return self._visa.is_open

    def connect(self) -> None:
        """Open the VISA session (no-op when open)."""
        try:
            self._visa.open()
        except LinkError as exc:
            raise SpectrumLinkError(self.name, exc.command, exc.reason) from exc

    def _drop(self) -> None:
        """Close the session after trouble (the next command re-opens it)."""
        self._visa.close()

    def close(self) -> None:
        """Close the session (and the resource manager the driver opened)."""
        self._visa.close(release=True)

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

    # ------------------------------------------------------------------ transport
    def _io(self, command: str, call: Callable[[Any], T], *, timeout_s: float | None) -> T:
        """Run one VISA exchange; the transport's failures become :class:`SpectrumError`."""
        return self._mapped(
            command, lambda: self._visa.exchange(command, call, timeout_s=timeout_s)
        )

    def _mapped(self, command: str, exchange: Callable[[], T]) -> T:
        """Run ``exchange`` (one transport exchange) with its failures as SpectrumError."""
        self.connect()  # an open failure names the resource, not the command
        try:
            return exchange()
        except TransportTimeout as exc:
            raise SpectrumTimeoutError(
                self.name,
                command,
                f"{exc.reason} (session closed; a setting or trigger may have been executed)",
            ) from exc
        except ReplyError as exc:
            raise SpectrumReplyError(self.name, command, exc.reason) from exc
        except LinkError as exc:
            raise SpectrumLinkError(self.name, command, exc.reason) from exc

    def write(self, command: str) -> None:
        """Send one command line (never retried)."""
        self._io(command, lambda r: r.write(command), timeout_s=None)

    def _ask(self, command: str, *, timeout_s: float | None = None) -> str:
        """One query, one reply line (not retried)."""
        reply: str = self._io(command, lambda r: r.query(command), timeout_s=timeout_s)
        return reply

    def _query(self, command: str, parse: Callable[[str], T], what: str) -> T:
        """An idempotent query, parsed, retried on link trouble or an unreadable reply."""

        def once() -> T:
            text = self._ask(command)
            try:
                return parse(text)
            except ValueError as exc:
                self._drop()  # the stream may be out of step: start clean
                raise SpectrumReplyError(
                    self.name, command, f"{what} reply {text!r} unreadable: {exc}"
                ) from exc

        return self._retried(once, command)

    def _retried(self, call: Callable[[], T], command: str) -> T:
        return retry_query(
            call,
            attempts=self.query_retries + 1,
            backoff_s=self.retry_backoff_s,
            clock=self.clock,
            what=f"{self.name} {command}",
        )

    def query_number(self, command: str, what: str = "number") -> float:
        """An idempotent query whose reply is a finite number."""
        return self._query(command, parse_number, what)

    # ------------------------------------------------------------------ identity, errors
    def identity(self) -> Identity:
        """``*IDN?``, parsed (cached for the snapshot)."""
        self._identity = self._query("*IDN?", Identity.parse, "identity")
        return self._identity

    def clear_status(self) -> None:
        """``*CLS``: clear the error queue and the status registers."""
        self.write("*CLS")

    def errors(self, max_entries: int = 20) -> list[tuple[int, str]]:
        """Read the error queue until it reports ``0,"No error"`` (at most ``max_entries``)."""
        out: list[tuple[int, str]] = []
        for _ in range(max_entries):
            code, text = self._query(":SYST:ERR?", parse_error, "error queue")
            if code == 0:
                return out
            out.append((code, text))
        return out

    def check_errors(self, command: str) -> None:
        """Raise :class:`SpectrumCommandError` when the error queue holds anything."""
        errs = self.errors()
        if errs:
            text = "; ".join(f"{c},{t!r}" for c, t in errs)
            raise SpectrumCommandError(self.name, command, f"analyzer reported {text}", errs)

    # ------------------------------------------------------------------ validation
    def check_center_hz(self, center_hz: float) -> float:
        """The centre frequency if finite and within ``freq_range_hz``, else ValueError."""
        f = float(center_hz)
        lo, hi = self.freq_range_hz
        if not (math.isfinite(f) and lo <= f <= hi):
            raise ValueError(
                f"{self.name}: centre frequency {center_hz} Hz outside {lo:g}..{hi:g} Hz; "
                "nothing sent"
            )
        return f

    def check_span_hz(self, span_hz: float) -> float:
        """The span if finite, > 0 and at most the top frequency, else ValueError."""
        s = float(span_hz)
        if not (math.isfinite(s) and 0 < s <= self.freq_range_hz[1]):
            raise ValueError(
                f"{self.name}: span {span_hz} Hz must be finite, > 0 and <= "
                f"{self.freq_range_hz[1]:g} Hz; nothing sent"
            )
        return s

    def check_rbw_hz(self, rbw_hz: float) -> float:
        """The RBW if finite and within ``rbw_range_hz``, else ValueError."""
        r = float(rbw_hz)
        lo, hi = self.rbw_range_hz
        if not (math.isfinite(r) and lo <= r <= hi):
            raise ValueError(
                f"{self.name}: resolution bandwidth {rbw_hz} Hz outside {lo:g}..{hi:g} Hz; "
                "nothing sent"
            )
        return r

    @staticmethod
    def check_points(points: int) -> int:
        """Trace points 2..40001, else ValueError."""
        if isinstance(points, bool) or int(points) != points or not 2 <= points <= MAX_POINTS:
            raise ValueError(f"trace points must be an integer 2..{MAX_POINTS}, got {points!r}")
        return int(points)

    # ------------------------------------------------------------------ settings
    def center_hz(self) -> float:
        """``:SENS:FREQ:CENT?``."""
        return self.query_number(":SENS:FREQ:CENT?", "centre frequency")

    def span_hz(self) -> float:
        """``:SENS:FREQ:SPAN?``."""
        return self.query_number(":SENS:FREQ:SPAN?", "span")

    def rbw_hz(self) -> float:
        """``:SENS:BAND:RES?``."""
        return self.query_number(":SENS:BAND:RES?", "resolution bandwidth")

    def sweep_points(self) -> int:
        """``:SENS:SWE:POIN?``."""
        return self._query(":SENS:SWE:POIN?", parse_int, "sweep points")

    def set_center_hz(self, center_hz: float) -> float:
        """Set the centre frequency; returns the value read back."""
        f = self.check_center_hz(center_hz)
        self.write(f":SENS:FREQ:CENT {format_number(f)}")
        return self.center_hz()

    def set_span_hz(self, span_hz: float) -> float:
        """Set the span; returns the value read back."""
        s = self.check_span_hz(span_hz)
        self.write(f":SENS:FREQ:SPAN {format_number(s)}")
        return self.span_hz()

    def set_rbw_hz(self, rbw_hz: float) -> float:
        """Set the resolution bandwidth; returns the value read back (snapped by the
        analyzer to its own steps)."""
        r = self.check_rbw_hz(rbw_hz)
        self.write(f":SENS:BAND:RES {format_number(r)}")
        return self.rbw_hz()

    def set_sweep_points(self, points: int) -> int:
        """Set the number of trace points; returns the value read back."""
        n = self.check_points(points)
        self.write(f":SENS:SWE:POIN {n}")
        return self.sweep_points()

    def settings(self) -> SpectrumSettings:
        """Centre, span, RBW and points, read back (one compound query)."""
        self._settings = self._query(SETTINGS_QUERY, parse_settings, "settings")
        return self._settings

    def configure(
        self,
        *,
        center_hz: float,
        span_hz: float,
        rbw_hz: float,
        points: int | None = None,
    ) -> SpectrumSettings:
        """Set the frequency axis and RBW (trace in dBm), check the error queue, read back.

        Everything is validated before the first line is sent. The centre and span read
        back must match the request (1 ppm + 1 mHz): an analyzer that clamped them would
        put the lines elsewhere than the procedure expects.

        Raises
        ------
        ValueError
            A setting outside the instrument's range (nothing was sent).
        SpectrumCommandError
            The analyzer reported an error, or took a different centre or span.
        """
        c = self.check_center_hz(center_hz)
        s = self.check_span_hz(span_hz)
        r = self.check_rbw_hz(rbw_hz)
        n = None if points is None else self.check_points(points)
        message = (
            f"*CLS;:UNIT:POW DBM;:SENS:FREQ:CENT {format_number(c)};"
            f":SENS:FREQ:SPAN {format_number(s)};:SENS:BAND:RES {format_number(r)}"
        )
        self.write(message if n is None else f"{message};:SENS:SWE:POIN {n}")
        got = self._settings_checked("configure")
        for label, want, have in (("centre", c, got.center_hz), ("span", s, got.span_hz)):
            if abs(have - want) > 1e-6 * abs(want) + 1e-3:
                raise SpectrumCommandError(
                    self.name,
                    "configure",
                    f"{label} read back {have:.12g} Hz, requested {want:.12g} Hz",
                    [],
                )
        if n is not None and got.points != n:
            raise SpectrumCommandError(
                self.name, "configure", f"points read back {got.points}, requested {n}", []
            )
        return got

    def _settings_checked(self, command: str) -> SpectrumSettings:
        """The settings read back with the error queue's first entry in one query; the rest
        of the queue read when that entry is an error (:class:`SpectrumCommandError`)."""
        query = f"{SETTINGS_QUERY};:SYST:ERR?"
        got, (code, text) = self._query(query, parse_settings_and_error, "settings and error")
        if code != 0:
            errs = [(code, text), *self.errors()]
            listed = "; ".join(f"{c},{t!r}" for c, t in errs)
            raise SpectrumCommandError(self.name, command, f"analyzer reported {listed}", errs)
        self._settings = got
        return got

    # ------------------------------------------------------------------ sweep, marker, trace
    def single_sweep(self, timeout_s: float | None = None) -> None:
        """Stop continuous sweeping and take one sweep; returns when it is complete.

        ``:INIT:CONT OFF;:INIT:IMM;*OPC?`` in one message (the reply ``1`` comes at the end
        of the sweep; its timeout is ``sweep_timeout_s``). Not retried.
        """
        wait_s = self.sweep_timeout_s if timeout_s is None else float(timeout_s)
        if not (math.isfinite(wait_s) and wait_s > 0):
            raise ValueError(f"{self.name}: sweep timeout must be finite and > 0, got {wait_s}")
        cmd = ":INIT:CONT OFF;:INIT:IMM;*OPC?"
        reply = self._ask(cmd, timeout_s=wait_s)
        if reply.strip() not in ("1", "+1"):
            self._drop()
            raise SpectrumReplyError(self.name, cmd, f"*OPC? answered {reply!r}, expected 1")

    def continuous(self, on: bool = True) -> None:
        """``:INIT:CONT ON|OFF``."""
        self.write(f":INIT:CONT {'ON' if on else 'OFF'}")

    def marker_peak(self) -> MarkerReading:
        """Marker 1 to the highest point of the trace; its frequency (Hz) and power (dBm)."""
        self.write(":CALC:MARK1:MAX")
        return self._query(":CALC:MARK1:X?;:CALC:MARK1:Y?", _parse_marker, "marker")

    def trace(self, settings: SpectrumSettings | None = None) -> SpectrumTrace:
        """Trace 1 as 32-bit little-endian floats (dBm) with its frequency axis.

        The axis comes from the centre, span and points read back at the same time, or from
        ``settings`` when the caller has just read them back (:meth:`measure`: nothing sent
        since changes them); the block must hold exactly ``points`` finite values.
        """
        self.write(":FORM:DATA REAL,32;:FORM:BORD SWAP")
        if settings is None:
            settings = self.settings()
        cmd = ":TRAC:DATA? TRACE1"

        def once() -> np.ndarray:
            data = self._mapped(cmd, lambda: self._visa.query_block(cmd))
            if len(data) % 4:
                self._drop()
                raise SpectrumReplyError(
                    self.name, cmd, f"block of {len(data)} bytes is not 32-bit values"
                )
            values = np.frombuffer(data, dtype="<f4").astype(float)
            if values.shape != (settings.points,):
                self._drop()
                raise SpectrumReplyError(
                    self.name, cmd, f"block holds {values.size} values, expected {settings.points}"
                )
            if not np.all(np.isfinite(values)):
                self._drop()
                raise SpectrumReplyError(self.name, cmd, "block holds non-finite values")
            return values

        power = self._retried(once, cmd)
        return SpectrumTrace(settings.frequency_axis(), power, settings)

    def measure(
        self,
        *,
        center_hz: float,
        span_hz: float,
        rbw_hz: float,
        points: int | None = None,
        timeout_s: float | None = None,
    ) -> tuple[SpectrumTrace, MarkerReading]:
        """Configure, take one sweep, put marker 1 on the peak, read the trace (its axis from
        the configuration's read-back: a sweep and a marker do not move it)."""
        got = self.configure(center_hz=center_hz, span_hz=span_hz, rbw_hz=rbw_hz, points=points)
        self.single_sweep(timeout_s)
        marker = self.marker_peak()
        return self.trace(got), marker

    # ------------------------------------------------------------------ safety, records
    def is_continuous(self) -> bool:
        """``:INIT:CONT?``."""
        return self._query(":INIT:CONT?", parse_int, "continuous sweep") == 1

    def safe_state(self) -> None:
        """Continuous sweep back on, read back (the analyzer drives nothing; nothing else to
        undo). Raises :class:`SpectrumCommandError` when the analyzer stays in single mode."""
        self.continuous(True)
        if not self.is_continuous():
            raise SpectrumCommandError(
                self.name, ":INIT:CONT ON", "the analyzer still reports single sweep", []
            )

    def snapshot(self) -> dict[str, Any]:
        """Settings and identity in plain types; failed reads under ``errors``."""
        snap: dict[str, Any] = {
            "resource": self.resource,
            "timeout_s": self.timeout_s,
            "sweep_timeout_s": self.sweep_timeout_s,
            "query_retries": self.query_retries,
            "rbw_range_hz": list(self.rbw_range_hz),
            "freq_range_hz": list(self.freq_range_hz),
        }
        errors: dict[str, str] = {}
        try:
            snap["identity"] = asdict(self.identity())
        except SpectrumError as exc:
            errors["identity"] = str(exc)
        try:
            snap["settings"] = asdict(self.settings())
        except SpectrumError as exc:
            errors["settings"] = str(exc)
        snap["errors"] = errors
        return snap
