"""``labgyro run rate-table`` on the simulated bench, as a user runs it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from sim_backend import simulated_station
from tests.e2e.inprocess import labgyro_in_process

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


#: ``labgyro ARGS`` through ``labgyro.cli.main`` in this process (no process boundary is
#: the point of these tests; the SIGKILL one runs its command as a process of its own).
labgyro = labgyro_in_process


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


def _err(res: dict[str, Any], key: str) -> float:
    """The 1-sigma error the JSON gives with ``key`` (``plain_results`` naming)."""
    name = key.removesuffix("_hz") + "_err_hz" if key.endswith("_hz") else key + "_err"
    return float(res[name])


def test_rate_table_killed_then_resumed_agrees_with_an_uninterrupted_run(tmp_path: Path) -> None:
    """Dual mode, seven steps: SIGKILL while step 4 runs, ``--resume`` finishes into the same
    file; scale factors and split agree with an uninterrupted run of the same settings and
    seed within 3 sigma, and the file holds every step once."""
    import signal

    from labgyro.run import read_run

    rates = "0,750,1500,0,-750,-1500,0"
    args = ["run", "rate-table", "--sim", "--device", "cantilever-1", "--rates", rates,
            "--dwell-s", "0.5", "--dual", "--seed", "3"]  # fmt: skip
    whole = labgyro(*args, "--out", str(tmp_path / "whole.h5"), "--json", cwd=tmp_path)
    assert whole.returncode == 0, whole.stderr
    ref = json.loads(whole.stdout)

    out = tmp_path / "rt.h5"
    proc = subprocess.Popen(
        [sys.executable, "-m", "labgyro.cli", *args, "--out", str(out)],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if "step 4/7" in line:
            proc.send_signal(signal.SIGKILL)
            break
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "".join(seen)
    killed = read_run(out)
    assert killed.interrupted and len(killed.data["steps"]["rate"]) >= 3
    from tests.h5_content import assert_kept, content

    before = content(out)  # what the killed run left, byte for byte

    done = labgyro("run", "rate-table", "--sim", "--seed", "3", "--resume", str(out), "--json",
                   cwd=tmp_path)  # fmt: skip
    assert done.returncode == 0, done.stderr
    res = json.loads(done.stdout)
    assert res["status"] == "completed" and res["file"] == str(out)
    assert res["device"] == "cantilever-1" and res["rates_dps"] == ref["rates_dps"]
    assert res["resumed_from_step"] == len(killed.data["steps"]["rate"])
    assert f"resuming at step {res['resumed_from_step'] + 1}/7" in done.stderr
    for key in (
        "scale_factor_hz_per_dps",
        "scale_factor_sense_hz_per_dps",
        "split_scale_factor_hz_per_dps",
        "mismatch_hz",
        "angular_gain",
    ):
        sigma = math.hypot(_err(res, key), _err(ref, key))
        assert abs(res[key] - ref[key]) <= 3 * sigma, (key, res[key], ref[key], sigma)
    rf = read_run(out)
    assert rf.status == "completed" and rf.settings["resumed_from_step"] >= 3
    steps = rf.data["steps"]
    assert steps["rate"].tolist() == ref["rates_dps"]  # every step once, in order
    assert np.all(np.diff(steps["t_start"]) > 0)
    samples = rf.data["rate_table"]
    assert np.array_equal(np.unique(samples["step"]), np.arange(7))
    assert np.all(np.diff(samples["time"]) > 0)
    assert not Path(str(out) + ".orig").exists()
    # appended, never rewritten (issue 21): the killed session's steps (t_start, t_end),
    # samples and table polls with their time axes, sweeps, start_time: the same bytes
    assert assert_kept(before, out) > 1000 and rf.start_time == killed.start_time
    n = len(killed.data["steps"]["t_end"])
    np.testing.assert_array_equal(steps["t_end"][:n], killed.data["steps"]["t_end"])


def _main(monkeypatch: pytest.MonkeyPatch, *argv: str) -> int:
    """``labgyro.cli.main`` in this process (quick refusals)."""
    from labgyro import cli

    return cli.main(list(argv))


def test_resume_refusals_exit_3(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from labgyro.run import Run

    missing = tmp_path / "none.h5"
    assert _main(monkeypatch, "run", "rate-table", "--sim", "--resume", str(missing)) == 3
    assert "no such run file" in capsys.readouterr().err
    rc = _main(monkeypatch, "run", "rate-table", "--sim", "--rates", "0", "500", "1000")
    assert rc == 3 and "--device: required (or --resume)" in capsys.readouterr().err
    other = tmp_path / "other.h5"
    st = simulated_station(["cantilever-1"], seed=0)
    with Run(other, procedure="sweep", station=st, clock=st.clock, sample={}, settings={},
             program_version="0", handle_sigint=False):  # fmt: skip
        pass
    st.bench.close()
    assert _main(monkeypatch, "run", "rate-table", "--sim", "--resume", str(other)) == 3
    assert "is a 'sweep' run" in capsys.readouterr().err


def test_rate_table_circular_drive_on_matched_modes(tmp_path: Path) -> None:
    """The issue's matched-mode command: --mismatch-hz 0 --drive circular (the simulated
    HF2 gets the MF option): per-mode shift k·Ω/360 = 4.17 Hz at 1500 °/s, angular gain 1."""
    out = tmp_path / "circ.h5"
    proc = labgyro(
        "run", "rate-table", "--sim", "--device", "cantilever-1", "--rates", "0", "1500",
        "-1500", "--dwell-s", "1", "--mismatch-hz", "0", "--drive", "circular",
        "--out", str(out), "--json", "--quiet", cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res: dict[str, Any] = json.loads(proc.stdout)
    for key in (*KEYS, "circular_side_vpk", "circular_balance_rel_err"):
        assert key in res, key
    assert res["status"] == "completed" and res["drive"] == "circular"
    assert res["shift_at_max_rate_hz"] == pytest.approx(1500 / 360, rel=0.01)
    assert res["angular_gain"] == pytest.approx(1.0, rel=0.01)
    assert res["mismatch_hz"] is None  # one orbit: no split model
    m = res["sim_truth"]["mismatch_set"]
    assert m["requested_hz"] == 0.0 and m["bottom_vdc_v"] == pytest.approx(0.8 / math.sqrt(2))
    assert abs(m["f_sense_hz"] - m["f_drive_hz"]) < 1e-6
    # the mismatch was set at the simulator's balance; the procedure measured its own
    assert res["circular_side_vpk"] == pytest.approx(m["side_vdc_v"] * math.sqrt(2), rel=2e-3)


def test_rate_table_circular_without_matched_modes_exits_with_the_reason(tmp_path: Path) -> None:
    proc = labgyro(
        "run", "rate-table", "--sim", "--device", "cantilever-1", "--rates", "0", "500",
        "1000", "--drive", "circular", "--out", str(tmp_path / "c.h5"), "--json", "--quiet",
        cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode != 0
    assert "circular orbit needs matched modes" in proc.stderr
