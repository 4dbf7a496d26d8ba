"""PLL and PID driver: exact node writes, validation before anything is written, read-back."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

from labgyro import InstrumentError

if TYPE_CHECKING:
    from tests.drivers.conftest import DriverRig


def test_configure_pll_writes_exactly_one_transaction(drv: DriverRig) -> None:
    drv.clear()
    s = drv.hf2.loops.configure_pll(
        0,
        input=0,
        center_hz=40174.1,
        range_hz=50.0,
        p_hz_per_deg=1.5,
        i_hz2_per_deg=20.0,
        tc_s=1e-3,
        setpoint_deg=-90.0,
        harmonic=1,
    )
    assert drv.transactions() == [
        [
            (f"/{drv.bench.hf2_serial}/plls/0/{k}", v)
            for k, v in [
                ("enable", 0),
                ("autocenter", 0),
                ("autotimeconstant", 0),
                ("autopid", 0),
                ("adcselect", 0),
                ("harmonic", 1),
                ("setpoint", -90.0),
                ("freqcenter", 40174.1),
                ("freqrange", 50.0),
                ("p", 1.5),
                ("i", 20.0),
                ("d", 0.0),
                ("timeconstant", 1e-3),
                ("order", 4),
                ("enable", 1),
            ]
        ]
    ]
    assert s.enable and s.center_hz == pytest.approx(40174.1) and s.range_hz == 50.0
    assert s.p_hz_per_deg == 1.5 and s.i_hz2_per_deg == 20.0 and s.tc_s == pytest.approx(1e-3)


def test_configure_pid_as_agc(drv: DriverRig) -> None:
    drv.clear()
    s = drv.hf2.loops.configure_pid(
        1,
        input="r",
        input_channel=0,
        output="sigout0_amplitude",
        output_channel=6,
        setpoint=1e-3,
        p=0.0,
        i=5.0,
        center=0.002,
        range=0.002,
    )
    assert drv.writes() == [
        ("pids/1/enable", 0),
        ("pids/1/input", 2),
        ("pids/1/inputchannel", 0),
        ("pids/1/output", 0),
        ("pids/1/outputchannel", 6),
        ("pids/1/setpoint", 1e-3),
        ("pids/1/p", 0.0),
        ("pids/1/i", 5.0),
        ("pids/1/d", 0.0),
        ("pids/1/center", 0.002),
        ("pids/1/range", 0.002),
        ("pids/1/enable", 1),
    ]
    assert len(drv.transactions()) == 1
    assert s.input == "r" and s.output == "sigout0_amplitude" and s.enable


@pytest.mark.parametrize(
    "kwargs",
    [
        {"range_hz": 0.0},
        {"center_hz": 10.0, "range_hz": 20.0},  # centre - range < 0
        {"center_hz": 49.99e6, "range_hz": 1e5},  # above 50 MHz
        {"tc_s": 0.0},
        {"order": 9},
        {"harmonic": 0},
        {"p_hz_per_deg": float("nan")},
        {"setpoint_deg": 270.0},
        {"input": 3},
    ],
)
def test_bad_pll_settings_write_nothing(drv: DriverRig, kwargs: dict[str, float]) -> None:
    base = {
        "input": 0,
        "center_hz": 40000.0,
        "range_hz": 50.0,
        "p_hz_per_deg": 1.0,
        "i_hz2_per_deg": 10.0,
        "tc_s": 1e-3,
    }
    drv.clear()
    with pytest.raises(ValueError):
        drv.hf2.loops.configure_pll(0, **{**base, **kwargs})  # type: ignore[arg-type]
    assert drv.set_calls() == []
    with pytest.raises(ValueError):
        drv.hf2.loops.configure_pll(2, **base)  # type: ignore[arg-type]
    assert drv.set_calls() == []


@pytest.mark.parametrize(
    "kwargs", [{"input": "phase"}, {"output": "laser"}, {"range": 0.0}, {"input_channel": 7}]
)
def test_bad_pid_settings_write_nothing(drv: DriverRig, kwargs: dict[str, object]) -> None:
    base = {
        "input": "r",
        "input_channel": 0,
        "output": "sigout0_amplitude",
        "output_channel": 6,
        "setpoint": 1e-3,
        "p": 0.0,
        "i": 1.0,
        "center": 0.001,
        "range": 0.001,
    }
    drv.clear()
    with pytest.raises(ValueError):
        drv.hf2.loops.configure_pid(0, **{**base, **kwargs})  # type: ignore[arg-type]
    assert drv.set_calls() == []


def test_a_running_pll_owns_its_oscillator(drv: DriverRig) -> None:
    loops = drv.hf2.loops
    loops.configure_pll(
        0,
        input=0,
        center_hz=40000.0,
        range_hz=50.0,
        p_hz_per_deg=1.0,
        i_hz2_per_deg=10.0,
        tc_s=1e-3,
    )
    drv.clear()
    with pytest.raises(InstrumentError, match="driven by PLL 0"):
        drv.hf2.set_oscillator(0, 40010.0)
    assert drv.set_calls() == []
    drv.hf2.set_oscillator(1, 40010.0)  # the other oscillator is free
    loops.pll_off(0)
    drv.hf2.set_oscillator(0, 40010.0)
    status = loops.pll_status(0)
    assert isinstance(status.locked, bool)


def test_safe_state_stops_every_loop(drv: DriverRig) -> None:
    loops = drv.hf2.loops
    loops.configure_pll(
        1,
        input=0,
        center_hz=40000.0,
        range_hz=50.0,
        p_hz_per_deg=1.0,
        i_hz2_per_deg=10.0,
        tc_s=1e-3,
    )
    loops.configure_pid(
        0,
        input="r",
        input_channel=0,
        output="sigout0_amplitude",
        output_channel=6,
        setpoint=1e-3,
        p=0.0,
        i=1.0,
        center=1e-3,
        range=1e-3,
    )
    drv.hf2.safe_state()
    assert not loops.pll_settings(1).enable
    assert not loops.pid_settings(0).enable


def test_the_simulated_bench_refuses_loops_it_does_not_run() -> None:
    """A PID the simulated bench does not model (here: onto an oscillator frequency) is an
    error, not a no-op; AGC (demod R -> signal output amplitude) runs."""
    from zhinst.toolkit import Session

    from drivers.zurich import HF2LI
    from sim_backend import SimBench

    bench = SimBench(("cantilever-1",), seed=0)
    session = Session("localhost", connection=bench.hf2_connection())
    hf2 = HF2LI(session, bench.hf2_serial, clock=bench.clock)
    with pytest.raises(InstrumentError, match="runs PIDs from a demodulator"):
        hf2.loops.configure_pid(
            0,
            input="r",
            input_channel=0,
            output="osc_freq",
            output_channel=0,
            setpoint=1e-3,
            p=0.0,
            i=1.0,
            center=1e-3,
            range=1e-3,
        )
    assert int(bench.hf2.nodes.values["pids/0/enable"]) == 0
    hf2.loops.configure_pid(
        0,
        input="r",
        input_channel=0,
        output="sigout0_amplitude",
        output_channel=6,
        setpoint=1e-3,
        p=0.0,
        i=1.0,
        center=1e-3,
        range=1e-3,
    )
    assert int(bench.hf2.nodes.values["pids/0/enable"]) == 1
    hf2.safe_state()  # turning loops off is always fine
    assert int(bench.hf2.nodes.values["pids/0/enable"]) == 0
