"""Protocol tests of the Soloist driver, in the spirit of PyMeasure's ``expected_protocol``.

Each behaviour test runs against two peers: a scripted TCP peer written here (it checks the
exact bytes the driver sends and answers from the script, independent of the project's
simulator) and :class:`sim_backend.aerotech.SimSoloist` (the same driver calls against the
simulated controller; its command log gives the bytes received). Both share a SimClock with
the driver, so waits and back-offs cost no wall time; only reply timeouts do (0.15 s).
"""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from drivers.aerotech import (
    AxisFault,
    AxisStatus,
    Soloist,
    SoloistCommandError,
    SoloistCommands,
    SoloistFaultError,
    SoloistLinkError,
    SoloistProtocolError,
    SoloistSafeStateError,
    SoloistTimeoutError,
    flag_names,
)
from labgyro.core import InstrumentError, InterlockError, SimClock
from sim_backend.aerotech import SimSoloist

TIMEOUT_S = 0.15


# ---------------------------------------------------------------------- scripted peer
class _Action:
    def __init__(self, name: str, delay_s: float = 0.0) -> None:
        self.name = name
        self.delay_s = delay_s


NO_REPLY = _Action("no reply")
DROP = _Action("drop")


def delay(seconds: float, reply: bytes) -> tuple[_Action, bytes]:
    """Hold ``reply`` ``seconds`` of wall time."""
    return (_Action("delay", seconds), reply)


Reply = bytes | _Action | tuple[_Action, bytes]


class ScriptedPeer:
    """A minimal Soloist stand-in: one scripted reply per expected line, every line logged.

    Connections are served in parallel threads (the driver reconnects while an abandoned
    connection may still be holding a delayed reply); the script is shared, in order.
    """

    def __init__(self) -> None:
        self._lst = socket.create_server(("127.0.0.1", 0))
        self._lst.settimeout(0.05)
        host, port = self._lst.getsockname()[:2]
        self.address = (str(host), int(port))
        self.script: deque[tuple[bytes, Reply]] = deque()
        self.received: list[bytes] = []
        self.mismatches: list[str] = []
        self.connections = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        th = threading.Thread(target=self._accept, daemon=True)
        th.start()
        self._threads.append(th)

    def expect(self, line: bytes, reply: Reply) -> None:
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
                    line += b"\n"
                    with self._lock:
                        self.received.append(line)
                        if self.script:
                            expected, reply = self.script.popleft()
                            if line != expected:
                                self.mismatches.append(f"expected {expected!r}, got {line!r}")
                        else:
                            self.mismatches.append(f"unexpected {line!r}")
                            reply = b"!\n"
                    if reply is DROP:
                        return
                    if reply is NO_REPLY:
                        continue
                    if isinstance(reply, tuple):
                        if self._stop.wait(reply[0].delay_s):
                            return
                        reply = reply[1]
                    assert isinstance(reply, bytes)
                    try:
                        conn.sendall(reply)
                    except OSError:
                        return
        finally:
            conn.close()

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._lst.shutdown(socket.SHUT_RDWR)  # wakes the blocked accept()
        self._lst.close()
        for th in self._threads:
            th.join(timeout=1.0)


# ---------------------------------------------------------------------- the two peers
@dataclass
class Peer:
    """A scripted peer or the simulator, behind one interface for the tests."""

    kind: str
    clock: SimClock
    scripted: ScriptedPeer | None = None
    sim: SimSoloist | None = None

    @property
    def address(self) -> tuple[str, int]:
        if self.scripted is not None:
            return self.scripted.address
        assert self.sim is not None
        return self.sim.address

    def script(self, *steps: tuple[bytes, Reply]) -> None:
        """Script replies (scripted peer); the simulator answers from its own state."""
        if self.scripted is not None:
            for line, reply in steps:
                self.scripted.expect(line, reply)

    def on_sim(self, action: Callable[[SimSoloist], Any]) -> None:
        """Act on the simulator (fault injection); nothing on the scripted peer."""
        if self.sim is not None:
            action(self.sim)

    def received(self) -> list[bytes]:
        """Every line received so far, terminator included."""
        if self.scripted is not None:
            return list(self.scripted.received)
        assert self.sim is not None
        return [line.encode("ascii") + b"\n" for _, line in self.sim.log]

    def clear(self) -> None:
        if self.scripted is not None:
            self.scripted.received.clear()
        else:
            assert self.sim is not None
            self.sim.log.clear()

    @property
    def connections(self) -> int:
        if self.scripted is not None:
            return self.scripted.connections
        assert self.sim is not None
        return self.sim.connections

    def close(self) -> None:
        if self.scripted is not None:
            self.scripted.close()
        if self.sim is not None:
            self.sim.close()

    def verify(self) -> None:
        """Scripted peer: every line matched its script and the script was used up."""
        if self.scripted is not None:
            assert self.scripted.mismatches == []
            assert list(self.scripted.script) == []


