"""Physics and protocol of the simulated Soloist + ARMS-200 (without the project's driver).

The tests talk to the server through a raw socket client written here, and read the true
table motion through the simulator's public methods. Time is a SimClock: nothing waits.
"""

from __future__ import annotations

import math
import pathlib
import socket
import time
from collections.abc import Iterator

import numpy as np
import pytest

import sim_backend.aerotech as aerotech_pkg
from labgyro.core import SimClock, WallClock
from sim_backend.aerotech import SimSoloist, TableProfile

ENABLED, HOMED, IN_POSITION, MOVE_ACTIVE, HOMING, ESTOP = 1, 2, 4, 8, 1 << 14, 1 << 31


class Client:
    """One line out, one line back."""

    def __init__(self, address: tuple[str, int], timeout_s: float = 1.0) -> None:
        self.sock = socket.create_connection(address, timeout=timeout_s)
        self.buf = b""

    def send(self, line: str) -> None:
        self.sock.sendall(line.encode("ascii") + b"\n")

    def read(self) -> str:
        while b"\n" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("closed")
            self.buf += chunk
        line, _, self.buf = self.buf.partition(b"\n")
        return line.decode("ascii")

    def ask(self, line: str) -> str:
        self.send(line)
        return self.read()

    def number(self, line: str) -> float:
        reply = self.ask(line)
        assert reply[0] == "%", reply
        return float(reply[1:])

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def clock() -> SimClock:
    return SimClock(start_epoch=0.0)


@pytest.fixture
def sim(clock: SimClock) -> Iterator[SimSoloist]:
    """No ripple, no noise: the deterministic profile."""
    s = SimSoloist(clock, rng=np.random.default_rng(0), ripple_amplitude_dps=0.0, noise_dps=0.0)
    with s:
        yield s


@pytest.fixture
def client(sim: SimSoloist) -> Iterator[Client]:
    c = Client(sim.address)
    yield c
    c.close()


# ---------------------------------------------------------------------- trapezoid
def test_reaches_1500_dps_in_exactly_rate_over_accel(
    sim: SimSoloist, client: Client, clock: SimClock
) -> None:
    assert client.ask("ENABLE") == "%"
    assert client.ask("SETPARM 103, 500") == "%"
    clock.advance_to(1.25)  # command at a non-zero time
    assert client.ask("FREERUN F1500") == "%"
    t_end = 1.25 + 1500.0 / 500.0
    t = np.linspace(1.25, t_end, 301)
    assert np.allclose(sim.profile_rate_dps(t), 500.0 * (t - 1.25), rtol=0, atol=1e-9)
    assert sim.rate_dps(t_end) == 1500.0
    assert sim.rate_dps(t_end - 1e-6) < 1500.0
    assert sim.rate_dps(t_end + 100.0) == 1500.0
    assert sim.rate_dps(1.0) == 0.0  # before the command: at rest
    clock.advance_to(t_end)
    assert client.number("VFBK") == 1500.0
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | MOVE_ACTIVE}"
    # exact angle at the end of the ramp: a t²/2
    assert sim.position_deg(t_end) == pytest.approx(0.5 * 500.0 * 3.0**2, abs=1e-9)
    assert client.number("PFBKPROG()") == pytest.approx(2250.0, abs=1e-6)


def test_ramp_rate_change_and_deceleration(
    sim: SimSoloist, client: Client, clock: SimClock
) -> None:
    client.ask("ENABLE")
    client.ask("SETPARM 103, 200")
    client.ask("FREERUN F-400")
    clock.advance_to(1.0)  # mid-ramp at -200 °/s
    assert sim.rate_dps(1.0) == pytest.approx(-200.0)
    client.ask("SETPARM 103, 1000")
    client.ask("FREERUN F0")  # new ramp rate applies to the new command
    assert sim.rate_dps(1.1) == pytest.approx(-100.0)
    assert sim.rate_dps(1.2) == pytest.approx(0.0, abs=1e-9)
    clock.advance_to(1.25)
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | IN_POSITION}"


