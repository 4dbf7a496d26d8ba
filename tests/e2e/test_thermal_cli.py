"""``labgyro run thermal`` on the simulated bench, as a user runs it."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from labgyro.run import read_run
from tests.e2e.inprocess import labgyro_in_process

#: ``labgyro ARGS`` through ``labgyro.cli.main`` in this process; the run that is SIGKILLed
#: runs as a process of its own.
labgyro = labgyro_in_process


def test_thermal_killed_then_resumed_json(tmp_path: Path) -> None:
    """Two dies, three plateaus with --settle; SIGKILL after the second plateau, then
    ``--resume`` finishes the run into the same file. Fine sweeps of 41 points (the default
    121 is the full protocol's, tests/procedures/test_thermal.py): the fits stay on the
    truth with the same margin (``POINTS`` there)."""
    out = tmp_path / "th.h5"
    args = ["run", "thermal", "--sim", "--device", "cantilever-1", "--device", "crab-leg-2"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "labgyro.cli", *args, "--temps", "22", "60,110", "--settle",
         "--points", "41", "--out", str(out)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if "plateau 2/3 (60 °C): cantilever-1 f0" in line:
            proc.send_signal(signal.SIGKILL)
            break
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "".join(seen)
    killed = read_run(out)
    assert killed.interrupted  # status still "running"
    from tests.h5_content import assert_kept, content

    before = content(out)  # what the killed run left, byte for byte

    done = labgyro(*args, "--resume", str(out), "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    res = json.loads(done.stdout)
    assert res["procedure"] == "thermal" and res["status"] == "completed"
    assert res["file"] == str(out) and res["resumed_from_plateau"] >= 1
    assert res["device"] == ["cantilever-1", "crab-leg-2"]
    assert res["plateaus_c"] == [22.0, 60.0, 110.0]
    assert res["lab_time_s"] > 0 and res["wall_time_s"] > 0  # its speed: benchmarks/
    for dev in ("cantilever-1", "crab-leg-2"):
        d = res["devices"][dev]
        for key in ("temp_c", "f0_hz", "f0_err_hz", "q", "q_err"):
            assert len(d[key]) == 3, key
        assert d["tcf_ppm_per_c"] < 0 and d["tcf_err_ppm_per_c"] > 0
        truth = res["sim_truth"][dev]
        # on the truth but for the 3w peak's predicted bias (the cantilever's x^2 capacitance
        # term, -37 Hz at 10 V pk; 0 on the comb)
        bias = d["drive_predicted_detection_bias_hz"]
        assert d["drive_scheme"] == "3w" and d["drive_vac_pk_v"] == 10.0
        assert all(
            abs(a - b - bias) < 0.2 + 0.05 * abs(bias)
            for a, b in zip(d["f0_hz"], truth["f0_hz"], strict=True)
        )
        assert truth["catalog_tcf_ppm_per_c"] < 0
    assert "%]" in done.stderr  # progress on stderr, JSON alone on stdout
    rf = read_run(out)
    assert rf.status == "completed" and len(rf.data["plateaus"]["f0_hz"]) == 6
    assert assert_kept(before, out) > 0 and rf.start_time == killed.start_time  # appended


def _main(monkeypatch: pytest.MonkeyPatch, *argv: str) -> int:
    """``labgyro.cli.main`` in this process (quick refusals)."""
    from labgyro import cli

    return cli.main(list(argv))


def test_thermal_refusals_exit_3_and_touch_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "no.h5"
    rc = _main(monkeypatch, "run", "thermal", "--sim", "--temps", "22", "130", "--out", str(out))
    err = capsys.readouterr().err
    assert rc == 3 and "130 °C outside 0..120 °C" in err and "nothing sent" in err
    assert not out.exists()
    rc = _main(monkeypatch, "run", "thermal", "--sim", "--temps", "22", "x", "--out", str(out))
    assert rc == 3 and "--temps: not a number" in capsys.readouterr().err
    rc = _main(monkeypatch, "run", "thermal", "--sim", "--resume", str(out))
    assert rc == 3 and "no such run file" in capsys.readouterr().err
    rc = _main(monkeypatch, "run", "thermal", "--sim", "--device", "nope-9", "--out", str(out))
    assert rc == 3 and "nope-9" in capsys.readouterr().err
