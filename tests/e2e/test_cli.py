"""The ``labgyro`` command on the simulated bench, as a user runs it.

The commands run through ``labgyro.cli.main`` in this process (:mod:`tests.e2e.inprocess`:
the same command line, exit code, stdout and stderr), except where the process is the point:
the installed ``labgyro`` entry point (:func:`test_the_installed_entry_point_runs`) and the
signals sent to a running command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.inprocess import labgyro_in_process as labgyro


def test_the_installed_entry_point_runs(tmp_path: Path) -> None:
    """The ``labgyro`` script pip installed (``[project.scripts]``) in a process of its own:
    its exit codes are those of ``main`` (0; 2 on a bad command line)."""
    script = Path(sys.executable).with_name("labgyro")
    assert script.exists(), f"no installed entry point beside {sys.executable}"
    ok = subprocess.run([str(script), "devices", "--json"], cwd=tmp_path, capture_output=True,
                        text=True, timeout=120)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert "cantilever-1" in [d["id"] for d in json.loads(ok.stdout)["devices"]]
    bad = subprocess.run([str(script), "devices", "--nope"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "--nope" in bad.stderr


def _json(proc: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    assert proc.returncode == 0, proc.stderr
    obj: dict[str, Any] = json.loads(proc.stdout)
    return obj


@pytest.mark.parametrize("dev_id", ["cantilever-1", "crab-leg-2"])
def test_run_sweep_json_and_analyze(dev_id: str, tmp_path: Path) -> None:
    out = tmp_path / f"{dev_id}.h5"
    res = _json(
        labgyro(
            "run",
            "sweep",
            "--sim",
            "--device",
            dev_id,
            "--seed",
            "7",
            "--out",
            str(out),
            "--json",
            cwd=tmp_path,
        )
    )
    for key in ("f0_hz", "f0_err_hz", "q", "q_err", "cp_f", "device", "file"):
        assert key in res
    assert res["device"] == dev_id
    assert Path(res["file"]) == out and out.exists()
    truth = res["sim_truth"]
    assert abs(res["f0_hz"] - truth["f0_hz"]) < 0.1
    assert abs(res["q"] / truth["q"] - 1) < 0.02
    again = _json(labgyro("analyze", str(out), "--json", cwd=tmp_path))
    assert again["status"] == "completed"
    for key in ("f0_hz", "f0_err_hz", "q", "q_err", "cp_f"):
        assert again[key] == pytest.approx(res[key], rel=1e-9)


def test_default_output_file_and_progress_on_stderr(tmp_path: Path) -> None:
    proc = labgyro("run", "sweep", "--sim", "--device", "cantilever-1", "--json", cwd=tmp_path)
    res = _json(proc)
    assert (tmp_path / res["file"]).exists()
    assert res["file"].startswith("runs/sweep-cantilever-1-")
    assert "%" in proc.stderr and "lab " in proc.stderr and "ETA" in proc.stderr
    quiet = labgyro(
        "run",
        "sweep",
        "--sim",
        "--device",
        "cantilever-1",
        "--quiet",
        "--out",
        "q.h5",
        cwd=tmp_path,
    )
    assert quiet.returncode == 0 and quiet.stderr == ""
    assert "f0_hz" in quiet.stdout


def test_devices_lists_the_catalog(tmp_path: Path) -> None:
    res = _json(labgyro("devices", "--json", cwd=tmp_path))
    ids = [d["id"] for d in res["devices"]]
    assert "cantilever-1" in ids and "crab-leg-2" in ids
    table = labgyro("devices", cwd=tmp_path)
    assert "40189" in table.stdout and "17283" in table.stdout


def test_refusals_are_clear_and_touch_nothing(tmp_path: Path) -> None:
    bad = labgyro("run", "sweep", "--sim", "--device", "nope", "--out", "n.h5", cwd=tmp_path)
    assert bad.returncode == 3
    assert "unknown device 'nope'" in bad.stderr and "cantilever-1" in bad.stderr
    hot = labgyro(
        "run",
        "sweep",
        "--sim",
        "--device",
        "crab-leg-2",
        "--vdc",
        "20",
        "--out",
        "h.h5",
        cwd=tmp_path,
    )
    assert hot.returncode == 3 and "exceeds its limit" in hot.stderr
    assert not (tmp_path / "n.h5").exists() and not (tmp_path / "h.h5").exists()
    (tmp_path / "bench.yaml").write_text("name: b\ninstruments: {hf2li: {host: 'http://x'}}\n")
    cfg = labgyro(
        "run",
        "sweep",
        "--station",
        "bench.yaml",
        "--device",
        "cantilever-1",
        "--out",
        "s.h5",
        cwd=tmp_path,
    )
    assert cfg.returncode == 3
    assert "bench.yaml" in cfg.stderr and "instruments.hf2li.host" in cfg.stderr
    usage = labgyro("run", "sweep", "--device", "cantilever-1", cwd=tmp_path)
    assert usage.returncode == 2


def test_existing_output_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "keep.h5").write_bytes(b"precious")
    proc = labgyro(
        "run", "sweep", "--sim", "--device", "cantilever-1", "--out", "keep.h5", cwd=tmp_path
    )
    assert proc.returncode == 3 and "exists" in proc.stderr
    assert (tmp_path / "keep.h5").read_bytes() == b"precious"


def test_file_opens_and_plots_in_an_independent_nexus_reader(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from nexusformat.nexus import nxload

    out = tmp_path / "c1.h5"
    _json(
        labgyro(
            "run",
            "sweep",
            "--sim",
            "--device",
            "cantilever-1",
            "--out",
            str(out),
            "--json",
            cwd=tmp_path,
        )
    )
    root = nxload(str(out))
    data = root.plottable_data
    assert data.nxpath == "/entry/sweep"
    assert data.nxsignal.nxname == "r"
    assert data.nxaxes[0].nxname == "frequency"
    assert data.nxsignal.attrs["units"] == "V"
    assert data.nxaxes[0].attrs["units"] == "Hz"
    data.plot()
    png = tmp_path / "default.png"
    plt.savefig(png)
    assert png.stat().st_size > 5000
    plt.close("all")


def test_analyze_reports_an_interrupted_run(tmp_path: Path) -> None:
    import h5py

    out = tmp_path / "c1.h5"
    _json(
        labgyro(
            "run",
            "sweep",
            "--sim",
            "--device",
            "cantilever-1",
            "--out",
            str(out),
            "--json",
            cwd=tmp_path,
        )
    )
    with h5py.File(out, "r+") as f:  # what a kill -9 leaves behind
        f["entry/status"][()] = "running"
    res = _json(labgyro("analyze", str(out), "--json", cwd=tmp_path))
    assert res["status"] == "interrupted"


def test_three_omega_json(tmp_path: Path) -> None:
    res = _json(
        labgyro(
            "run",
            "three-omega",
            "--sim",
            "--device",
            "cantilever-1",
            "--modes",
            "drive",
            "--out",
            "t.h5",
            "--json",
            cwd=tmp_path,
        )
    )
    d = res["drive"]
    for key in ("f0_hz", "f0_err_hz", "q", "q_err", "cp_f", "drive_vpp"):
        assert key in d
    truth = res["sim_truth"]["drive"]
    assert abs(d["f0_hz"] - truth["f0_hz"]) < 0.1
    assert abs(d["q"] / truth["q"] - 1) < 0.03
    assert abs(d["cp_f"] / truth["cp_f"] - 1) < 0.05
    assert "sense" not in res
    again = _json(labgyro("analyze", "t.h5", "--json", cwd=tmp_path))
    assert again["status"] == "completed" and again["procedure"] == "three-omega"
    for key in ("f0_hz", "f0_err_hz", "q", "cp_f"):
        assert again["drive"][key] == pytest.approx(d[key], rel=1e-9)


def test_softening_json(tmp_path: Path) -> None:
    res = _json(
        labgyro(
            "run",
            "softening",
            "--sim",
            "--device",
            "cantilever-1",
            "--steps",
            "4",
            "--out",
            "s.h5",
            "--json",
            cwd=tmp_path,
        )
    )
    assert abs(res["pull_in_estimate_v"] / res["sim_truth"]["static_pull_in_v"] - 1) < 0.1
    assert len(res["f0_vs_vdc"]["vdc_v"]) == 4
    assert max(res["f0_vs_vdc"]["vdc_v"]) <= 0.8 * res["sim_truth"]["static_pull_in_v"]
    again = _json(labgyro("analyze", "s.h5", "--json", cwd=tmp_path))
    assert again["pull_in_estimate_v"] == pytest.approx(res["pull_in_estimate_v"], rel=1e-9)


def test_devices_lists_every_thesis_die(tmp_path: Path) -> None:
    res = _json(labgyro("devices", "--json", cwd=tmp_path))
    ids = {d["id"] for d in res["devices"]}
    assert {
        "cantilever-1",
        "cantilever-3",
        "cantilever-4",
        "cantilever-6",
        "cantilever-13",
        "crab-leg-2",
    } <= ids


def test_ringdown_json(tmp_path: Path) -> None:
    res = _json(
        labgyro(
            "run",
            "ringdown",
            "--sim",
            "--device",
            "cantilever-1",
            "--out",
            "r.h5",
            "--json",
            cwd=tmp_path,
        )
    )
    for key in ("q", "q_err", "f0_hz", "tau_s", "q_sweep"):
        assert key in res
    assert abs(res["q"] / res["sim_truth"]["q"] - 1) < 0.02
    again = _json(labgyro("analyze", "r.h5", "--json", cwd=tmp_path))
    assert again["q"] == pytest.approx(res["q"], rel=1e-9)


@pytest.mark.parametrize(
    ("sig", "code", "status"), [("TERM", 143, "aborted"), ("INT", 130, "aborted")]
)
def test_signal_mid_run_leaves_a_safe_aborted_file(
    sig: str, code: int, status: str, tmp_path: Path
) -> None:
    import signal as _signal
    import time

    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "labgyro.cli",
            "run",
            "three-omega",
            "--sim",
            "--device",
            "crab-leg-2",
            "--out",
            "long.h5",
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a suite started in the background (nohup … &) hands its children SIGINT ignored,
        # which labgyro respects by design: give this one the default disposition back
        preexec_fn=lambda: _signal.signal(_signal.SIGINT, _signal.SIG_DFL),
    )
    deadline = time.time() + 60
    while not (tmp_path / "long.h5").exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # well inside the run (it takes ~10 s)
    proc.send_signal(getattr(_signal, f"SIG{sig}"))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "safe state" in err
    from labgyro.run import read_run

    rf = read_run(tmp_path / "long.h5")
    assert rf.status == status
    assert rf.all_safe and rf.safe_state


def test_track_json(tmp_path: Path) -> None:
    res = _json(
        labgyro(
            "run",
            "track",
            "--sim",
            "--device",
            "cantilever-1",
            "--duration-s",
            "0.5",
            "--out",
            "k.h5",
            "--json",
            cwd=tmp_path,
        )
    )
    for key in ("f_drive_hz", "locked", "lock_time_s", "pll_bandwidth_hz", "amplitude_v"):
        assert key in res
    assert res["locked"] is True
    assert (
        abs(res["f_drive_hz"] - res["sim_truth"]["f_drive_hz"]) < 0.01 + 3 * res["f_drive_err_hz"]
    )
