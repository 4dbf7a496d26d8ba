"""Run.write_table_rows: several table rows in one write, the same file as row by row."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.core import SimClock
from labgyro.run import Run, read_tree

ROWS: list[dict[str, Any]] = [
    {"t": 0.0, "f_hz": 24_000.5, "n": 1, "ok": True, "mode": "drive"},
    {"t": 1.0, "f_hz": 24_001.0, "n": 2, "ok": False, "mode": "sense"},
    {"t": 2.0, "f_hz": 24_001.5, "n": 3, "ok": True, "mode": "drive"},
]
UNITS = {"t": "s", "f_hz": "Hz"}


class _Station:
    def snapshot(self) -> dict[str, Any]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        return {}


def _run(path: Path) -> Run:
    return Run(
        path,
        procedure="toy",
        station=_Station(),
        clock=SimClock(start_epoch=1_700_000_000.0),
        sample={"name": "G7"},
        settings={},
        program_version="0.1.0",
    )


def _table(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    with h5py.File(path, "r") as f:
        grp = f["/entry/sim_truth/rate"]
        units = {c: grp[c].attrs.get("units") for c in grp}
        dtypes = {c: grp[c].dtype.kind for c in grp}
        return read_tree(grp), {"units": units, "dtypes": dtypes}


def test_rows_at_once_equal_rows_one_by_one(tmp_path: Path) -> None:
    one, batch = tmp_path / "one.nxs", tmp_path / "batch.nxs"
    with _run(one) as run:
        for row in ROWS:
            run.write_table("sim_truth/rate", row, units=UNITS)
    with _run(batch) as run:
        run.write_table_rows("sim_truth/rate", ROWS[:1], units=UNITS)  # creates the table
        run.write_table_rows("sim_truth/rate", ROWS[1:], units=UNITS)  # appends two at once
        run.write_table_rows("sim_truth/rate", [], units=UNITS)  # nothing to do
    assert _table(batch) == _table(one)
    tree, meta = _table(batch)
    assert tree["mode"] == ["drive", "sense", "drive"]
    np.testing.assert_allclose(tree["f_hz"], [24_000.5, 24_001.0, 24_001.5])
    assert meta["units"]["f_hz"] == "Hz" and meta["dtypes"]["ok"] == "b"


def test_a_refused_row_writes_none_of_the_batch(tmp_path: Path) -> None:
    path = tmp_path / "r.nxs"
    with _run(path) as run:
        run.write_table_rows("sim_truth/rate", ROWS[:1], units=UNITS)
        with pytest.raises(ValueError, match="columns"):
            run.write_table_rows("sim_truth/rate", [ROWS[1], {"t": 3.0}], units=UNITS)
        with pytest.raises(TypeError, match="cannot hold"):
            run.write_table_rows("sim_truth/rate", [ROWS[1], {**ROWS[2], "n": 2.5}])
    tree, _ = _table(path)
    assert tree["n"] == [1]
