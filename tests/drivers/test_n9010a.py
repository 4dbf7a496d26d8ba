"""Protocol tests of the N9010A driver through the real pyvisa + pyvisa-py stack.

In the spirit of PyMeasure's ``expected_protocol``: a scripted SCPI peer written here (a TCP
server independent of the project's simulator) checks the exact bytes every driver call
sends and answers from the script — identity, NR3 numbers, the error queue, IEEE 488.2
definite-length blocks — so that the parsing of every reply type is tested. A second part
runs the driver against :class:`sim_backend.keysight.SimEXA` (its command log gives the
lines received). Back-offs wait on a SimClock (no wall time); reply timeouts are 0.2 s.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Iterator

import numpy as np
import pytest

from drivers.keysight import (
    N9010A,
    Identity,
    SpectrumCommandError,
    SpectrumLinkError,
    SpectrumReplyError,
    SpectrumSettings,
    SpectrumTimeoutError,
    format_number,
)
from labgyro.core import InstrumentError, SimClock
from sim_backend.keysight import SimEXA, SpectralLine

TIMEOUT_S = 0.2
IDN = b"Agilent Technologies,N9010A,MY55160105,A.23.05\n"


# ---------------------------------------------------------------------- scripted peer
class _Action:
    def __init__(self, name: str) -> None:
        self.name = name


NO_REPLY = _Action("no reply")
DROP = _Action("drop")
Reply = bytes | _Action | None  # None: a command without a reply


class ScriptedPeer:
    """A SCPI stand-in on 127.0.0.1: one scripted entry per expected line, every line logged.

    Connections are served one thread each (the driver reconnects after trouble).
    """

    def __init__(self) -> None:
        self._lst = socket.create_server(("127.0.0.1", 0))
        self._lst.settimeout(0.05)
        self.port = int(self._lst.getsockname()[1])
        self.script: deque[tuple[bytes, Reply]] = deque()
        self.received: list[bytes] = []
        self.mismatches: list[str] = []
        self.connections = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._accept, daemon=True)]
        self._threads[0].start()

    @property
    def resource(self) -> str:
        return f"TCPIP0::127.0.0.1::{self.port}::SOCKET"

    def expect(self, line: bytes, reply: Reply = None) -> None:
        self.script.append((line, reply))

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._lst.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with self._lock:
                self.connections += 1
            th = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            th.start()
            self._threads.append(th)

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.05)
        buf = b""
        try:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(65536)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, _, buf = buf.partition(b"\n")
                    line += b"\n"
                    with self._lock:
                        self.received.append(line)
                        if self.script:
                            expected, reply = self.script.popleft()
                            if line != expected:
                                self.mismatches.append(f"expected {expected!r}, got {line!r}")
                        else:
                            self.mismatches.append(f"unexpected {line!r}")
                            reply = None
                    if reply is DROP:
                        return
                    if reply is None or reply is NO_REPLY:
                        continue
                    assert isinstance(reply, bytes)
                    try:
                        conn.sendall(reply)
                    except OSError:
                        return
        finally:
            conn.close()

    def verify(self) -> None:
        deadline = time.monotonic() + 1.0  # a last write may still be in flight
        while self.script and time.monotonic() < deadline:
            time.sleep(0.005)
        assert self.mismatches == []
        assert list(self.script) == [], "script not used up"

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._lst.shutdown(socket.SHUT_RDWR)
        self._lst.close()
        for th in self._threads:
            th.join(timeout=1.0)


@pytest.fixture
def peer() -> Iterator[ScriptedPeer]:
    p = ScriptedPeer()
    try:
        yield p
        p.verify()
    finally:
        p.close()


@pytest.fixture
def clock() -> SimClock:
    return SimClock(start_epoch=0.0)


@pytest.fixture
def sa(peer: ScriptedPeer, clock: SimClock) -> Iterator[N9010A]:
    drv = N9010A.open(
        peer.resource, clock=clock, timeout_s=TIMEOUT_S, sweep_timeout_s=0.5, retry_backoff_s=0.01
    )
    try:
        yield drv
    finally:
        drv.close()


def block(values: np.ndarray, *, dtype: str = "<f4") -> bytes:
    """An IEEE 488.2 definite-length block of ``values``, LF-terminated."""
    data = np.asarray(values, dtype=dtype).tobytes()
    n = str(len(data)).encode()
    return b"#" + str(len(n)).encode() + n + data + b"\n"


def nr3(value: float) -> bytes:
    return f"{value:+.11E}\n".encode()


SETTINGS_Q = b":SENS:FREQ:CENT?;:SENS:FREQ:SPAN?;:SENS:BAND:RES?;:SENS:SWE:POIN?"
NO_ERROR = b'+0,"No error"'


def settings_reply(center: float, span: float, rbw: float, points: int) -> bytes:
    """A compound query's response: the units in order, ``;``-separated, one line."""
    return b";".join([nr3(center)[:-1], nr3(span)[:-1], nr3(rbw)[:-1], str(points).encode()])


