"""The NeXus writer of a run file: groups, extendable datasets, rows and values.

The :class:`~labgyro.run.Run` lifecycle decides *when* to write (under its lock, while it
runs) and when to flush; the functions here decide *how* the HDF5 layout looks.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import h5py
import numpy as np

from labgyro.run._nexus import STR_DTYPE

__all__ = ["CHUNK_ROWS", "TABLE_CHUNK_ROWS", "append_table_row", "check_name"]

#: Rows per HDF5 chunk of every streamed dataset.
CHUNK_ROWS = 1024
#: Rows per HDF5 chunk of a table written row by row (:func:`append_table_row`).
TABLE_CHUNK_ROWS = 64


def check_name(name: object, what: str) -> str:
    """``name`` if it is a valid HDF5 member name (non-empty, no ``/``, not ``.``)."""
    if not isinstance(name, str) or not name or "/" in name or name == ".":
        raise ValueError(f"{what} must be a non-empty string without '/', got {name!r}")
    return name


# --------------------------------------------------------------------------- tables


def _table_cell(path: str, col: str, value: Any) -> tuple[Any, np.dtype[Any]]:
    """The value to store and the dtype of a new column, for one scalar cell."""
    if isinstance(value, bool | np.bool_):
        return bool(value), np.dtype(bool)
    if isinstance(value, int | np.integer):
        return int(value), np.dtype("i8")
    if isinstance(value, float | np.floating):
        return float(value), np.dtype("f8")
    if isinstance(value, str):
        return value, STR_DTYPE
    raise TypeError(
        f"table {path!r}: column {col!r} must be a float, int, bool or str, got {value!r}"
    )


def _table_group(entry: h5py.Group, parts: list[str], path: str) -> h5py.Group:
    """``/entry/<path>``, created (with NXcollection parents) if needed."""
    group = entry
    for part in parts:
        sub = group.get(part)
        if sub is None:
            sub = group.create_group(part)
            sub.attrs["NX_class"] = "NXcollection"
        elif not isinstance(sub, h5py.Group):
            raise ValueError(f"table {path!r}: {sub.name} exists and is not a group")
        group = sub
    return group


def _cast_cell(path: str, col: str, ds: h5py.Dataset, value: Any, dtype: np.dtype[Any]) -> Any:
    """``value`` as stored in the existing column ``ds`` (TypeError if it does not fit)."""
    if h5py.check_string_dtype(ds.dtype) is not None:
        if dtype is not STR_DTYPE:
            raise TypeError(f"table {path!r}: column {col!r} holds text, got {value!r}")
        return value
    if dtype is STR_DTYPE or not np.can_cast(dtype, ds.dtype, casting="same_kind"):
        raise TypeError(f"table {path!r}: column {col!r} of dtype {ds.dtype} cannot hold {value!r}")
    return value


def append_table_row(
    entry: h5py.Group,
    path: str,
    row: Mapping[str, Any],
    units: Mapping[str, str] | None = None,
) -> int:
    """Append one row of scalar columns to ``/entry/<path>``; the row count after it.

    The group (NXcollection) and one extendable 1-D dataset per column are created at the
    first row, each column with a ``units`` attribute when ``units`` names it. Every later row
    must have the same columns.

    Raises
    ------
    ValueError
        A bad path or column name, an empty row, columns that differ from the table's, units
        that differ from a column's, or a path that is not a table.
    TypeError
        A value that is not a float/int/bool/str scalar, or does not fit its column.
    """
    if not isinstance(path, str):
        raise ValueError(f"table path must be a string, got {path!r}")
    parts = [check_name(p, f"table path {path!r} part") for p in path.strip("/").split("/")]
    if not row:
        raise ValueError(f"table {path!r}: a row needs at least one column")
    units = dict(units or {})
    cells = {
        check_name(c, f"table {path!r} column"): _table_cell(path, c, v) for c, v in row.items()
    }
    unknown_units = sorted(set(units) - set(cells))
    if unknown_units:
        raise ValueError(f"table {path!r}: units given for unknown columns {unknown_units}")
    group = _table_group(entry, parts, path)
    if len(group) == 0:
        for col, (_, dtype) in cells.items():
            ds = group.create_dataset(
                col, shape=(0,), maxshape=(None,), chunks=(TABLE_CHUNK_ROWS,), dtype=dtype
            )
            if col in units:
                ds.attrs["units"] = str(units[col])
    columns = sorted(group)
    if columns != sorted(cells) or not all(
        isinstance(group[c], h5py.Dataset) and group[c].ndim == 1 for c in columns
    ):
        raise ValueError(
            f"table {path!r}: the row has the columns {sorted(cells)}, the table {columns}"
        )
    for col, unit in units.items():  # units are fixed by the first row
        old = group[col].attrs.get("units")
        if old is None or str(old) != str(unit):
            raise ValueError(f"table {path!r}: column {col!r} has units {old!r}, not {unit!r}")
    values = {c: _cast_cell(path, c, group[c], v, dt) for c, (v, dt) in cells.items()}
    n = int(group[columns[0]].shape[0])
    for col, value in values.items():
        ds = group[col]
        ds.resize((n + 1,))
        ds[n] = value
    return n + 1
