"""Run.write_table_matrix: a table of numbers as ONE 2-D dataset, read back as the column
table's readers read a group of columns; a path that holds a column table (a file written
before) is appended to as columns."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.run import is_table_matrix, read_table_any, read_table_matrix
from labgyro.run._append import last_time_s
from labgyro.run._matrix import append_table_matrix
from tests.toy_run import toy_run

COLUMNS = ("f_hz", "q", "contact", "time_s")
UNITS = {"f_hz": "Hz", "q": "1", "time_s": "s"}
ROWS = [(40_000.5, 2000.0, 0.0, 1.0), (40_000.25, 1999.0, 1.0, 2.5), (math.nan, 3.0, 0.0, 4.0)]


def _expected() -> dict[str, np.ndarray]:
    cols = list(zip(*ROWS, strict=True))
    return {
        "f_hz": np.array(cols[0]),
        "q": np.array(cols[1]),
        "contact": np.array(cols[2], dtype=bool),
        "time_s": np.array(cols[3]),
    }


def _assert_tables_equal(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    assert sorted(got) == sorted(want)
    for col, values in want.items():
        assert got[col].dtype == values.dtype, col
        np.testing.assert_array_equal(got[col], values, err_msg=col)


def test_a_matrix_table_is_one_dataset_with_its_columns_units_and_dtypes(tmp_path: Path) -> None:
    out = tmp_path / "m.h5"
    with toy_run(out) as run:
        for rows in (ROWS[:1], ROWS[1:], np.empty((0, 4))):  # two calls, then no rows
            run.write_table_matrix("sim_truth/die-1/probe", COLUMNS, rows, UNITS, {"contact"})
    with h5py.File(out, "r") as f:
        assert f["entry/sim_truth"].attrs["NX_class"] == "NXcollection"
        assert f["entry/sim_truth/die-1"].attrs["NX_class"] == "NXcollection"
        ds = f["entry/sim_truth/die-1/probe"]
        assert isinstance(ds, h5py.Dataset) and is_table_matrix(ds)
        assert ds.dtype == np.float64 and ds.shape == (3, 4) and ds.maxshape == (None, 4)
        assert ds.chunks == (64, 4)
        assert list(ds.attrs["columns"]) == list(COLUMNS)
        assert list(ds.attrs["units"]) == ["Hz", "1", "", "s"]
        assert list(ds.attrs["dtypes"]) == ["float64", "float64", "bool", "float64"]
        np.testing.assert_array_equal(ds[()], np.array(ROWS))
        table = read_table_matrix(ds)
        assert list(table) == list(COLUMNS)  # the dataset's column order
        _assert_tables_equal(table, _expected())
        assert last_time_s(f["entry"]) == 4.0  # a resume sees the matrix's time_s


def test_either_layout_reads_the_same(tmp_path: Path) -> None:
    """The same rows written as a column table (the layout of files written before matrix
    tables) and as a matrix table: :func:`read_table_any` gives the same columns, dtypes and
    values (in name order for the group, as h5py lists it)."""
    out = tmp_path / "both.h5"
    with toy_run(out) as run:
        expected = _expected()
        run.write_table_columns("old/probe", expected, units=UNITS)
        run.write_table_matrix("new/probe", COLUMNS, ROWS, UNITS, {"contact"})
    with h5py.File(out, "r") as f:
        old, new = read_table_any(f["entry/old/probe"]), read_table_any(f["entry/new/probe"])
        assert isinstance(f["entry/old/probe"], h5py.Group)
        assert read_table_any(f["entry/procedure"]) is None  # a scalar dataset: no table
        assert read_table_any(None) is None
    assert old is not None and new is not None
    _assert_tables_equal(old, expected)
    _assert_tables_equal(new, expected)


def test_a_column_table_already_there_is_appended_to_as_columns(tmp_path: Path) -> None:
    """A resumed run of a file written before matrix tables: its truth tables are groups of
    columns, and the rows written as a matrix go to those columns (flags as bools)."""
    out = tmp_path / "resumed.h5"
    with toy_run(out) as run:
        first = {c: v[:1] for c, v in _expected().items()}
        run.write_table_columns("sim_truth/die-1/probe", first, units=UNITS)
        run.write_table_matrix("sim_truth/die-1/probe", COLUMNS, ROWS[1:], UNITS, {"contact"})
    with h5py.File(out, "r") as f:
        group = f["entry/sim_truth/die-1/probe"]
        assert isinstance(group, h5py.Group) and sorted(group) == sorted(COLUMNS)
        assert group["contact"].dtype == bool
        table = read_table_any(group)
    assert table is not None
    _assert_tables_equal(table, _expected())


def test_refused_rows_write_nothing(tmp_path: Path) -> None:
    out = tmp_path / "bad.h5"
    with toy_run(out) as run:
        run.write_table_matrix("t/probe", COLUMNS, ROWS[:1], UNITS, {"contact"})
        with pytest.raises(ValueError, match="2-D array of 4 columns"):
            run.write_table_matrix("t/probe", COLUMNS, [(1.0, 2.0, 0.0)], UNITS, {"contact"})
        with pytest.raises(TypeError, match="flags"):
            run.write_table_matrix("t/probe", COLUMNS, [(1.0, 2.0, 2.0, 3.0)], UNITS, {"contact"})
        with pytest.raises(TypeError, match="numbers"):
            run.write_table_matrix("t/probe", COLUMNS, [("a", "b", "c", "d")], UNITS)
        with pytest.raises(ValueError, match="unknown columns"):
            run.write_table_matrix("t/probe", COLUMNS, ROWS[1:], {"x": "s"})
        with pytest.raises(ValueError, match="the table has"):
            renamed = ("a", "q", "contact", "time_s")
            run.write_table_matrix("t/probe", renamed, ROWS[1:], {"q": "1", "time_s": "s"})
        with pytest.raises(ValueError, match="the table has"):
            run.write_table_matrix("t/probe", COLUMNS, ROWS[1:], {**UNITS, "q": "s"})
        with pytest.raises(ValueError, match="distinct"):
            run.write_table_matrix("t/other", ("a", "a"), [(1.0, 2.0)])
        with pytest.raises(ValueError, match="not a table"):
            run.write_table_matrix("procedure", ("a",), [(1.0,)])
    with h5py.File(out, "r") as f:
        assert f["entry/t/probe"].shape == (1, 4)
        assert "other" not in f["entry/t"]


def test_handles_skip_the_lookup_but_not_the_checks(tmp_path: Path) -> None:
    """The dataset kept between calls is the one in the file, and a call with other columns
    than those it was checked with is checked against the file again (and refused)."""
    out = tmp_path / "h.h5"
    handles: dict[str, Any] = {}
    with h5py.File(out, "w") as f:
        entry = f.create_group("entry")
        flags = {"contact"}
        assert append_table_matrix(entry, "a/t", COLUMNS, ROWS[:2], UNITS, flags, handles) == 2
        assert append_table_matrix(entry, "a/t", COLUMNS, ROWS[2:], UNITS, flags, handles) == 3
        with pytest.raises(ValueError, match="the table has"):
            append_table_matrix(entry, "a/t", COLUMNS[::-1], ROWS[:1], UNITS, (), handles)
        assert entry["a/t"].shape == (3, 4)


def test_the_low_level_matrix_is_the_object_h5py_makes(tmp_path: Path) -> None:
    """The matrix table and its attributes, made in h5py's low-level calls, against the
    same made by ``create_dataset`` and ``attrs[...]``: type, dataspace, chunks, layout,
    creation-time tracking, fill, attributes (type, charset, dataspace, value), values."""
    out = tmp_path / "ll.h5"
    with h5py.File(out, "w") as f:
        entry = f.create_group("entry")
        append_table_matrix(entry, "got/t", COLUMNS, ROWS, UNITS, {"contact"})
        ref = f.create_group("ref").create_dataset(
            "t", shape=(0, 4), maxshape=(None, 4), chunks=(64, 4), dtype="f8"
        )
        ref.attrs["columns"] = np.array(COLUMNS, dtype=h5py.string_dtype())
        ref.attrs["units"] = np.array(["Hz", "1", "", "s"], dtype=h5py.string_dtype())
        dtypes = ["float64", "float64", "bool", "float64"]
        ref.attrs["dtypes"] = np.array(dtypes, dtype=h5py.string_dtype())
        ref.resize((3, 4))
        ref[:] = np.array(ROWS)
        got = f["entry/got/t"]
        assert got.id.get_type().equal(ref.id.get_type())
        assert got.shape == ref.shape and got.maxshape == ref.maxshape
        assert got.chunks == ref.chunks and got.fillvalue == ref.fillvalue
        g_pl, r_pl = got.id.get_create_plist(), ref.id.get_create_plist()
        assert g_pl.get_layout() == r_pl.get_layout()
        # creation times as the object header holds them (h5py's default: none)
        assert h5py.h5o.get_info(got.id).ctime == h5py.h5o.get_info(ref.id).ctime == 0
        parents = (f["entry/got"], f["ref"])
        assert parents[0].id.links.get_info(b"t").cset == parents[1].id.links.get_info(b"t").cset
        assert g_pl.get_fill_time() == r_pl.get_fill_time()
        assert g_pl.get_attr_creation_order() == r_pl.get_attr_creation_order()
        assert g_pl.get_alloc_time() == r_pl.get_alloc_time()
        assert list(got.attrs) == list(ref.attrs)
        for name in ref.attrs:
            ga, ra = h5py.h5a.open(got.id, name.encode()), h5py.h5a.open(ref.id, name.encode())
            assert ga.get_type().equal(ra.get_type()), name
            assert ga.get_type().get_cset() == ra.get_type().get_cset(), name
            assert ga.get_space().shape == ra.get_space().shape, name
            assert list(got.attrs[name]) == list(ref.attrs[name]), name
        np.testing.assert_array_equal(got[()], ref[()])


def test_a_matrix_whose_attributes_do_not_fit_is_refused(tmp_path: Path) -> None:
    """Column names or dtypes that do not describe the matrix, or an unknown dtype: a
    ValueError naming the dataset, never a misread column."""
    out = tmp_path / "bad.h5"
    with h5py.File(out, "w") as f:
        for name, attrs in (
            ("short", {"columns": ["a"]}),
            ("dtypes", {"columns": ["a", "b"], "dtypes": ["float64"]}),
            ("unknown", {"columns": ["a", "b"], "dtypes": ["float64", "complex128"]}),
        ):
            ds = f.create_dataset(name, data=np.zeros((2, 2)), maxshape=(None, 2))
            for key, value in attrs.items():
                ds.attrs[key] = np.array(value, dtype=h5py.string_dtype())
        for name, match in (("short", "2 columns stored, 1 named"), ("dtypes", "1 dtypes"),
                            ("unknown", "unknown column dtypes")):  # fmt: skip
            with pytest.raises(ValueError, match=match):
                read_table_matrix(f[name])
        with pytest.raises(ValueError, match="not a matrix table"):
            read_table_matrix(f.create_dataset("flat", data=np.zeros(3)))