def readback(peer: ScriptedPeer, center: float, span: float, rbw: float, points: int) -> None:
    peer.expect(SETTINGS_Q + b"\n", settings_reply(center, span, rbw, points) + b"\n")


def checked_readback(
    peer: ScriptedPeer, center: float, span: float, rbw: float, points: int, error: bytes
) -> None:
    """The configuration's read-back: the settings and the error queue's first entry."""
    reply = settings_reply(center, span, rbw, points) + b";" + error + b"\n"
    peer.expect(SETTINGS_Q + b";:SYST:ERR?\n", reply)


# ---------------------------------------------------------------------- replies
def test_identity_is_parsed(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b"*IDN?\n", IDN)
    idn = sa.identity()
    assert idn == Identity("Agilent Technologies", "N9010A", "MY55160105", "A.23.05")
    assert peer.received == [b"*IDN?\n"]


def test_garbled_identity_is_retried_then_refused(
    peer: ScriptedPeer, sa: N9010A, clock: SimClock
) -> None:
    for _ in range(3):  # query_retries = 2: three attempts, each on a fresh session
        peer.expect(b"*IDN?\n", b"hello\n")
    with pytest.raises(SpectrumReplyError) as err:
        sa.identity()
    assert isinstance(err.value, InstrumentError)
    assert err.value.instrument == "spectrum" and err.value.command == "*IDN?"
    assert "gave up after 3 attempts" in str(err.value)
    assert peer.connections == 3
    assert clock.now() == pytest.approx(0.01 + 0.02)  # back-off on the station clock


@pytest.mark.parametrize(
    ("reply", "value"),
    [
        (b"+2.00945000000E+04\n", 20094.5),
        (b"20094.5\n", 20094.5),
        (b"2.00945e4\r\n", 20094.5),
        (b"+1.0E+01\n", 10.0),
    ],
)
def test_number_replies(peer: ScriptedPeer, sa: N9010A, reply: bytes, value: float) -> None:
    peer.expect(b":SENS:FREQ:CENT?\n", reply)
    assert sa.center_hz() == value


@pytest.mark.parametrize("reply", [b"abc\n", b"nan\n", b"+9.9E+37x\n", b"\n"])
def test_unreadable_numbers_raise_after_retries(
    peer: ScriptedPeer, sa: N9010A, reply: bytes
) -> None:
    for _ in range(3):
        peer.expect(b":SENS:BAND:RES?\n", reply)
    with pytest.raises(SpectrumReplyError, match="resolution bandwidth reply"):
        sa.rbw_hz()


def test_integer_reply_of_points(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b":SENS:SWE:POIN?\n", b"+1001\n")
    assert sa.sweep_points() == 1001
    for _ in range(3):
        peer.expect(b":SENS:SWE:POIN?\n", b"1001.5\n")
    with pytest.raises(SpectrumReplyError):
        sa.sweep_points()


# ---------------------------------------------------------------------- settings
def test_setters_send_then_read_back(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b":SENS:FREQ:CENT 20094.5\n")
    peer.expect(b":SENS:FREQ:CENT?\n", nr3(20094.5))
    peer.expect(b":SENS:FREQ:SPAN 200\n")
    peer.expect(b":SENS:FREQ:SPAN?\n", nr3(200.0))
    peer.expect(b":SENS:BAND:RES 11.5\n")
    peer.expect(b":SENS:BAND:RES?\n", nr3(12.0))  # the analyzer snaps to its own steps
    peer.expect(b":SENS:SWE:POIN 2001\n")
    peer.expect(b":SENS:SWE:POIN?\n", b"2001\n")
    assert sa.set_center_hz(20094.5) == 20094.5
    assert sa.set_span_hz(200) == 200.0
    assert sa.set_rbw_hz(11.5) == 12.0
    assert sa.set_sweep_points(2001) == 2001


