"""Matrix tables: a table of numeric columns stored as ONE extendable 2-D dataset.

A row table of :meth:`Run.write_table_columns <labgyro.run.Run.write_table_columns>` is a
group holding one chunked 1-D dataset per column; HDF5 spends ~80 µs of its own per
dataset made and ~35 µs per column extended, which a table of many columns and few rows (a
simulated run's truth tables: 27 columns, one row each, nine tables in a spectrum run) pays
many times over. A *matrix table* holds the same numbers in one dataset:

* ``/entry/<path>``: float64, shape ``(rows, columns)``, maxshape ``(None, columns)``,
  chunks ``(64, columns)``;
* its attributes ``columns`` (the column names, in the order of the matrix's columns),
  ``units`` (one per column, ``""`` where none was given) and ``dtypes`` (one per column:
  ``"float64"``, or ``"bool"`` for a flag column stored as 0.0/1.0 and read back as bool).

:func:`read_table_matrix` gives it back as the column table's readers give a column group
(name -> 1-D array in the column's dtype); :func:`read_table_any` reads either layout, so a
file written before matrix tables existed reads the same. Appending to a path that already
holds a column table (a resumed run of such a file) appends to that table, as columns.
"""

from __future__ import annotations

import functools
from collections.abc import Collection, Mapping, Sequence
from typing import Any

import h5py
import numpy as np

from labgyro.run._writer import (
    TABLE_CHUNK_ROWS,
    _h5_types,
    _member,
    _new_array_attr,
    _str_array,
    _table_group,
    _table_parts,
    append_table_columns,
    check_name,
)

__all__ = [
    "MATRIX_DTYPES",
    "append_table_matrix",
    "is_table_matrix",
    "read_table_any",
    "read_table_matrix",
]

#: The dtypes a matrix table's column may be read back as (by name: never evaluated).
MATRIX_DTYPES: dict[str, np.dtype[Any]] = {"float64": np.dtype("f8"), "bool": np.dtype(bool)}


class _MatrixHandle:
    """A matrix table's dataset and what it was checked against (kept by the run between
    appends, as the column tables' handles are)."""

    def __init__(self, ds: h5py.Dataset, columns: tuple[str, ...], units: tuple[str, ...]):
        self.ds = ds
        self.columns = columns
        self.units = units


def is_table_matrix(obj: object) -> bool:
    """Whether ``obj`` is a matrix table (a 2-D dataset with a ``columns`` attribute)."""
    return isinstance(obj, h5py.Dataset) and obj.ndim == 2 and "columns" in obj.attrs


def _text_list(value: Any) -> list[str]:
    """A string-array attribute as a list of str (bytes decoded as UTF-8)."""
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in np.atleast_1d(value)]


def read_table_matrix(ds: h5py.Dataset) -> dict[str, np.ndarray]:
    """A matrix table's columns, name -> 1-D array (in the column's ``dtypes``), in the
    dataset's column order.

    Raises
    ------
    ValueError
        ``ds`` is not a matrix table, or its attributes do not describe its columns.
    """
    if not is_table_matrix(ds):
        raise ValueError(f"{ds.name}: not a matrix table (a 2-D dataset with 'columns')")
    columns = _text_list(ds.attrs["columns"])
    dtypes = _text_list(ds.attrs.get("dtypes", ["float64"] * len(columns)))
    if len(columns) != ds.shape[1] or len(dtypes) != len(columns):
        raise ValueError(
            f"{ds.name}: {ds.shape[1]} columns stored, {len(columns)} named, {len(dtypes)} dtypes"
        )
    unknown = sorted(set(dtypes) - set(MATRIX_DTYPES))
    if unknown:
        raise ValueError(f"{ds.name}: unknown column dtypes {unknown}")
    values = np.asarray(ds[()], dtype=np.float64)
    return {
        col: values[:, i].astype(MATRIX_DTYPES[dt])
        for i, (col, dt) in enumerate(zip(columns, dtypes, strict=True))
    }


def read_table_any(obj: object) -> dict[str, np.ndarray] | None:
    """A table in either layout (name -> 1-D array): a matrix table, or a group of column
    datasets (a column table, also every file written before matrix tables), its columns
    in name order; None for anything else."""
    if is_table_matrix(obj):
        assert isinstance(obj, h5py.Dataset)
        return read_table_matrix(obj)
    if isinstance(obj, h5py.Group):
        return {col: np.asarray(ds[()]) for col, ds in obj.items()}
    return None


def _checked_values(
    path: str, columns: Sequence[str], values: Any, bools: Collection[str]
) -> np.ndarray:
    """The rows as a float64 ``(m, n)`` array (ValueError for another shape, a value that
    is not a number, a flag column holding something else than 0 and 1)."""
    arr = np.asarray(values)
    if arr.ndim != 2 or arr.shape[1] != len(columns):
        raise ValueError(
            f"table {path!r}: rows must be a 2-D array of {len(columns)} columns, "
            f"got shape {arr.shape}"
        )
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"table {path!r}: rows must hold numbers or bools, got {arr.dtype}")
    out = arr.astype(np.float64, copy=False)
    for i, col in enumerate(columns):
        if col in bools and not np.isin(out[:, i], (0.0, 1.0)).all():
            raise TypeError(f"table {path!r}: column {col!r} holds flags, got {out[:, i]}")
    return out


