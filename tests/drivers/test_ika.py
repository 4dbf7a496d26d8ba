"""IKA hot-plate driver: exact NAMUR lines both ways, limits, errors; then over the simulator.

The first part drives :class:`drivers.ika.HotPlate` against a scripted fake port (every
written line recorded, replies scripted per line), so each test states the exact bytes on the
wire. The second part runs the same driver over ``socket://`` against
:class:`sim_backend.ika.SimHotPlate`, and once over its pseudo-terminal.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import serial

from drivers.ika import (
    HotPlate,
    HotPlateError,
    HotPlateLinkError,
    HotPlateProtocolError,
    HotPlateSetpointError,
    HotPlateTimeoutError,
)
from labgyro.core import InstrumentError, InterlockError, SimClock
from sim_backend.ika import SimHotPlate

# ---------------------------------------------------------------------- scripted peer


class FakePlate:
    """The instrument side of the fake port: replies per line, one-shot overrides first."""

    def __init__(self) -> None:
        self.name = "C-MAG HS7"
        self.plate_c = 25.3
        self.probe_c = 24.1
        self.setpoint_c = 0.0
        self.safety_c = 150.0
        self.start_resets_to: float | None = 0.0
        self.readback_offset_c = 0.0
        self.queued: dict[bytes, list[bytes | None]] = {}

    def reply(self, line: bytes) -> bytes | None:
        if self.queued.get(line):
            return self.queued[line].pop(0)
        text = line.decode("ascii").strip()
        if text == "IN_NAME":
            return f"{self.name}\r\n".encode()
        if text == "IN_PV_1":
            return f"{self.probe_c:.1f} 1\r\n".encode()
        if text == "IN_PV_2":
            return f"{self.plate_c:.1f} 2\r\n".encode()
        if text == "IN_SP_1":
            return f"{self.setpoint_c + self.readback_offset_c:.1f} 1\r\n".encode()
        if text == "IN_SP_3":
            return f"{self.safety_c:.1f} 3\r\n".encode()
        if text.startswith("OUT_SP_1 "):
            self.setpoint_c = float(int(text.split()[1]))
        elif text == "START_1" and self.start_resets_to is not None:
            self.setpoint_c = self.start_resets_to
        return None


class FakePort:
    """A pyserial-shaped port: records writes, serves scripted replies, counts reads."""

    def __init__(self, plate: FakePlate) -> None:
        self.plate = plate
        self.writes: list[bytes] = []
        self.pending = bytearray()
        self.reads = 0
        self.flushes = 0
        self.closed = False
        self.fail_writes = 0

    def write(self, data: bytes) -> int:
        if self.fail_writes:
            self.fail_writes -= 1
            raise serial.SerialException("write failed (fake)")
        self.writes.append(bytes(data))
        reply = self.plate.reply(bytes(data))
        if reply:
            self.pending += reply
        return len(data)

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        self.reads += 1
        i = self.pending.find(expected)
        n = len(self.pending) if i < 0 else i + len(expected)  # i < 0: a timeout
        out = bytes(self.pending[:n])
        del self.pending[:n]
        return out

    def reset_input_buffer(self) -> None:
        self.flushes += 1
        self.pending.clear()

    def close(self) -> None:
        self.closed = True


class Rig:
    """A driver on a fake port; ``opened`` records the factory calls."""

    def __init__(self, **kwargs: Any) -> None:
        self.plate = FakePlate()
        self.ports: list[FakePort] = []
        self.opened: list[tuple[str, dict[str, Any]]] = []
        self.clock = SimClock(start_epoch=0.0)
        kwargs.setdefault("max_temp_c", 120.0)
        self.hp = HotPlate(
            "/dev/ttyUSB0", clock=self.clock, port_factory=self._factory, **kwargs
        ).open()

    def _factory(self, url: str, **kw: Any) -> FakePort:
        self.opened.append((url, kw))
        port = FakePort(self.plate)
        self.ports.append(port)
        return port

    @property
    def port(self) -> FakePort:
        return self.ports[-1]

    @property
    def writes(self) -> list[bytes]:
        return [w for p in self.ports for w in p.writes]


@pytest.fixture
def rig() -> Rig:
    return Rig()


# ---------------------------------------------------------------------- link settings


def test_open_passes_namur_serial_defaults(rig: Rig) -> None:
    assert rig.opened == [
        (
            "/dev/ttyUSB0",
            {
                "baudrate": 9600,
                "bytesize": 7,
                "parity": "E",
                "stopbits": 1,
                "timeout": 1.0,
                "write_timeout": 1.0,
            },
        )
    ]
    assert rig.writes == []  # opening sends nothing


def test_serial_settings_are_constructor_arguments() -> None:
    r = Rig(baudrate=19200, bytesize=8, parity="N", stopbits=2, timeout_s=0.25)
    assert r.opened[0][1] == {
        "baudrate": 19200,
        "bytesize": 8,
        "parity": "N",
        "stopbits": 2,
        "timeout": 0.25,
        "write_timeout": 0.25,
    }


def test_default_factory_is_serial_for_url() -> None:
    with HotPlate("loop://", max_temp_c=100.0) as hp:
        port: Any = hp._port
        assert isinstance(port, serial.SerialBase)
        assert (port.baudrate, port.bytesize, port.parity, port.stopbits) == (9600, 7, "E", 1)
        assert port.timeout == 1.0
    assert not hp.is_open


def test_context_manager_closes_port(rig: Rig) -> None:
    with rig.hp:
        pass
    assert rig.port.closed and not rig.hp.is_open


# ---------------------------------------------------------------------- exact lines


@pytest.mark.parametrize(
    ("method", "line", "reply", "expected"),
    [
        ("identify", b"IN_NAME \r\n", b"C-MAG HS7\r\n", "C-MAG HS7"),
        ("plate_temp_c", b"IN_PV_2 \r\n", b"25.3 2\r\n", 25.3),
        ("probe_temp_c", b"IN_PV_1 \r\n", b"24.1 1\r\n", 24.1),
        ("setpoint_c", b"IN_SP_1 \r\n", b"80.0 1\r\n", 80.0),
        ("safety_temp_c", b"IN_SP_3 \r\n", b"150 3\r\n", 150.0),
        ("plate_temp_c", b"IN_PV_2 \r\n", b"-3.5 2 \r\n", -3.5),  # blank before CR LF too
    ],
)
def test_query_sends_exact_line_and_parses_reply(
    rig: Rig, method: str, line: bytes, reply: bytes, expected: object
) -> None:
    rig.plate.queued[line] = [reply]
    assert getattr(rig.hp, method)() == expected
    assert rig.writes == [line]
    assert rig.port.reads == 1
    assert rig.port.flushes == 1  # stale input discarded before the query


@pytest.mark.parametrize(
    ("call", "line"),
    [
        (lambda hp: hp.start_heating(), b"START_1 \r\n"),
        (lambda hp: hp.stop_heating(), b"STOP_1 \r\n"),
        (lambda hp: hp.reset(), b"RESET \r\n"),
        (lambda hp: hp.set_watchdog(30), b"OUT_WD1@30 \r\n"),
        (lambda hp: hp.set_watchdog(1500.0), b"OUT_WD1@1500 \r\n"),
    ],
)
def test_writes_send_exact_line_and_never_read(
    rig: Rig, call: Callable[[HotPlate], None], line: bytes
) -> None:
    call(rig.hp)
    assert rig.writes == [line]
    assert rig.port.reads == 0  # a write gets no reply: the driver does not wait for one


def test_heating_commanded_tracks_writes(rig: Rig) -> None:
    assert rig.hp.heating_commanded is None
    rig.hp.start_heating()
    assert rig.hp.heating_commanded is True
    rig.hp.stop_heating()
    assert rig.hp.heating_commanded is False


def test_format_line_rules() -> None:
    assert HotPlate.format_line("OUT_SP_1", "80") == b"OUT_SP_1 80 \r\n"
    assert HotPlate.format_line("IN_PV_2") == b"IN_PV_2 \r\n"
    with pytest.raises(ValueError, match="upper-case"):
        HotPlate.format_line("in_pv_2")
    with pytest.raises(ValueError, match="80 characters"):
        HotPlate.format_line("OUT_NAME", "X" * 70)
    assert len(HotPlate.format_line("OUT_NAME", "X" * 68)) == 80


# ---------------------------------------------------------------------- setpoints


def test_set_setpoint_reads_safety_then_writes_then_reads_back(rig: Rig) -> None:
    assert rig.hp.set_setpoint_c(80) == 80
    assert rig.writes == [b"IN_SP_3 \r\n", b"OUT_SP_1 80 \r\n", b"IN_SP_1 \r\n"]
    assert rig.plate.setpoint_c == 80.0


def test_integral_float_setpoint_is_sent_as_integer(rig: Rig) -> None:
    rig.hp.set_setpoint_c(80.0)
    assert b"OUT_SP_1 80 \r\n" in rig.writes


@pytest.mark.parametrize("value", [80.5, 79.999, 0.1])
def test_non_integral_setpoint_refused_nothing_sent(rig: Rig, value: float) -> None:
    with pytest.raises(ValueError, match="integers"):
        rig.hp.set_setpoint_c(value)
    with pytest.raises(ValueError, match="integers"):
        rig.hp.heat_to(value)
    assert rig.writes == [] and rig.port.reads == 0


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, 121, 500, -1])
def test_setpoint_outside_limits_refused_nothing_sent(rig: Rig, value: float) -> None:
    with pytest.raises(InterlockError, match="nothing sent"):
        rig.hp.set_setpoint_c(value)
    with pytest.raises(InterlockError, match="nothing sent"):
        rig.hp.heat_to(value)
    assert rig.writes == [] and rig.port.reads == 0


def test_setpoint_at_station_limit_accepted(rig: Rig) -> None:
    assert rig.hp.set_setpoint_c(120) == 120


def test_setpoint_above_safety_temperature_refused_before_any_write(rig: Rig) -> None:
    rig.plate.safety_c = 60.0
    with pytest.raises(InterlockError, match="safety temperature"):
        rig.hp.set_setpoint_c(70)
    with pytest.raises(InterlockError, match="safety temperature"):
        rig.hp.heat_to(70)
    assert rig.writes == [b"IN_SP_3 \r\n", b"IN_SP_3 \r\n"]  # only the safety reads
    assert rig.hp.heating_commanded is None


def test_safety_temperature_read_before_every_setpoint(rig: Rig) -> None:
    rig.hp.set_setpoint_c(50)
    rig.plate.safety_c = 40.0  # someone turned the dial
    with pytest.raises(InterlockError):
        rig.hp.set_setpoint_c(50)
    assert rig.writes.count(b"IN_SP_3 \r\n") == 2


def test_readback_mismatch_raises_naming_instrument_and_command(rig: Rig) -> None:
    rig.plate.readback_offset_c = 1.0
    with pytest.raises(HotPlateSetpointError) as info:
        rig.hp.set_setpoint_c(80)
    err = info.value
    assert isinstance(err, InstrumentError)
    assert (err.instrument, err.command) == ("hotplate", "OUT_SP_1 80")
    assert "read back 81" in err.reason
    assert rig.writes[-1] == b"IN_SP_1 \r\n"  # not heating: nothing else sent


def test_heat_to_sends_start_before_setpoint_then_reads_back(rig: Rig) -> None:
    assert rig.hp.heat_to(80) == 80
    assert rig.writes == [
        b"IN_SP_3 \r\n",
        b"START_1 \r\n",
        b"OUT_SP_1 80 \r\n",
        b"IN_SP_1 \r\n",
    ]
    assert rig.plate.setpoint_c == 80.0  # START_1 reset it to 0; OUT_SP_1 came after
    assert rig.hp.heating_commanded is True


def test_setpoint_then_start_shows_the_quirk(rig: Rig) -> None:
    rig.hp.set_setpoint_c(80)
    rig.hp.start_heating()
    assert rig.hp.setpoint_c() == 0.0  # why heat_to sends START_1 first


def test_heat_to_mismatch_stops_heating(rig: Rig) -> None:
    rig.plate.readback_offset_c = -5.0
    with pytest.raises(HotPlateSetpointError, match=r"heating stopped \(STOP_1 sent\)"):
        rig.hp.heat_to(80)
    assert rig.writes[-2:] == [b"IN_SP_1 \r\n", b"STOP_1 \r\n"]
    assert rig.hp.heating_commanded is False


def test_heat_to_readback_timeout_stops_heating() -> None:
    r = Rig(retries=0)
    r.plate.queued[b"IN_SP_1 \r\n"] = [None]
    with pytest.raises(HotPlateTimeoutError, match="heating stopped"):
        r.hp.heat_to(80)
    assert r.writes[-1] == b"STOP_1 \r\n"


# ---------------------------------------------------------------------- errors and retries


def test_wrong_channel_is_retried_then_protocol_error(rig: Rig) -> None:
    rig.plate.queued[b"IN_PV_2 \r\n"] = [b"25.3 1\r\n"] * 3
    with pytest.raises(HotPlateProtocolError) as info:
        rig.hp.plate_temp_c()
    assert (info.value.instrument, info.value.command) == ("hotplate", "IN_PV_2")
    assert "channel 1, not 2" in info.value.reason and "after 3 attempts" in info.value.reason
    assert rig.writes == [b"IN_PV_2 \r\n"] * 3
    assert rig.clock.now() == pytest.approx(0.1 + 0.2)  # backoff 0.1 s, doubled, on the clock


@pytest.mark.parametrize(
    "reply",
    [b"\xb25.3 2\r\n", b"25.3\r\n", b"hot 2\r\n", b"25.3 2 7\r\n", b"nan 2\r\n", b"\x07\r\n"],
)
def test_garbled_reply_is_protocol_error(reply: bytes) -> None:
    r = Rig(retries=0)
    r.plate.queued[b"IN_PV_2 \r\n"] = [reply]
    with pytest.raises(HotPlateProtocolError, match="IN_PV_2"):
        r.hp.plate_temp_c()


def test_no_reply_is_timeout_after_bounded_retries(rig: Rig) -> None:
    rig.plate.queued[b"IN_PV_2 \r\n"] = [None, None, None]
    with pytest.raises(HotPlateTimeoutError) as info:
        rig.hp.plate_temp_c()
    assert info.value.reason == "no reply within 1 s (after 3 attempts)"
    assert len(rig.writes) == 3


def test_incomplete_reply_is_timeout() -> None:
    r = Rig(retries=0)
    r.plate.queued[b"IN_PV_2 \r\n"] = [b"25."]
    with pytest.raises(HotPlateTimeoutError, match="incomplete reply"):
        r.hp.plate_temp_c()


def test_retry_recovers_from_one_garbled_reply(rig: Rig) -> None:
    rig.plate.queued[b"IN_PV_2 \r\n"] = [b"\xff\xfe\r\n"]
    assert rig.hp.plate_temp_c() == 25.3
    assert rig.writes == [b"IN_PV_2 \r\n"] * 2


def test_stale_input_is_discarded_before_a_query(rig: Rig) -> None:
    rig.port.pending += b"99.9 2\r\n30\r\n"  # a late reply and a watchdog echo
    assert rig.hp.plate_temp_c() == 25.3


def test_stale_line_arriving_after_the_flush_is_skipped(rig: Rig) -> None:
    rig.plate.queued[b"IN_SP_3 \r\n"] = [b"22.0 2\r\n30\r\n150.0 3\r\n"]
    assert rig.hp.safety_temp_c() == 150.0
    assert rig.writes == [b"IN_SP_3 \r\n"]  # no resend needed


def test_identify_skips_a_stale_value_reply(rig: Rig) -> None:
    rig.plate.queued[b"IN_NAME \r\n"] = [b"25.3 2\r\nC-MAG HS7\r\n"]
    assert rig.hp.identify() == "C-MAG HS7"


def test_link_error_on_query_reopens_and_retries(rig: Rig) -> None:
    rig.port.fail_writes = 1
    assert rig.hp.plate_temp_c() == 25.3
    assert len(rig.opened) == 2 and rig.ports[0].closed


def test_not_open_is_link_error_without_retry() -> None:
    def never(url: str, **kw: Any) -> Any:
        raise AssertionError("the driver was never opened")

    hp = HotPlate("/dev/null-plate", max_temp_c=100.0, port_factory=never)
    with pytest.raises(HotPlateLinkError, match="not open"):
        hp.plate_temp_c()
    with pytest.raises(HotPlateLinkError, match="not open"):
        hp.stop_heating()


def test_open_failure_is_link_error() -> None:
    hp = HotPlate("/dev/does-not-exist-ika", max_temp_c=100.0)
    with pytest.raises(HotPlateLinkError, match="open /dev/does-not-exist-ika"):
        hp.open()


@pytest.mark.parametrize("value", [5, 1501, 30.5, math.nan])
def test_watchdog_out_of_range_refused(rig: Rig, value: float) -> None:
    with pytest.raises(ValueError, match=r"20\.\.1500"):
        rig.hp.set_watchdog(value)  # type: ignore[arg-type]
    assert rig.writes == []


def test_constructor_validates_limits() -> None:
    with pytest.raises(ValueError):
        HotPlate("loop://", max_temp_c=math.nan)
    with pytest.raises(ValueError):
        HotPlate("loop://", max_temp_c=100.0, timeout_s=0)


# ---------------------------------------------------------------------- safe state, snapshot


def test_safe_state_sends_stop(rig: Rig) -> None:
    rig.hp.start_heating()
    rig.hp.safe_state()
    assert rig.writes[-1] == b"STOP_1 \r\n"
    assert rig.hp.heating_commanded is False


def test_safe_state_reopens_a_flaky_link(rig: Rig) -> None:
    rig.port.fail_writes = 1
    rig.hp.safe_state()
    assert len(rig.opened) == 2
    assert rig.port.writes == [b"STOP_1 \r\n"]


def test_safe_state_opens_a_closed_link(rig: Rig) -> None:
    rig.hp.close()
    rig.hp.safe_state()
    assert rig.port.writes == [b"STOP_1 \r\n"]


def test_safe_state_reports_what_could_not_be_made_safe() -> None:
    class Dead:
        def write(self, data: bytes) -> int:
            raise serial.SerialException("device disconnected")

        def close(self) -> None:
            pass

    calls = {"n": 0}

    def factory(url: str, **kw: Any) -> Any:
        calls["n"] += 1
        if calls["n"] > 1:
            raise serial.SerialException("could not open port")
        return Dead()

    hp = HotPlate("/dev/ttyUSB0", max_temp_c=100.0, clock=SimClock(), port_factory=factory)
    hp.open()
    with pytest.raises(HotPlateError) as info:
        hp.safe_state()
    reason = info.value.reason
    assert info.value.command == "safe state"
    assert "heating NOT confirmed off" in reason
    assert "attempt 1: write failed: device disconnected" in reason
    assert "attempt 3: could not open port" in reason


def test_snapshot(rig: Rig) -> None:
    rig.plate.setpoint_c = 80.0
    snap = rig.hp.snapshot()
    assert snap == {
        "url": "/dev/ttyUSB0",
        "identity": "C-MAG HS7",
        "plate_temp_c": 25.3,
        "probe_temp_c": 24.1,
        "setpoint_c": 80.0,
        "safety_temp_c": 150.0,
        "max_temp_c": 120.0,
        "heating_commanded": None,
        "watchdog_s": None,
        "serial": {"baudrate": 9600, "bytesize": 7, "parity": "E", "stopbits": 1, "timeout_s": 1.0},
    }


# ---------------------------------------------------------------------- against SimHotPlate


@pytest.fixture
def sim() -> Iterator[SimHotPlate]:
    with SimHotPlate(SimClock(start_epoch=0.0)) as plate:
        yield plate


def driver_on(sim: SimHotPlate, url: str | None = None, **kw: Any) -> HotPlate:
    kw.setdefault("max_temp_c", 120.0)
    kw.setdefault("timeout_s", 0.2)
    kw.setdefault("retries", 1)
    return HotPlate(url or sim.url, clock=sim.clock, **kw).open()


def wait_for(cond: Callable[[], bool], wall_s: float = 2.0) -> bool:
    end = time.monotonic() + wall_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.002)
    return True


def test_sim_exact_lines_and_heating(sim: SimHotPlate) -> None:
    with driver_on(sim) as hp:
        assert hp.identify() == "C-MAG HS7"
        assert hp.plate_temp_c() == pytest.approx(22.0, abs=0.1)
        sim.received.clear()
        assert hp.heat_to(80) == 80
        assert [raw for _, raw in sim.received] == [
            b"IN_SP_3 \r\n",
            b"START_1 \r\n",
            b"OUT_SP_1 80 \r\n",
            b"IN_SP_1 \r\n",
        ]
        assert sim.replies[-1][1] == b"80.0 1\r\n"
        assert sim.heating
        sim.clock.sleep(1200.0)
        assert hp.plate_temp_c() == pytest.approx(sim.thermal.plate_temp_c(), abs=0.15)
        assert hp.probe_temp_c() == pytest.approx(sim.thermal.die_temp_c(), abs=0.3)
        assert hp.setpoint_c() == 80.0
        hp.stop_heating()
        assert wait_for(lambda: not sim.heating)


def test_sim_start_quirk_and_safety_dial(sim: SimHotPlate) -> None:
    with driver_on(sim) as hp:
        hp.set_setpoint_c(80)
        hp.start_heating()
        assert hp.setpoint_c() == 0.0  # START_1 reset the setpoint
        hp.stop_heating()
        sim.thermal.set_safety_temp(60.0)
        assert hp.safety_temp_c() == 60.0
        sim.received.clear()
        with pytest.raises(InterlockError, match="safety temperature"):
            hp.heat_to(70)
        assert [raw for _, raw in sim.received] == [b"IN_SP_3 \r\n"]
        assert not sim.heating


def test_sim_writes_do_not_wait_for_a_reply(sim: SimHotPlate) -> None:
    with driver_on(sim, timeout_s=1.0) as hp:
        sim.inject_fault("no_reply")
        t0 = time.perf_counter()
        hp.start_heating()
        hp.stop_heating()
        hp.set_watchdog(60)
        assert time.perf_counter() - t0 < 0.2  # far below one 1 s read timeout
        assert wait_for(lambda: sim.watchdog_s == 60)


@pytest.mark.parametrize(
    ("fault", "error"),
    [("no_reply", HotPlateTimeoutError), ("garbled", HotPlateProtocolError)],
)
def test_sim_link_faults_give_clear_errors(
    sim: SimHotPlate, fault: Any, error: type[HotPlateError]
) -> None:
    with driver_on(sim, timeout_s=0.05) as hp:
        sim.inject_fault(fault)
        with pytest.raises(error) as info:
            hp.plate_temp_c()
        assert info.value.instrument == "hotplate" and info.value.command == "IN_PV_2"
        sim.clear_fault()
        assert hp.plate_temp_c() == pytest.approx(22.0, abs=0.1)


def test_sim_dropped_link_then_recovery(sim: SimHotPlate) -> None:
    with driver_on(sim, timeout_s=0.05) as hp:
        sim.inject_fault("drop")
        with pytest.raises((HotPlateLinkError, HotPlateTimeoutError)):
            hp.plate_temp_c()
        sim.clear_fault()
        assert hp.identify() == "C-MAG HS7"  # the retry reopened the link


def test_sim_watchdog_stops_heating_when_the_link_dies(sim: SimHotPlate) -> None:
    clock = sim.clock
    with driver_on(sim, timeout_s=0.05) as hp:
        hp.set_watchdog(30)
        hp.heat_to(80)
        clock.sleep(25.0)
        hp.plate_temp_c()  # any command feeds the watchdog
        clock.sleep(25.0)
        assert sim.heating
        sim.inject_fault("drop")
        t_last = clock.now() - 25.0
        clock.sleep(31.0)
        assert not sim.heating
        assert sim.error == "ER 2"
        assert sim.thermal.cutoff_fired_at_s == pytest.approx(t_last + 30.0)
        sim.clear_fault()
        # the drop closed the driver's connection: a query reconnects (writes are not
        # retried, test_transport); without it the next write met the closed socket's
        # broken pipe or not depending on when the peer's reset arrived
        assert hp.plate_temp_c() > 22.0
        hp.heat_to(80)  # START_1 ignored while ER 2 is latched ...
        assert not sim.heating
        hp.reset()
        hp.heat_to(80)  # ... until RESET
        assert wait_for(lambda: sim.heating)


def test_sim_watchdog_echo_does_not_confuse_the_next_query() -> None:
    with SimHotPlate(SimClock(), watchdog_echo=True) as sim, driver_on(sim) as hp:
        for _ in range(5):
            hp.set_watchdog(30)
            assert hp.plate_temp_c() == pytest.approx(22.0, abs=0.1)
            assert hp.safety_temp_c() == 150.0


def test_sim_over_temperature_shows_on_the_driver(sim: SimHotPlate) -> None:
    with driver_on(sim) as hp:
        hp.heat_to(80)
        sim.clock.sleep(3600.0)
        sim.inject_fault("over_temperature")
        hp.safe_state()  # STOP_1 cannot stop a stuck heater
        sim.clock.sleep(840.0 + 5.0)
        assert hp.plate_temp_c() > hp.max_temp_c
        assert sim.error is not None and "over-temperature" in sim.error
        assert hp.plate_temp_c() <= 150.0 + 0.2


def test_sim_over_pseudo_terminal() -> None:
    with SimHotPlate(SimClock(start_epoch=0.0)) as sim:
        assert sim.pty_path is not None
        # Linux ptys reject 7E1 (pyserial issue 196): 8N1 on the pty
        with driver_on(sim, sim.pty_path, bytesize=8, parity="N") as hp:
            assert hp.identify() == "C-MAG HS7"
            sim.received.clear()
            assert hp.heat_to(75) == 75
            assert [raw for _, raw in sim.received] == [
                b"IN_SP_3 \r\n",
                b"START_1 \r\n",
                b"OUT_SP_1 75 \r\n",
                b"IN_SP_1 \r\n",
            ]
            sim.clock.sleep(600.0)
            assert hp.plate_temp_c() == pytest.approx(sim.thermal.plate_temp_c(), abs=0.15)
            hp.safe_state()
            assert wait_for(lambda: not sim.heating)
