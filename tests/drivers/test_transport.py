"""drivers.transport: the line transports, the shared error bases and the query-only retry.

The TCP, serial (``socket://``, pty) and VISA transports run against a line server made
here on 127.0.0.1; the retry tests check that queries retry on :func:`labgyro.core.retry`
(its log lines, its back-off on the station clock) and that commands are sent once.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import serial

from drivers.aerotech import (
    Soloist,
    SoloistError,
    SoloistLinkError,
    SoloistProtocolError,
    SoloistTimeoutError,
)
from drivers.ika import (
    HotPlate,
    HotPlateError,
    HotPlateLinkError,
    HotPlateProtocolError,
    HotPlateTimeoutError,
)
from drivers.keysight import (
    N9010A,
    SpectrumError,
    SpectrumLinkError,
    SpectrumReplyError,
    SpectrumTimeoutError,
)
from drivers.transport import (
    QUERY_RETRY_ON,
    LinkError,
    ReplyError,
    SerialTransport,
    TcpTransport,
    TransportTimeout,
    VisaTransport,
    query_line,
    retry_query,
)
from labgyro.core import InstrumentError, SimClock

Handler = Callable[[bytes], bytes | None]
"""What the server answers to one received line (None: nothing; b"": close the link)."""


class LineServer:
    """A TCP server on 127.0.0.1 that logs each LF-terminated line and answers it."""

    def __init__(self, handler: Handler) -> None:
        self.handler = handler
        self.received: list[bytes] = []
        self.sent = 0
        self.connections = 0
        self._lst = socket.create_server(("127.0.0.1", 0))
        self._lst.settimeout(0.05)
        self.port = int(self._lst.getsockname()[1])
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._accept, daemon=True)]
        self._threads[0].start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._lst.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            th = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            th.start()
            self._threads.append(th)

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.05)
        buf = b""
        with conn:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(4096)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, _, buf = buf.partition(b"\n")
                    self.received.append(line + b"\n")
                    reply = self.handler(line + b"\n")
                    if reply == b"":
                        return
                    if reply is not None:
                        conn.sendall(reply)
                        self.sent += 1

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._lst.shutdown(socket.SHUT_RDWR)
        self._lst.close()
        for th in self._threads:
            th.join(timeout=1.0)


@pytest.fixture
def make_server() -> Iterator[Callable[[Handler], LineServer]]:
    made: list[LineServer] = []

    def make(handler: Handler) -> LineServer:
        made.append(LineServer(handler))
        return made[-1]

    yield make
    for s in made:
        s.close()


def echo_upper(line: bytes) -> bytes | None:
    return line.upper()


def free_port() -> int:
    with socket.create_server(("127.0.0.1", 0)) as s:
        return int(s.getsockname()[1])


# ---------------------------------------------------------------------- TCP transport
def test_tcp_write_read_query_against_a_loopback_server(make_server: Any) -> None:
    srv = make_server(echo_upper)
    t = TcpTransport("127.0.0.1", srv.port, name="dev", terminator=b"\n", connect_timeout_s=1.0)
    assert not t.is_open
    t.open()
    t.open()  # no-op when open
    assert t.is_open and t.description == f"tcp 127.0.0.1:{srv.port}"
    t.write_line(b"abc\n")
    assert t.read_line(1.0) == b"ABC\n"
    assert query_line(t, b"x y\n", 1.0) == b"X Y\n"
    t.close()
    t.close()
    assert not t.is_open
    assert srv.received == [b"abc\n", b"x y\n"]
    assert srv.connections == 1


def test_tcp_two_lines_in_one_chunk_are_read_one_at_a_time(make_server: Any) -> None:
    srv = make_server(lambda line: b"one\ntwo\n")
    t = TcpTransport("127.0.0.1", srv.port, name="dev", terminator=b"\n", connect_timeout_s=1.0)
    t.open()
    t.write_line(b"q\n")
    assert t.read_line(1.0) == b"one\n"
    assert t.read_line(1.0) == b"two\n"
    t.close()


def test_tcp_timeout_keeps_the_partial_line(make_server: Any) -> None:
    srv = make_server(lambda line: b"12.")
    t = TcpTransport("127.0.0.1", srv.port, name="dev", terminator=b"\n", connect_timeout_s=1.0)
    t.open()
    t.write_line(b"q\n")
    t0 = time.monotonic()
    with pytest.raises(TransportTimeout) as err:
        t.read_line(0.2)
    assert time.monotonic() - t0 >= 0.18
    assert err.value.partial == b"12."
    assert (err.value.instrument, err.value.command) == ("dev", "read line")
    assert "within 0.2 s" in err.value.reason
    assert isinstance(err.value, InstrumentError)
    t.close()


def test_tcp_peer_close_and_refused_connection_are_link_errors(make_server: Any) -> None:
    srv = make_server(lambda line: b"")  # closes the link on the first line
    t = TcpTransport("127.0.0.1", srv.port, name="dev", terminator=b"\n", connect_timeout_s=1.0)
    t.open()
    t.write_line(b"q\n")
    with pytest.raises(LinkError, match="connection closed"):
        t.read_line(1.0)
    t.close()
    with pytest.raises(LinkError, match="not open"):
        t.write_line(b"q\n")
    port = free_port()
    dead = TcpTransport("127.0.0.1", port, name="dev", terminator=b"\n", connect_timeout_s=0.5)
    with pytest.raises(LinkError) as err:
        dead.open()
    assert err.value.command == f"open tcp 127.0.0.1:{port}"
    assert "cannot connect" in err.value.reason
    assert not dead.is_open


def test_tcp_discard_input_drops_a_late_reply(make_server: Any) -> None:
    srv = make_server(lambda line: b"late\n" if line == b"a\n" else b"fresh\n")
    t = TcpTransport("127.0.0.1", srv.port, name="dev", terminator=b"\n", connect_timeout_s=1.0)
    t.open()
    t.write_line(b"a\n")
    deadline = time.monotonic() + 2.0
    while not srv.sent and time.monotonic() < deadline:
        time.sleep(0.005)
    time.sleep(0.05)  # "late" is in the socket now
    t.discard_input()
    assert query_line(t, b"b\n", 1.0) == b"fresh\n"
    t.close()


# ---------------------------------------------------------------------- serial transport
def test_serial_transport_over_a_socket_url(make_server: Any) -> None:
    srv = make_server(echo_upper)
    t = SerialTransport(
        f"socket://127.0.0.1:{srv.port}",
        name="dev",
        terminator=b"\n",
        timeout_s=1.0,
        flush_writes=True,
        discard_on_open=True,
    )
    t.open()
    assert isinstance(t.port, serial.SerialBase)
    assert query_line(t, b"hello\n") == b"HELLO\n"
    assert query_line(t, b"again\n", 0.5) == b"AGAIN\n"
    t.close()
    assert t.port is None and srv.received == [b"hello\n", b"again\n"]


def test_serial_transport_passes_its_settings_to_the_factory() -> None:
    opened: list[tuple[str, dict[str, Any]]] = []

    class Port:
        def write(self, data: bytes) -> int:
            return len(data)

        def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
            return b"abcdef"[: size or 6]

        def reset_input_buffer(self) -> None:
            pass

        def close(self) -> None:
            pass

    def factory(url: str, **kw: Any) -> Port:
        opened.append((url, kw))
        return Port()

    t = SerialTransport(
        "/dev/ttyX",
        name="dev",
        terminator=b"\r\n",
        timeout_s=0.5,
        settings={"baudrate": 9600, "parity": "E"},
        max_line_bytes=4,
        port_factory=factory,
    )
    t.open()
    assert opened == [
        ("/dev/ttyX", {"baudrate": 9600, "parity": "E", "timeout": 0.5, "write_timeout": 0.5})
    ]
    with pytest.raises(TransportTimeout, match="incomplete reply") as err:
        t.read_line()  # cut at max_line_bytes, no terminator
    assert err.value.partial == b"abcd"


def test_serial_open_failure_is_a_link_error() -> None:
    t = SerialTransport("/dev/does-not-exist-transport", name="dev", terminator=b"\n", timeout_s=1)
    with pytest.raises(LinkError, match="open /dev/does-not-exist-transport"):
        t.open()


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pseudo-terminal")
def test_serial_transport_over_a_pseudo_terminal() -> None:
    import tty

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    t = SerialTransport(os.ttyname(slave), name="dev", terminator=b"\r\n", timeout_s=1.0)
    try:
        t.open()
        t.write_line(b"IN_PV_2 \r\n")
        got = b""
        deadline = time.monotonic() + 2.0
        while not got.endswith(b"\r\n") and time.monotonic() < deadline:
            got += os.read(master, 64)
        assert got == b"IN_PV_2 \r\n"
        os.write(master, b"25.3 2\r\n")
        assert t.read_line() == b"25.3 2\r\n"
    finally:
        t.close()
        os.close(master)
        os.close(slave)


# ---------------------------------------------------------------------- VISA adapter
def test_visa_adapter_query_and_timeout(make_server: Any) -> None:
    def scpi(line: bytes) -> bytes | None:
        if b"?" not in line or line == b"SILENT?\n":
            return None  # a setting, or a query left unanswered
        return b"+1.5E+00\n"

    srv = make_server(scpi)
    t = VisaTransport(
        f"TCPIP0::127.0.0.1::{srv.port}::SOCKET", name="sa", timeout_s=1.0, connect_timeout_s=1.0
    )
    try:
        assert t.query("*IDN?") == "+1.5E+00"
        t.write_line(":INIT:CONT ON")
        assert t.is_open
        with pytest.raises(TransportTimeout, match=r"within 0\.2 s"):
            t.query("SILENT?", timeout_s=0.2)
        assert not t.is_open  # a late reply must not answer the next query
        assert t.query("*IDN?") == "+1.5E+00"
        assert srv.connections == 2
    finally:
        t.close(release=True)
    assert srv.received == [b"*IDN?\n", b":INIT:CONT ON\n", b"SILENT?\n", b"*IDN?\n"]


def test_visa_adapter_bad_resource_is_a_link_error() -> None:
    t = VisaTransport("NOT-A-RESOURCE", name="sa", timeout_s=1.0, connect_timeout_s=1.0)
    with pytest.raises(LinkError, match="open NOT-A-RESOURCE"):
        t.open()
    t.close(release=True)


# ---------------------------------------------------------------------- retry_query
def test_retry_query_backs_off_on_the_clock_through_the_core_retry(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = SimClock(start_epoch=0.0)
    calls: list[float] = []

    def flaky() -> str:
        calls.append(clock.now())
        if len(calls) < 3:
            raise TransportTimeout("dev", "Q?", "no reply")
        return "ok"

    with caplog.at_level(logging.INFO, logger="labgyro.core"):
        assert retry_query(flaky, attempts=3, backoff_s=0.1, clock=clock, what="dev Q?") == "ok"
    assert calls == pytest.approx([0.0, 0.1, 0.3])  # 0.1 then 0.2, on the clock
    failed = [r.getMessage() for r in caplog.records if "failed (attempt" in r.getMessage()]
    assert len(failed) == 2 and failed[0].startswith("dev Q? failed (attempt 1 of 3)")


@pytest.mark.parametrize(
    ("note", "attempts", "reason"),
    [
        ("core", 3, "no reply"),
        ("reason", 3, "no reply (after 3 attempts)"),
        ("reason", 1, "no reply (after 1 attempts)"),
        ("reason_if_retried", 3, "no reply (after 3 attempts)"),
        ("reason_if_retried", 1, "no reply"),
    ],
)
def test_retry_query_names_the_attempts(note: Any, attempts: int, reason: str) -> None:
    def dead() -> None:
        raise LinkError("dev", "Q?", "no reply")

    with pytest.raises(LinkError) as err:
        retry_query(dead, attempts=attempts, backoff_s=0.0, clock=SimClock(), what="q", note=note)
    assert err.value.reason == reason
    if note == "core":
        assert str(err.value) == "dev: Q?: no reply (gave up after 3 attempts)"
    else:
        assert str(err.value) == f"dev: Q?: {reason}"


def test_retry_query_does_not_retry_other_failures() -> None:
    calls = []

    def refused() -> None:
        calls.append(1)
        raise InstrumentError("dev", "Q?", "refused")

    with pytest.raises(InstrumentError, match=r"^dev: Q\?: refused$"):
        retry_query(refused, attempts=3, backoff_s=0.1, clock=SimClock(), what="q", note="reason")
    assert calls == [1]
    assert set(QUERY_RETRY_ON) == {LinkError, ReplyError, TransportTimeout}


# ---------------------------------------------------------------------- drivers: query vs command
def soloist_on(port: int, clock: SimClock, **kw: Any) -> Soloist:
    return Soloist(
        ("127.0.0.1", port),
        clock=clock,
        max_rate_dps=100.0,
        max_accel_dps2=100.0,
        timeout_s=0.2,
        retry_backoff_s=0.05,
        **kw,
    )


def test_soloist_query_retries_on_the_core_retry_and_commands_are_sent_once(
    make_server: Any, caplog: pytest.LogCaptureFixture
) -> None:
    srv = make_server(lambda line: b"")  # every line drops the link
    clock = SimClock(start_epoch=0.0)
    d = soloist_on(srv.port, clock)
    with caplog.at_level(logging.INFO, logger="labgyro.core"), pytest.raises(LinkError) as err:
        d.velocity_dps()
    assert isinstance(err.value, SoloistLinkError)
    assert "(after 3 attempts)" in err.value.reason
    assert srv.received == [b"VFBK\n"] * 3
    assert clock.now() == pytest.approx(0.05 + 0.10)
    assert sum("soloist VFBK failed" in r.getMessage() for r in caplog.records) == 2
    srv.received.clear()
    with pytest.raises(SoloistLinkError, match="may have been executed"):
        d.enable()
    assert srv.received == [b"ENABLE\n"]  # a command is never repeated
    d.close()


def test_soloist_garbled_reply_is_a_reply_error(make_server: Any) -> None:
    srv = make_server(lambda line: b"?\n")
    d = soloist_on(srv.port, SimClock(), query_retries=0)
    with pytest.raises(ReplyError) as err:
        d.enable()
    assert isinstance(err.value, SoloistProtocolError)
    assert srv.received == [b"ENABLE\n"]
    d.close()


class _ScriptedPort:
    """A pyserial-shaped port: writes fail ``fail_writes`` times, queries get no reply."""

    def __init__(self, fail_writes: int = 0) -> None:
        self.writes: list[bytes] = []
        self.fail_writes = fail_writes

    def write(self, data: bytes) -> int:
        if self.fail_writes:
            self.fail_writes -= 1
            raise serial.SerialException("gone")
        self.writes.append(data)
        return len(data)

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        return b""

    def reset_input_buffer(self) -> None:
        pass

    def close(self) -> None:
        pass


def test_hotplate_query_retried_write_not(caplog: pytest.LogCaptureFixture) -> None:
    ports: list[_ScriptedPort] = []

    def factory(url: str, **kw: Any) -> _ScriptedPort:
        ports.append(_ScriptedPort(fail_writes=5))
        return ports[-1]

    clock = SimClock(start_epoch=0.0)
    hp = HotPlate("/dev/ttyX", max_temp_c=100.0, clock=clock, port_factory=factory).open()
    with caplog.at_level(logging.INFO, logger="labgyro.core"), pytest.raises(LinkError) as err:
        hp.plate_temp_c()
    assert isinstance(err.value, HotPlateLinkError)
    assert err.value.reason == "write failed: gone (after 3 attempts)"
    assert len(ports) == 3  # reopened before each retry
    assert clock.now() == pytest.approx(0.1 + 0.2)
    assert sum("hotplate IN_PV_2 failed" in r.getMessage() for r in caplog.records) == 2
    n_ports = len(ports)
    with pytest.raises(HotPlateLinkError, match="write failed"):
        hp.start_heating()
    assert len(ports) == n_ports and hp.heating_commanded is None  # sent once, not retried


def test_hotplate_no_reply_is_a_transport_timeout() -> None:
    hp = HotPlate(
        "/dev/ttyX", max_temp_c=100.0, clock=SimClock(), retries=0, port_factory=_factory_ok
    ).open()
    with pytest.raises(TransportTimeout) as err:
        hp.probe_temp_c()
    assert isinstance(err.value, HotPlateTimeoutError)
    assert err.value.reason == "no reply within 1 s"


def _factory_ok(url: str, **kw: Any) -> _ScriptedPort:
    return _ScriptedPort()


def test_n9010a_errors_are_the_shared_bases(make_server: Any) -> None:
    srv = make_server(lambda line: b"garbage\n")
    clock = SimClock(start_epoch=0.0)
    sa = N9010A.open(
        f"TCPIP0::127.0.0.1::{srv.port}::SOCKET",
        clock=clock,
        timeout_s=0.2,
        retry_backoff_s=0.01,
    )
    try:
        with pytest.raises(ReplyError) as err:
            sa.center_hz()
        assert isinstance(err.value, SpectrumReplyError)
        assert "gave up after 3 attempts" in str(err.value)
        assert clock.now() == pytest.approx(0.01 + 0.02)
        srv.received.clear()
        sa.write(":INIT:CONT ON")
        time.sleep(0.05)
        assert srv.received == [b":INIT:CONT ON\n"]
    finally:
        sa.close()
    with pytest.raises(LinkError, match="open NOT-A-RESOURCE") as link_err:
        N9010A.open("NOT-A-RESOURCE", clock=clock)
    assert isinstance(link_err.value, SpectrumLinkError)


# ---------------------------------------------------------------------- error classes
@pytest.mark.parametrize(
    ("vendor", "family", "base"),
    [
        (SoloistLinkError, SoloistError, LinkError),
        (SoloistProtocolError, SoloistError, ReplyError),
        (SoloistTimeoutError, SoloistError, TransportTimeout),
        (HotPlateLinkError, HotPlateError, LinkError),
        (HotPlateProtocolError, HotPlateError, ReplyError),
        (HotPlateTimeoutError, HotPlateError, TransportTimeout),
        (SpectrumLinkError, SpectrumError, LinkError),
        (SpectrumReplyError, SpectrumError, ReplyError),
        (SpectrumTimeoutError, SpectrumError, TransportTimeout),
    ],
)
def test_vendor_errors_are_caught_by_their_names_and_by_the_bases(
    vendor: type[InstrumentError], family: type[InstrumentError], base: type[InstrumentError]
) -> None:
    for catch in (vendor, family, base, InstrumentError):
        with pytest.raises(catch) as err:
            raise vendor("dev", "CMD", "why")
        assert (err.value.instrument, err.value.command, err.value.reason) == ("dev", "CMD", "why")
        assert str(err.value) == "dev: CMD: why"
    others = {LinkError, ReplyError, TransportTimeout} - {base}
    assert not any(issubclass(vendor, o) for o in others)


def test_soloist_timeout_keeps_its_controller_flag_and_a_partial() -> None:
    err = SoloistTimeoutError("soloist", "HOME", "late", controller=True)
    assert err.controller is True and err.partial == b""
    assert isinstance(err, TransportTimeout)