def test_position_is_the_integral_of_the_rate_ripple_included(clock: SimClock) -> None:
    with SimSoloist(clock, ripple_amplitude_dps=0.05, ripple_freq_hz=7.0, noise_dps=0.0) as sim:
        c = Client(sim.address)
        c.ask("ENABLE")
        c.ask("SETPARM 103, 700")
        c.ask("FREERUN F1500")
        clock.advance_to(4.0)
        c.ask("FREERUN X -300")
        clock.advance_to(8.0)
        c.ask("DISABLE")  # hardware deceleration (500 °/s²)
        c.close()
        t = np.linspace(0.0, 10.0, 200_001)
        rate = sim.rate_dps(t)
        pos = sim.position_deg(t)
        integral = np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))))
        assert np.max(np.abs(pos - pos[0] - integral)) < 1e-5
        assert sim.rate_dps(9.0) == 0.0  # at rest 0.6 s after DISABLE: no ripple
        assert sim.position_deg(9.0) == sim.position_deg(10.0)


def test_rate_and_position_accept_arrays(sim: SimSoloist) -> None:
    out = sim.rate_dps(np.zeros((3, 4)))
    assert isinstance(out, np.ndarray) and out.shape == (3, 4)
    assert isinstance(sim.position_deg(0.5), float)


# ---------------------------------------------------------------------- ripple and noise
def test_ripple_amplitude_and_frequency(clock: SimClock) -> None:
    amp, freq = 0.02, 10.0
    with SimSoloist(clock, ripple_amplitude_dps=amp, ripple_freq_hz=freq, noise_dps=0.0) as sim:
        c = Client(sim.address)
        c.ask("ENABLE")
        c.ask("SETPARM 103, 1000")
        c.ask("FREERUN F1000")
        c.close()
        t = 2.0 + np.arange(4000) / 4000.0  # 1 s at constant velocity
        ripple = sim.rate_dps(t) - 1000.0
        assert np.max(ripple) == pytest.approx(amp, rel=1e-3)
        assert np.min(ripple) == pytest.approx(-amp, rel=1e-3)
        spectrum = np.abs(np.fft.rfft(ripple)) * 2 / len(t)
        k = int(np.argmax(spectrum))
        assert np.fft.rfftfreq(len(t), 1 / 4000.0)[k] == pytest.approx(freq)
        assert spectrum[k] == pytest.approx(amp, rel=1e-6)
        assert sim.rate_dps(0.0 - 1.0) == 0.0  # at rest there is no ripple


def test_feedback_noise_is_white_and_seeded(clock: SimClock) -> None:
    replies = []
    for _ in range(2):
        with SimSoloist(
            clock, rng=np.random.default_rng(42), ripple_amplitude_dps=0.0, noise_dps=0.01
        ) as sim:
            c = Client(sim.address)
            replies.append([c.number("VFBK") for _ in range(400)])
            c.close()
    a = np.array(replies[0])
    assert replies[0] == replies[1]  # same seed, same noise
    assert np.std(a) == pytest.approx(0.01, rel=0.15)
    assert abs(np.mean(a)) < 4 * 0.01 / math.sqrt(len(a))
    assert abs(np.corrcoef(a[:-1], a[1:])[0, 1]) < 0.2


# ---------------------------------------------------------------------- status word, homing
def test_status_bits_through_a_session(sim: SimSoloist, client: Client, clock: SimClock) -> None:
    assert client.ask("AXISSTATUS()") == "%0"
    client.ask("ENABLE")
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | IN_POSITION}"
    client.ask("SETPARM 103, 100")
    client.ask("FREERUN F50")
    assert client.ask("AXISSTATUS") == f"%{ENABLED | MOVE_ACTIVE}"
    clock.advance_to(3.0)  # 0.5 s ramp, then 2.5 s at 50 °/s: 12.5 + 125 = 137.5°
    client.ask("FREERUN F0")
    clock.advance_to(3.5)
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | IN_POSITION}"
    angle = sim.position_deg(3.5)
    assert angle == pytest.approx(12.5 + 125.0 + 12.5)
    assert client.ask("HOME") == "%"
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | MOVE_ACTIVE | HOMING}"
    assert client.ask("FREERUN F10") == "!"  # no freerun during homing
    # forward to the next marker (360°) at the home speed (20 °/s) and ramp rate (100 °/s²)
    distance = 360.0 - angle
    duration = distance / 20.0 + 20.0 / 100.0
    clock.advance_to(3.5 + duration - 0.01)
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | MOVE_ACTIVE | HOMING}"
    clock.advance_to(3.5 + duration + 1e-9)
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | HOMED | IN_POSITION}"
    assert client.number("PFBKPROG()") == pytest.approx(0.0, abs=1e-6)
    assert sim.position_deg(clock.now()) == pytest.approx(360.0, abs=1e-9)  # true angle
    client.ask("DISABLE")
    assert client.ask("AXISSTATUS()") == f"%{HOMED}"