PeerFactory = Callable[..., Peer]


@pytest.fixture
def make_peer() -> Iterator[PeerFactory]:
    made: list[Peer] = []

    def make(kind: str, **sim_kwargs: Any) -> Peer:
        clock = SimClock(start_epoch=0.0)
        if kind == "scripted":
            peer = Peer(kind, clock, scripted=ScriptedPeer())
        else:
            sim_kwargs.setdefault("rng", np.random.default_rng(0))
            peer = Peer(kind, clock, sim=SimSoloist(clock, **sim_kwargs).start())
        made.append(peer)
        return peer

    yield make
    try:
        for p in made:
            p.verify()
    finally:
        for p in made:
            p.close()


@pytest.fixture(params=["scripted", "sim"])
def peer(request: pytest.FixtureRequest, make_peer: PeerFactory) -> Peer:
    """Each behaviour test runs once per peer."""
    return make_peer(request.param)


def driver(peer: Peer, **kwargs: Any) -> Soloist:
    kwargs.setdefault("max_rate_dps", 1500.0)
    kwargs.setdefault("max_accel_dps2", 500.0)
    kwargs.setdefault("timeout_s", TIMEOUT_S)
    kwargs.setdefault("retry_backoff_s", 0.05)
    kwargs.setdefault("poll_s", 0.1)
    address = kwargs.pop("address", peer.address)
    return Soloist.open(address, clock=peer.clock, **kwargs)


def ok(data: str = "") -> bytes:
    return f"%{data}\n".encode()


# ---------------------------------------------------------------------- replies: %
def test_enable_and_status_exact_bytes(peer: Peer) -> None:
    peer.script((b"ENABLE\n", ok()), (b"AXISSTATUS()\n", ok("5")))
    with driver(peer) as d:
        d.enable()
        status = d.axis_status()
    assert peer.received() == [b"ENABLE\n", b"AXISSTATUS()\n"]
    assert status == AxisStatus.ENABLED | AxisStatus.IN_POSITION
    assert flag_names(status) == ["ENABLED", "IN_POSITION"]


def test_run_velocity_writes_ramp_rate_first_then_freerun(peer: Peer) -> None:
    peer.script(
        (b"ENABLE\n", ok()),
        (b"SETPARM 103, 500.000000\n", ok()),
        (b"FREERUN F1500.000000\n", ok()),
        (b"VFBK\n", ok("1500.000000")),
        (b"FREERUN F-250.500000\n", ok()),  # the ramp rate is not written again
    )
    with driver(peer) as d:
        d.enable()
        d.run_velocity(1500.0)
        peer.clock.sleep(3.0)  # 1500 °/s at 500 °/s² takes 3 s
        assert d.velocity_dps() == pytest.approx(1500.0, abs=0.05)
        d.run_velocity(-250.5)
    assert peer.received()[:5] == [
        b"ENABLE\n",
        b"SETPARM 103, 500.000000\n",
        b"FREERUN F1500.000000\n",
        b"VFBK\n",
        b"FREERUN F-250.500000\n",
    ]


def test_queries_parse_numbers(peer: Peer) -> None:
    peer.script(
        (b"PFBKPROG()\n", ok("0.000000")),
        (b"VFBK\n", ok("0.001000")),
        (b"AXISFAULT()\n", ok("0")),
        (b"GETPARM(103)\n", ok("100.000000")),
    )
    with driver(peer) as d:
        assert d.position_deg() == pytest.approx(0.0, abs=1e-9)
        assert abs(d.velocity_dps()) < 0.02
        assert d.axis_fault() == AxisFault(0)
        assert d.ramp_rate_dps2() == pytest.approx(100.0)


