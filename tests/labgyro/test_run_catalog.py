"""The run catalog (``summarize_run``, ``find_runs``), the cross-die table and the exports.

Small run files are written with :class:`labgyro.run.Run` itself: two single-die runs and
one two-die run (results prefixed by the die id), plus a file that is not a run file.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pandas as pd
import pytest

from labgyro.core import SimClock
from labgyro.report import die_table, format_quantity, render_summary_html
from labgyro.run import (
    Field,
    NotARunFileError,
    Result,
    Run,
    export_run,
    find_runs,
    read_run,
    results_frame,
    run_dataset,
    summarize_run,
)


class Station:
    def snapshot(self) -> dict[str, Any]:
        return {"hf2li": {"serial": "dev1234"}}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


KEYS = {"ringdown": {"q": "", "f0_hz": "Hz"}, "thermal": {"tcf_ppm_per_c": "ppm/°C"}}


def _run(path: Path, procedure: str, settings: dict[str, Any], t0: float) -> Run:
    return Run(
        path,
        procedure=procedure,
        station=Station(),
        clock=SimClock(start_epoch=t0),
        sample={"id": settings.get("device", "two-dies")},
        settings=settings,
        program_version="0.1.0",
    )


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("campaign")
    for i, (die, q) in enumerate((("cantilever-1", 1850.0), ("crab-leg-2", 3010.0))):
        (root / die).mkdir()
        with _run(root / die / "ringdown.h5", "ringdown", {"device": die}, 1.7e9 + i) as run:
            s = run.create_data(
                "decay", [Field("time", "s"), Field("r", "V")], signal="r", axes=["time"]
            )
            s.append(time=np.arange(5.0), r=np.exp(-np.arange(5.0)))
            run.write_results(
                {"q": Result(q, "1", 7.7), "f0_hz": Result(40189.00171 - i * 1e4, "Hz", 0.0055)}
            )
    path = root / "thermal.h5"
    with _run(path, "thermal", {"devices": ["cantilever-1", "crab-leg-2"]}, 1.7e9 + 9) as run:
        run.write_results(
            {
                "cantilever-1_tcf_ppm_per_c": Result(-1.608, "ppm/°C", 0.024),
                "crab-leg-2_tcf_ppm_per_c": Result(-6.515, "ppm/°C", 0.05),
                "mode": Result("drive", None),
            }
        )
    with h5py.File(root / "not-a-run.h5", "w") as f:
        f["x"] = [1, 2]
    (root / "index.json").write_text("{}")
    return root


def test_summarize_run_reads_identity_results_and_key_results(folder: Path) -> None:
    s = summarize_run(folder / "cantilever-1" / "ringdown.h5", KEYS["ringdown"])
    assert s["procedure"] == "ringdown" and s["devices"] == ["cantilever-1"]
    assert s["status"] == "completed" and s["warnings"] == []
    assert s["results"]["q"] == {"value": 1850.0, "units": "1", "error": 7.7}
    assert list(s["key_results"]) == ["q", "f0_hz"]
    thermal = summarize_run(folder / "thermal.h5", lambda proc: KEYS[proc])
    assert thermal["devices"] == ["cantilever-1", "crab-leg-2"]
    assert set(thermal["key_results"]) == {"cantilever-1_tcf_ppm_per_c", "crab-leg-2_tcf_ppm_per_c"}


def test_summarize_run_refuses_folders_and_foreign_files(folder: Path) -> None:
    with pytest.raises(FileNotFoundError, match="a folder"):
        summarize_run(folder)
    with pytest.raises(NotARunFileError, match="no /entry"):
        summarize_run(folder / "not-a-run.h5")
    with pytest.raises(FileNotFoundError, match="a folder"):
        read_run(folder)


def test_find_runs_filters_and_reports_skipped_files(folder: Path) -> None:
    runs, skipped = find_runs(folder, key_results=lambda p: KEYS.get(p, {}))
    assert [Path(r["file"]).name for r in runs] == ["ringdown.h5", "ringdown.h5", "thermal.h5"]
    assert len(skipped) == 1 and "not-a-run.h5" in skipped[0]
    only, _ = find_runs(folder, device="crab-leg-2")
    assert [r["procedure"] for r in only] == ["ringdown", "thermal"]
    assert find_runs(folder, procedure="thermal")[0][0]["procedure"] == "thermal"
    assert find_runs(folder, status="aborted")[0] == []


def test_die_table_keeps_dies_apart_and_the_page_shows_them(folder: Path) -> None:
    runs, skipped = find_runs(folder, key_results=lambda p: KEYS.get(p, {}))
    table = die_table(runs)
    assert set(table.rows) == {"cantilever-1", "crab-leg-2"}
    assert table.rows["cantilever-1"]["thermal: tcf_ppm_per_c"]["value"] == -1.608
    assert table.rows["crab-leg-2"]["thermal: tcf_ppm_per_c"]["value"] == -6.515
    assert table.rows["crab-leg-2"]["ringdown: q"]["value"] == 3010.0
    html = render_summary_html(runs, "campaign", skipped)
    assert "-1.608 ± 0.024 ppm/°C" in html and "-6.51 ± 0.05 ppm/°C" in html
    assert "40189.002 ± 0.005 Hz" in html  # rounded to its uncertainty (PDG rule)
    assert "not-a-run.h5" in html


def test_format_quantity_rounds_to_the_uncertainty_and_prints_degree_units() -> None:
    assert format_quantity(40189.00171, "Hz", 0.0055) == "40189.002 ± 0.005 Hz"
    assert format_quantity(3.50002e-12, "F", 5.4e-17) == "3.50002 ± 0.00005 pF"
    assert format_quantity(18.95, "deg/sqrt(h)", 0.31) == "18.95 ± 0.31 °/√h"
    assert format_quantity(30.1, "deg/h", 0.98) == "30.1 ± 1.0 °/h"


def test_results_frame_and_dataset_carry_units_and_uncertainties(folder: Path) -> None:
    path = folder / "cantilever-1" / "ringdown.h5"
    frame = results_frame(path)
    assert frame.loc["q", "value"] == 1850.0 and frame.loc["q", "error"] == 7.7
    assert frame.loc["f0_hz", "units"] == "Hz" and frame.attrs["procedure"] == "ringdown"
    ds = run_dataset(path)
    assert float(ds["q"]) == 1850.0 and ds["q"].attrs["uncertainty"] == 7.7
    assert ds["f0_hz"].attrs["units"] == "Hz"
    assert ds["decay.r"].attrs["units"] == "V" and ds["decay.r"].size == 5
    text = json.loads(run_dataset(folder / "thermal.h5").attrs["text_results"])
    assert text == {"mode": "drive"}


@pytest.mark.parametrize("fmt", ["csv", "parquet", "netcdf"])
def test_export_round_trips_the_results_with_units(folder: Path, tmp_path: Path, fmt: str) -> None:
    path = folder / "thermal.h5"
    written = export_run(path, fmt, tmp_path / ("out.nc" if fmt == "netcdf" else "out"))
    truth = read_run(path).results
    if fmt == "netcdf":
        import xarray as xr

        with xr.open_dataset(written[0], engine="h5netcdf") as ds:
            for name in ("cantilever-1_tcf_ppm_per_c", "crab-leg-2_tcf_ppm_per_c"):
                assert float(ds[name]) == truth[name].value
                assert ds[name].attrs["units"] == truth[name].units
                assert ds[name].attrs["uncertainty"] == truth[name].error
        return
    results = written[0]
    back = pd.read_csv(results) if fmt == "csv" else pd.read_parquet(results)
    back = back.set_index("name")
    for name, res in truth.items():
        if isinstance(res.value, str):
            assert back.loc[name, "text"] == res.value and math.isnan(back.loc[name, "value"])
            continue
        assert back.loc[name, "value"] == res.value
        assert back.loc[name, "error"] == res.error
        assert back.loc[name, "units"] == res.units


def test_export_of_series_keeps_units_in_headers(folder: Path, tmp_path: Path) -> None:
    written = export_run(folder / "cantilever-1" / "ringdown.h5", "csv", tmp_path / "csv")
    decay = next(p for p in written if p.name == "decay.csv")
    assert decay.read_text().splitlines()[0] == "time [s],r [V]"
    with pytest.raises(ValueError, match="unknown export format"):
        export_run(folder / "thermal.h5", "xlsx", tmp_path / "x")


def test_a_stored_warnings_text_is_one_warning_per_line(tmp_path: Path) -> None:
    """``/entry/results/warnings`` holds one warning per line: the catalog (and the report's
    list) gives them one by one."""
    from labgyro.run import summarize_run

    path = tmp_path / "w.h5"
    with h5py.File(path, "w") as f:
        entry = f.create_group("entry")
        entry.attrs["NX_class"] = "NXentry"
        entry["procedure"] = "sweep"
        entry["status"] = "completed"
        entry.create_group("results")["warnings"] = "first: too short\nsecond: no scale factor\n"
    assert summarize_run(path)["warnings"] == ["first: too short", "second: no scale factor"]


def test_netcdf_export_ignores_a_dask_scheduler_left_configured(
    folder: Path, tmp_path: Path
) -> None:
    """A distributed scheduler left in dask's config by earlier code of the process (a closed
    client's) made xarray's write lock fail "no Client active"; the export writes its
    in-memory arrays itself."""
    import dask
    import xarray as xr

    with dask.config.set(scheduler="dask.distributed"):
        (written,) = export_run(folder / "thermal.h5", "netcdf", tmp_path / "t.nc")
    with xr.open_dataset(written, engine="h5netcdf") as ds:
        assert "cantilever-1_tcf_ppm_per_c" in ds.data_vars
