"""Ring-down Q on the simulated bench, and the envelope fit on synthetic decays."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labgyro.analysis import fit_ringdown
from labgyro.catalog import device
from labgyro.run import read_run, results_json
from procedures import RingdownConfig, analyze_ringdown, run_ringdown
from sim_backend import simulated_station


def test_envelope_fit_recovers_tau_and_offset() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(0, 0.06, 1 / 5000.0)
    tau, df = 0.0147, 3.2
    taus = []
    for _ in range(50):
        noise = 2e-6 * (rng.standard_normal(t.size) + 1j * rng.standard_normal(t.size))
        z = 1e-3 * np.exp((-1 / tau + 2j * math.pi * df) * t + 0.4j) + noise
        fit = fit_ringdown(t, z, 40000.0)
        taus.append(fit.tau_s)
        assert fit.freq_offset_hz == pytest.approx(df, abs=0.05)
    taus_a = np.array(taus)
    assert abs(taus_a.mean() / tau - 1) < 3 * taus_a.std() / math.sqrt(taus_a.size) / tau + 1e-4
    # the reported error matches the scatter within 30 %
    assert fit.tau_err_s == pytest.approx(taus_a.std(), rel=0.3)
    with pytest.raises(ValueError, match="no decay"):
        fit_ringdown(t, np.exp(t / tau) + 0j, 40000.0)


@pytest.mark.parametrize("dev", ["cantilever-1", "crab-leg-2"])
def test_ringdown_q_matches_catalog_and_sweep(dev: str, tmp_path: Path) -> None:
    st = simulated_station([dev], seed=4)
    out = run_ringdown(st, RingdownConfig(dev), tmp_path / "rd.h5")
    r = results_json(out.results)
    q_cat = device(dev).mode("drive").q_initial
    assert abs(r["q"] / q_cat - 1) < 0.02
    assert abs(r["q"] / r["q_sweep"] - 1) < 0.02
    assert r["tau_s"] == pytest.approx(r["q"] / (math.pi * r["f0_hz"]), rel=1e-6)
    again = analyze_ringdown(read_run(tmp_path / "rd.h5"))
    assert again["q"] == pytest.approx(r["q"], rel=1e-9)
    nodes = st.bench.hf2.nodes.values
    assert nodes["sigouts/0/on"] == 0