# ---------------------------------------------------------------------- replies: ! # $
def test_invalid_reply_raises_command_error_without_retry(peer: Peer) -> None:
    peer.script((b"ENABLEX\n", b"!\n"))
    with (
        driver(peer, commands=SoloistCommands(enable="ENABLEX")) as d,
        pytest.raises(SoloistCommandError) as err,
    ):
        d.enable()
    assert isinstance(err.value, InstrumentError)
    assert (err.value.instrument, err.value.command) == ("soloist", "ENABLEX")
    assert "invalid" in str(err.value)
    assert peer.received() == [b"ENABLEX\n"]


def test_fault_reply_reads_and_names_the_fault_flags(peer: Peer) -> None:
    peer.script(
        (b"ENABLE\n", ok()),
        (b"SETPARM 103, 500.000000\n", ok()),
        (b"FREERUN F100.000000\n", b"#\n"),
        (b"AXISFAULT()\n", ok("1")),
        (b"ACKNOWLEDGEALL\n", ok()),
        (b"AXISFAULT()\n", ok("0")),
        (b"ENABLE\n", ok()),
    )
    with driver(peer) as d:
        d.enable()
        d.set_ramp_rate(500.0)
        peer.on_sim(lambda s: s.inject_fault("position_error"))
        with pytest.raises(SoloistFaultError) as err:
            d.run_velocity(100.0)
        assert err.value.fault == AxisFault.POSITION_ERROR
        assert err.value.command == "FREERUN F100.000000"
        assert "POSITION_ERROR" in str(err.value) and "soloist" in str(err.value)
        assert d.acknowledge_faults() == AxisFault(0)
        d.enable()
    assert peer.received()[2:4] == [b"FREERUN F100.000000\n", b"AXISFAULT()\n"]


def test_fault_flags_unknown_when_the_fault_query_fails_too(make_peer: PeerFactory) -> None:
    peer = make_peer("scripted")
    peer.script((b"ENABLE\n", b"#\n"), (b"AXISFAULT()\n", b"#\n"))
    with driver(peer) as d, pytest.raises(SoloistFaultError) as err:
        d.enable()
    assert err.value.fault is None
    assert "unknown" in str(err.value)


def test_controller_timeout_reply_on_a_command_is_not_retried(peer: Peer) -> None:
    peer.script((b"ENABLE\n", b"$\n"))
    peer.on_sim(lambda s: s.inject_fault("command_timeout"))
    with driver(peer) as d:
        with pytest.raises(SoloistTimeoutError) as err:
            d.enable()
        assert err.value.controller is True
        assert d.connected  # the link is in step: no reconnect needed
    assert peer.received() == [b"ENABLE\n"]


# ---------------------------------------------------------------------- lost/garbled replies
def test_no_reply_on_motion_times_out_once_and_closes_the_link(peer: Peer) -> None:
    peer.script(
        (b"ENABLE\n", ok()),
        (b"SETPARM 103, 500.000000\n", ok()),
        (b"FREERUN F100.000000\n", NO_REPLY),
        (b"VFBK\n", ok("100.000000")),
    )
    with driver(peer) as d:
        d.enable()
        d.set_ramp_rate(500.0)
        peer.on_sim(lambda s: s.inject_fault("no_reply"))
        t0 = time.monotonic()
        with pytest.raises(SoloistTimeoutError) as err:
            d.run_velocity(100.0)
        assert time.monotonic() - t0 >= TIMEOUT_S * 0.9
        assert err.value.controller is False
        assert "may have been executed" in str(err.value)
        assert not d.connected
        peer.clock.sleep(1.0)  # the simulated controller did execute it
        assert d.velocity_dps() == pytest.approx(100.0, abs=0.05)  # reconnects
    assert peer.received().count(b"FREERUN F100.000000\n") == 1
    assert peer.connections == 2


