"""Fault injection on the simulated HF2 link and device (``SimHF2Connection.inject_fault``):
each kind does what it says on the raw ``ziDAQServer``-shaped connection, starts after the
calls it is told to let through, and goes away when cleared."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest

from sim_backend import SimBench
from sim_backend.zi._faults import FAULT_KINDS, SimConnectionLostError, SimTimeoutError

if TYPE_CHECKING:
    from conftest import Rig, RigFactory

OSC = "oscs/0/freq"


def _driven(rig: Rig) -> None:
    """Cantilever-1 driven near resonance, demodulator 0 on its current."""
    rig.set(OSC, 40180.0)
    rig.drive(0, vdc_die_v=2.0, vac_die_pk_v=0.01)
    rig.demod(0, tc_s=1e-3, order=4, rate_hz=2000.0)
    rig.bench.clock.sleep(0.5)


def test_kinds_and_arguments_are_checked(rig: Rig) -> None:
    assert set(FAULT_KINDS) == {
        "drop",
        "timeout",
        "delay",
        "pll_unlock",
        "input_overload",
        "pull_in",
    }
    with pytest.raises(ValueError, match="unknown fault kind 'garble'"):
        rig.conn.inject_fault("garble")
    with pytest.raises(ValueError, match="after_calls"):
        rig.conn.inject_fault("timeout", after_calls=-1)
    with pytest.raises(ValueError, match="count"):
        rig.conn.inject_fault("timeout", count=0)
    with pytest.raises(ValueError, match="lasts until cleared"):
        rig.conn.inject_fault("drop", count=3)
    with pytest.raises(ValueError, match="no die 'crab-leg-2'"):
        rig.conn.inject_fault("pull_in", device="crab-leg-2")
    with pytest.raises(ValueError, match="signal input"):
        rig.conn.inject_fault("input_overload", input=2)
    assert rig.conn.faults.faults == []


def test_drop_refuses_every_call_until_reconnect(rig: Rig) -> None:
    rig.set(OSC, 1000.0)
    rig.conn.inject_fault("drop", after_calls=2)
    assert rig.get(OSC) == 1000.0  # two calls still pass
    rig.conn.getInt(rig.path("demods/0/enable"))
    for call in (
        lambda: rig.get(OSC),
        lambda: rig.set(OSC, 2000.0),
        lambda: rig.conn.poll(0.01, 10, 0, True),
        lambda: rig.conn.sync(),
        lambda: rig.conn.sweep(),
    ):
        with pytest.raises(RuntimeError, match="connection to the data server lost") as exc:
            call()
        assert isinstance(exc.value, SimConnectionLostError)
        assert isinstance(exc.value, ConnectionError)  # as zhinst.core.errors.ConnectionError
    rig.conn.reconnect()
    assert rig.get(OSC) == 1000.0  # the refused set did nothing; the device stayed connected
    assert ("reconnect", ()) in rig.conn.calls
    assert [k for k, _, _ in rig.conn.faults.log] == ["drop"] * 6


def test_timeout_hits_count_calls_and_does_nothing(rig: Rig) -> None:
    rig.set(OSC, 1000.0)
    rig.conn.inject_fault("timeout", after_calls=1, count=2)
    rig.get(OSC)
    with pytest.raises(RuntimeError, match="ZIAPITimeoutException") as exc:
        rig.set(OSC, 3000.0)
    assert isinstance(exc.value, SimTimeoutError)
    assert isinstance(exc.value, TimeoutError)  # as zhinst.core.errors.TimeoutError
    with pytest.raises(TimeoutError):
        rig.get(OSC)
    assert rig.get(OSC) == 1000.0  # the third call passes; the timed-out set was not applied
    assert rig.conn.faults.faults == []


def test_delay_advances_the_simulated_clock(rig: Rig) -> None:
    clock = rig.bench.clock
    t0 = clock.now()
    rig.conn.inject_fault("delay", count=2, delay_s=0.25)
    rig.get(OSC)
    rig.get(OSC)
    rig.get(OSC)
    assert clock.now() - t0 == pytest.approx(0.5)


def test_delay_takes_wall_time_in_realtime_mode() -> None:
    bench = SimBench(("cantilever-1",), seed=0, realtime=True)
    conn = bench.hf2_connection()
    conn.connectDevice(bench.hf2_serial, "USB")
    conn.inject_fault("delay", delay_s=0.05)
    t = time.perf_counter()
    conn.getDouble(f"/{bench.hf2_serial}/{OSC}")
    assert time.perf_counter() - t >= 0.05


def test_sweeper_module_calls_go_through_the_link(rig: Rig) -> None:
    _driven(rig)
    sw = rig.conn.sweep()
    sw.set("/device", rig.bench.hf2_serial)
    sw.set("/gridnode", rig.path(OSC))
    sw.set([("/start", 40000.0), ("/stop", 40400.0), ("/samplecount", 11)])
    sw.subscribe(rig.path("demods/0/sample"))
    sw.execute()
    rig.conn.inject_fault("drop")
    with pytest.raises(SimConnectionLostError):
        sw.finished()
    with pytest.raises(SimConnectionLostError):
        sw.read()
    rig.conn.reconnect()
    while not sw.finished():
        rig.bench.clock.sleep(0.5)
    assert len(sw.read()[rig.path("demods/0/sample")][0][0]["grid"]) == 11
    assert ("sweep/finished", ()) in rig.conn.calls


def test_pll_unlock_takes_the_die_signal_off_its_input(rig: Rig) -> None:
    _driven(rig)
    before = abs(rig.mean_z(0, 0.2))
    rig.conn.inject_fault("pll_unlock")
    rig.bench.clock.sleep(0.05)  # the filter forgets the signal
    after = abs(rig.mean_z(0, 0.2))
    assert after < 0.02 * before  # only the input noise is left
    rig.conn.clear_faults()
    rig.bench.clock.sleep(0.05)
    assert abs(rig.mean_z(0, 0.2)) == pytest.approx(before, rel=0.05)


def test_input_overload_sets_the_clip_flag_and_saturates_the_demodulators(rig: Rig) -> None:
    _driven(rig)
    flag = rig.path("status/flags/adcclip/0")
    assert rig.conn.getInt(flag) == 0
    normal = abs(rig.mean_z(0, 0.1))
    rig.conn.inject_fault("input_overload", input=0)
    assert rig.conn.getInt(flag) == 1
    assert rig.conn.getInt(rig.path("status/flags/adcclip/1")) == 0
    full_scale = 1.0 / math.sqrt(2.0)  # input range 1 V
    s = rig.stream(0, 0.1)
    np.testing.assert_allclose(np.hypot(s["x"], s["y"]), full_scale)
    one = rig.conn.getSample(rig.path("demods/0/sample"))
    assert math.hypot(one["x"][0], one["y"][0]) == pytest.approx(full_scale)
    rec = rig.sweep(40000.0, 40400.0, 11, settling__time=0.01)
    np.testing.assert_allclose(rec["r"], full_scale)
    rig.conn.clear_faults()
    assert rig.conn.getInt(flag) == 0
    assert abs(rig.mean_z(0, 0.1)) == pytest.approx(normal, rel=0.1)


def test_pull_in_sticks_the_die_until_it_is_reset(rig: Rig) -> None:
    _driven(rig)
    rig.conn.inject_fault("pull_in", after_calls=3)
    die = rig.bench.dies["cantilever-1"]
    for _ in range(3):
        rig.get(OSC)
        assert not die.contact
    rig.get(OSC)
    assert die.contact and "fault injection" in die.contact_reason
    assert rig.bench.truth("cantilever-1")["contact"]
    rig.conn.clear_faults()
    assert die.contact  # a snapped die stays stuck until the operator resets it
    rig.bench.reset_device("cantilever-1")
    assert not die.contact


def test_clear_removes_pending_faults(make_rig: RigFactory) -> None:
    rig = make_rig()
    rig.conn.inject_fault("drop", after_calls=5)
    rig.conn.inject_fault("timeout", after_calls=2, count=4)
    rig.conn.clear_faults()
    for _ in range(10):
        rig.get(OSC)
    assert rig.conn.faults.log == []