def test_configure_sends_the_exact_sequence(peer: ScriptedPeer, sa: N9010A) -> None:
    # one program message of settings, one compound query: read-back and error queue
    peer.expect(
        b"*CLS;:UNIT:POW DBM;:SENS:FREQ:CENT 60283.5;:SENS:FREQ:SPAN 200;:SENS:BAND:RES 10;"
        b":SENS:SWE:POIN 1001\n"
    )
    checked_readback(peer, 60283.5, 200.0, 10.0, 1001, NO_ERROR)
    got = sa.configure(center_hz=60283.5, span_hz=200.0, rbw_hz=10.0, points=1001)
    assert got == SpectrumSettings(60283.5, 200.0, 10.0, 1001)
    assert got.start_hz == 60183.5 and got.stop_hz == 60383.5
    assert len(peer.received) == 2


def test_configure_reports_the_error_queue(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b"*CLS;:UNIT:POW DBM;:SENS:FREQ:CENT 1000;:SENS:FREQ:SPAN 100;:SENS:BAND:RES 1\n")
    # the first entry ends the compound reply, whole with its ';'; the rest read one by one
    checked_readback(peer, 1000.0, 100.0, 1.0, 1001, b'-222,"Data out of range;Span"')
    peer.expect(b":SYST:ERR?\n", b'-221,"Settings conflict"\n')
    peer.expect(b":SYST:ERR?\n", b'+0,"No error"\n')
    with pytest.raises(SpectrumCommandError) as err:
        sa.configure(center_hz=1000.0, span_hz=100.0, rbw_hz=1.0)
    assert err.value.errors == [(-222, "Data out of range;Span"), (-221, "Settings conflict")]
    assert "-222" in str(err.value)


def test_configure_refuses_a_clamped_centre(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b"*CLS;:UNIT:POW DBM;:SENS:FREQ:CENT 1000;:SENS:FREQ:SPAN 100;:SENS:BAND:RES 1\n")
    checked_readback(peer, 1001.0, 100.0, 1.0, 1001, NO_ERROR)
    with pytest.raises(SpectrumCommandError, match="centre read back 1001"):
        sa.configure(center_hz=1000.0, span_hz=100.0, rbw_hz=1.0)


def test_configure_retries_its_read_back_never_its_settings(
    peer: ScriptedPeer, sa: N9010A, clock: SimClock
) -> None:
    settings = b"*CLS;:UNIT:POW DBM;:SENS:FREQ:CENT 1000;:SENS:FREQ:SPAN 100;:SENS:BAND:RES 1\n"
    peer.expect(settings)
    peer.expect(SETTINGS_Q + b";:SYST:ERR?\n", NO_REPLY)  # the reply is lost
    checked_readback(peer, 1000.0, 100.0, 1.0, 1001, NO_ERROR)
    assert sa.configure(center_hz=1000.0, span_hz=100.0, rbw_hz=1.0).points == 1001
    assert peer.received.count(settings) == 1 and len(peer.received) == 3
    assert peer.connections == 2 and clock.now() == pytest.approx(0.01)


@pytest.mark.parametrize(
    "reply",
    [
        b"+1.0E+03;+1.0E+02;+1.0E+00\n",  # a unit short (an error mid-query)
        b"+1.0E+03;+1.0E+02;+1.0E+00;1001.5\n",  # points not an integer
        b"+1.0E+03;abc;+1.0E+00;1001\n",
    ],
)
def test_a_short_or_bad_compound_reply_is_retried_then_refused(
    peer: ScriptedPeer, sa: N9010A, reply: bytes
) -> None:
    for _ in range(3):
        peer.expect(SETTINGS_Q + b"\n", reply)
    with pytest.raises(SpectrumReplyError, match="settings reply"):
        sa.settings()
    assert peer.connections == 3  # a fresh session after each unreadable reply