@pytest.mark.parametrize("execute", [False, True])
def test_dropped_link_on_motion_is_not_retried(peer: Peer, execute: bool) -> None:
    peer.script(
        (b"ENABLE\n", ok()),
        (b"SETPARM 103, 500.000000\n", ok()),
        (b"FREERUN F200.000000\n", DROP),
    )
    with driver(peer) as d:
        d.enable()
        d.set_ramp_rate(500.0)
        peer.on_sim(lambda s: s.inject_fault("drop_connection", execute=execute))
        with pytest.raises(SoloistLinkError) as err:
            d.run_velocity(200.0)
        assert "may have been executed" in str(err.value)
        assert err.value.command == "FREERUN F200.000000"
    assert peer.received().count(b"FREERUN F200.000000\n") == 1
    if peer.sim is not None:
        peer.clock.sleep(1.0)
        assert peer.sim.profile_rate_dps(peer.clock.now()) == (200.0 if execute else 0.0)


def test_garbled_reply_on_a_command_raises_protocol_error(peer: Peer) -> None:
    peer.script((b"ENABLE\n", b"?\n"))
    peer.on_sim(lambda s: s.inject_fault("garbled"))
    with driver(peer) as d, pytest.raises(SoloistProtocolError) as err:
        d.enable()
    assert "garbled" in str(err.value)
    assert peer.received() == [b"ENABLE\n"]


@pytest.mark.parametrize(
    ("kind", "first_reply"),
    [
        ("no_reply", NO_REPLY),
        ("drop_connection", DROP),
        ("garbled", b"&0.000000\n"),
        ("command_timeout", b"$\n"),
        ("delay", delay(0.3, ok("0.000000"))),
    ],
)
def test_query_is_retried_with_backoff_on_the_clock(
    peer: Peer, kind: str, first_reply: Reply
) -> None:
    peer.script((b"VFBK\n", first_reply), (b"VFBK\n", ok("0.000000")))
    peer.on_sim(lambda s: s.inject_fault(kind, delay_s=0.3))
    with driver(peer) as d:
        t0 = peer.clock.now()
        assert abs(d.velocity_dps()) < 0.02
        assert peer.clock.now() - t0 == pytest.approx(0.05)  # one back-off, on the clock
    assert peer.received() == [b"VFBK\n", b"VFBK\n"]
    expected_connections = 1 if kind == "command_timeout" else 2
    assert peer.connections == expected_connections


def test_query_retries_are_bounded(peer: Peer) -> None:
    peer.script(*[(b"AXISSTATUS()\n", DROP)] * 3)
    peer.on_sim(lambda s: s.inject_fault("drop_connection", count=3))
    with driver(peer, query_retries=2) as d, pytest.raises(SoloistLinkError) as err:
        d.axis_status()
    assert "after 3 attempts" in str(err.value)
    assert peer.received() == [b"AXISSTATUS()\n"] * 3
    assert peer.clock.now() == pytest.approx(0.05 + 0.10)  # back-off doubles


def test_serial_url_link(peer: Peer) -> None:
    peer.script((b"ENABLE\n", ok()), (b"AXISFAULT()\n", ok("0")))
    host, port = peer.address
    with driver(peer, address=f"socket://{host}:{port}") as d:
        assert d.link_description == f"serial socket://{host}:{port}"
        d.enable()
        assert d.axis_fault() == AxisFault(0)
    assert peer.received() == [b"ENABLE\n", b"AXISFAULT()\n"]


def test_loop_url_echo_is_a_garbled_reply() -> None:
    with (
        Soloist("loop://", clock=SimClock(), max_rate_dps=10, max_accel_dps2=10) as d,
        pytest.raises(SoloistProtocolError, match="garbled"),
    ):
        d.enable()  # loop:// echoes "ENABLE": status character "E"


def test_connection_refused_is_a_link_error() -> None:
    lst = socket.create_server(("127.0.0.1", 0))
    port = lst.getsockname()[1]
    lst.close()
    d = Soloist(("127.0.0.1", port), clock=SimClock(), max_rate_dps=10, max_accel_dps2=10)
    with pytest.raises(SoloistLinkError, match="connect"):
        d.connect()


