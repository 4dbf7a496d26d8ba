"""An HF2 input overload stops (or suspends) every procedure that reads the input.

The overload is physical, not a fault flag: mid-run, after the procedure's first data are in
its file, another client of the data server drops the signal inputs' range to 0.1 mV (an HF2
data server takes settings from every client; the simulated ADC then clips the die's current
and latches ``status/flags/adcclip/<i>``). Each procedure must fail with the driver's
overload named — input, its flag, the drive at the die — never fit clipped samples, and leave
the HF2 safe; a rate-table dwell (suspenders on) suspends on the overload and fails when the
suspension times out.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from labgyro.core import InstrumentError
from labgyro.run import SuspendTimeout, read_run
from labgyro.station import Station
from procedures import (
    MatchModesConfig,
    RateTableConfig,
    RingdownConfig,
    SofteningConfig,
    SpectrumConfig,
    SweepConfig,
    ThermalConfig,
    ThreeOmegaConfig,
    TrackConfig,
    ZeroRateConfig,
    run_match_modes,
    run_rate_table,
    run_ringdown,
    run_softening,
    run_spectrum,
    run_sweep,
    run_thermal,
    run_three_omega,
    run_track,
    run_zero_rate,
)
from sim_backend import SimulatedStation, simulated_station

DEV = "cantilever-1"
PAIR = (DEV, "crab-leg-2")
SLIP_RANGE_V = 1e-4  # far below the die's current at any drive the procedures use

Runner = Callable[[Station, Path], Any]
#: procedure -> (station options, dies, runner) with short settings
CASES: dict[str, tuple[dict[str, Any], tuple[str, ...], Runner]] = {
    "sweep": ({}, (DEV,), lambda st, p: run_sweep(st, SweepConfig(DEV, points=41), p)),
    "three_omega": (
        {},
        (DEV,),
        lambda st, p: run_three_omega(
            st, ThreeOmegaConfig(DEV, modes=("drive",), points=41, avg_tc=5.0), p
        ),
    ),
    "softening": (
        {},
        (DEV,),
        lambda st, p: run_softening(st, SofteningConfig(DEV, steps=3, points=41), p),
    ),
    "ringdown": (
        {},
        (DEV,),
        lambda st, p: run_ringdown(st, RingdownConfig(DEV, repeats=2, points=41), p),
    ),
    "track": ({}, (DEV,), lambda st, p: run_track(st, TrackConfig(DEV, duration_s=1.0), p)),
    "zero_rate": (
        {},
        (DEV,),
        lambda st, p: run_zero_rate(
            st, ZeroRateConfig(DEV, duration_s=2.0, poll_s=0.25, scheme="1w"), p
        ),
    ),
    "rate_table": (
        {"table": True},
        (DEV,),
        lambda st, p: run_rate_table(
            st, RateTableConfig(DEV, rates_dps=(0.0, 500.0, -500.0, 0.0), dwell_s=0.5), p
        ),
    ),
    "thermal": (  # the aged dies of Table 6.4, the config's q_state (as the CLI builds them)
        {"hotplate": True, "q_state": "aged"},
        PAIR,
        lambda st, p: run_thermal(st, ThermalConfig(devices=PAIR, temps_c=(22, 40)), p),
    ),
    "match_modes": (
        {},
        (DEV,),
        lambda st, p: run_match_modes(st, MatchModesConfig(DEV, max_iterations=2), p),
    ),
    "spectrum": (
        {"spectrum": True},
        (DEV,),
        lambda st, p: run_spectrum(st, SpectrumConfig(DEV), p),
    ),
}


def slip_input_range(station: SimulatedStation, after: str | None = None) -> list[str]:
    """Drop both inputs' range on the bench at the first append (to ``after`` if given)."""
    hit: list[str] = []

    def hook(event: Any) -> None:
        if event.kind == "close":
            station.run_subscribers.remove(hook)
        if event.kind == "append" and not hit and after in (None, event.name):
            hit.append(event.name)
            for i in (0, 1):
                station.bench.hf2.nodes.values[f"sigins/{i}/range"] = SLIP_RANGE_V

    station.run_subscribers.append(hook)
    return hit


def hf2_outputs_off(st: SimulatedStation) -> bool:
    v = st.bench.hf2.nodes.values
    return all(
        int(v[f"sigouts/{o}/on"]) == 0 and int(v[f"plls/{o}/enable"]) == 0 for o in (0, 1)
    ) and all(int(v[f"pids/{q}/enable"]) == 0 for q in range(4))


@pytest.mark.parametrize("name", list(CASES))
def test_an_input_overload_fails_the_procedure_naming_input_and_drive(
    name: str, tmp_path: Path
) -> None:
    options, dies, runner = CASES[name]
    st = simulated_station(
        list(dies),
        seed=1,
        table=options.get("table", False),
        hotplate=options.get("hotplate", False),
        spectrum=options.get("spectrum", False),
        q_state=options.get("q_state", "initial"),
    )
    hit = slip_input_range(st)
    path = tmp_path / f"{name}.h5"
    with pytest.raises(InstrumentError) as err:
        runner(st, path)
    assert hit, "the slip never happened"
    msg = str(err.value)
    assert err.value.command.startswith("sigins/")
    i = int(err.value.command.split("/")[1])
    assert f"HF2 input {i + 1} overloaded at " in msg and " Vpp drive" in msg
    assert f"status/flags/adcclip/{i} = 1" in msg
    rf = read_run(path)
    assert rf.status == "failed"
    assert "overloaded" in rf.abort_reason
    assert hf2_outputs_off(st)


def test_an_overload_during_a_rate_table_dwell_suspends_then_fails(tmp_path: Path) -> None:
    st = simulated_station([DEV], seed=1, table=True)
    hit = slip_input_range(st, after="rate_table")
    cfg = RateTableConfig(
        DEV, rates_dps=(0.0, 500.0, -500.0, 0.0), dwell_s=0.5, suspend_timeout_s=2.0
    )
    with pytest.raises(SuspendTimeout, match="HF2 input overload"):
        run_rate_table(st, cfg, tmp_path / "rt.h5")
    assert hit == ["rate_table"]
    rf = read_run(tmp_path / "rt.h5")
    assert rf.status == "failed"
    assert "status/flags/adcclip/0 = 1" in rf.abort_reason
    assert rf.data["rate_table"]["overload"][-1] == 1  # the clipped polls are flagged
    assert hf2_outputs_off(st)