def test_moves(sim: SimSoloist, client: Client, clock: SimClock) -> None:
    client.ask("ENABLE")
    client.ask("SETPARM 103, 100")
    assert client.ask("MOVEINC D90 F30") == "%"
    clock.sleep(90.0 / 30.0 + 30.0 / 100.0 + 1e-9)
    assert client.number("PFBKPROG()") == pytest.approx(90.0, abs=1e-9)
    assert client.ask("MOVEABS D-10") == "%"  # speed parameter 102 (20 °/s)
    clock.sleep(100.0 / 20.0 + 20.0 / 100.0 + 1e-9)
    assert client.number("PFBKPROG()") == pytest.approx(-10.0, abs=1e-9)
    assert client.ask("MOVEINC D1") == "%"  # short: triangle
    clock.sleep(2 * math.sqrt(1.0 / 100.0) + 1e-9)
    assert client.number("PFBKPROG()") == pytest.approx(-9.0, abs=1e-9)
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | IN_POSITION}"


# ---------------------------------------------------------------------- spellings, refusals
@pytest.mark.parametrize(
    "command", ["FREERUN F100", "FREERUN X 100", "FREERUN X F100", "freerun f 1.0e2"]
)
def test_both_freerun_spellings(sim: SimSoloist, client: Client, command: str) -> None:
    client.ask("ENABLE")
    client.ask("SETPARM(103, 100)")
    assert client.ask(command) == "%"
    assert sim.rate_dps(1.0) == 100.0
    assert client.ask("FREERUN X STOP") == "%"
    assert sim.rate_dps(2.0) == 0.0


def test_parameters(client: Client) -> None:
    assert client.ask("GETPARM(103)") == "%100.000000"
    assert client.ask("SETPARM 103, 250.5") == "%"
    assert client.ask("GETPARM(103)") == "%250.500000"
    assert client.ask("SETPARM 102, 40") == "%"
    assert client.ask("GETPARM(102)") == "%40.000000"
    assert client.ask("GETPARM(999)") == "!"
    assert client.ask("SETPARM 999, 1") == "!"


def test_controller_side_limits_and_refusals(sim: SimSoloist, client: Client) -> None:
    assert client.ask("FREERUN F100") == "!"  # disabled
    assert client.ask("ENABLE") == "%"
    assert client.ask("FREERUN F1500.5") == "!"  # above the controller's 1500 °/s
    assert client.ask("FREERUN F-1600") == "!"
    assert client.ask("SETPARM 103, 1000.1") == "!"  # above its 1000 °/s²
    assert client.ask("SETPARM 103, 0") == "!"
    assert client.ask("SETPARM 103, nan") == "!"
    assert client.ask("FOO") == "!"
    assert client.ask("") == "!"
    assert sim.rate_dps(10.0) == 0.0  # nothing of that moved the table


# ---------------------------------------------------------------------- axis faults
@pytest.mark.parametrize(("kind", "bit"), [("position_error", 1), ("estop", 1 << 11)])
def test_axis_fault_disables_and_latches(
    sim: SimSoloist, client: Client, clock: SimClock, kind: str, bit: int
) -> None:
    client.ask("ENABLE")
    client.ask("SETPARM 103, 500")
    client.ask("FREERUN F1000")
    clock.advance_to(5.0)
    sim.inject_fault(kind)
    # hardware deceleration 500 °/s²: 1000 °/s to rest in 2 s
    assert sim.rate_dps(6.0) == pytest.approx(500.0)
    assert sim.rate_dps(7.0) == 0.0
    status = int(client.ask("AXISSTATUS()")[1:])
    assert not status & ENABLED and status & MOVE_ACTIVE
    assert bool(status & ESTOP) == (kind == "estop")
    assert client.ask("AXISFAULT()") == f"%{bit}"
    for command in ("FREERUN F0", "ENABLE", "SETPARM 103, 100", "HOME", "MOVEINC D1"):
        assert client.ask(command) == "#", command
    assert client.number("VFBK") == pytest.approx(1000.0)  # queries still answer
    assert client.ask("ABORT") == "%"
    assert client.ask("DISABLE") == "%"
    assert client.ask("ACKNOWLEDGEALL") == "%"
    assert client.ask("AXISFAULT()") == "%0"
    assert client.ask("ENABLE") == "%"
    clock.advance_to(7.0)
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | IN_POSITION}"