# ---------------------------------------------------------------------- limits
@pytest.mark.parametrize("rate", [1500.001, -1600.0, math.nan, math.inf, -math.inf])
def test_rate_limit_refused_before_anything_is_sent(peer: Peer, rate: float) -> None:
    with driver(peer) as d, pytest.raises(InterlockError) as err:
        d.run_velocity(rate)
    assert "soloist" in str(err.value)
    if math.isfinite(rate):
        assert "max_rate_dps" in str(err.value)
    assert peer.received() == []


@pytest.mark.parametrize("accel", [500.5, 0.0, -1.0, math.nan, math.inf])
def test_accel_limit_refused_before_anything_is_sent(peer: Peer, accel: float) -> None:
    with driver(peer) as d, pytest.raises(InterlockError) as err:
        d.set_ramp_rate(accel)
    if math.isfinite(accel) and accel > 500:
        assert "max_accel_dps2" in str(err.value)
    assert peer.received() == []


def test_limits_at_the_boundary_are_accepted(peer: Peer) -> None:
    peer.script(
        (b"ENABLE\n", ok()),
        (b"SETPARM 103, 500.000000\n", ok()),
        (b"FREERUN F-1500.000000\n", ok()),
    )
    with driver(peer) as d:
        d.enable()
        d.set_ramp_rate(500.0)
        d.run_velocity(-1500.0)


def test_constructor_refuses_bad_limits() -> None:
    with pytest.raises(ValueError, match="accel_dps2"):
        Soloist(("h", 1), clock=SimClock(), max_rate_dps=10, max_accel_dps2=10, accel_dps2=20)
    with pytest.raises(ValueError, match="max_rate_dps"):
        Soloist(("h", 1), clock=SimClock(), max_rate_dps=math.nan, max_accel_dps2=10)


# ---------------------------------------------------------------------- configurable spellings
def test_configurable_spellings(peer: Peer) -> None:
    cmds = SoloistCommands(
        freerun="FREERUN X {rate:.3f}",
        stop="FREERUN X STOP",
        velocity_query="VFBK()",
        acknowledge="FAULTACK",
        set_parameter="SETPARM({number}, {value:.1f})",
        status_query="AXISSTATUS(X)",
    )
    peer.script(
        (b"ENABLE\n", ok()),
        (b"SETPARM(103, 200.0)\n", ok()),
        (b"FREERUN X 100.000\n", ok()),
        (b"VFBK()\n", ok("100.000000")),
        (b"FREERUN X STOP\n", ok()),
        (b"FAULTACK\n", ok()),
        (b"AXISFAULT()\n", ok("0")),
        (b"AXISSTATUS(X)\n", ok("5")),
    )
    with driver(peer, commands=cmds, accel_dps2=200.0) as d:
        d.enable()
        d.run_velocity(100.0)
        peer.clock.sleep(0.5)
        assert d.velocity_dps() == pytest.approx(100.0, abs=0.05)
        d.stop()
        peer.clock.sleep(0.5)
        assert d.acknowledge_faults() == AxisFault(0)
        assert d.axis_status() == AxisStatus.ENABLED | AxisStatus.IN_POSITION
    assert peer.received()[:3] == [b"ENABLE\n", b"SETPARM(103, 200.0)\n", b"FREERUN X 100.000\n"]


@pytest.mark.parametrize("kind", ["scripted", "sim"])
def test_configurable_status_characters(make_peer: PeerFactory, kind: str) -> None:
    peer = make_peer(kind, reply_chars="OEFT")
    peer.script((b"ENABLE\n", b"O\n"), (b"NOPE\n", b"E\n"), (b"AXISFAULT()\n", b"O0\n"))
    cmds = SoloistCommands(
        success_char="O", invalid_char="E", fault_char="F", timeout_char="T", home="NOPE"
    )
    with driver(peer, commands=cmds) as d:
        d.enable()
        with pytest.raises(SoloistCommandError):
            d.home(wait=False)
        assert d.axis_fault() == AxisFault(0)


def test_commands_are_validated() -> None:
    with pytest.raises(ValueError, match="success_char"):
        SoloistCommands(success_char="%%")
    with pytest.raises(ValueError, match="differ"):
        SoloistCommands(fault_char="%")
    with pytest.raises(ValueError, match="freerun"):
        SoloistCommands(freerun="FREERUN F{speed}")
    with pytest.raises(ValueError, match="line break"):
        SoloistCommands(enable="ENABLE\nHOME")
    assert SoloistCommands().stop_command() == "FREERUN F0.000000"
    assert SoloistCommands(freerun="FREERUN X {rate:.6f}").freerun_command(30) == (
        "FREERUN X 30.000000"
    )


