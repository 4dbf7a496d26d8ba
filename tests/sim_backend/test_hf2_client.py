"""Client connections and the connection semantics a raw ``zhinst.core`` script relies on.

The speed factor is checked with a fake wall clock (exact, load-independent); one test uses
the real wall clock with a ratio tolerance.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
import pytest
import zhinst.utils
from zhinst.toolkit import Session

from labgyro.core import SimClock, WallClock
from sim_backend import SimBench
from sim_backend.zi._client import ClientTime

if TYPE_CHECKING:
    from conftest import Rig


class FakeWall:
    """A wall clock the test moves by hand; ``sleep`` moves it too."""

    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s

    def sleep(self, dt_s: float) -> None:
        self.t_s += dt_s


def test_client_time_is_k_times_the_wall_time() -> None:
    clock = SimClock()
    wall = FakeWall()
    ct = ClientTime(clock, 10.0, wall=wall, sleep=wall.sleep)
    wall.t_s += 0.5  # the client sleeps 0.5 s between two calls
    ct.sync(ct.speed)
    assert clock.now() == pytest.approx(5.0)
    ct.done()
    wall.t_s += 0.2
    ct.sync(1.0)  # a raw subscription is held: 1x
    assert clock.now() == pytest.approx(5.2)
    ct.wait(3.0, 10.0)  # blocks 0.3 s of wall time for 3 s of bench time
    assert wall.t_s == pytest.approx(100.0 + 0.5 + 0.2 + 0.3)
    assert clock.now() == pytest.approx(8.2)


def test_client_time_refuses_a_wall_clock_bench_and_bad_factors() -> None:
    with pytest.raises(ValueError, match="simulated clock only"):
        ClientTime(WallClock(), 10.0)
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="speed factor"):
            ClientTime(SimClock(), bad)


def test_server_compute_time_is_not_client_time() -> None:
    bench = SimBench(seed=0)
    wall = FakeWall()
    conn = bench.hf2_connection(speed=10.0)
    conn.client = ClientTime(bench.clock, 10.0, wall=wall, sleep=wall.sleep)
    conn.connectDevice("dev1234", "USB")
    t0 = bench.clock.now()
    wall.t_s += 1.0  # the client's own second
    conn.getDouble("/dev1234/oscs/0/freq")
    assert bench.clock.now() - t0 == pytest.approx(10.0)
    real_done = conn.client.done

    def slow_done() -> None:  # the server computes for 3 s before the call returns
        wall.t_s += 3.0
        real_done()

    conn.client.done = slow_done  # type: ignore[method-assign]
    conn.getDouble("/dev1234/oscs/0/freq")
    conn.client.done = real_done  # type: ignore[method-assign]
    t1 = bench.clock.now()
    conn.getDouble("/dev1234/oscs/0/freq")
    assert bench.clock.now() == pytest.approx(t1)  # those 3 s were the server's


def test_a_sleeping_client_sees_the_bench_advance_faster_than_real_time() -> None:
    bench = SimBench(seed=0)
    conn = bench.hf2_connection(speed=20.0)
    conn.connectDevice("dev1234", "USB")
    t_sim0, t_wall0 = conn.getDouble("/dev1234/status/time"), time.monotonic()
    time.sleep(0.2)
    t_sim1 = conn.getDouble("/dev1234/status/time")
    wall = time.monotonic() - t_wall0
    # simulated time = 20 x the client's wall time (the server's compute time excluded)
    assert 0.5 * 20 * 0.2 <= t_sim1 - t_sim0 <= 20 * wall * 1.01


def test_poll_after_a_wall_sleep_returns_the_buffered_samples_at_1x() -> None:
    bench = SimBench(seed=0)
    wall = FakeWall()
    conn2 = bench.hf2_connection(speed=10.0)
    conn2.client = ClientTime(bench.clock, 10.0, wall=wall, sleep=wall.sleep)
    conn2.connectDevice("dev1234", "USB")
    conn2.set([("/dev1234/demods/0/enable", 1), ("/dev1234/demods/0/rate", 1000)])
    conn2.subscribe("/dev1234/demods/0/sample")
    assert conn2.speed_now == 1.0  # a raw subscription: the client reads on its wall clock
    wall.t_s += 1.0  # time.sleep(1.0)
    data = conn2.poll(0.1, 500, 0, True)
    ts = data["/dev1234/demods/0/sample"]["timestamp"]
    assert (float(ts[-1]) - float(ts[0])) / 210e6 == pytest.approx(1.1, abs=2e-3)
    conn2.unsubscribe("*")
    assert conn2.speed_now == 10.0


# ------------------------------------------------------------------ semantics
def test_set_debug_level_and_wildcard_sets(rig: Rig) -> None:
    rig.conn.setDebugLevel(3)
    assert rig.conn.debug_level == 3
    with pytest.raises(RuntimeError, match=r"0\.\.6"):
        rig.conn.setDebugLevel(9)
    rig.conn.set("/dev1234/demods/*/order", 2)
    assert [rig.get(f"demods/{d}/order") for d in range(6)] == [2.0] * 6
    rig.conn.set([("/dev1234/sigouts/0/amplitudes/*", 0.25), ("/dev1234/demods/*/rate", 900)])
    assert rig.get("sigouts/0/amplitudes/6") == 0.25
    assert rig.get("sigouts/0/amplitudes/7") == 0.25
    assert rig.get("demods/5/rate") == 900.0
    # a transaction with a bad path writes nothing
    with pytest.raises(RuntimeError, match="not found"):
        rig.conn.set([("/dev1234/demods/0/order", 5), ("/dev1234/nosuch/node", 1)])
    assert rig.get("demods/0/order") == 2.0
    rig.conn.set("/dev1234/mods/*/enable", 0)  # the HF2 has no MOD branch: nothing to set


def test_unsubscribe_keeps_buffered_samples_and_sync_clears_them(rig: Rig) -> None:
    rig.demod(0, tc_s=0.01, order=4, rate_hz=1000.0)
    node = "/dev1234/demods/0/sample"
    rig.conn.subscribe(node)
    rig.bench.clock.sleep(0.5)
    rig.conn.unsubscribe(node)
    rig.bench.clock.sleep(0.5)  # not recorded
    data = rig.conn.poll(0.0, 10, 0, True)
    n = data[node]["timestamp"].size
    assert 490 <= n <= 510
    assert rig.conn.poll(0.0, 10, 0, True) == {}
    rig.conn.subscribe(node)
    rig.bench.clock.sleep(0.2)
    rig.conn.unsubscribe(node)
    rig.conn.sync()
    assert rig.conn.poll(0.0, 10, 0, True) == {}


def test_get_as_event_delivers_the_value_at_the_next_poll(rig: Rig) -> None:
    rig.set("oscs/0/freq", 12345.0)
    rig.conn.getAsEvent("/dev1234/oscs/0/freq")
    data = rig.conn.poll(0.01, 10, 0, True)
    ev = data["/dev1234/oscs/0/freq"]
    assert list(ev["value"]) == [12345.0]
    assert ev["timestamp"].dtype == np.uint64
    nested = (rig.conn.getAsEvent("/dev1234/oscs/*/freq"), rig.conn.poll(0.0, 10, 0, False))[1]
    assert set(nested["dev1234"]["oscs"]) == {"0", "1"}
    with pytest.raises(RuntimeError, match="not found"):
        rig.conn.getAsEvent("/dev1234/nosuch")


def test_list_nodes_honours_its_flags(rig: Rig) -> None:
    branches = rig.conn.listNodes("/dev1234/", 0)
    assert "demods" in branches and "zctrls" in branches
    assert all("/" not in b for b in branches)
    assert rig.conn.listNodes("/dev1234/mods/0/enable", 0) == []  # no MOD option
    assert rig.conn.listNodes("/dev1234/pids/0/enable", 0) != []
    leaves = rig.conn.listNodes("/dev1234/demods/0", recursive=True, leavesonly=True)
    assert "/dev1234/demods/0/timeconstant" in leaves
    assert all(p.startswith("/dev1234/demods/0/") for p in leaves)
    settings = rig.conn.listNodes("/dev1234/demods/0", flags=1 | 2 | 4 | 8)
    assert "/dev1234/demods/0/sample" not in settings and "/dev1234/demods/0/rate" in settings
    streaming = rig.conn.listNodes("/dev1234/demods/*", flags=1 | 2 | 4 | 16)
    assert streaming == [f"/dev1234/demods/{d}/sample" for d in range(6)]


def test_disable_everything_builds_a_list_the_server_accepts(rig: Rig) -> None:
    rig.set("demods/2/enable", 1)
    rig.set("sigouts/1/on", 1)
    settings = zhinst.utils.disable_everything(rig.conn, "dev1234")
    assert ["/dev1234/demods/*/enable", 0] in settings
    assert rig.get("demods/2/enable") == 0.0
    assert rig.get("sigouts/1/on") == 0.0


def test_toolkit_child_nodes_are_paths_of_the_tree() -> None:
    bench = SimBench(seed=0)
    session = Session("localhost", connection=bench.hf2_connection())
    dev = session.connect_device("dev1234")
    children = [str(n) for n in dev.demods[0].child_nodes()]
    assert "/dev1234/demods/0/timeconstant" in children
    top = [str(n) for n in dev.child_nodes()]
    assert "/dev1234/clockbase" in top and not any("DEV1234" in p for p in top)
    assert dev.demods[0].timeconstant() == pytest.approx(0.01)