def test_faultack_spelling(sim: SimSoloist, client: Client) -> None:
    sim.inject_fault("overcurrent")
    assert client.ask("AXISFAULT") == "%2"
    assert client.ask("FAULTACK") == "%"
    assert sim.fault_word() == 0


def test_unknown_fault_kind(sim: SimSoloist) -> None:
    with pytest.raises(ValueError, match="unknown fault"):
        sim.inject_fault("meteor")


# ---------------------------------------------------------------------- link faults
def test_drop_connection_then_a_new_connection(sim: SimSoloist) -> None:
    c = Client(sim.address)
    sim.inject_fault("drop_connection")
    c.send("ENABLE")
    with pytest.raises(ConnectionError):
        c.read()
    c.close()
    assert not sim.enabled  # not executed
    c2 = Client(sim.address)
    sim.inject_fault("drop_connection", execute=True)
    c2.send("ENABLE")
    with pytest.raises(ConnectionError):
        c2.read()
    c2.close()
    assert sim.enabled
    c3 = Client(sim.address)
    assert c3.ask("AXISSTATUS()") == f"%{ENABLED | IN_POSITION}"
    c3.close()
    assert sim.connections == 3


def test_garbled_no_reply_and_command_timeout(sim: SimSoloist, client: Client) -> None:
    sim.inject_fault("garbled")
    reply = client.ask("AXISFAULT()")
    assert reply[0] not in "%!#$" and reply[1:] == "0"
    sim.inject_fault("no_reply")
    client.send("ENABLE")  # executed, reply swallowed
    client.sock.settimeout(0.1)
    with pytest.raises(TimeoutError):
        client.read()
    client.sock.settimeout(1.0)
    assert client.ask("AXISSTATUS()") == f"%{ENABLED | IN_POSITION}"  # the next reply is its own
    sim.inject_fault("command_timeout", count=2)
    assert client.ask("DISABLE") == "$"
    assert client.ask("DISABLE") == "$"
    assert sim.enabled  # not executed
    assert client.ask("DISABLE") == "%"


def test_delay_holds_the_reply_in_wall_time(sim: SimSoloist, client: Client) -> None:
    sim.inject_fault("delay", delay_s=0.2)
    t0 = time.monotonic()
    assert client.ask("AXISFAULT()") == "%0"
    assert time.monotonic() - t0 >= 0.19
    t0 = time.monotonic()
    assert client.ask("AXISFAULT()") == "%0"
    assert time.monotonic() - t0 < 0.1


def test_configurable_reply_characters(clock: SimClock) -> None:
    with SimSoloist(clock, reply_chars="OEFT") as sim:
        c = Client(sim.address)
        assert c.ask("ENABLE") == "O"
        assert c.ask("NOPE") == "E"
        sim.inject_fault("amplifier")
        assert c.ask("ENABLE") == "F"
        sim.inject_fault("command_timeout")
        assert c.ask("ENABLE") == "T"
        c.close()


# ---------------------------------------------------------------------- clocks
def test_simclock_hours_cost_no_wall_time(sim: SimSoloist, client: Client, clock: SimClock) -> None:
    wall0 = time.monotonic()
    client.ask("ENABLE")
    client.ask("SETPARM 103, 500")
    client.ask("FREERUN F1500")
    clock.sleep(3600.0)
    assert client.number("PFBKPROG()") == pytest.approx(2250.0 + 1500.0 * 3597.0, abs=1e-3)
    first = client.ask("VFBK")
    time.sleep(0.02)  # wall time passing changes nothing
    assert client.ask("VFBK") == first
    assert time.monotonic() - wall0 < 0.5


def test_wallclock_follows_real_time() -> None:
    clock = WallClock()
    with SimSoloist(clock, ripple_amplitude_dps=0.0, noise_dps=0.0) as sim:
        c = Client(sim.address)
        c.ask("ENABLE")
        c.ask("SETPARM 103, 1000")
        t0 = clock.now()
        c.ask("FREERUN F1000")
        time.sleep(0.05)
        v = c.number("VFBK")
        t1 = clock.now()
        c.close()
    assert 1000.0 * (0.05 - 0.01) <= v <= 1000.0 * (t1 - t0) + 1e-6


# ---------------------------------------------------------------------- independence, profile
def test_the_simulator_does_not_use_the_driver() -> None:
    folder = pathlib.Path(aerotech_pkg.__file__).parent
    for path in folder.glob("*.py"):
        text = path.read_text()
        assert "from drivers" not in text and "import drivers" not in text, path