# ---------------------------------------------------------------------- home, waits
def test_home_waits_for_the_homed_bit(peer: Peer) -> None:
    peer.script(
        (b"ENABLE\n", ok()),
        (b"HOME\n", ok()),
        (b"AXISSTATUS()\n", ok("7")),
    )
    with driver(peer) as d:
        d.enable()
        d.home()
    assert peer.received()[-2:] == [b"HOME\n", b"AXISSTATUS()\n"]


def test_wait_for_velocity_raises_on_an_axis_fault(peer: Peer) -> None:
    peer.script((b"VFBK\n", ok("0.000000")), (b"AXISFAULT()\n", ok("2048")))
    peer.on_sim(lambda s: s.inject_fault("estop"))
    with driver(peer) as d, pytest.raises(SoloistFaultError) as err:
        d.wait_for_velocity(100.0, 0.5, 10.0, peer.clock)
    assert err.value.fault == AxisFault.ESTOP
    assert "ESTOP" in str(err.value)


def test_wait_for_velocity_polls_on_the_clock(make_peer: PeerFactory) -> None:
    peer = make_peer("sim")
    with driver(peer) as d:
        d.enable()
        d.run_velocity(1500.0)
        wall0 = time.monotonic()
        v = d.wait_for_velocity(1500.0, 0.05, 10.0, peer.clock)
        assert time.monotonic() - wall0 < 1.0
        assert v == pytest.approx(1500.0, abs=0.05)
        assert 2.9 <= peer.clock.now() <= 3.0 + 0.1 + 1e-9  # 1500/500 s, one poll granularity
        with pytest.raises(SoloistTimeoutError, match="wait_for_velocity"):
            d.wait_for_velocity(0.0, 0.5, 1.0, peer.clock)
        assert peer.clock.now() >= 3.0 + 1.0 - 1e-9


# ---------------------------------------------------------------------- safe state
REST_SEQUENCE = [
    (b"SETPARM 103, 500.000000\n", ok()),
    (b"FREERUN F0.000000\n", ok()),
    (b"VFBK\n", ok("0.000000")),  # speed, for the bound of the wait
    (b"VFBK\n", ok("0.000000")),  # wait for rest: in tolerance ...
    (b"VFBK\n", ok("0.000000")),  # ... and still after one poll
    (b"DISABLE\n", ok()),
    (b"AXISSTATUS()\n", ok("0")),
    (b"VFBK\n", ok("0.000000")),
    (b"AXISFAULT()\n", ok("0")),
]


def test_safe_state_exact_sequence(peer: Peer) -> None:
    peer.script((b"ENABLE\n", ok()), *REST_SEQUENCE)
    with driver(peer) as d:
        d.enable()
        assert d.safe_state() == []
    assert peer.received()[1:] == [line for line, _ in REST_SEQUENCE]


def test_safe_state_falls_back_to_abort_and_keeps_going(peer: Peer) -> None:
    steps = list(REST_SEQUENCE)
    steps[1] = (b"STOPX\n", b"!\n")
    steps.insert(2, (b"ABORT\n", ok()))
    peer.script(*steps)
    with driver(peer, commands=SoloistCommands(stop="STOPX")) as d:
        notes = d.safe_state()
    assert len(notes) == 1 and notes[0].startswith("stop: soloist: STOPX")
    assert peer.received() == [line for line, _ in steps]


def test_safe_state_raises_a_summary_when_not_disabled(peer: Peer) -> None:
    steps = list(REST_SEQUENCE)
    steps[5] = (b"DISABLEX\n", b"!\n")
    steps[6] = (b"AXISSTATUS()\n", ok("5"))
    peer.script((b"ENABLE\n", ok()), *steps)
    with driver(peer, commands=SoloistCommands(disable="DISABLEX")) as d:
        d.enable()
        with pytest.raises(SoloistSafeStateError) as err:
            d.safe_state()
    problems = err.value.problems
    assert any(p.startswith("disable: ") for p in problems)
    assert "check: axis still enabled" in problems
    assert err.value.command == "safe state"
    assert peer.received()[1:] == [line for line, _ in steps]


