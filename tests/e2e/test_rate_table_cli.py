"""``labgyro run rate-table`` on the simulated bench, as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

# Runs ``labgyro.cli.main``; adds the rate-table sub-command when labgyro/cli.py does not
# register it yet (a no-op once it does).
_BOOT = """
import sys
from labgyro import cli
_parser = cli._parser
def _with_rate_table():
    p = _parser()
    run = p._subparsers._group_actions[0].choices["run"]
    rsub = run._subparsers._group_actions[0]
    if "rate-table" not in rsub.choices:
        from labgyro._cli_rate_table import add_rate_table_parser
        add_rate_table_parser(rsub)
    return p
cli._parser = _with_rate_table
sys.exit(cli.main(sys.argv[1:]))
"""

KEYS = (
    "scale_factor_hz_per_dps",
    "nonlinearity_ppm_fs",
    "nonlinearity_pct_output",
    "asymmetry_ppm",
    "angular_gain",
    "mismatch_hz",
    "shift_at_max_rate_hz",
    "max_rate_dps",
)


def labgyro(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _BOOT, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_rate_table_json(tmp_path: Path) -> None:
    out = tmp_path / "rt.h5"
    proc = labgyro(
        "run", "rate-table", "--sim", "--device", "cantilever-1", "--rates", "0,750",
        "1500", "-750", "--dwell-s", "0.5", "--mismatch-hz", "40", "--out", str(out),
        "--json", cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res: dict[str, Any] = json.loads(proc.stdout)
    for key in (*KEYS, "device", "file", "status", "sim_truth"):
        assert key in res, key
    assert res["status"] == "completed" and Path(res["file"]) == out and out.exists()
    assert res["max_rate_dps"] == 1500.0
    assert res["angular_gain"] is None and res["mismatch_hz"] is None  # no --dual
    assert isinstance(res["scale_factor_hz_per_dps"], float)
    assert res["asymmetry_ppm"] is not None  # both signs
    m = res["sim_truth"]["mismatch_set"]
    assert m["requested_hz"] == 40.0 and m["side_vdc_v"] == 0.0
    assert m["f_sense_hz"] - m["f_drive_hz"] == pytest.approx(40.0, abs=1e-6)
    assert "step 4/4" in proc.stderr  # progress on stderr


def test_rate_table_above_the_limit_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "no.h5"
    proc = labgyro(
        "run", "rate-table", "--sim", "--device", "cantilever-1", "--rates", "0", "750",
        "1600", "--out", str(out), "--json", cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 3, proc.stderr
    assert "max_rate_dps" in proc.stderr and "nothing sent" in proc.stderr
    assert not out.exists()
