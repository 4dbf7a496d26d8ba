"""A raw zhinst script (``tests/e2e/hf2_raw_script.py``) on the default simulated bench."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tests" / "e2e" / "hf2_raw_script.py"


def test_raw_zhinst_script_runs_to_its_end(tmp_path: Path) -> None:
    """The README's command line ``python tests/e2e/hf2_raw_script.py --speed 10``."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--speed", "10"],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    # poll() returned the 0.5 s buffered since subscribe plus its own 0.1 s (1x while held)
    assert abs(out["poll_s"] - 0.6) < 0.06
    assert out["sweep_points"] == 81
    assert abs(out["f_peak_hz"] - out["f_true_hz"]) < 25.0
    assert out["overload"] == 0
    assert len(out["saved"]) == 1 and (tmp_path / out["saved"][0]).is_file()
    assert out["sweep_lab_s"] > 1.0
