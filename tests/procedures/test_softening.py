"""Softening: resonance vs DC bias and a pull-in estimate that never pulls in."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from labgyro import InterlockError
from labgyro.run import results_json
from procedures import SofteningConfig, fit_softening, run_softening, softened_frequency_hz
from sim_backend import read_truth, read_truth_table, simulated_station


def test_softening_law_round_trip() -> None:
    v = np.linspace(2.0, 30.0, 7)
    f = softened_frequency_hz(v, 40189.0, 45.0)
    assert f[0] > f[-1] and softened_frequency_hz(45.0, 1.0, 45.0) < 1e-3  # f -> 0 at V_pi
    f0, _, vpi, _ = fit_softening(v, f, np.full(v.size, 1e-3), 40.0)
    assert f0 == pytest.approx(40189.0, abs=1e-6)
    assert vpi == pytest.approx(45.0, rel=1e-8)


def test_pull_in_estimate_on_cantilever_1(tmp_path: Path) -> None:
    st = simulated_station(["cantilever-1"], seed=4)
    applied: list[float] = []
    real = st.set_drive

    def spy(device_id: str, **kw: float) -> object:
        applied.append(abs(float(kw.get("vdc_v", 0.0))) + float(kw.get("vac_pk_v", 0.0)))
        return real(device_id, **kw)  # type: ignore[arg-type]

    st.set_drive = spy  # type: ignore[method-assign]
    out = run_softening(st, SofteningConfig("cantilever-1"), tmp_path / "s.h5")
    truth = read_truth(out.path, "cantilever-1")
    assert truth is not None
    bench_pull_in = truth["static_pull_in_v"]
    r = results_json(out.results)
    assert abs(r["pull_in_estimate_v"] / bench_pull_in - 1) < 0.10
    assert max(applied) <= 0.8 * bench_pull_in  # never past 80 % of the bench's pull-in
    # the bench's pull-in against the thesis ROM value (45.25 V): the simulated electrode
    # is calibrated to the measured 45.0 V, which is within 1 % of the ROM
    assert abs(bench_pull_in / 45.25 - 1) < 0.15
    f = np.array(out.f0_vs_vdc["f0_hz"])
    assert np.all(np.diff(f) < 0)  # softening
    at_steps = read_truth_table(out.path, "cantilever-1", "sweeps")  # each step's sweep
    assert at_steps is not None
    assert np.max(np.abs(f - at_steps["f0_hz"])) < 0.5
    assert len(out.f0_vs_vdc["vdc_v"]) == 6


def test_refused_above_the_station_margin(tmp_path: Path) -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    with pytest.raises(InterlockError):
        run_softening(st, SofteningConfig("cantilever-1", max_fraction=0.9), tmp_path / "s.h5")
    assert not (tmp_path / "s.h5").exists()


def test_a_comb_axis_reports_its_measured_shift_and_no_pull_in(tmp_path: Path) -> None:
    """crab-leg-2 drives with a comb (catalog): the ladder is measured, the resonance does not
    move with the bias, and the run reports no pull-in estimate, with a warning saying why."""
    from labgyro.run import read_run, results_json
    from procedures.blocks import warnings_list

    st = simulated_station(["crab-leg-2"], seed=4)
    out = run_softening(st, SofteningConfig("crab-leg-2", steps=4, points=81), tmp_path / "c.h5")
    r = results_json(out.results)
    r["warnings"] = warnings_list(r)
    assert np.isnan(r["pull_in_estimate_v"])
    shift, err = out.results["softening_hz_per_v2"].value, out.results["softening_hz_per_v2"].error
    assert err is not None
    assert 0 < err < 1e-3 and abs(shift) < 4 * err  # a plate of 15 V: -11 Hz/V² at the start
    assert r["f0_unbiased_hz"] == pytest.approx(17283.0, abs=5 * r["f0_unbiased_err_hz"] + 0.01)
    vdc_v = out.f0_vs_vdc["vdc_v"]
    assert len(vdc_v) == 4 and max(vdc_v) == pytest.approx(9.0)
    assert "comb" in r["warnings"][0] and "no pull-in" in r["warnings"][0]
    rf = read_run(out.path)
    assert rf.status == "completed" and "comb" in str(rf.results["warnings"].value)
    assert rf.sample["electrode_laws"]["bottom"] == "comb"
