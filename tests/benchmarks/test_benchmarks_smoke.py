"""Smoke test of the benchmark suite's pieces (seconds, not the suite itself)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from benchmarks import overhead, precision, throughput
from benchmarks.__main__ import Row, Suite
from labgyro.analysis import resonance_crb


def test_numerical_crb_matches_the_analytic_one() -> None:
    f = np.linspace(40_000.0, 40_200.0, 101)
    theta = np.array([40_100.0, 1850.0, 2e-4, -1e-4, 5e-3, 2e-3, 1e-6, -2e-6])
    f_ref = float(f.mean())
    ours = precision.numerical_crb(f, theta, f_ref, 4e-7)
    ref = resonance_crb(f, 40_100.0, 1850.0, 2e-4 - 1e-4j, 5e-3 + 2e-3j, 1e-6 - 2e-6j, 4e-7)
    assert math.isclose(ours[0], ref["f0_hz"], rel_tol=1e-6)
    assert math.isclose(ours[1], ref["q"], rel_tol=1e-6)


def test_required_wait_counts_settling_and_averaging() -> None:
    from procedures import SweepConfig

    cfg = SweepConfig("cantilever-1", points=21)
    need = overhead.required_wait_s(40_174.0, 1849.0, 21, cfg)
    tau = 1849.0 / (math.pi * 40_174.0)
    # 22 mechanical settles of tau ln(1000) and 21 averages of 10 tc (tc = tau / 4)
    assert math.isclose(need, 22 * tau * math.log(1000) + 21 * 10 * tau / 4, rel_tol=1e-9)


def test_logging_rate_runs_and_reports_ratios() -> None:
    t = throughput.logging_rate(lab_hours=0.005, repeats=1)
    assert t["rows"] == 18 * 1800
    assert t["product_sps"] > 0 and t["raw_sps"] > 0
    assert math.isclose(t["ratio"], t["product_sps"] / t["raw_sps"])


def test_results_table_is_written(tmp_path: Path) -> None:
    suite = Suite()
    suite.add(Row("1. x", "a figure", "1 s", "2 s", "0.50", "a | note"))
    out = tmp_path / "RESULTS.md"
    suite.write(12.0, out)
    text = out.read_text(encoding="utf-8")
    assert "| a figure | 1 s | 2 s | 0.50 | a / note |" in text
    assert "Total runtime of the suite: 12 s" in text