def test_settings_are_one_compound_query(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(SETTINGS_Q + b"\n", b"+6.02835000000E+04;+2.0E+02;+1.2E+01;+1001\n")
    assert sa.settings() == SpectrumSettings(60283.5, 200.0, 12.0, 1001)
    assert peer.received == [SETTINGS_Q + b"\n"]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"span_hz": 0.0},
        {"span_hz": -5.0},
        {"span_hz": math.nan},
        {"span_hz": 1e12},
        {"rbw_hz": 0.5},
        {"rbw_hz": 10e6},
        {"rbw_hz": math.inf},
        {"center_hz": 0.0},
        {"center_hz": 50e9},
        {"center_hz": math.nan},
        {"points": 1},
        {"points": 40002},
        {"points": 2.5},
    ],
)
def test_invalid_settings_send_nothing(
    peer: ScriptedPeer, sa: N9010A, kwargs: dict[str, float]
) -> None:
    settings = {"center_hz": 1e4, "span_hz": 100.0, "rbw_hz": 1.0, "points": 1001, **kwargs}
    with pytest.raises(ValueError, match=r"nothing sent|trace points"):
        sa.configure(**settings)  # type: ignore[arg-type]
    if "span_hz" in kwargs:
        with pytest.raises(ValueError):
            sa.set_span_hz(kwargs["span_hz"])
    assert peer.received == []


def test_constructor_validates() -> None:
    clk = SimClock()
    with pytest.raises(ValueError):
        N9010A("", clock=clk)
    with pytest.raises(ValueError):
        N9010A("TCPIP0::h::1::SOCKET", clock=clk, timeout_s=0)
    with pytest.raises(ValueError):
        N9010A("TCPIP0::h::1::SOCKET", clock=clk, rbw_range_hz=(10.0, 1.0))
    with pytest.raises(ValueError):
        N9010A("TCPIP0::h::1::SOCKET", clock=clk, query_retries=-1)


def test_format_number() -> None:
    assert format_number(20094.5) == "20094.5"
    assert format_number(1e6) == "1000000"
    assert format_number(26.5e9) == "26500000000"
    assert format_number(1.0 / 3.0) == "0.333333333333"
    assert format_number(2.5e-3) == "0.0025"


# ---------------------------------------------------------------------- sweep, marker, trace
def test_single_sweep(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b":INIT:CONT OFF;:INIT:IMM;*OPC?\n", b"1\n")
    sa.single_sweep()


def test_single_sweep_timeout_is_not_retried(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b":INIT:CONT OFF;:INIT:IMM;*OPC?\n", NO_REPLY)
    with pytest.raises(SpectrumTimeoutError, match=r"no complete reply within 0\.3 s"):
        sa.single_sweep(timeout_s=0.3)
    assert not sa.connected  # a late "1" must not answer the next query
    peer.expect(b"*IDN?\n", IDN)
    assert sa.identity().model == "N9010A"
    assert peer.connections == 2


def test_single_sweep_wrong_opc_reply(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b":INIT:CONT OFF;:INIT:IMM;*OPC?\n", b"0\n")
    with pytest.raises(SpectrumReplyError, match="expected 1"):
        sa.single_sweep()


def test_marker_peak(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b":CALC:MARK1:MAX\n")
    peer.expect(b":CALC:MARK1:X?;:CALC:MARK1:Y?\n", b"+6.02835000000E+04;-5.04476433425E+01\n")
    m = sa.marker_peak()
    assert (m.freq_hz, m.power_dbm) == (60283.5, -50.4476433425)


def _trace_script(peer: ScriptedPeer, reply: bytes, points: int, repeats: int = 1) -> None:
    peer.expect(b":FORM:DATA REAL,32;:FORM:BORD SWAP\n")
    readback(peer, 60283.5, 200.0, 10.0, points)
    for _ in range(repeats):
        peer.expect(b":TRAC:DATA? TRACE1\n", reply)


