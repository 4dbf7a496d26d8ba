"""Single-port 3ω characterization on the simulated bench (issue 3's acceptance)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import pytest

from labgyro import InterlockError
from labgyro.catalog import device
from labgyro.run import read_run, results_json
from procedures import ThreeOmegaConfig, run_three_omega
from sim_backend import simulated_station


@pytest.fixture(scope="module", params=["cantilever-1", "crab-leg-2"])
def outcome(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    dev = request.param
    st = simulated_station([dev], seed=21)
    path = tmp_path_factory.mktemp(dev) / "3w.h5"
    return dev, st, run_three_omega(st, ThreeOmegaConfig(dev), path)


def test_frequencies_q_and_cp_match_the_catalog(outcome: Any) -> None:
    dev, _, out = outcome
    spec = device(dev)
    for mode in ("drive", "sense"):
        r = results_json(out.results, groups=(mode,))[mode]
        cat = spec.mode(mode)
        assert abs(r["f0_hz"] - cat.f0_hz) < 0.1, (mode, r["f0_hz"], cat.f0_hz)
        assert abs(r["q"] / cat.q_initial - 1) < 0.03
        assert abs(r["cp_f"] / spec.parasitic_capacitance_f - 1) < 0.05
        # the honest uncertainty covers the difference
        assert abs(r["f0_hz"] - cat.f0_hz) < 5 * r["f0_err_hz"] + 0.01


MODE_ELECTRODE = {"drive": "bottom", "sense": "side"}


def test_motion_stays_small_and_below_the_test_voltage(outcome: Any) -> None:
    dev, _, out = outcome
    spec = device(dev)
    for mode in ("drive", "sense"):
        r = results_json(out.results, groups=(mode,))[mode]
        assert 0.01 < r["motion_gap_fraction"] < 0.05
        # the catalog's test voltage would swing a high-Q die through its gap: never used
        assert r["drive_vpp"] < spec.test_drive_vpp
        if spec.electrode(MODE_ELECTRODE[mode]).is_comb:
            # a comb has no electrostatic spring: far below what a plate of the catalog's
            # 15 V would show, f0 (2/27) / V^2 per A^2 (5.7 Hz/V^2 on crab-leg-2)
            plate = spec.mode(mode).f0_hz * (2 / 27) / spec.pull_in_v**2
            assert abs(r["softening_hz_per_v2"]) < 0.02 * plate
        else:
            # the electrostatic spring of <V^2> is measured (it softens: negative)
            assert r["softening_hz_per_v2"] < 0


def test_run_file_has_both_modes_and_outputs_end_off(outcome: Any) -> None:
    _, st, out = outcome
    rf = read_run(out.path)
    assert rf.status == "completed" and rf.all_safe
    for mode in ("drive", "sense"):
        for kind in ("3w", "1w", "search"):
            d = rf.data[f"{mode}_{kind}"]
            assert d["frequency"].size > 20
            assert rf.units[f"{mode}_{kind}"]["frequency"] == "Hz"
        assert f"{mode}_f0_hz" in rf.results and rf.results[f"{mode}_f0_hz"].units == "Hz"
    with h5py.File(out.path, "r") as f:
        assert f["entry"].attrs["default"] == "drive_3w"
    nodes = st.bench.hf2.nodes.values
    assert nodes["sigouts/0/on"] == 0 and nodes["sigouts/1/on"] == 0


def test_interlock_refuses_a_drive_above_the_limit(tmp_path: Path) -> None:
    st = simulated_station(["crab-leg-2"], seed=0)
    conn = st.bench.hf2_connection()
    conn.calls.clear()
    with pytest.raises(InterlockError):
        run_three_omega(st, ThreeOmegaConfig("crab-leg-2", drive_vpp=30.0), tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()
    assert [c for c in conn.calls if c[0] in ("set", "syncSet")] == []


def test_sense_mode_needs_its_electrode_wired(tmp_path: Path) -> None:
    st = simulated_station(["cantilever-1", "crab-leg-2"], seed=0)  # no sidewall outputs left
    with pytest.raises(ValueError, match="sense mode needs its side electrode"):
        run_three_omega(st, ThreeOmegaConfig("cantilever-1"), tmp_path / "x.h5")
