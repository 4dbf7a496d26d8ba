"""Run.write_table_rows: several table rows in one write, the same file as row by row."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.run import read_tree
from tests.toy_run import toy_run

ROWS: list[dict[str, Any]] = [
    {"t": 0.0, "f_hz": 24_000.5, "n": 1, "ok": True, "mode": "drive"},
    {"t": 1.0, "f_hz": 24_001.0, "n": 2, "ok": False, "mode": "sense"},
    {"t": 2.0, "f_hz": 24_001.5, "n": 3, "ok": True, "mode": "drive"},
]
UNITS = {"t": "s", "f_hz": "Hz"}


def _table(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    with h5py.File(path, "r") as f:
        grp = f["/entry/sim_truth/rate"]
        units = {c: grp[c].attrs.get("units") for c in grp}
        dtypes = {c: grp[c].dtype.kind for c in grp}
        return read_tree(grp), {"units": units, "dtypes": dtypes}


def test_rows_at_once_equal_rows_one_by_one(tmp_path: Path) -> None:
    one, batch = tmp_path / "one.nxs", tmp_path / "batch.nxs"
    with toy_run(one) as run:
        for row in ROWS:
            run.write_table("sim_truth/rate", row, units=UNITS)
    with toy_run(batch) as run:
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
    with toy_run(path) as run:
        run.write_table_rows("sim_truth/rate", ROWS[:1], units=UNITS)
        with pytest.raises(ValueError, match="columns"):
            run.write_table_rows("sim_truth/rate", [ROWS[1], {"t": 3.0}], units=UNITS)
        with pytest.raises(TypeError, match="cannot hold"):
            run.write_table_rows("sim_truth/rate", [ROWS[1], {**ROWS[2], "n": 2.5}])
    tree, _ = _table(path)
    assert tree["n"] == [1]


def _columns(rows: list[dict[str, Any]]) -> dict[str, list[Any]]:
    return {c: [r[c] for r in rows] for c in rows[0]}


def test_columns_at_once_equal_rows_one_by_one(tmp_path: Path) -> None:
    """Run.write_table_columns: the same table (values, dtypes, units) as the rows."""
    one, cols = tmp_path / "one.nxs", tmp_path / "cols.nxs"
    with toy_run(one) as run:
        for row in ROWS:
            run.write_table("sim_truth/rate", row, units=UNITS)
    with toy_run(cols) as run:
        run.write_table_columns("sim_truth/rate", _columns(ROWS[:1]), units=UNITS)
        arrays = {c: np.asarray(v) for c, v in _columns(ROWS[1:]).items()}
        run.write_table_columns("sim_truth/rate", arrays, units=UNITS)  # numpy columns
        run.write_table_columns("sim_truth/rate", {c: [] for c in ROWS[0]}, units=UNITS)
    assert _table(cols) == _table(one)
    tree, meta = _table(cols)
    assert tree["n"] == [1, 2, 3] and meta["dtypes"]["n"] == "i"
    assert tree["mode"] == ["drive", "sense", "drive"] and meta["dtypes"]["ok"] == "b"


def test_a_refused_column_writes_none_of_the_rows(tmp_path: Path) -> None:
    path = tmp_path / "c.nxs"
    with toy_run(path) as run:
        run.write_table_columns("sim_truth/rate", _columns(ROWS[:1]), units=UNITS)
        with pytest.raises(ValueError, match="columns"):  # a column missing
            run.write_table_columns("sim_truth/rate", {"t": [3.0]}, units=UNITS)
        with pytest.raises(ValueError, match="different lengths"):
            run.write_table_columns("sim_truth/rate", {**_columns(ROWS[1:]), "t": [3.0]})
        with pytest.raises(TypeError, match="cannot hold"):  # a float into the int column
            run.write_table_columns("sim_truth/rate", {**_columns(ROWS[1:]), "n": [2.5, 3.5]})
        with pytest.raises(TypeError, match="holds text"):
            run.write_table_columns("sim_truth/rate", {**_columns(ROWS[1:]), "mode": [1, 2]})
        with pytest.raises(TypeError, match="must hold"):
            run.write_table_columns("sim_truth/rate", {**_columns(ROWS[1:]), "t": [None, 1]})
        with pytest.raises(ValueError, match="1-D"):
            run.write_table_columns("sim_truth/rate", {**_columns(ROWS[1:]), "t": [[1.0, 2.0]]})
    tree, _ = _table(path)
    assert tree["n"] == [1] and tree["mode"] == ["drive"]