def test_trace_block_is_parsed_with_its_axis(peer: ScriptedPeer, sa: N9010A) -> None:
    # values whose little-endian bytes contain LF (0x0A) and the header's '#': a block is
    # read by length, never up to a terminator
    lf = struct.unpack("<f", b"\n\n\n\n")[0]
    hashes = struct.unpack("<f", b"#4\n#")[0]
    values = np.concatenate([[lf, hashes], np.linspace(-120.0, -50.0, 999)]).astype("<f4")
    _trace_script(peer, block(values), 1001)
    tr = sa.trace()
    np.testing.assert_array_equal(tr.power_dbm, values.astype(float))
    np.testing.assert_allclose(tr.frequency_hz, np.linspace(60183.5, 60383.5, 1001))
    assert tr.frequency_hz[500] == pytest.approx(60283.5)
    assert tr.peak().power_dbm == float(values.max())


def test_measure_is_seven_exchanges_and_reads_the_axis_once(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(
        b"*CLS;:UNIT:POW DBM;:SENS:FREQ:CENT 60283.5;:SENS:FREQ:SPAN 200;:SENS:BAND:RES 10;"
        b":SENS:SWE:POIN 5\n"
    )
    checked_readback(peer, 60283.5, 200.0, 10.0, 5, NO_ERROR)
    peer.expect(b":INIT:CONT OFF;:INIT:IMM;*OPC?\n", b"1\n")
    peer.expect(b":CALC:MARK1:MAX\n")
    peer.expect(b":CALC:MARK1:X?;:CALC:MARK1:Y?\n", b"+6.02835000000E+04;-5.0E+01\n")
    peer.expect(b":FORM:DATA REAL,32;:FORM:BORD SWAP\n")
    values = np.array([-90.0, -70.0, -50.0, -70.0, -90.0])
    peer.expect(b":TRAC:DATA? TRACE1\n", block(values))
    tr, marker = sa.measure(center_hz=60283.5, span_hz=200.0, rbw_hz=10.0, points=5)
    assert (marker.freq_hz, marker.power_dbm) == (60283.5, -50.0)
    np.testing.assert_array_equal(tr.power_dbm, values)
    np.testing.assert_allclose(tr.frequency_hz, [60183.5, 60233.5, 60283.5, 60333.5, 60383.5])
    assert tr.settings == SpectrumSettings(60283.5, 200.0, 10.0, 5)
    assert len(peer.received) == 7


def test_trace_with_five_digit_length(peer: ScriptedPeer, sa: N9010A) -> None:
    values = np.linspace(-130.0, 0.0, 40001).astype("<f4")  # 160004 bytes: header #6160004
    reply = block(values)
    assert reply.startswith(b"#6160004")
    _trace_script(peer, reply, 40001)
    np.testing.assert_array_equal(sa.trace().power_dbm, values.astype(float))


def test_a_block_is_read_by_its_length_not_at_every_lf(
    peer: ScriptedPeer, sa: N9010A, monkeypatch: pytest.MonkeyPatch
) -> None:
    lf = struct.unpack("<f", b"\n\n\n\n")[0]  # every data byte a termination character
    values = np.full(4001, lf, dtype="<f4")
    _trace_script(peer, block(values), 4001)
    visalib = sa._visa._rm.visalib
    reads: list[int] = []
    inner = visalib.read

    def counted(session: object, count: int) -> object:
        reads.append(count)
        return inner(session, count)

    monkeypatch.setattr(visalib, "read", counted)
    tr = sa.trace()
    np.testing.assert_array_equal(tr.power_dbm, values.astype(float))
    # the settings line, then the block: '#5', '16004', the bytes and the LF in one read
    assert reads[-3:] == [2, 5, 16005]
    assert sa._visa._res.read_termination == "\n"  # restored for the next exchange
    readback(peer, 60283.5, 200.0, 10.0, 4001)
    assert sa.settings().points == 4001  # the stream is in step


@pytest.mark.parametrize(
    "reply",
    [
        b"#14abcdX\n",  # the block not followed by the termination
        b"#0abcd\n",  # indefinite length: not what the analyzer sends
        b"#A1234\n",
        b"1\n",
    ],
)
def test_a_malformed_block_is_retried_then_refused(
    peer: ScriptedPeer, sa: N9010A, reply: bytes
) -> None:
    _trace_script(peer, reply, 1, repeats=3)
    with pytest.raises(SpectrumReplyError, match="TRAC:DATA"):
        sa.trace()


def test_trace_of_wrong_length_is_refused(peer: ScriptedPeer, sa: N9010A) -> None:
    _trace_script(peer, block(np.zeros(10)), 1001, repeats=3)
    with pytest.raises(SpectrumReplyError, match="block holds 10 values, expected 1001"):
        sa.trace()


def test_trace_with_bad_header_is_refused(peer: ScriptedPeer, sa: N9010A) -> None:
    _trace_script(peer, b"-1.2,-3.4\n", 2, repeats=3)
    with pytest.raises(SpectrumReplyError):
        sa.trace()


def test_trace_with_non_finite_values_is_refused(peer: ScriptedPeer, sa: N9010A) -> None:
    _trace_script(peer, block(np.array([0.0, np.nan])), 2, repeats=3)
    with pytest.raises(SpectrumReplyError, match="non-finite"):
        sa.trace()


# ---------------------------------------------------------------------- link trouble
def test_query_retried_after_a_lost_reply(peer: ScriptedPeer, sa: N9010A, clock: SimClock) -> None:
    peer.expect(b":CALC:MARK1:X?\n", NO_REPLY)
    peer.expect(b":CALC:MARK1:X?\n", b"+1.0E+03\n")
    assert sa.query_number(":CALC:MARK1:X?") == 1000.0
    assert peer.connections == 2  # the session was re-opened
    assert clock.now() == pytest.approx(0.01)


def test_query_retried_after_a_dropped_link(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b"*IDN?\n", DROP)
    peer.expect(b"*IDN?\n", IDN)
    assert sa.identity().serial == "MY55160105"


def test_timeouts_exhaust_the_retries(peer: ScriptedPeer, sa: N9010A) -> None:
    for _ in range(3):
        peer.expect(b":SENS:FREQ:SPAN?\n", NO_REPLY)
    with pytest.raises(SpectrumTimeoutError, match="gave up after 3 attempts"):
        sa.span_hz()


def test_a_closed_port_is_a_link_error(clock: SimClock) -> None:
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]
    # pyvisa-py connects a socket session lazily: the first exchange fails
    sa = N9010A.open(f"TCPIP0::127.0.0.1::{port}::SOCKET", clock=clock, connect_timeout_s=0.5)
    with pytest.raises(SpectrumLinkError, match="refused") as err:
        sa.identity()
    assert err.value.command == "*IDN?"
    assert "gave up after 3 attempts" in str(err.value)
    sa.close()


