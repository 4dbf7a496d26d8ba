"""Smoke test of the benchmark suite's pieces (seconds, not the suite itself)."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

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


def test_resume_cost_runs_on_a_small_file() -> None:
    r = throughput.resume_cost(lab_minutes=0.2)
    assert r["rows"] == 12 * 1800 and r["file_mb"] > 0
    assert r["killed_cpu_s"] > 0 and r["closed_cpu_s"] > 0 and r["copy_wall_s"] > 0


def test_results_table_is_written(tmp_path: Path) -> None:
    suite = Suite()
    suite.add(Row("1. x", "a figure", "1 s", "2 s", "0.50", "a | note"))
    out = tmp_path / "RESULTS.md"
    suite.write(12.0, out)
    text = out.read_text(encoding="utf-8")
    assert "| a figure | 1 s | 2 s | 0.50 | a / note |" in text
    assert "Total runtime of the suite: 12 s" in text
    # each section says how long it took and the load it was measured at
    assert re.search(
        r"## 1\. x\n\nMeasured in \d+ s; 1-min load average [\d.]+–[\d.]+ on \d+ cores", text
    )


def test_startup_figures_are_ratios_to_a_bare_interpreter() -> None:
    from benchmarks import speed

    rows = speed.startup(repeats=1)
    assert [r["command"] for r in rows] == [
        "labgyro --version",
        "labgyro --help",
        "labgyro devices",
    ]
    for r in rows:
        assert r["rc"] == 0
        assert r["wall_s"] > 0 and r["bare_s"] > 0
        assert math.isclose(r["ratio"], r["wall_s"] / r["bare_s"])


def test_suite_time_is_read_from_the_suites_record(tmp_path: Path) -> None:
    import json

    from benchmarks import speed

    record = tmp_path / "suite.json"
    assert speed.suite_time(record) is None
    record.write_text(
        json.dumps(
            {
                "duration_s": 240.0,
                "tests": 1100,
                "failed": 0,
                "exitstatus": 0,
                "workers": 2,
                "cpus": 2,
                "finished": "2026-12-18 19:00 UTC",
            }
        )
    )
    assert speed.suite_time(record)["duration_s"] == 240.0  # type: ignore[index]
    speed_rows = speed.RUNS
    assert {r.settings for r in speed_rows} == {"default", "thesis-faithful"}
    from procedures import registered_procedures

    assert {s.name for s in registered_procedures()} <= {r.procedure for r in speed_rows}
    # the suite row alone (section 0 without its runs: the runs are the benchmark's, not a test's)
    from benchmarks.__main__ import _speed_suite

    suite = Suite()
    _speed_suite(suite, record)
    assert suite.rows[-1].value.startswith("240 s (4.0 min)")
    assert suite.rows[-1].ratio == "0.80"


def test_raw_toolkit_sweep_is_timed_against_a_real_hf2s_duration() -> None:
    """The row's anchor is the vendor's per-point rule on the sweeper's own record (settling
    + the longest of averaging samples and time constants), and the simulated sweep takes
    that long on the bench clock too (its first point's settling from the start aside)."""
    from benchmarks import _hf2_client

    rec = {"settling": np.array([0.01, 0.02]), "tc": np.array([1e-3, 4e-3])}
    # point 1: 5 samples at 1 kSa/s (5 ms) > 5 tc (5 ms)? equal; point 2: 5 tc = 20 ms
    got = _hf2_client.real_hf2_sweep_s(rec, 1000.0, avg_samples=5, avg_tc=5.0)
    assert math.isclose(got, 0.01 + 0.005 + 0.02 + 0.02, rel_tol=1e-12)
    fig = _hf2_client.raw_toolkit_sweep(_hf2_client.SPEED)
    assert fig["points"] == _hf2_client.SWEEP["points"]
    assert 0.0 < fig["lab_s"] - fig["hf2_s"] < 0.05 * fig["hf2_s"]


def test_zero_rate_recording_row_runs_its_child() -> None:
    """The zero-rate rows' child script runs (it once named a function it did not import, and
    the row printed the child's traceback as its figure)."""
    from benchmarks import zero_rate

    fig = zero_rate.recording("cantilever-1", 2.0)
    assert fig["lab_s"] > 10.0 and fig["n_samples"] > 0 and fig["file_mb"] > 0


def test_report_row_alone_gives_wall_and_cpu(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``python -m benchmarks.speed report FILE 1``: the report row of one run file, its
    wall and CPU time (the row of RESULTS.md, run alone)."""
    from benchmarks import speed
    from procedures import SweepConfig, run_sweep
    from sim_backend import simulated_station

    st = simulated_station(["cantilever-1"], seed=2)
    try:
        run_sweep(st, SweepConfig("cantilever-1", points=41, q_guess=300.0), tmp_path / "s.h5")
    finally:
        st.close()
    speed._main(["report", str(tmp_path / "s.h5"), "1"])
    line = capsys.readouterr().out.strip()
    assert line.startswith("labgyro report of one run file (s.h5, fresh process, best of 1): ")
    wall, cpu = (float(x.split(" s ")[0]) for x in line.split(": ", 1)[1].split(", ")[:2])
    assert line.endswith("exit 0") and cpu > 0 and wall > 0


def test_in_process_row_times_the_run_without_the_start_up(tmp_path: Path) -> None:
    """The one in-process mechanism: its child imports, calls every compiled kernel once
    (numba's load, reported as its own figure) and then times the command; the run itself
    loads no kernel (the warm-up had its types), so its CPU holds no numba load. Every row
    of RUNS and the 1 h zero-rate are run so; characterize's steps come from its index."""
    from benchmarks import speed

    row = speed.ProcedureRun("sweep", "default", ("--device", "cantilever-1"))  # the cheapest
    fig = speed.in_process_speed(row, tmp_path)
    assert fig["rc"] == 0 and fig["status"] == "completed"
    assert fig["lab_s"] > 30.0  # coarse search and fine sweep of the default sweep, lab clock
    assert 0.0 < fig["cpu_s"] < fig["lab_s"]
    assert fig["cpu_ratio"] == pytest.approx(fig["lab_s"] / fig["cpu_s"])
    assert fig["start_cpu_s"] > 0.0 and fig["numba_load_cpu_s"] > 0.0
    assert fig["numba_missed"] == []
    note = speed.in_process_note(fig)
    assert f"({fig['numba_load_cpu_s']:.2f} s CPU: every kernel called once" in note
    assert "WARNING" not in note
    assert "WARNING" in speed.in_process_note({**fig, "numba_missed": ["zi.k"]})
    assert speed.IN_PROCESS_RUNS[: len(speed.RUNS)] == speed.RUNS
    assert [r.args[-1] for r in speed.IN_PROCESS_RUNS[len(speed.RUNS) :]] == ["3600"]
    text = speed.steps_text(
        [{"step": "ringdown", "lab_time_s": 37.2, "cpu_time_s": 1.25}, {"step": "sweep"}]
    )
    assert text == "ringdown 37 s lab / 1.2 s CPU; sweep 0 s lab / CPU not recorded"


def test_in_process_rows_say_their_conditions(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Each in-process row of RESULTS.md: the command, lab s, CPU s, the ratio and a note
    with the start-up and numba's load it left out (a warning when the run loaded a kernel
    the warm-up missed); a failed child is a row saying so."""
    from benchmarks import speed
    from benchmarks.__main__ import _speed_in_process_runs

    row = speed.ProcedureRun("zero-rate", "default", ("--device", "c1"), "a note")
    fig = {"lab_s": 650.0, "cpu_s": 4.0, "wall_s": 4.2, "cpu_ratio": 162.5, "ratio": 154.8,
           "status": "completed", "steps": [], "start_cpu_s": 1.5, "numba_load_cpu_s": 0.35,
           "numba_missed": ["zi._fastkernel.run_kernel"]}  # fmt: skip
    monkeypatch.setattr(speed, "IN_PROCESS_RUNS", (row, row))
    answers = iter([fig, {"error": "boom", "rc": 4}])
    monkeypatch.setattr(speed, "in_process_speed", lambda run, out: next(answers))
    suite = Suite()
    _speed_in_process_runs(suite, False, tmp_path)
    first, failed = suite.rows
    assert first.figure == "in process: `labgyro run zero-rate --sim --device c1` (default)"
    assert first.value == "650 s lab in 4.00 s CPU, 4.20 s wall (status completed)"
    assert first.ratio == "162x CPU, 155x wall"
    assert first.notes.startswith("target >= 500x (streaming); labgyro.cli.main timed")
    assert "(1.50 s CPU: interpreter, imports)" in first.notes
    assert "(0.35 s CPU: every kernel called once, untimed)" in first.notes
    assert "WARNING" in first.notes and first.notes.endswith("; a note")
    assert failed.value == "error: boom"


def test_start_up_parts_are_imports_and_numba_load() -> None:
    """The start-up figure the whole commands' rows subtract: the imports and numba's load
    of the kernels, measured in a child as the in-process rows' child does."""
    from benchmarks import speed

    su = speed.start_up_cpu(repeats=1)
    assert su["imports_cpu_s"] > 0.0 and su["numba_load_cpu_s"] > 0.0
    assert su["total_cpu_s"] == pytest.approx(su["imports_cpu_s"] + su["numba_load_cpu_s"])


def test_fixed_cost_splits_a_runs_cpu_into_parts(tmp_path: Path) -> None:
    """``speed.fixed_cost``: the command's CPU in exclusive parts that add up to it."""
    from benchmarks import speed

    fig = speed.fixed_cost(speed.FIXED_COST_RUNS[0], tmp_path)  # the sweep, the cheapest
    assert fig["rc"] == 0 and fig["lab_s"] > 30.0
    parts = fig["parts"]
    assert set(parts) == {
        "station", "run_open", "results", "run_close", "truth", "simulation", "other",
    }  # fmt: skip
    assert all(v > 0.0 for v in parts.values()), parts
    assert sum(parts.values()) == pytest.approx(fig["cpu_s"])
    assert fig["fixed_s"] == pytest.approx(fig["cpu_s"] - parts["simulation"])
    assert "simulation" in speed.fixed_cost_text(fig)
    assert [r.procedure for r in speed.FIXED_COST_RUNS] == ["sweep", "ringdown", "spectrum"]


def test_a_childs_peak_memory_is_its_own_not_the_parents() -> None:
    """The memory rows' figure (``benchmarks._child.peak_rss_mb``) in a child started by a
    process holding a large array is the child's own peak: ``ru_maxrss`` carried the
    parent's resident size into every child, so every memory row once read the benchmark
    process's 1214 MB."""
    import json
    import subprocess
    import sys

    from benchmarks._child import peak_rss_mb

    held = np.ones(40_000_000)  # 320 MB, resident (written) while the child starts
    code = (
        "import json, resource; from benchmarks._child import peak_rss_mb; "
        "print(json.dumps([peak_rss_mb(), "
        "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0]))"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=root
    )
    child_mb, _maxrss_mb = json.loads(out.stdout)
    assert held.sum() == 40_000_000
    assert peak_rss_mb() > 320.0  # this process: the array is in its peak
    assert 1.0 < child_mb < 100.0  # the child: an interpreter and json, not the array


def test_report_rows_compile_the_checkouts_bytecode(tmp_path: Path) -> None:
    """``compile_bytecode`` writes a module's ``__pycache__`` copy, so that a report row's
    fresh processes do not compile an edited module again each (PYTHONDONTWRITEBYTECODE)."""
    import importlib.util

    from benchmarks import speed

    pkg = tmp_path / "labgyro"
    pkg.mkdir()
    (pkg / "m.py").write_text("X = 1\n", encoding="utf-8")
    (tmp_path / "drivers").mkdir()
    (tmp_path / "drivers" / "bad.py").write_text("def (:\n", encoding="utf-8")
    cached = Path(importlib.util.cache_from_source(str(pkg / "m.py")))
    assert not cached.exists()
    assert speed.compile_bytecode(tmp_path) == 1  # drivers/bad.py does not compile
    assert cached.is_file()


def test_a_short_in_process_row_is_the_median_of_three_children(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """A command of under SHORT_CPU_S is measured in three fresh children and reported by
    the median one, the spread in its note; a long one is measured once."""
    from benchmarks import speed
    from benchmarks.__main__ import _speed_in_process_runs

    row = speed.ProcedureRun("ringdown", "default", ("--device", "c1"))
    base = {"lab_s": 37.0, "wall_s": 0.3, "status": "completed", "steps": [],
            "start_cpu_s": 1.5, "numba_load_cpu_s": 0.35, "numba_missed": []}  # fmt: skip
    cpus = iter([0.27, 0.20, 0.23, 5.0])
    calls: list[float] = []
    dirs: list[Path] = []

    def fake(run: Any, out: Path) -> dict[str, Any]:
        cpu = next(cpus)
        calls.append(cpu)
        dirs.append(out)
        assert out.is_dir()
        return {**base, "cpu_s": cpu, "cpu_ratio": 37.0 / cpu, "ratio": 37.0 / 0.3}

    monkeypatch.setattr(speed, "in_process_speed", fake)
    monkeypatch.setattr(speed, "IN_PROCESS_RUNS", (row, row))
    suite = Suite()
    _speed_in_process_runs(suite, False, tmp_path)
    short, long = suite.rows
    assert calls == [0.27, 0.20, 0.23, 5.0]  # three children for the short one, one after
    assert len(set(dirs[:3])) == 3  # each child its own run file (no run file is refused)
    assert short.value.startswith("37 s lab in 0.23 s CPU")
    assert "the median of 3 children (a fresh one each; CPU 0.20–0.27 s: 137–185x)" in short.notes
    assert long.value.startswith("37 s lab in 5.00 s CPU") and "median" not in long.notes
