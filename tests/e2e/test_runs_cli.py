"""``labgyro runs``, ``summary``, ``export``, ``report DIR``, ``analyze`` and ``allan`` on run
files, in this process (the same ``main`` as the command).

The zero-rate file is synthetic but shaped as the procedure writes it: raw samples at
irregular poll times (``/entry/zero_rate``), uniform block means (``/entry/blocks``), the
settings and results the re-analysis reads; its status is left ``running`` (a killed run).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.cli import main
from labgyro.core import SimClock
from labgyro.run import Field, Result, Run

SF_HZ_PER_DPS = 1.0 / 360.0


class Station:
    def snapshot(self) -> dict[str, Any]:
        return {"hf2li": {"serial": "dev1234"}}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


def _zero_rate(path: Path, *, close: bool) -> None:
    run = Run(
        path,
        procedure="zero-rate",
        station=Station(),
        clock=SimClock(start_epoch=1.7e9),
        sample={"id": "cantilever-1", "name": "cantilever-1"},
        settings={
            "device": "cantilever-1",
            "bandwidth_hz": 10.0,
            "scale_factor_used_hz_per_dps": SF_HZ_PER_DPS,
        },
        program_version="0.1.0",
    )
    rng = np.random.default_rng(7)
    n = 40_000
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))  # irregular polls, 1 ms on average
    f = 40_000.0 + 2e-3 * rng.standard_normal(n)
    run.__enter__()
    raw = run.create_data(
        "zero_rate",
        [Field("time", "s"), Field("frequency", "Hz")],
        signal="frequency",
        axes=["time"],
    )
    raw.append(time=t, frequency=f)
    k = np.floor(t / 0.01).astype(int)
    fb = np.bincount(k, weights=f) / np.maximum(np.bincount(k), 1)
    blk = run.create_data(
        "blocks", [Field("time", "s"), Field("frequency", "Hz")], signal="frequency", axes=["time"]
    )
    blk.append(time=0.01 * np.arange(fb.size), frequency=fb)
    run.write_results({"scale_factor_hz_per_dps": Result(SF_HZ_PER_DPS, "Hz/(deg/s)")})
    run.__exit__(None, None, None)
    if not close:  # as a killed run leaves it: status still "running"
        with h5py.File(path, "r+") as f:
            del f["entry/status"]
            f["entry/status"] = "running"


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    _zero_rate(root / "zero-rate-killed.h5", close=False)
    (root / "index.json").write_text("{}")
    return root


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict[str, Any]]:
    rc = main([*argv, "--json"])
    out = capsys.readouterr().out
    return rc, json.loads(out)


def test_analyze_a_killed_zero_rate_file(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out = _json(capsys, "analyze", str(folder / "zero-rate-killed.h5"))
    assert rc == 0 and out["status"] == "interrupted" and "data it holds" in out["note"]
    assert "/entry/blocks" in out["analysis_source"] and "1/PLL bandwidth" in out["analysis_source"]
    # white frequency noise of 2 mHz at 1 kHz: ARW = sigma/sqrt(rate) in deg/sqrt(h)
    arw = 2e-3 / SF_HZ_PER_DPS / np.sqrt(1000.0) * 60.0
    assert out["arw_deg_per_sqrt_h"] == pytest.approx(arw, rel=0.3)


def test_allan_reads_the_run_files_irregular_series(
    folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out = _json(
        capsys,
        "allan",
        str(folder / "zero-rate-killed.h5"),
        "--dataset",
        "/entry/zero_rate/frequency",
    )
    assert rc == 0
    assert "is not uniform" in out["rate_source"] and "uniform blocks" in out["rate_source"]
    assert out["scale_factor_source"] == "the run file's scale_factor_hz_per_dps result"


def test_runs_summary_export_and_folder_report(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out = _json(capsys, "runs", str(folder), "--status", "interrupted")
    assert rc == 0 and [r["procedure"] for r in out["runs"]] == ["zero-rate"]
    rc, out = _json(capsys, "runs", str(folder), "--procedure", "rate-table")
    assert rc == 0 and out["runs"] == []
    rc, out = _json(capsys, "summary", str(folder), "--out", str(tmp_path / "s.html"))
    assert rc == 0 and "cantilever-1" in out["dies"]
    assert "zero-rate-killed.h5" in (tmp_path / "s.html").read_text()
    rc, out = _json(
        capsys,
        "export",
        str(folder / "zero-rate-killed.h5"),
        "--format",
        "csv",
        "--out",
        str(tmp_path / "csv"),
    )
    assert rc == 0 and {Path(p).name for p in out["written"]} == {
        "results.csv",
        "zero_rate.csv",
        "blocks.csv",
    }
    rc = main(["report", str(folder / "index.json"), "--out", str(tmp_path / "rep"), "--dpi", "30"])
    assert rc == 0
    index = (tmp_path / "rep" / "index.html").read_text()
    assert "zero-rate-killed_report/zero-rate-killed.html" in index


def test_bad_inputs_are_refused_with_exit_3(tmp_path: Path) -> None:
    assert main(["runs", str(tmp_path / "missing")]) == 3
    assert main(["summary", str(tmp_path / "missing")]) == 3
    assert (
        main(
            [
                "export",
                str(tmp_path / "missing.h5"),
                "--format",
                "csv",
                "--out",
                str(tmp_path / "x"),
            ]
        )
        == 3
    )
    with pytest.raises(SystemExit) as exc:  # no prefix abbreviations of options
        main(["export", str(tmp_path / "x.h5"), "--form", "csv", "--out", "x"])
    assert exc.value.code == 2


def test_mistyped_options_choices_and_devices_get_a_suggestion(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "sweep", "--sim", "--device", "cantilever-1", "--pionts", "3"])
    assert exc.value.code == 2 and "did you mean --points?" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["reprot", "x.h5"])
    assert "did you mean 'report'?" in capsys.readouterr().err
    assert main(["run", "sweep", "--sim", "--device", "cantilever1"]) == 3
    assert "did you mean 'cantilever-1'?" in capsys.readouterr().err


def test_summary_of_a_glob_reads_the_files_on_dask(
    folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A glob with ``--workers 2``: each file one task on a LocalCluster, the same table as
    the folder read in process; a file that is not a run file is skipped with its reason."""
    import shutil

    batch = tmp_path / "batch"
    batch.mkdir()
    shutil.copy(folder / "zero-rate-killed.h5", batch / "a.h5")
    shutil.copy(folder / "zero-rate-killed.h5", batch / "b.h5")
    (batch / "junk.h5").write_bytes(b"not HDF5 at all")
    rc, local = _json(capsys, "summary", str(batch))
    assert rc == 0 and local["counts"] == {"files": 3, "runs": 2, "skipped": 1}
    html = tmp_path / "batch.html"
    import dask as dask_module

    scheduler_before = dask_module.config.get("scheduler", None)
    rc, dask = _json(capsys, "summary", str(batch / "*.h5"), "--workers", "2", "--out", str(html))
    assert rc == 0, dask
    assert dask["counts"] == local["counts"]
    assert dask["dies"] == local["dies"] and "cantilever-1" in dask["dies"]
    assert [r["file"] for r in dask["runs"]] == [r["file"] for r in local["runs"]]
    assert dask["runs"] == local["runs"]
    (skipped,) = dask["skipped"]
    assert skipped.startswith(str(batch / "junk.h5")) and "not" in skipped
    assert "a.h5" in html.read_text() and "b.h5" in html.read_text()
    # the batch's client was not left as the process's default scheduler (xarray's netCDF
    # export failed after it: "Requested dask.distributed scheduler but no Client active"):
    # the process's scheduler setting is what it was, and where that was dask's own, dask
    # still computes here. (Compared with its value before: a test that ran earlier in the
    # same xdist worker can leave the setting behind, which is not this batch's doing.)
    import dask.array as da

    assert dask_module.config.get("scheduler", None) == scheduler_before
    if scheduler_before is None:
        assert float(da.ones(4, chunks=2).sum().compute()) == 4.0
    assert main(["summary", str(tmp_path / "nothing-*.h5"), "--workers", "2"]) == 3
    assert main(["summary", str(batch), "--workers", "0"]) == 3