def test_profile_segments_are_exact() -> None:
    p = TableProfile()
    end = p.ramp_to(0.0, 1500.0, 500.0)
    assert end == 3.0
    assert p.rate(3.0) == 1500.0 and p.position(3.0) == 2250.0
    with pytest.raises(ValueError, match="from rest"):
        p.move_by(10.0, 5.0, 1.0, 1.0)
    p.ramp_to(10.0, 0.0, 1500.0)
    assert p.move_by(11.0, 0.0, 1.0, 1.0) == 11.0  # zero move: stays at rest
    assert p.rate(12.0) == 0.0


def test_a_query_in_one_segment_is_the_searched_evaluation_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Times all in one segment skip the search and the gathers (the table's polls and the
    HF2's rate pieces): rate, position and every part of the evaluation are the searched
    path's own values, bit for bit, for scalars, one-element arrays and grids, also at a
    segment's start and across segments (which take the searched path)."""
    p = TableProfile(ripple_amplitude_dps=0.01, ripple_freq_hz=7.3, ripple_phase_rad=0.4)
    t = 0.0
    for k in range(12):
        t = p.ramp_to(t + 5.0, 250.0 * (k % 5 - 2), 100.0)
    rng = np.random.default_rng(1)
    starts = [s.t0 for s in p._segs[1:]]
    queries: list[float | np.ndarray] = [*starts, np.array(starts)]
    for c in rng.uniform(-5.0, t + 5.0, 300):
        n = int(rng.integers(2, 400))
        queries += [float(c), np.array([c]), np.linspace(c, c + rng.uniform(0.0, 0.6), n)]
    fast = [p._eval(q) for q in queries]
    assert sum(p._segment_of(np.asarray(q, dtype=float)) is not None for q in queries) > 800
    monkeypatch.setattr(p, "_segment_of", lambda _t: None)
    for q, got in zip(queries, fast, strict=True):
        want = p._eval(q)
        for g, w in zip(got, want, strict=True):
            assert type(g) is type(w) and np.shape(g) == np.shape(w)
            assert np.array_equal(np.asarray(g), np.asarray(w)), q


def test_the_rate_in_one_segment_is_the_searched_rate_bit_for_bit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """:meth:`TableProfile.rate` in one segment (the HF2's rate source at every chunk)
    computes only the velocity and the ripple: the searched evaluation's sum, bit for bit."""
    p = TableProfile(ripple_amplitude_dps=0.02, ripple_freq_hz=3.1, ripple_phase_rad=1.0)
    t = 0.0
    for k in range(8):
        t = p.ramp_to(t + 3.0, 300.0 * (k % 3 - 1), 250.0)
    rng = np.random.default_rng(2)
    queries: list[float | np.ndarray] = []
    for c in rng.uniform(-2.0, t + 2.0, 300):
        queries += [float(c), np.array([c]), np.linspace(c, c + 0.5, 1000)]
    got = [p.rate(q) for q in queries]
    monkeypatch.setattr(p, "_segment_of", lambda _t: None)
    for q, g in zip(queries, got, strict=True):
        w = p.rate(q)
        assert type(g) is type(w) and np.array_equal(g, w), q


def test_blocking_connections_end_when_the_server_closes_or_the_client_leaves(
    clock: SimClock,
) -> None:
    """Issue 19 (hostpoll): a connection's thread blocks in its receive (no 50 ms timeout);
    a client that leaves ends its thread, and :meth:`close` ends an idle connection's
    thread at once (the shut-down socket wakes the receive) and the client sees it."""
    s = SimSoloist(clock, rng=np.random.default_rng(0), ripple_amplitude_dps=0.0, noise_dps=0.0)
    assert s.recv_timeout_s is None
    s.start()
    leaving, idle = Client(s.address), Client(s.address)
    assert leaving.ask("AXISFAULT()") == "%0" and idle.ask("AXISFAULT()") == "%0"
    deadline = time.monotonic() + 2.0
    while len(s._threads) < 3 and time.monotonic() < deadline:  # accept + 2 connections
        time.sleep(0.01)
    conn_threads = s._threads[1:]
    assert len(conn_threads) == 2 and all(th.is_alive() for th in conn_threads)
    leaving.close()
    conn_threads[0].join(timeout=1.0)
    assert not conn_threads[0].is_alive()
    t0 = time.monotonic()
    s.close()
    assert time.monotonic() - t0 < 1.0
    assert not any(th.is_alive() for th in conn_threads)
    idle.sock.settimeout(1.0)
    assert idle.sock.recv(16) == b""  # the server shut the connection down
    idle.close()
