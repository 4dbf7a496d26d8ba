"""The real zhinst-toolkit 1.4 drives the simulated HF2LI unchanged.

Every test goes through ``Session("localhost", connection=bench.hf2_connection())`` and the
toolkit's node tree; the connection logs each call it receives in ``conn.calls``, which is how
the tests see what the toolkit actually sent.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from zhinst.toolkit import Session

from sim_backend import SimBench

if TYPE_CHECKING:
    from conftest import Toolkit

CLOCKBASE_HZ = 210e6


def names(calls: list[tuple[str, tuple[Any, ...]]]) -> list[str]:
    return [c[0] for c in calls]


# ------------------------------------------------------------------ session and connect
def test_session_recognises_an_hf2_data_server() -> None:
    bench = SimBench(seed=0)
    conn = bench.hf2_connection()
    session = Session("localhost", connection=conn)
    assert session.is_hf2_server
    assert ("getString", ("/zi/about/dataserver",)) in conn.calls
    assert session.daq_server is conn


def test_connect_device_gives_an_hf2li_with_pll_and_pid(tk: Toolkit) -> None:
    dev = tk.dev
    assert dev.serial == "dev1234"
    assert dev.device_type == "HF2LI"
    assert dev.device_options.split("\n") == ["PLL", "PID"]
    # the calls the toolkit makes on an HF2 connection, in order (instruments.md)
    wanted = [
        ("connectDevice", ("dev1234", "USB")),
        ("getString", ("/dev1234/features/devtype",)),
        ("getString", ("/dev1234/features/options",)),
    ]
    idx = [tk.conn.calls.index(w) for w in wanted]
    assert idx == sorted(idx)
    list_calls = [i for i, c in enumerate(tk.conn.calls) if c[0] == "listNodes"]
    assert list_calls and list_calls[-1] > idx[-1]
    # the node tree is the HF2 node doc filtered to what listNodes returned
    counts = [len(dev.demods), len(dev.oscs), len(dev.plls), len(dev.pids), len(dev.zctrls)]
    assert counts == [6, 2, 2, 4, 2]  # an HF2LI without MF
    with pytest.raises(KeyError):
        dev.demods[6].timeconstant()


def test_connect_unknown_serial_is_a_runtime_error() -> None:
    bench = SimBench(seed=0)
    session = Session("localhost", connection=bench.hf2_connection())
    with pytest.raises(RuntimeError, match="dev1234"):
        session.connect_device("dev9999")


# ------------------------------------------------------------------ node get/set
def test_set_and_get_through_the_node_tree(tk: Toolkit) -> None:
    dev, conn = tk.dev, tk.conn
    conn.calls.clear()
    dev.oscs[0].freq(40123.5)
    dev.demods[0].harmonic(3)
    assert conn.calls == [
        ("set", ("/dev1234/oscs/0/freq", 40123.5)),
        ("set", ("/dev1234/demods/0/harmonic", 3)),
    ]
    conn.calls.clear()
    assert dev.oscs[0].freq() == pytest.approx(40123.5)
    assert dev.demods[0].harmonic() == 3
    # the toolkit reads by the documented type
    assert conn.calls == [
        ("getDouble", ("/dev1234/oscs/0/freq",)),
        ("getInt", ("/dev1234/demods/0/harmonic",)),
    ]
    # the simulated instrument took it: the demod reference is osc × harmonic
    assert tk.bench.hf2.demod_freq_hz(0) == pytest.approx(3 * 40123.5)


def test_deep_get_and_deep_set(tk: Toolkit) -> None:
    dev, conn = tk.dev, tk.conn
    conn.calls.clear()
    assert dev.oscs[1].freq(41000.0, deep=True) == pytest.approx(41000.0)
    assert conn.calls == [("syncSet", ("/dev1234/oscs/1/freq", 41000.0))]
    # a deep set returns what the device took: the time constant is clamped to its minimum
    took = dev.demods[0].timeconstant(1e-9, deep=True)
    assert took == pytest.approx(7.8e-7)
    assert dev.demods[0].order(3, deep=True) == 3
    conn.calls.clear()
    ts, value = dev.oscs[1].freq(deep=True)
    assert ts is None  # HF2 servers send no timestamps
    assert value == pytest.approx(41000.0)
    assert names(conn.calls) == ["get"]


def test_wildcard_get_returns_every_demodulator(tk: Toolkit) -> None:
    tk.dev.demods[2].rate(900.0)
    rates = tk.dev.demods["*"].rate()
    assert len(rates) == 6
    by_index = {int(str(k).split("/")[3]): float(v) for k, v in rates.items()}
    assert by_index == {0: 1800.0, 1: 1800.0, 2: 900.0, 3: 1800.0, 4: 1800.0, 5: 1800.0}


def test_transaction_is_one_set_call(tk: Toolkit) -> None:
    dev, conn = tk.dev, tk.conn
    conn.calls.clear()
    with dev.set_transaction():
        dev.demods[1].rate(1000.0)
        dev.oscs[1].freq(1234.0)
        dev.sigouts[1].on(1)
    assert conn.calls == [
        (
            "set",
            (
                [
                    ("/dev1234/demods/1/rate", 1000.0),
                    ("/dev1234/oscs/1/freq", 1234.0),
                    ("/dev1234/sigouts/1/on", 1),
                ],
            ),
        )
    ]
    v = tk.bench.hf2.nodes.values
    assert (v["demods/1/rate"], v["oscs/1/freq"], v["sigouts/1/on"]) == (1000.0, 1234.0, 1)


def test_unknown_node_is_a_runtime_error_from_the_connection(tk: Toolkit) -> None:
    conn = tk.conn
    for call in (
        lambda: conn.getDouble("/dev1234/oscs/7/freq"),
        lambda: conn.getInt("/dev1234/no/such/node"),
        lambda: conn.set("/dev1234/demods/0/nosuch", 1),
        lambda: conn.get("/dev1234/nosuch/*", flat=True),
        lambda: conn.syncSetDouble("/dev1234/oscs/2/freq", 1.0),
    ):
        with pytest.raises(RuntimeError, match="ZIAPI"):
            call()
    # a transaction with one unknown node writes nothing at all
    before = tk.bench.hf2.nodes.values["oscs/0/freq"]
    with pytest.raises(RuntimeError, match="not found"):
        conn.set([("/dev1234/oscs/0/freq", 5e3), ("/dev1234/oscs/9/freq", 1.0)])
    assert tk.bench.hf2.nodes.values["oscs/0/freq"] == before


def test_read_only_node_write_is_refused(tk: Toolkit) -> None:
    conn, values = tk.conn, tk.bench.hf2.nodes.values
    # the toolkit refuses before sending anything ...
    conn.calls.clear()
    with pytest.raises(AttributeError, match="read-only"):
        tk.dev.plls[0].locked(1)
    assert conn.calls == []
    # ... and the server refuses a raw write, alone or inside a transaction (nothing written)
    with pytest.raises(RuntimeError, match="ReadOnly"):
        conn.set("/dev1234/zctrls/0/tamp/available", 0)
    with pytest.raises(RuntimeError, match="ReadOnly"):
        conn.set([("/dev1234/oscs/0/freq", 5e3), ("/dev1234/features/devtype", "HF2IS")])
    assert values["zctrls/0/tamp/available"] == 1
    assert values["features/devtype"] == "HF2LI"
    assert values["oscs/0/freq"] == 100e3


# ------------------------------------------------------------------ streaming
@pytest.mark.parametrize(("rate_hz", "duration_s"), [(1000.0, 0.5), (1800.0, 0.25)])
def test_poll_after_subscribe(tk: Toolkit, rate_hz: float, duration_s: float) -> None:
    dev, session = tk.dev, tk.session
    dev.demods[0].rate(rate_hz)
    dev.demods[0].enable(1)
    node = dev.demods[0].sample
    node.subscribe()
    session.sync()
    t0 = tk.bench.clock.now()
    first = session.poll(duration_s)[node]
    second = session.poll(duration_s)[node]
    node.unsubscribe()
    assert tk.bench.clock.now() == pytest.approx(t0 + 2 * duration_s)
    for data in (first, second):
        assert data["x"].size == round(rate_hz * duration_s)
        assert {"timestamp", "x", "y", "frequency", "phase"} <= set(data)
        assert all(data[k].size == data["x"].size for k in data)
        steps = np.diff(data["timestamp"].astype(np.int64))
        np.testing.assert_allclose(steps, CLOCKBASE_HZ / rate_hz, atol=1.0)  # ±1 clock tick
    # the second poll continues the first: no gap, no repeat
    gap = int(second["timestamp"][0]) - int(first["timestamp"][-1])
    assert gap == pytest.approx(CLOCKBASE_HZ / rate_hz, abs=1.0)
    # samples lie in the polled window, on the bench clock
    ts = np.concatenate([first["timestamp"], second["timestamp"]]).astype(float) / CLOCKBASE_HZ
    assert ts[0] > t0
    assert ts[-1] <= t0 + 2 * duration_s + 1e-9
    np.testing.assert_allclose(first["frequency"], 100e3)
    # unsubscribed: nothing more arrives
    assert node not in session.poll(0.1)


def test_get_sample(tk: Toolkit) -> None:
    dev, conn = tk.dev, tk.conn
    with pytest.raises(RuntimeError, match="not streaming"):
        dev.demods[4].sample()  # disabled demodulator
    dev.oscs[1].freq(2e4)
    dev.demods[4].harmonic(2)
    dev.demods[4].enable(1)
    tk.bench.clock.sleep(0.3)
    conn.calls.clear()
    s = dev.demods[4].sample()
    assert names(conn.calls) == ["getSample"]
    assert s["timestamp"][0] == round(0.3 * CLOCKBASE_HZ)
    assert s["frequency"][0] == pytest.approx(4e4)  # demod 4 uses osc 1, harmonic 2
    assert math.isclose(s["phase"][0], math.atan2(s["y"][0], s["x"][0]))
    # the HF2 input noise is always there
    assert 0 < math.hypot(s["x"][0], s["y"][0]) < 1e-5


# ------------------------------------------------------------------ sweeper module
def test_sweeper_module(tk: Toolkit) -> None:
    dev, session, clock = tk.dev, tk.session, tk.bench.clock
    dev.demods[0].enable(1)
    dev.demods[0].timeconstant(1e-3)
    dev.demods[0].rate(2000.0)
    sw = session.modules.sweeper
    sw.device(dev)
    sw.gridnode(dev.oscs[0].freq)
    sw.start(39000.0)
    sw.stop(41000.0)
    sw.samplecount(11)
    sw.loopcount(2)
    sw.settling.inaccuracy(1e-3)
    sw.averaging.sample(8)
    assert sw.samplecount() == 11
    assert sw.gridnode() == dev.oscs[0].freq  # read back as a toolkit node
    sw.subscribe(dev.demods[0].sample)
    sw.execute()
    assert not sw.finished()
    assert sw.progress() == 0.0
    clock.sleep(0.05)
    p = sw.progress()
    assert 0.0 < p < 1.0
    while not sw.finished():
        clock.sleep(0.1)
    assert sw.progress() == 1.0
    result = sw.read()
    sw.unsubscribe(dev.demods[0].sample)
    loops = result[dev.demods[0].sample]
    assert len(loops) == 2
    fields = {"grid", "frequency", "x", "y", "r", "phase", "count", "settling", "tc", "bandwidth"}
    for loop in loops:
        rec = loop[0]
        assert fields <= set(rec)
        np.testing.assert_allclose(rec["grid"], np.linspace(39000.0, 41000.0, 11))
        np.testing.assert_allclose(rec["frequency"], rec["grid"])
        assert list(rec["count"]) == [8] * 11
        np.testing.assert_allclose(rec["phase"], np.arctan2(rec["y"], rec["x"]))
        assert np.all(rec["r"] >= np.hypot(rec["x"], rec["y"]) * (1 - 1e-12))  # mean |z| ≥ |mean z|
        np.testing.assert_allclose(rec["tc"], 1e-3)
    # the oscillator was left at the last grid point
    assert dev.oscs[0].freq() == pytest.approx(41000.0)


# ------------------------------------------------------------------ HF2TA, quirks
def test_hf2ta_nodes_on_zctrl_0_only(tk: Toolkit) -> None:
    dev = tk.dev
    assert dev.zctrls[0].tamp.available() == 1
    assert dev.zctrls[1].tamp.available() == 0
    listed = set(tk.conn.listNodes("/dev1234/zctrls/0/tamp/*", recursive=True, leavesonly=True))
    assert "/dev1234/zctrls/0/tamp/1/currentgain" in listed
    dev.zctrls[0].tamp[1].currentgain(1_000_000)
    dev.zctrls[0].tamp[1].voltagegain(10)
    assert dev.zctrls[0].tamp[1].currentgain() == 1_000_000
    assert tk.bench.hf2.transimpedance_v_per_a(1) == pytest.approx(1e7)
    assert tk.bench.hf2.transimpedance_v_per_a(0) == pytest.approx(1e4)  # default 10 kV/A


def test_sigout_range_quirk(tk: Toolkit) -> None:
    dev, conn = tk.dev, tk.conn
    conn.calls.clear()
    dev.sigouts[0].range(0.1)
    assert conn.calls == [("set", ("/dev1234/sigouts/0/range", 0.1))]
    assert dev.sigouts[0].range() == 0  # documented as an enumerated integer: truncated
    assert conn.getDouble("/dev1234/sigouts/0/range") == pytest.approx(0.1)
    assert dev.sigouts[0].range(deep=True)[1] == pytest.approx(0.1)
    # a range between two steps snaps up to the next one
    dev.sigouts[0].range(0.5)
    assert conn.getDouble("/dev1234/sigouts/0/range") == pytest.approx(1.0)
