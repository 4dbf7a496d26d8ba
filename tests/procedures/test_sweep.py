"""Resonance sweep on the simulated bench: accuracy against the simulator's truth, the run
file it leaves, and every exit path ending with the outputs off."""

from __future__ import annotations

from pathlib import Path

import h5py
import pytest

from labgyro import InterlockError
from labgyro.catalog import device
from labgyro.run import read_run, results_json
from labgyro.station import Station
from procedures import SweepConfig, analyze_sweep, run_sweep
from sim_backend import read_truth, simulated_station


@pytest.mark.parametrize("dev_id", ["cantilever-1", "crab-leg-2"])
def test_sweep_recovers_the_simulated_resonance(dev_id: str, tmp_path: Path) -> None:
    st = simulated_station([dev_id], seed=11)
    out = run_sweep(st, SweepConfig(dev_id), tmp_path / "s.h5")
    truth = read_truth(out.path, dev_id)
    assert truth is not None
    r = results_json(out.results)
    assert abs(r["f0_hz"] - truth["f0_hz"]) < 0.1
    assert abs(r["q"] / truth["q"] - 1) < 0.02
    assert abs(r["cp_f"] / truth["port_capacitance_f"] - 1) < 0.02
    # the uncertainties are honest: truth within 4 sigma
    # + 10 mHz: the crab leg at D = 3 % of the gap softens by ~7 mHz with amplitude (the
    # truth is the small-amplitude natural frequency)
    assert abs(r["f0_hz"] - truth["f0_hz"]) < 4 * r["f0_err_hz"] + 0.01
    assert abs(r["q"] - truth["q"]) < 4 * r["q_err"] + 0.5
    # the softened resonance is below the mechanical one (DC bias)
    assert truth["f0_hz"] < truth["f0_mechanical_hz"]


def test_run_file_layout_and_reanalysis(tmp_path: Path) -> None:
    path = tmp_path / "c1.h5"
    st = simulated_station(["cantilever-1"], seed=3)
    out = run_sweep(st, SweepConfig("cantilever-1", points=101), path)
    with h5py.File(path, "r") as f:
        assert f.attrs["default"] == "entry"
        entry = f["entry"]
        assert entry.attrs["NX_class"] == "NXentry"
        assert entry.attrs["default"] == "sweep"
        assert entry["status"][()].decode() == "completed"
        assert entry["procedure"][()].decode() == "sweep"
        data = entry["sweep"]
        assert data.attrs["NX_class"] == "NXdata"
        assert data.attrs["signal"] == "r"
        assert list(data.attrs["axes"]) == ["frequency"]
        for name in ("frequency", "r", "x", "y", "phase", "x_std", "y_std"):
            assert data[name].shape == (101,)
            assert data[name].attrs["units"]
        assert data["frequency"].attrs["units"] == "Hz"
        assert data["r"].attrs["units"] == "V"
        assert entry["coarse_sweep"]["frequency"].size > 100
        res = entry["results"]
        assert res["f0_hz"].attrs["units"] == "Hz"
        assert res["cp_f"].attrs["units"] == "F"
        assert res["f0_hz_error"][()] == pytest.approx(results_json(out.results)["f0_err_hz"])
        assert entry["sample"]["name"][()].decode() == "cantilever-1"
        snap = entry["instrument"]
        assert "hf2li" in snap and "hf2ta" in snap
        assert entry["safe_state"].attrs["all_safe"]
    rf = read_run(path)
    again = analyze_sweep(rf)
    for key in ("f0_hz", "f0_err_hz", "q", "q_err", "cp_f"):
        assert again[key] == pytest.approx(results_json(out.results)[key], rel=1e-9)


def test_interlock_refusal_touches_nothing(tmp_path: Path) -> None:
    st = simulated_station(["crab-leg-2"], seed=0)
    conn = st.bench.hf2_connection()
    conn.calls.clear()
    with pytest.raises(InterlockError):
        run_sweep(st, SweepConfig("crab-leg-2", vdc_v=14.0), tmp_path / "no.h5")
    assert not (tmp_path / "no.h5").exists()
    assert [c for c in conn.calls if c[0] in ("set", "syncSet")] == []


def _fail_mid_sweep(st: Station, exc: BaseException) -> None:
    real = st.hf2.sweep_multi

    def sweep(*args: object, **kwargs: object) -> object:
        nodes = st.bench.hf2.nodes.values
        assert nodes["sigouts/0/on"] == 1 and nodes["sigouts/0/offset"] != 0.0
        raise exc

    st.hf2.sweep_multi = sweep  # type: ignore[method-assign]
    del real


@pytest.mark.parametrize(
    ("exc", "status"), [(RuntimeError("link lost"), "failed"), (KeyboardInterrupt(), "aborted")]
)
def test_interrupted_run_leaves_outputs_off(
    exc: BaseException, status: str, tmp_path: Path
) -> None:
    path = tmp_path / "x.h5"
    st = simulated_station(["cantilever-1"], seed=0)
    _fail_mid_sweep(st, exc)
    with pytest.raises(type(exc)):
        run_sweep(st, SweepConfig("cantilever-1"), path)
    nodes = st.bench.hf2.nodes.values
    for o in (0, 1):
        assert nodes[f"sigouts/{o}/on"] == 0
        assert nodes[f"sigouts/{o}/offset"] == 0.0
        assert nodes[f"sigouts/{o}/amplitudes/{6 + o}"] == 0.0
    assert st.bench.truth("cantilever-1")["vdc_at_die_v"] == 0.0  # type: ignore[index]
    rf = read_run(path)
    assert rf.status == status
    assert rf.all_safe
    if status == "failed":
        assert "link lost" in rf.abort_reason


def test_aged_die_with_its_q_guess(tmp_path: Path) -> None:
    st = simulated_station(["crab-leg-2"], seed=5, q_state="aged")
    q_aged = device("crab-leg-2").mode("drive").q_aged
    out = run_sweep(st, SweepConfig("crab-leg-2", drive_vpp=0.1, q_guess=q_aged), tmp_path / "a.h5")
    truth = read_truth(out.path, "crab-leg-2")
    assert truth is not None
    assert abs(results_json(out.results)["f0_hz"] - truth["f0_hz"]) < 0.1
    assert abs(results_json(out.results)["q"] / truth["q"] - 1) < 0.02


def test_bad_settings_are_rejected_before_the_station_is_used() -> None:
    with pytest.raises(ValueError, match="points"):
        SweepConfig("cantilever-1", points=5)
    with pytest.raises(ValueError, match="drive_vpp"):
        SweepConfig("cantilever-1", drive_vpp=-1.0)
    with pytest.raises(ValueError, match="q_guess"):
        SweepConfig("cantilever-1", q_guess=0.0)
