"""``labgyro analyze FILE.h5`` re-derives the validity warnings the run wrote (issue 16).

Each file is made by the procedure on the simulated bench with short settings whose figures
are outside their validity (the linear drive on modes ~300 Hz apart: an even response; a
zero-rate record too short for its Allan minimum), then re-analysed by the command: the
re-derived ``warnings`` are those the run stored, and they are not empty.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from labgyro.run import read_run, results_json
from procedures import (
    RateTableConfig,
    ThermalConfig,
    ZeroRateConfig,
    run_rate_table,
    run_thermal,
    run_zero_rate,
    warnings_list,
)
from sim_backend import simulated_station
from tests.e2e.inprocess import labgyro_in_process

DEV = "cantilever-1"


def analyze(path: Path) -> dict[str, Any]:
    """``labgyro analyze PATH --json`` through ``labgyro.cli.main`` in this process."""
    proc = labgyro_in_process("analyze", str(path), "--json", cwd=path.parent)
    assert proc.returncode == 0, proc.stderr
    obj: dict[str, Any] = json.loads(proc.stdout)
    return obj


def test_rate_table_reanalysis_gives_the_runs_warnings(tmp_path: Path) -> None:
    st = simulated_station([DEV], seed=3, table=True)
    path = tmp_path / "rt.h5"
    cfg = RateTableConfig(DEV, rates_dps=(0.0, 750.0, 1500.0, -1500.0, 0.0), dwell_s=0.5)
    out = run_rate_table(st, cfg, path)
    stored = warnings_list(results_json(out.results))
    assert any("response not linear" in w for w in stored), stored
    res = analyze(path)
    assert res["warnings"] == stored
    assert res["stored_warnings"] == stored and res["warnings_as_stored"] is True


def test_zero_rate_reanalysis_gives_the_runs_warnings(tmp_path: Path) -> None:
    st = simulated_station([DEV], seed=3)
    path = tmp_path / "zr.h5"
    out = run_zero_rate(st, ZeroRateConfig(DEV, duration_s=40.0), path)
    stored = warnings_list(results_json(out.results))
    assert stored, "a 40 s record must warn (sigma_min at its edge, catalog scale factor)"
    res = analyze(path)
    assert res["warnings"] == stored
    assert res["warnings_as_stored"] is True


def test_thermal_reanalysis_gives_the_runs_warnings(tmp_path: Path) -> None:
    devs = ["cantilever-1", "crab-leg-2"]
    st = simulated_station(devs, seed=3, hotplate=True, q_state="aged")
    path = tmp_path / "th.h5"
    cfg = ThermalConfig(
        devices=tuple(devs), temps_c=(22.0, 50.0, 80.0, 110.0), dwell_s=60.0, points=41
    )
    run_thermal(st, cfg, path)
    stored = warnings_list({k: r.value for k, r in read_run(path).results.items()})
    assert stored, "f(T) is curved beyond the plateaus' errors: the TCF line must warn"
    res = analyze(path)
    assert res["stored_warnings"] == stored and res["warnings"] == stored
    assert res["warnings_as_stored"] is True
    # the per-die lack of fit of the TCF line is what the run flags (f(T) is curved)
    assert all(w.split(":")[0] in devs for w in stored)