def test_a_bad_resource_name_is_a_link_error(clock: SimClock) -> None:
    with pytest.raises(SpectrumLinkError, match="open NOT-A-RESOURCE"):
        N9010A.open("NOT-A-RESOURCE", clock=clock)


# ---------------------------------------------------------------------- safe state, snapshot
def test_safe_state_turns_continuous_sweep_back_on(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b":INIT:CONT ON\n")
    peer.expect(b":INIT:CONT?\n", b"1\n")
    sa.safe_state()


def test_safe_state_reports_an_analyzer_left_in_single_sweep(
    peer: ScriptedPeer, sa: N9010A
) -> None:
    peer.expect(b":INIT:CONT ON\n")
    peer.expect(b":INIT:CONT?\n", b"0\n")
    with pytest.raises(SpectrumCommandError, match="still reports single sweep"):
        sa.safe_state()


def test_snapshot_records_failures_without_raising(peer: ScriptedPeer, sa: N9010A) -> None:
    peer.expect(b"*IDN?\n", IDN)
    for _ in range(3):
        peer.expect(SETTINGS_Q + b"\n", b"garbage\n")
    snap = sa.snapshot()
    assert snap["identity"]["model"] == "N9010A"
    assert "settings" in snap["errors"] and "settings" not in snap
    assert snap["resource"] == peer.resource


# ---------------------------------------------------------------------- against SimEXA
class _FlatSource:
    """One line on a flat floor (no bench needed)."""

    def __init__(self) -> None:
        self.line = SpectralLine(50e3, 0.05 + 0j)  # 3.5 mV rms -> -36.0 dBm

    def lines(self) -> list[SpectralLine]:
        return [self.line]

    def noise_psd_w_per_hz(self, f: np.ndarray) -> np.ndarray:
        return np.full(np.shape(f), 1e-18)  # -150 dBm/Hz


