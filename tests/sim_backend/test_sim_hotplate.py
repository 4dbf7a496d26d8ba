"""Simulated hot plate: thermal physics against closed forms and an ODE solver, the NAMUR device
(protocol core, raw TCP and pty framing), watchdog, safety dial, faults and speed."""

from __future__ import annotations

import math
import os
import socket
import termios
import time
import tty
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from labgyro.core import SimClock
from sim_backend.ika import HotPlateThermal, SimHotPlate

AMB = 22.0
R = 5.0 / 60.0  # K/s, default rate limit
TAU_H, TAU_C, TAU_D = 120.0, 600.0, 60.0


def make(**kw: Any) -> tuple[SimClock, HotPlateThermal]:
    clock = SimClock(start_epoch=0.0)
    return clock, HotPlateThermal(clock, **kw)


def reference(
    t_end: float,
    events: list[tuple[float, bool, float]],
    tau_h: float = TAU_H,
    tau_d: float = TAU_D,
    t_eval: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the plate/die ODEs numerically: events = (time, heating, setpoint)."""

    def rhs_for(heating: bool, sp: float):  # type: ignore[no-untyped-def]
        def rhs(_t: float, y: np.ndarray) -> list[float]:
            p, d = y
            if heating and p < sp:
                dp = min(R, (sp - p) / tau_h)
            elif heating and sp > AMB and p <= sp + 1e-12:
                dp = 0.0 if p >= sp else (AMB - p) / TAU_C
            else:
                dp = (AMB - p) / TAU_C
            return [dp, (p - d) / tau_d]

        return rhs

    ts, ps, ds = [], [], []
    y = np.array([AMB, AMB])
    bounds = [e[0] for e in events] + [t_end]
    for (t0, heating, sp), t1 in zip(events, bounds[1:], strict=True):
        te = None if t_eval is None else t_eval[(t_eval >= t0) & (t_eval < t1)]
        sol = solve_ivp(
            rhs_for(heating, sp),
            (t0, t1),
            y,
            rtol=1e-10,
            atol=1e-10,
            max_step=5.0,
            t_eval=te,
            dense_output=False,
        )
        ts.append(sol.t)
        ps.append(sol.y[0])
        ds.append(sol.y[1])
        end = solve_ivp(rhs_for(heating, sp), (t0, t1), y, rtol=1e-10, atol=1e-10, max_step=5.0)
        y = end.y[:, -1]
    return np.concatenate(ts), np.concatenate(ps), np.concatenate(ds)


# ---------------------------------------------------------------------- heating law


def test_rate_limited_ramp_then_exponential_closed_form() -> None:
    _clock, th = make()
    th.set_setpoint(100.0)
    th.heater_on()
    t_switch = (100.0 - AMB - R * TAU_H) / R  # ramp ends 10 K below the setpoint
    assert t_switch == pytest.approx(816.0)
    assert th.plate_temp_c(60.0) == pytest.approx(AMB + R * 60.0, abs=1e-12)  # 27 °C
    assert th.plate_temp_c(t_switch) == pytest.approx(90.0, abs=1e-12)
    for s in (1.0, 120.0, 600.0):
        assert th.plate_temp_c(t_switch + s) == pytest.approx(
            100.0 - R * TAU_H * math.exp(-s / TAU_H), abs=1e-12
        )
    t = np.linspace(0.0, 4000.0, 40001)
    plate, _ = th.trace(t)
    slope = np.diff(plate) / np.diff(t)
    assert slope.max() <= R * (1 + 1e-9)  # never faster than 5 K/min
    assert np.allclose(slope[t[1:] < t_switch], R, rtol=1e-9)
    assert plate.max() < 100.0  # first-order approach: no overshoot


def test_small_step_is_pure_first_order() -> None:
    _clock, th = make()
    th.set_setpoint(27.0)  # 5 K < r*tau = 10 K: no ramp
    th.heater_on()
    assert th.plate_temp_c(120.0) == pytest.approx(27.0 - 5.0 * math.exp(-1.0), abs=1e-12)


@pytest.mark.parametrize("tau_h", [TAU_H, TAU_D])  # TAU_D: the degenerate tau_heat == tau_die
def test_plate_and_die_match_ode_integration(tau_h: float) -> None:
    clock, th = make(tau_heat_s=tau_h)
    th.set_setpoint(110.0)
    th.heater_on()
    clock.sleep(1500.0)
    th.set_setpoint(60.0)  # plate above: cools passively to 60, then holds
    clock.sleep(1500.0)
    th.heater_off()  # Newton cooling
    t_eval = np.linspace(0.0, 5000.0, 501)
    ts, p_ref, d_ref = reference(
        5000.0,
        [(0.0, True, 110.0), (1500.0, True, 60.0), (3000.0, False, 0.0)],
        tau_h=tau_h,
        t_eval=t_eval,
    )
    plate, die = th.trace(ts)
    assert np.max(np.abs(plate - p_ref)) < 1e-5
    assert np.max(np.abs(die - d_ref)) < 1e-5


def test_die_lags_the_ramp_by_tau_die() -> None:
    _clock, th = make()
    th.set_setpoint(100.0)
    th.heater_on()
    s = 600.0  # in the ramp: D = P - r*tau_d*(1 - exp(-s/tau_d))
    expected = AMB + R * s - R * TAU_D * (1 - math.exp(-s / TAU_D))
    assert th.die_temp_c(s) == pytest.approx(expected, abs=1e-10)
    assert th.plate_temp_c(s) - th.die_temp_c(s) == pytest.approx(R * TAU_D, rel=1e-4)


def test_cooling_is_newton_towards_ambient() -> None:
    clock, th = make()
    th.set_setpoint(100.0)
    th.heater_on()
    clock.sleep(3 * 3600.0)
    p0 = th.plate_temp_c()
    assert p0 == pytest.approx(100.0, abs=1e-9)
    th.heater_off()
    t0 = clock.now()
    for s in (10.0, 600.0, 3600.0):
        assert th.plate_temp_c(t0 + s) == pytest.approx(
            AMB + (p0 - AMB) * math.exp(-s / TAU_C), abs=1e-10
        )
    assert th.plate_temp_c(t0 + 10 * 3600.0) == pytest.approx(AMB, abs=1e-10)


def test_lower_setpoint_cools_then_holds_exactly() -> None:
    clock, th = make()
    th.set_setpoint(100.0)
    th.heater_on()
    clock.sleep(3 * 3600.0)
    th.set_setpoint(60.0)
    t0, p0 = clock.now(), th.plate_temp_c()
    t_reach = TAU_C * math.log((p0 - AMB) / (60.0 - AMB))
    assert th.plate_temp_c(t0 + t_reach / 2) > 60.0
    assert th.plate_temp_c(t0 + t_reach + 1.0) == 60.0
    assert th.plate_temp_c(t0 + t_reach + 5000.0) == 60.0


def test_history_and_prediction_are_consistent() -> None:
    clock, th = make()
    th.set_setpoint(90.0)
    th.heater_on()
    predicted = th.plate_temp_c(700.0)  # ahead of the clock: a prediction
    clock.sleep(700.0)
    assert th.plate_temp_c() == predicted
    past = th.die_temp_c(300.0)
    th.heater_off()
    clock.sleep(100.0)
    assert th.die_temp_c(300.0) == past  # the past does not change
    with pytest.raises(ValueError, match="before the model began"):
        th.plate_temp_c(-1.0)


# ---------------------------------------------------------------------- dial and readings


def test_safety_dial_caps_the_setpoint() -> None:
    _clock, th = make(safety_temp_c=60.0)
    th.set_setpoint(100.0)
    th.heater_on()
    assert th.setpoint_c == 100.0 and th.effective_setpoint_c == 60.0
    plate, _ = th.trace(np.linspace(0.0, 5 * 3600.0, 5001))
    assert plate.max() <= 60.0
    assert plate[-1] == pytest.approx(60.0, abs=1e-9)
    assert th.safety_tripped_at_s is None


def test_turning_the_dial_below_a_hot_plate_trips_the_safety_circuit() -> None:
    clock, th = make()
    th.set_setpoint(100.0)
    th.heater_on()
    clock.sleep(3600.0)
    th.set_safety_temp(80.0)
    assert th.safety_tripped_at_s == clock.now()
    assert not th.heating
    clock.sleep(60.0)
    assert th.plate_temp_c() < 100.0


def test_readings_noise_and_ir_offset() -> None:
    _clock, th = make(ir_offset_c=-1.5, ir_noise_c=0.2, plate_noise_c=0.02, seed=3)
    ir = np.array([th.ir_temp_c() for _ in range(4000)])
    plate = np.array([th.plate_reading_c() for _ in range(4000)])
    assert ir.mean() == pytest.approx(AMB - 1.5, abs=0.02)
    assert ir.std() == pytest.approx(0.2, rel=0.06)
    assert plate.std() == pytest.approx(0.02, rel=0.06)
    assert plate.mean() == pytest.approx(AMB, abs=0.002)
    _, again = make(ir_offset_c=-1.5, ir_noise_c=0.2, plate_noise_c=0.02, seed=3)
    assert again.ir_temp_c() == ir[0]  # seeded


# ---------------------------------------------------------------------- faults in the physics


def test_over_temperature_runs_away_until_the_safety_circuit_opens() -> None:
    clock, th = make()
    th.set_setpoint(80.0)
    th.heater_on()
    clock.sleep(4 * 3600.0)
    t0, p0 = clock.now(), th.plate_temp_c()
    th.inject_over_temperature()
    th.heater_off()  # the regulator says off; the stuck heater does not listen
    t_trip = t0 + (150.0 - p0) / R  # ramp at the rate limit towards 150 + 25
    plate, _ = th.trace(np.linspace(t0, t0 + 3600.0, 36001))
    assert 150.0 - R * 0.1 <= plate.max() <= 150.0 + 1e-9
    clock.sleep(3600.0)
    assert th.safety_tripped_at_s == pytest.approx(t_trip, abs=1e-9)
    assert th.plate_temp_c(t_trip + 60.0) == pytest.approx(
        AMB + (150.0 - AMB) * math.exp(-60.0 / TAU_C), abs=1e-9
    )
    th.clear_over_temperature()
    th.heater_on()
    assert not th.heating  # safety circuit still open
    th.reset_safety_circuit()
    assert th.heating


def test_five_hours_of_staircase() -> None:
    clock, th = make()
    th.heater_on()
    for k in range(10):  # a staircase 30..120 °C, 30 min per step
        th.set_setpoint(30.0 + 10.0 * k)
        clock.sleep(1800.0)
    plate, die = th.trace(np.arange(0.0, 5 * 3600.0 + 1.0, 1.0))
    scalar = [th.die_temp_c(float(t)) for t in np.linspace(0.0, 18000.0, 200)]
    assert clock.now() == 18000.0
    assert plate[-1] == pytest.approx(120.0, abs=1e-3)
    assert die[-1] == pytest.approx(120.0, abs=1e-3)
    assert scalar[-1] == pytest.approx(die[-1], abs=1e-12)


# ---------------------------------------------------------------------- NAMUR device core


@pytest.fixture
def dev() -> SimHotPlate:
    return SimHotPlate(SimClock(start_epoch=0.0), use_pty=False)  # protocol core only


def ask(dev: SimHotPlate, line: str) -> bytes | None:
    return dev.handle_line(line + " \r\n")


def test_queries_and_silent_writes(dev: SimHotPlate) -> None:
    assert ask(dev, "IN_NAME") == b"C-MAG HS7\r\n"
    assert ask(dev, "IN_SP_3") == b"150.0 3\r\n"
    assert ask(dev, "IN_SP_1") == b"0.0 1\r\n"
    for query, channel in (("IN_PV_2", b"2"), ("IN_PV_1", b"1")):
        reply = ask(dev, query)
        assert reply is not None and reply.endswith(b" " + channel + b"\r\n")
        assert float(reply.split()[0]) == pytest.approx(AMB, abs=0.3)
    for write in ("OUT_SP_1 80", "START_1", "STOP_1", "RESET", "OUT_WD1@30"):
        assert ask(dev, write) is None
    assert dev.rejected == []


@pytest.mark.parametrize(
    "line",
    [
        "OUT_SP_1 80.5",
        "OUT_SP_1",
        "in_pv_2",
        "IN_PV_9",
        "OUT_WD1@5",
        "OUT_WD1@x",
        "IN_PV_2 3",
        "OUT_SP_1 " + "9" * 80,
    ],
)
def test_invalid_lines_are_ignored(dev: SimHotPlate, line: str) -> None:
    assert ask(dev, line) is None
    assert len(dev.rejected) == 1 and dev.received == []
    assert ask(dev, "IN_SP_1") == b"0.0 1\r\n"  # nothing changed


def test_start_resets_the_setpoint(dev: SimHotPlate) -> None:
    ask(dev, "OUT_SP_1 80")
    assert ask(dev, "IN_SP_1") == b"80.0 1\r\n"
    ask(dev, "START_1")
    assert ask(dev, "IN_SP_1") == b"0.0 1\r\n"
    ask(dev, "OUT_SP_1 80")
    assert ask(dev, "IN_SP_1") == b"80.0 1\r\n" and dev.heating
    quirkless = SimHotPlate(SimClock(), use_pty=False, start_setpoint_c=None)
    ask(quirkless, "OUT_SP_1 80")
    ask(quirkless, "START_1")
    assert ask(quirkless, "IN_SP_1") == b"80.0 1\r\n"


def test_setpoint_reported_capped_at_the_dial(dev: SimHotPlate) -> None:
    dev.thermal.set_safety_temp(60.0)
    ask(dev, "OUT_SP_1 100")
    assert ask(dev, "IN_SP_1") == b"60.0 1\r\n"
    assert ask(dev, "IN_SP_3") == b"60.0 3\r\n"


def test_watchdog_switches_heating_off_at_the_exact_deadline(dev: SimHotPlate) -> None:
    clock = dev.clock
    ask(dev, "OUT_WD1@20")
    ask(dev, "START_1")
    ask(dev, "OUT_SP_1 80")
    clock.sleep(15.0)
    ask(dev, "IN_PV_2")  # feeds: deadline now 35 s
    clock.sleep(15.0)
    assert dev.heating and dev.error is None
    clock.sleep(10.0)  # t = 40 s, nothing since 15 s
    assert not dev.heating
    assert dev.error == "ER 2"
    assert dev.thermal.cutoff_fired_at_s == 35.0
    p35 = AMB + R * 35.0  # still in the ramp when it fired
    assert dev.thermal.plate_temp_c(40.0) == pytest.approx(
        AMB + (p35 - AMB) * math.exp(-5.0 / TAU_C), abs=1e-10
    )
    ask(dev, "START_1")
    assert not dev.heating  # latched until RESET
    ask(dev, "RESET")
    assert dev.error is None and dev.watchdog_s is None
    ask(dev, "START_1")
    assert dev.heating


def test_watchdog_fires_with_nobody_asking(dev: SimHotPlate) -> None:
    ask(dev, "OUT_WD1@60")
    ask(dev, "OUT_SP_1 80")
    ask(dev, "START_1")  # START_1 reset it ...
    ask(dev, "OUT_SP_1 80")  # ... so set it again; last command at t = 0
    dev.clock.sleep(3600.0)
    plate, _ = dev.thermal.trace(np.array([59.0, 60.0, 61.0, 3600.0]))
    assert plate[0] < plate[1] and plate[2] < plate[1]  # peak at the 60 s cut-off
    assert plate[3] < 30.0


def test_watchdog_kept_fed_never_fires(dev: SimHotPlate) -> None:
    ask(dev, "OUT_WD1@20")
    ask(dev, "START_1")
    ask(dev, "OUT_SP_1 80")
    for _ in range(200):
        dev.clock.sleep(19.0)
        ask(dev, "IN_PV_2")
    assert dev.heating and dev.error is None
    assert dev.thermal.plate_temp_c() == pytest.approx(80.0, abs=1e-6)


def test_over_temperature_fault_on_the_device(dev: SimHotPlate) -> None:
    ask(dev, "START_1")
    ask(dev, "OUT_SP_1 50")
    dev.clock.sleep(3600.0)
    dev.inject_fault("over_temperature")
    ask(dev, "STOP_1")
    dev.clock.sleep(1800.0)
    assert dev.error is not None and "over-temperature" in dev.error
    assert dev.thermal.safety_tripped_at_s == pytest.approx(3600.0 + 100.0 / R, abs=1e-6)
    dev.clear_fault("over_temperature")
    assert dev.error is None
    with pytest.raises(ValueError, match="unknown fault"):
        bad: Any = "fire"
        dev.inject_fault(bad)


def test_link_faults_on_the_device(dev: SimHotPlate) -> None:
    dev.inject_fault("no_reply")
    assert ask(dev, "IN_PV_2") is None
    ask(dev, "OUT_SP_1 70")  # writes still act
    dev.clear_fault("no_reply")
    assert ask(dev, "IN_SP_1") == b"70.0 1\r\n"
    dev.inject_fault("garbled")
    assert ask(dev, "IN_SP_1") == bytes([ord("7") | 0x80]) + b"0.0\r\n"
    dev.clear_fault()
    dev.inject_fault("drop")
    assert ask(dev, "OUT_SP_1 90") is None
    dev.clear_fault()
    assert ask(dev, "IN_SP_1") == b"70.0 1\r\n"  # nothing acted upon while dropped


# ---------------------------------------------------------------------- framing: TCP and pty


@pytest.fixture
def served() -> Iterator[SimHotPlate]:
    with SimHotPlate(SimClock(start_epoch=0.0)) as plate:
        yield plate


def recv_line(sock: socket.socket, lines: int = 1) -> bytes:
    data = b""
    while data.count(b"\r\n") < lines:
        chunk = sock.recv(100)
        if not chunk:
            break
        data += chunk
    return data


def test_tcp_framing(served: SimHotPlate) -> None:
    assert served.url.startswith("socket://127.0.0.1:")
    with socket.create_connection(("127.0.0.1", served.port), timeout=2.0) as s:
        s.sendall(b"IN_NAME \r\n")
        assert recv_line(s) == b"C-MAG HS7\r\n"
        s.sendall(b"OUT_SP_1 6")  # a line in pieces, then two lines in one packet
        s.sendall(b"5 \r\nIN_SP_1 \r\nIN_SP_3 \r\n")
        assert recv_line(s, 2) == b"65.0 1\r\n150.0 3\r\n"


def test_tcp_drop_disconnects(served: SimHotPlate) -> None:
    with socket.create_connection(("127.0.0.1", served.port), timeout=2.0) as s:
        served.inject_fault("drop")
        assert s.recv(100) == b""  # the server hung up
    with socket.create_connection(("127.0.0.1", served.port), timeout=2.0) as s:
        assert s.recv(100) == b""  # new connections too, while dropped
    served.clear_fault()
    with socket.create_connection(("127.0.0.1", served.port), timeout=2.0) as s:
        s.sendall(b"IN_SP_3 \r\n")
        assert recv_line(s) == b"150.0 3\r\n"


def test_pty_framing(served: SimHotPlate) -> None:
    assert served.pty_path is not None
    fd = os.open(served.pty_path, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        attrs = termios.tcgetattr(fd)
        assert attrs[2] & termios.CSIZE == termios.CS8  # 8N1 on the pty
        os.write(fd, b"IN_NAME \r\n")
        data = b""
        deadline = time.monotonic() + 2.0
        while not data.endswith(b"\r\n") and time.monotonic() < deadline:
            data += os.read(fd, 100)
        assert data == b"C-MAG HS7\r\n"
    finally:
        os.close(fd)
