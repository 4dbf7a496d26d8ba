"""One result shape: every procedure's in-process ``outcome.results`` is the file's.

For every registered procedure, a short simulated run in this process: its outcome's
``results`` are :class:`labgyro.run.Result` objects, and equal, key by key (value, units,
error), to what :func:`labgyro.run.read_run` reads back from the file the run wrote. A
scientist's script then reads ``outcome.results["f0_hz"].value / .error / .units`` the same
way from a live run and from a file.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from labgyro.run import Result, read_run
from procedures import get_procedure, registered_procedures
from sim_backend import simulated_station

DIE = "cantilever-1"
PAIR = ("cantilever-1", "crab-leg-2")

#: Each procedure's short run: config settings (seconds of CPU each).
SETTINGS: dict[str, dict[str, Any]] = {
    "sweep": {"points": 61, "q_guess": 300.0},
    "three-omega": {"modes": ("drive", "sense"), "points": 41, "q_guess": 300.0},
    "softening": {"steps": 3, "points": 41, "q_guess": 300.0},
    "ringdown": {"q_guess": 300.0, "points": 41},
    "track": {"duration_s": 0.5},
    "rate-table": {"rates_dps": (0.0, 1500.0, 0.0, -1500.0, 0.0), "dwell_s": 1.0},
    "thermal": {"temps_c": (22.0, 60.0, 100.0), "dwell_s": 0.0, "points": 41,
                "cool_down": False},
    "zero-rate": {"duration_s": 30.0},
    "spectrum": {},
    "match-modes": {},
}  # fmt: skip


def test_every_registered_procedure_has_a_short_run_here() -> None:
    assert set(SETTINGS) == {s.name for s in registered_procedures()}


def _same(a: Result, b: Result) -> bool:
    """Equal results (a NaN value equals a NaN value)."""

    def eq(x: object, y: object) -> bool:
        if isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            return True
        return type(x) is type(y) and x == y

    return eq(a.value, b.value) and a.units == b.units and eq(a.error, b.error)


@pytest.mark.parametrize("procedure", list(SETTINGS))
def test_outcome_results_are_the_files_results(procedure: str, tmp_path: Path) -> None:
    spec = get_procedure(procedure)
    devices = PAIR if procedure == "thermal" else (DIE,)
    if procedure == "thermal":
        cfg = spec.config(devices=devices, **SETTINGS[procedure])
    else:
        cfg = spec.config_for(DIE, **SETTINGS[procedure])
    # the dies in the state the config names, as `labgyro run thermal --sim` builds them
    # (thermal: the aged dies of Table 6.4; an initial die would be located at its Q of
    # thousands, a sweep that costs seconds of CPU and tests nothing more here)
    q_state = getattr(cfg, "q_state", "initial")
    station = simulated_station(
        list(devices),
        seed=3,
        q_state=q_state,
        table="table" in spec.instruments,
        hotplate="plate" in spec.instruments,
        spectrum="spectrum" in spec.instruments,
    )
    out = tmp_path / f"{procedure}.h5"
    try:
        outcome = spec.run(station, cfg, out)
    finally:
        station.close()
    live = outcome.results
    stored = read_run(out).results
    assert live, procedure
    assert all(type(r) is Result for r in live.values()), procedure
    assert sorted(live) == sorted(stored)
    for name, r in stored.items():
        assert _same(live[name], r), (name, live[name], r)
    assert any(r.units for r in live.values())
    # the JSON the command line prints is the one conversion of these same results
    plain = spec.plain_results(outcome, devices[0])
    if spec.results_of is None:
        for name, r in live.items():
            group = next((g for g in spec.result_groups if name.startswith(f"{g}_")), None)
            shown, key = (plain[group], name[len(group) + 1 :]) if group else (plain, name)
            assert _same(Result(shown[key], r.units, r.error), r), name
