"""The HF2LI/HF2TA drivers on a link that fails (faults injected in the simulated connection):
idempotent reads retried with backoff on the station clock then an error naming the
instrument and the node, writes never retried, reconnection through a session factory, a
safe state that tries every step, input-overload detection."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from zhinst.toolkit import Session

from drivers.zurich import HF2LI, HF2TA, SweepSettings
from drivers.zurich._hf2li import READ_ATTEMPTS, link_failure
from labgyro.core import InstrumentError
from sim_backend import simulated_station

if TYPE_CHECKING:
    from conftest import DriverRig

#: Station-clock time the default backoff waits before giving up (0.1 + 0.2 s).
BACKOFF_TOTAL_S = 0.1 + 0.2


def _pll_on(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.002, offset_v=0.2, range_v=1.0)
    drv.hf2.loops.configure_pll(
        0,
        input=0,
        center_hz=40180.0,
        range_hz=50.0,
        p_hz_per_deg=0.1,
        i_hz2_per_deg=1.0,
        tc_s=1e-3,
    )


READS: list[tuple[str, Callable[[HF2LI], Any], str]] = [
    ("oscillator", lambda h: h.oscillator_freq_hz(0), "oscs/0/freq"),
    ("output range", lambda h: h.output_range_v(0), "sigouts/0/range"),
    ("output settings", lambda h: h.output_settings(1), "sigouts/1"),
    ("input settings", lambda h: h.input_settings(0), "sigins/0"),
    ("demod settings", lambda h: h.demod_settings(2), "demods/2"),
    ("demod sample", lambda h: h.demod_sample(0), "demods/0/sample"),
    ("pll settings", lambda h: h.loops.pll_settings(0), "plls/0"),
    ("pll status", lambda h: h.loops.pll_status(0), "plls/0 status"),
    ("pid settings", lambda h: h.loops.pid_settings(1), "pids/1"),
    ("pid status", lambda h: h.loops.pid_status(1), "pids/1 status"),
    ("clip flag", lambda h: h.input_overloaded(0), "status/flags/adcclip/0"),
]


@pytest.mark.parametrize(("name", "read", "node"), READS, ids=[r[0] for r in READS])
def test_a_read_survives_two_timeouts(
    drv: DriverRig, name: str, read: Callable[[HF2LI], Any], node: str
) -> None:
    _pll_on(drv)
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=2000.0)
    expected = read(drv.hf2)
    drv.clear()
    t0 = drv.bench.clock.now()
    drv.conn.inject_fault("timeout", count=2)
    got = read(drv.hf2)
    assert type(got) is type(expected)
    assert drv.bench.clock.now() - t0 == pytest.approx(BACKOFF_TOTAL_S)  # waited on the clock
    assert [k for k, _, _ in drv.conn.faults.log] == ["timeout", "timeout"]
    assert drv.set_calls() == []  # a read never writes


@pytest.mark.parametrize(("name", "read", "node"), READS, ids=[r[0] for r in READS])
def test_a_read_gives_up_after_three_attempts_naming_the_node(
    drv: DriverRig, name: str, read: Callable[[HF2LI], Any], node: str
) -> None:
    _pll_on(drv)
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=2000.0)
    drv.conn.inject_fault("timeout", count=READ_ATTEMPTS)
    with pytest.raises(InstrumentError, match="gave up after 3 attempts") as exc:
        read(drv.hf2)
    assert exc.value.instrument == "hf2li"
    assert exc.value.command == node
    assert "ZIAPITimeoutException" in exc.value.reason
    assert read(drv.hf2) is not None  # the link is fine again


def test_a_failing_read_that_is_not_a_link_failure_is_not_retried(
    drv: DriverRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[str] = []

    def broken(path: str) -> float:
        calls.append(path)
        raise RuntimeError("ZIAPINotFoundException: node not found")

    monkeypatch.setattr(drv.conn, "getDouble", broken)
    t0 = drv.bench.clock.now()
    with pytest.raises(InstrumentError, match="hf2li: sigouts/0/range: ZIAPINotFound"):
        drv.hf2.output_range_v(0)
    assert len(calls) == 1 and drv.bench.clock.now() == t0


def test_a_write_is_never_retried(drv: DriverRig) -> None:
    f0 = drv.hf2.oscillator_freq_hz(0)
    drv.clear()
    drv.conn.inject_fault("timeout", after_calls=1)  # after the read "is a PLL on it?"
    with pytest.raises(InstrumentError, match="not retried") as exc:
        drv.hf2.set_oscillator(0, 12345.0)
    assert exc.value.command == "oscs/0/freq" and "ZIAPITimeoutException" in exc.value.reason
    assert len(drv.set_calls()) == 1  # one attempt, no repeat
    assert drv.hf2.oscillator_freq_hz(0) == f0
    drv.clear()
    drv.conn.inject_fault("timeout", count=1)
    with pytest.raises(InstrumentError, match=r"hf2li: sigouts/0: .*not retried"):
        drv.hf2.configure_output(0, amplitude_vpk=0.1)
    assert len(drv.set_calls()) == 1
    assert drv.bench.hf2.nodes.values["sigouts/0/on"] == 0


def test_link_failure_classification() -> None:
    class TimeoutLikeError(RuntimeError, TimeoutError):
        pass

    assert link_failure(TimeoutLikeError("x")) == "timeout"
    assert link_failure(RuntimeError("ZIAPITimeoutException: timeout during get")) == "timeout"
    assert link_failure(RuntimeError("ZIAPIServerException: connection lost")) == "connection"
    assert link_failure(ConnectionResetError()) == "connection"
    assert link_failure(RuntimeError("ZIAPINotFoundException: no such node")) is None
    assert link_failure(RuntimeError("ZIAPIReadOnlyException: read-only")) is None


def test_a_dropped_link_without_factory_fails_the_read(drv: DriverRig) -> None:
    drv.conn.inject_fault("drop")
    with pytest.raises(InstrumentError, match="connection to the data server lost") as exc:
        drv.hf2.oscillator_freq_hz(0)
    assert "gave up after 3 attempts" in exc.value.reason
    with pytest.raises(InstrumentError, match="no session factory"):
        drv.hf2.reconnect()


def test_a_dropped_link_is_reconnected_through_the_factory(drv: DriverRig) -> None:
    made: list[Session] = []

    def factory() -> Session:
        drv.conn.reconnect()  # the data server is back
        s = Session("localhost", connection=drv.conn)
        made.append(s)
        return s

    hf2 = HF2LI(drv.session, drv.bench.hf2_serial, clock=drv.bench.clock, reconnect=factory)
    ta = HF2TA(hf2, 0)
    hf2.set_oscillator(0, 25000.0)
    drv.conn.inject_fault("drop")
    assert hf2.oscillator_freq_hz(0) == 25000.0  # retried after a reconnection
    assert hf2.reconnects == 1 and len(made) == 1 and hf2.session is made[0]
    drv.conn.inject_fault("drop")
    assert ta.settings(1).channel == 1  # the HF2TA follows the new session
    assert hf2.reconnects == 2


def test_safe_state_tries_every_step_on_a_dropped_link(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.05, offset_v=0.02)
    drv.conn.inject_fault("drop")
    with pytest.raises(InstrumentError) as exc:
        drv.hf2.safe_state()
    text = str(exc.value)
    assert text.startswith("hf2li: safe state: ")
    for step in ("sigouts/0 off", "sigouts/1 off", "plls/1/enable", "pids/3/enable"):
        assert step in text
    assert "connection to the data server lost" in text
    assert "the outputs may still drive the die" in text
    # after the first lost step, one attempt per step (no hammering of a dead link)
    refused = [name for k, name, _ in drv.conn.faults.log if k == "drop"]
    assert len(refused) == 1 + READ_ATTEMPTS + 7
    drv.conn.reconnect()
    drv.hf2.safe_state()
    assert drv.bench.hf2.nodes.values["sigouts/0/on"] == 0


def test_safe_state_rides_through_timeouts(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.05, offset_v=0.02)
    drv.conn.inject_fault("timeout", count=2)
    drv.hf2.safe_state()  # the off writes are idempotent: retried, not abandoned
    v = drv.bench.hf2.nodes.values
    assert v["sigouts/0/on"] == 0 and v["sigouts/0/offset"] == 0.0
    assert v["sigouts/0/amplitudes/6"] == 0.0


def test_station_safe_state_reports_the_unreachable_hf2_and_never_raises() -> None:
    st = simulated_station(["cantilever-1"], seed=0, table=True, hotplate=True)
    try:
        st.set_drive("cantilever-1", vdc_v=5.0, vac_pk_v=0.5)
        st.bench.hf2_connection().inject_fault("drop")
        out = st.safe_state()
        assert out["hf2li"] is not None and "not done" in out["hf2li"]
        assert out["tabor"] == "its HF2 output could not be confirmed at zero"
        assert st.table is not None and st.plate is not None
        assert out[st.table.name] is None and out[st.plate.name] is None  # still made safe
    finally:
        st.bench.close()


def test_the_hf2ta_names_itself(drv: DriverRig) -> None:
    ta = HF2TA(drv.hf2, 0)
    drv.conn.inject_fault("timeout", count=2)
    assert ta.settings(0).channel == 0
    drv.conn.inject_fault("timeout", count=READ_ATTEMPTS)
    with pytest.raises(InstrumentError, match=r"hf2ta: zctrls/0/tamp/0: .*gave up"):
        ta.settings(0)
    drv.conn.inject_fault("timeout")
    with pytest.raises(InstrumentError, match=r"hf2ta: zctrls/0/tamp/1: .*not retried"):
        ta.configure(1, current_gain_v_per_a=1e6)


def _overload_rig(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.002, offset_v=0.2, range_v=1.0)
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=2000.0)
    drv.conn.inject_fault("input_overload", input=0)


def test_an_overloaded_input_fails_a_recording(drv: DriverRig) -> None:
    _overload_rig(drv)
    assert drv.hf2.input_overloaded(0) and not drv.hf2.input_overloaded(1)
    with pytest.raises(InstrumentError, match="input overload") as exc:
        drv.hf2.record([0], 0.05)
    assert exc.value.command == "sigins/0" and "status/flags/adcclip/0" in exc.value.reason
    assert not any(d.listeners for d in drv.bench.hf2.demods)  # unsubscribed
    drv.hf2.check_overload = False
    rec = drv.hf2.record([0], 0.05)[0]
    np.testing.assert_allclose(np.hypot(rec.x_v, rec.y_v), 1 / np.sqrt(2))  # saturated


def test_an_overloaded_input_fails_a_sweep(drv: DriverRig) -> None:
    _overload_rig(drv)
    settings = SweepSettings(39800.0, 40000.0, 21, settle_s=0.02, avg_samples=8)
    with pytest.raises(InstrumentError, match=r"sigins/0: input overload .* before the sweep"):
        drv.hf2.sweep(settings, poll_s=0.1)
    drv.conn.clear_faults()

    def mid_sweep(frac: float) -> None:
        if not drv.conn.faults.overloaded_inputs:
            drv.conn.inject_fault("input_overload", input=0)

    with pytest.raises(InstrumentError, match=r"input overload .* during the sweep"):
        drv.hf2.sweep(settings, poll_s=0.1, progress=mid_sweep)
    raw = drv.session.modules.sweeper.raw_module
    assert not raw._running and raw._subs == []


def test_a_recording_on_a_dropped_link_reports_the_first_error(drv: DriverRig) -> None:
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=2000.0)
    drv.conn.inject_fault("drop", after_calls=6)  # during the polls
    with pytest.raises(InstrumentError, match=r"demods/0/sample stream: .*connection"):
        drv.hf2.record([0], 1.0, poll_s=0.1)
