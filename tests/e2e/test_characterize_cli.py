"""labgyro characterize on the simulated bench: steps, index, summary against the catalog."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from labgyro.run import read_run


def test_characterize_writes_one_file_per_step_and_a_summary(tmp_path: Path) -> None:
    out = tmp_path / "ch"
    proc = subprocess.run(
        [
            sys.executable, "-m", "labgyro.cli", "characterize", "--sim",
            "--device", "cantilever-1", "--steps", "three-omega", "ringdown", "zero-rate",
            "--zero-rate-s", "60", "--out", str(out), "--json", "--quiet",
        ],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["status"] == "completed"
    assert [s["step"] for s in res["steps"]] == ["three-omega", "ringdown", "zero-rate"]
    index = json.loads((out / "index.json").read_text())
    for s in index["steps"]:
        assert s["status"] == "completed"
        assert read_run(out / s["file"]).status == "completed"
    rows = {r["quantity"]: r for r in index["summary"]}
    # the simulated die is the catalog's die: its f0, Q and Cp come back
    assert abs(rows["f0 drive mode"]["relative_difference"]) < 1e-4
    assert abs(rows["Q drive mode"]["relative_difference"]) < 0.02
    assert abs(rows["port capacitance"]["relative_difference"]) < 0.01
    assert abs(rows["Q (ring-down)"]["relative_difference"]) < 0.02
    assert "sigma_min (Allan minimum)" in rows
    # every row states its kind and the thesis's conditions; simulator inputs say so
    assert all(r["kind"] in ("calibrated input", "prediction") for r in rows.values())
    assert rows["f0 drive mode"]["kind"] == "calibrated input" and rows["f0 drive mode"]["note"]
    assert rows["sigma_min (Allan minimum)"]["conditions"].startswith("§5.5")
    assert all(r["device"] == "cantilever-1" for r in rows.values())


def test_unknown_step_is_a_usage_error(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "labgyro.cli", "characterize", "--sim", "--device",
         "cantilever-1", "--steps", "bogus", "--out", str(tmp_path / "x")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr
    assert not (tmp_path / "x").exists()