def test_safe_state_on_a_faulted_spinning_table(make_peer: PeerFactory) -> None:
    peer = make_peer("sim", hw_decel_dps2=500.0)
    assert peer.sim is not None
    with driver(peer) as d:
        d.enable()
        d.run_velocity(1000.0)
        peer.clock.sleep(2.0)
        peer.sim.inject_fault("position_error")  # hardware decel: at rest 2 s later
        notes = d.safe_state()
        assert not d.axis_status() & AxisStatus.ENABLED
    assert any("POSITION_ERROR" in n and "not acknowledged" in n for n in notes)
    assert any(n.startswith("stop: ") for n in notes)  # '#': the controller had disabled it
    assert peer.sim.profile_rate_dps(peer.clock.now()) == 0.0


def test_safe_state_bounded_wait_then_disables_and_reports(make_peer: PeerFactory) -> None:
    # The controller refuses the driver's deceleration (500 °/s² > its own 50) and stops at
    # 40 °/s² (7.5 s): the bounded wait for rest times out, the axis is disabled anyway.
    peer = make_peer("sim", max_accel_dps2=50.0, ramp_rate_dps2=10.0)
    assert peer.sim is not None
    with driver(peer, max_accel_dps2=500.0) as d:
        d.enable()
        d.set_ramp_rate(40.0)  # accepted: the controller's limit is 50 °/s²
        d.run_velocity(300.0)
        peer.clock.sleep(10.0)
        with pytest.raises(SoloistSafeStateError) as err:
            d.safe_state()
        assert not d.axis_status() & AxisStatus.ENABLED
    problems = err.value.problems
    assert problems[0].startswith("set ramp rate: ")
    assert any(p.startswith("wait for rest: ") for p in problems)
    assert any(p.startswith("check: table still turning") for p in problems)
    assert peer.clock.now() - 10.0 < d.rest_timeout_s(300.0) + 1.0


# ---------------------------------------------------------------------- snapshot
def test_snapshot_plain_types(peer: Peer) -> None:
    peer.script(
        (b"PFBKPROG()\n", ok("0.000000")),
        (b"VFBK\n", ok("0.000000")),
        (b"GETPARM(103)\n", ok("100.000000")),
        (b"AXISSTATUS()\n", ok("0")),
        (b"AXISFAULT()\n", ok("0")),
    )
    with driver(peer) as d:
        snap = d.snapshot()
    assert snap["errors"] == {}
    assert snap["readings"]["axis_status"] == {"word": 0, "flags": []}
    assert snap["readings"]["ramp_rate_dps2"] == pytest.approx(100.0)
    assert snap["commands"]["freerun"] == "FREERUN F{rate:.6f}"
    assert snap["max_rate_dps"] == 1500.0 and snap["link"].startswith("tcp 127.0.0.1:")


def test_snapshot_records_errors_instead_of_raising(make_peer: PeerFactory) -> None:
    peer = make_peer("scripted")
    peer.script(
        (b"PFBKPROG()\n", b"!\n"),
        (b"VFBK\n", ok("0")),
        (b"GETPARM(103)\n", ok("abc")),
        (b"AXISSTATUS()\n", ok("0x4001")),
        (b"AXISFAULT()\n", ok("0")),
    )
    with driver(peer) as d:
        snap = d.snapshot()
    assert set(snap["errors"]) == {"position_deg", "ramp_rate_dps2"}
    assert snap["readings"]["axis_status"]["flags"] == ["ENABLED", "HOMING"]


def test_status_word_printed_as_signed_32_bit(make_peer: PeerFactory) -> None:
    peer = make_peer("scripted")
    peer.script((b"AXISSTATUS()\n", ok("-2147483647")))
    with driver(peer) as d:
        assert d.axis_status() == AxisStatus.ENABLED | AxisStatus.ESTOP


def test_flag_names_keep_unnamed_bits() -> None:
    assert flag_names(AxisFault(1 | 1 << 9 | 1 << 11)) == ["POSITION_ERROR", "bit 9", "ESTOP"]
    assert flag_names(AxisStatus(0)) == []