@functools.lru_cache(maxsize=8)
def _matrix_dcpl(n_columns: int) -> h5py.h5p.PropDCID:
    """The creation property list of ``create_dataset(shape=(0, n), maxshape=(None, n),
    chunks=(64, n))``: the chunk, no creation times, no attribute order (made once)."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_chunk((TABLE_CHUNK_ROWS, n_columns))
    dcpl.set_obj_track_times(False)
    dcpl.set_attr_creation_order(0)
    return dcpl


def _new_matrix(
    group: h5py.Group,
    name: str,
    columns: tuple[str, ...],
    units: tuple[str, ...],
    bools: Collection[str],
) -> h5py.Dataset:
    """The empty matrix table ``name`` of ``group`` with its three attributes, in h5py's
    low-level calls (``create_dataset`` for a non-ASCII name or a non-default h5py
    ``track_order``)."""
    n = len(columns)
    if not name.isascii() or h5py.get_config().track_order:
        ds = group.create_dataset(
            name, shape=(0, n), maxshape=(None, n), chunks=(TABLE_CHUNK_ROWS, n), dtype="f8"
        )
    else:
        space = h5py.h5s.create_simple((0, n), (h5py.h5s.UNLIMITED, n))
        ftype = _h5_types(np.dtype("f8"))[0]
        dsid = h5py.h5d.create(group.id, name.encode("ascii"), ftype, space, dcpl=_matrix_dcpl(n))
        ds = h5py.Dataset(dsid)
    _new_array_attr(ds, "columns", _str_array(columns))
    _new_array_attr(ds, "units", _str_array(units))
    dtypes = tuple("bool" if c in bools else "float64" for c in columns)
    _new_array_attr(ds, "dtypes", _str_array(dtypes))
    return ds


def _matrix_handle(
    entry: h5py.Group,
    path: str,
    columns: tuple[str, ...],
    units: tuple[str, ...],
    bools: Collection[str],
) -> _MatrixHandle | None:
    """The matrix table at ``path`` (made if there is none), checked against ``columns``
    and ``units``; None where ``path`` holds a column table (appended to as columns)."""
    parts = _table_parts(path)
    group = _table_group(entry, parts[:-1], path)
    existing = _member(group, parts[-1])
    if isinstance(existing, h5py.Group):
        return None
    if existing is None:
        return _MatrixHandle(_new_matrix(group, parts[-1], columns, units, bools), columns, units)
    if not is_table_matrix(existing):
        raise ValueError(f"table {path!r}: {existing.name} exists and is not a table")
    stored = tuple(_text_list(existing.attrs["columns"]))
    stored_units = tuple(_text_list(existing.attrs.get("units", [""] * len(stored))))
    if stored != columns or stored_units != units:
        raise ValueError(
            f"table {path!r}: columns {list(columns)} (units {list(units)}), the table has "
            f"{list(stored)} (units {list(stored_units)})"
        )
    return _MatrixHandle(existing, columns, units)


def _extend_matrix(ds: h5py.Dataset, start: int, rows: np.ndarray) -> None:
    """Resize the matrix ``ds`` to ``start + len(rows)`` rows and write the float64
    ``rows`` from row ``start`` (``ds.resize`` and ``ds[start:] = rows`` in h5py's
    low-level calls)."""
    m, n = rows.shape
    did = ds.id
    did.set_extent((start + m, n))
    if m == 0:
        return
    file_space = did.get_space()
    file_space.select_hyperslab((start, 0), (m, n))
    did.write(h5py.h5s.create_simple((m, n)), file_space, np.ascontiguousarray(rows))


def append_table_matrix(
    entry: h5py.Group,
    path: str,
    columns: Sequence[str],
    values: Any,
    units: Mapping[str, str] | None = None,
    bools: Collection[str] = (),
    handles: dict[str, Any] | None = None,
) -> int:
    """Append rows (``values``: ``(m, len(columns))`` numbers) to the matrix table
    ``/entry/<path>``, made at the first call with ``columns``, ``units`` and the flag
    columns ``bools``; the row count after them.

    Where ``path`` already holds a column table (a run file written before matrix tables,
    resumed), the rows are appended to it as columns (:func:`append_table_columns`), the
    flag columns as bools. ``handles`` (kept by the caller) spares the look-up and checks
    of the dataset on the next call. Nothing is written when the rows are refused.

    Raises
    ------
    ValueError
        A bad path or column name, repeated columns, units for unknown columns, rows of
        another shape, or columns/units that differ from the table's.
    TypeError
        Rows that are not numbers, or a flag column holding something else than 0/1.
    """
    cols = tuple(check_name(c, f"table {path!r} column") for c in columns)
    if not cols or len(set(cols)) != len(cols):
        raise ValueError(f"table {path!r}: columns must be distinct and not none: {cols}")
    unit_map = dict(units or {})
    unknown = sorted(set(unit_map) - set(cols))
    if unknown:
        raise ValueError(f"table {path!r}: units given for unknown columns {unknown}")
    unit_row = tuple(str(unit_map.get(c, "")) for c in cols)
    arr = _checked_values(path, cols, values, bools)
    kept = handles.get(path) if handles is not None else None
    if not (isinstance(kept, _MatrixHandle) and kept.columns == cols and kept.units == unit_row):
        kept = _matrix_handle(entry, path, cols, unit_row, bools)
        if kept is None:  # a column table: the rows as its columns
            as_columns = {
                c: arr[:, i].astype(bool) if c in bools else arr[:, i] for i, c in enumerate(cols)
            }
            return append_table_columns(entry, path, as_columns, unit_map, handles)
        if handles is not None:
            handles[path] = kept
    n = int(kept.ds.shape[0])
    if len(arr):
        _extend_matrix(kept.ds, n, arr)
    return n + len(arr)