@pytest.fixture
def sim() -> Iterator[tuple[SimEXA, N9010A]]:
    clk = SimClock(start_epoch=0.0)
    exa = SimEXA(clk, _FlatSource(), rng=np.random.default_rng(1)).start()
    drv = N9010A.open(exa.resource, clock=clk, timeout_s=TIMEOUT_S, retry_backoff_s=0.01)
    try:
        yield exa, drv
    finally:
        drv.close()
        exa.close()


def test_driver_against_the_simulator(sim: tuple[SimEXA, N9010A]) -> None:
    exa, sa = sim
    assert sa.identity().model == "N9010A"
    exa.log.clear()
    got = sa.configure(center_hz=50e3, span_hz=400.0, rbw_hz=11.5, points=801)
    assert got == SpectrumSettings(50e3, 400.0, 12.0, 801)  # E24 RBW step
    sa.single_sweep()
    marker = sa.marker_peak()
    tr = sa.trace()
    settings_q = SETTINGS_Q.decode()
    assert [line for _, line in exa.log] == [
        "*CLS;:UNIT:POW DBM;:SENS:FREQ:CENT 50000;:SENS:FREQ:SPAN 400;:SENS:BAND:RES 11.5;"
        ":SENS:SWE:POIN 801",
        f"{settings_q};:SYST:ERR?",
        ":INIT:CONT OFF;:INIT:IMM;*OPC?",
        ":CALC:MARK1:MAX",
        ":CALC:MARK1:X?;:CALC:MARK1:Y?",
        ":FORM:DATA REAL,32;:FORM:BORD SWAP",
        settings_q,
        ":TRAC:DATA? TRACE1",
    ]
    expected = 10 * math.log10(2 * 0.05**2 / 50 / 1e-3)
    assert marker.freq_hz == 50e3 and marker.power_dbm == pytest.approx(expected, abs=1e-3)
    assert tr.peak().power_dbm == pytest.approx(marker.power_dbm, abs=1e-4)  # same sweep
    assert exa.sweeps == 1  # single mode: the marker and the trace read the held sweep
    assert not exa.state()["continuous"]
    sa.safe_state()
    assert exa.state()["continuous"]


def test_simulator_refusals_reach_the_driver(sim: tuple[SimEXA, N9010A]) -> None:
    _, sa = sim
    sa.write(":SENS:FREQ:SPAN 0")  # zero span is not simulated
    sa.write(":BOGUS:NODE 1")
    errors = sa.errors()
    assert [c for c, _ in errors] == [-221, -113]
    assert sa.errors() == []  # the queue was read out
    with pytest.raises(SpectrumTimeoutError):  # a failing query sends no reply
        sa._ask(":CALC:MARK2:X?")


def test_simulator_refuses_a_configuration_and_the_driver_says_why(
    sim: tuple[SimEXA, N9010A],
) -> None:
    exa, sa = sim
    exa.log.clear()
    with pytest.raises(SpectrumCommandError, match="-222") as err:  # above its 26.5 GHz
        sa.configure(center_hz=30e9, span_hz=1e3, rbw_hz=10.0)
    assert err.value.errors == [(-222, "Data out of range")]
    assert sa.errors() == []
    # the message stopped at the refused unit (the span and RBW were not taken)
    assert exa.state()["span_hz"] == pytest.approx(26.5e9)


def test_simulator_fault_injection_is_retried(sim: tuple[SimEXA, N9010A]) -> None:
    exa, sa = sim
    exa.inject_fault("no_reply")
    assert sa.center_hz() == pytest.approx(13.25e9)  # the preset: full span
    exa.inject_fault("garbled")
    assert sa.span_hz() == pytest.approx(26.5e9)
    exa.inject_fault("drop_connection", count=3)
    with pytest.raises((SpectrumLinkError, SpectrumTimeoutError), match="gave up after 3"):
        sa.rbw_hz()
    # one session, then a new one after each lost, garbled or dropped reply but the last
    assert exa.connections == 5 and not sa.connected
