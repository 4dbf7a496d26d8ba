"""The NeXus writer of a run file: layout, extendable datasets, rows, values.

A run file is an HDF5 file laid out as NeXus (``NXroot`` / ``NXentry`` / ``NXdata`` ...). The
:class:`~labgyro.run.Run` lifecycle decides *when* to write (under its lock, while it runs)
and when to flush; the functions here decide *what* is written and *how* the HDF5 layout
looks: the metadata at the start (:func:`write_metadata`), the NXdata groups and their
rows (:func:`create_nxdata`, :func:`append_columns`), results (:func:`check_results`,
:func:`write_results`), NXlogs (:func:`append_log`), row-by-row tables
(:func:`append_table_row`), the outcome at the end (:func:`write_outcome`), and nested
mappings of plain values (:func:`write_tree`, :func:`write_value`; read back by
:func:`~labgyro.run.read_tree`).

Encoding rules of :func:`write_tree`:

* a mapping becomes a subgroup with ``NX_class="NXcollection"``;
* a string becomes a scalar variable-length UTF-8 dataset (so it can be rewritten in place);
* ``None`` becomes the string ``"None"`` with the attribute ``none=True``;
* ``bool``, ``int``, ``float`` (and NumPy scalars) become scalar datasets;
* a list/tuple of strings becomes a 1-D variable-length UTF-8 string dataset, a rectangular
  list of numbers (or a NumPy array) a numeric array;
* anything else that JSON can encode (ragged or mixed lists, lists holding ``None`` or
  mappings, integers beyond 64 bits) is stored as its JSON text with the attribute
  ``json=True``;
* a key that is not a valid HDF5 name (empty, ``"."``, containing ``"/"``) is stored under a
  sanitised name with the original in the attribute ``original_name``.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from h5py import h5s
from numpy.typing import ArrayLike

from labgyro.run._nexus import Result

__all__ = [
    "CHUNK_ROWS",
    "STR_DTYPE",
    "TABLE_CHUNK_ROWS",
    "Field",
    "append_columns",
    "append_log",
    "append_table_columns",
    "append_table_row",
    "append_table_rows",
    "check_name",
    "check_results",
    "column_array",
    "create_nxdata",
    "extend_dataset",
    "source_revision",
    "write_metadata",
    "write_outcome",
    "write_results",
    "write_tree",
    "write_value",
]

#: HDF5 dtype of every string dataset and attribute we write.
STR_DTYPE = h5py.string_dtype(encoding="utf-8")
#: Rows per HDF5 chunk of every streamed dataset.
CHUNK_ROWS = 1024
#: Rows per HDF5 chunk of a table written row by row (:func:`append_table_row`).
TABLE_CHUNK_ROWS = 64


def check_name(name: object, what: str) -> str:
    """``name`` if it is a valid HDF5 member name (non-empty, no ``/``, not ``.``)."""
    if not isinstance(name, str) or not name or "/" in name or name == ".":
        raise ValueError(f"{what} must be a non-empty string without '/', got {name!r}")
    return name


# --------------------------------------------------------------------------- values


def _h5_name(key: object) -> tuple[str, bool]:
    """HDF5-safe name for ``key`` and whether it differs from ``str(key)``."""
    text = str(key)
    name = text.replace("/", "_")
    if name in ("", "."):
        name = "_" + name
    return name, name != text or not isinstance(key, str)


def _is_plain_number(value: object) -> bool:
    return isinstance(value, bool | int | float | np.bool_ | np.integer | np.floating)


def _h5_types(dtype: np.dtype[Any]) -> tuple[h5py.h5t.TypeID, h5py.h5t.TypeID]:
    """The file type h5py's ``create_dataset`` gives ``dtype`` (``py_create(logical=1)``)
    and the memory type its write converts from (``py_create(dtype)``), made once per
    dtype. Keyed by the dtype's code and metadata too: NumPy finds h5py's UTF-8 and ASCII
    string dtypes (and a bare object dtype) equal, with equal hashes."""
    return _h5_types_of(dtype.str, repr(dtype.metadata), dtype)


@functools.lru_cache(maxsize=32)
def _h5_types_of(
    code: str, metadata: str, dtype: np.dtype[Any]
) -> tuple[h5py.h5t.TypeID, h5py.h5t.TypeID]:
    return h5py.h5t.py_create(dtype, logical=1), h5py.h5t.py_create(dtype)


@functools.lru_cache(maxsize=1)
def _scalar_plists() -> tuple[h5py.h5p.PropDCID, h5py.h5s.SpaceID]:
    """The creation property list h5py gives a scalar dataset by default (no creation
    times, no attribute order) and a scalar dataspace, made once and reused."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_obj_track_times(False)
    dcpl.set_attr_creation_order(0)
    return dcpl, h5py.h5s.create_simple(())


def _scalar_dataset(group: h5py.Group, name: str, data: np.ndarray) -> h5py.Dataset:
    """A new scalar dataset ``name`` of ``group`` holding the 0-d array ``data``.

    The object ``group.create_dataset(name, data=data, dtype=data.dtype)`` makes, in
    h5py's own low-level calls (a scalar dataspace, the logical type of the dtype, a
    creation property list without creation times nor attribute order, the default link
    properties), without its argument handling and with the types, the property list and
    the dataspace made once: ~3x less CPU per dataset, and a run's metadata and results
    are ~180 of them (``tests/labgyro/test_run_writer_layout.py`` compares the two objects
    property by property). ``create_dataset`` itself for a non-ASCII name or a non-default h5py
    ``track_order``.
    """
    made = _scalar_id(group, name, data)
    return made if isinstance(made, h5py.Dataset) else h5py.Dataset(made)


def _scalar_id(group: h5py.Group, name: str, data: np.ndarray) -> h5py.h5d.DatasetID | h5py.Dataset:
    """:func:`_scalar_dataset` without its high-level wrapper (h5py's ``Dataset`` object
    reads the new dataset's property list and filters back, ~13 µs, which a leaf with no
    attribute to add does not need): the low-level id, or the ``Dataset`` that
    ``create_dataset`` made on its fallback."""
    if not name.isascii() or h5py.get_config().track_order:
        return group.create_dataset(name, data=data, dtype=data.dtype)
    ftype, mtype = _h5_types(data.dtype)
    dcpl, space = _scalar_plists()
    dsid = h5py.h5d.create(group.id, name.encode("ascii"), ftype, space, dcpl=dcpl)
    dsid.write(h5py.h5s.ALL, h5py.h5s.ALL, data, mtype=mtype)
    return dsid


def _scalar_str(group: h5py.Group, name: str, text: str) -> h5py.Dataset:
    """A new scalar variable-length UTF-8 string dataset (``dtype=STR_DTYPE``)."""
    return _scalar_dataset(group, name, np.array(text, dtype=STR_DTYPE))


@functools.lru_cache(maxsize=4)
def _extendable_dcpl(chunk_rows: int) -> h5py.h5p.PropDCID:
    """The creation property list of ``create_dataset(shape=(0,), maxshape=(None,),
    chunks=(chunk_rows,))``: the chunk, no creation times, no attribute order (made once)."""
    dcpl = h5py.h5p.create(h5py.h5p.DATASET_CREATE)
    dcpl.set_chunk((chunk_rows,))
    dcpl.set_obj_track_times(False)
    dcpl.set_attr_creation_order(0)
    return dcpl


def _new_extendable(
    group: h5py.Group, name: str, dtype: np.dtype[Any], chunk_rows: int = CHUNK_ROWS
) -> h5py.Dataset:
    """``group.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(chunk_rows,),
    dtype=dtype)`` in h5py's own low-level calls, its property list and type made once
    (``create_dataset`` itself for a non-ASCII name or a non-default ``track_order``)."""
    if not name.isascii() or h5py.get_config().track_order:
        return group.create_dataset(
            name, shape=(0,), maxshape=(None,), chunks=(chunk_rows,), dtype=dtype
        )
    space = h5py.h5s.create_simple((0,), (h5py.h5s.UNLIMITED,))
    dsid = h5py.h5d.create(
        group.id,
        name.encode("ascii"),
        _h5_types(dtype)[0],
        space,
        dcpl=_extendable_dcpl(chunk_rows),
    )
    return h5py.Dataset(dsid)


@functools.lru_cache(maxsize=1)
def _group_plists() -> tuple[h5py.h5p.PropGCID, h5py.h5p.PropLCID]:
    """The group creation (no creation times) and link creation (intermediate groups, an
    ASCII name) property lists h5py's ``create_group`` passes by default, made once."""
    gcpl = h5py.h5p.create(h5py.h5p.GROUP_CREATE)
    gcpl.set_obj_track_times(False)
    lcpl = h5py.h5p.create(h5py.h5p.LINK_CREATE)
    lcpl.set_create_intermediate_group(True)
    lcpl.set_char_encoding(h5py.h5t.CSET_ASCII)
    return gcpl, lcpl


def _new_group(parent: h5py.Group, name: str) -> h5py.Group:
    """``parent.create_group(name)`` in h5py's low-level calls, its property lists made once
    (``create_group`` itself for a non-ASCII name or a non-default ``track_order``)."""
    if not name.isascii() or h5py.get_config().track_order:
        return parent.create_group(name)
    gcpl, lcpl = _group_plists()
    return h5py.Group(h5py.h5g.create(parent.id, name.encode("ascii"), lcpl=lcpl, gcpl=gcpl))


def _new_attr(
    obj: h5py.Group | h5py.Dataset | h5py.h5d.DatasetID, name: str, value: str | bool
) -> None:
    """``obj.attrs[name] = value`` for a str or bool ``value`` and an ``obj`` (a group, a
    dataset or a dataset's low-level id) without that attribute: the same type, dataspace
    and write as h5py's ``AttributeManager.create``, its types made once (``attrs[name] =
    value`` itself for a non-ASCII name)."""
    if not name.isascii():
        (h5py.Dataset(obj) if isinstance(obj, h5py.h5d.DatasetID) else obj).attrs[name] = value
        return
    oid = obj if isinstance(obj, h5py.h5d.DatasetID) else obj.id
    data = np.array(value, dtype=STR_DTYPE) if isinstance(value, str) else np.array(bool(value))
    ftype, mtype = _h5_types(data.dtype)
    attr = h5py.h5a.create(oid, name.encode("ascii"), ftype, _scalar_plists()[1])
    try:
        attr.write(data, mtype=mtype)
    finally:
        attr.close()


@functools.lru_cache(maxsize=64)
def _str_array(values: tuple[str, ...]) -> np.ndarray:
    """A string-array attribute's value (``dtype=STR_DTYPE``), made once per distinct list
    (read-only: shared by every object it is written to)."""
    arr = np.array(values, dtype=STR_DTYPE)
    arr.flags.writeable = False
    return arr


def _new_array_attr(obj: h5py.Group | h5py.Dataset, name: str, data: np.ndarray) -> None:
    """``obj.attrs.create(name, data, dtype=data.dtype)`` for a numeric array or scalar, or
    a 1-D ``STR_DTYPE`` array of ASCII text, and an ``obj`` without that attribute: the same
    type, dataspace and write as h5py's ``AttributeManager.create``, its types made once
    (``attrs.create`` itself for a non-ASCII name or text)."""
    text = data.dtype.kind == "O"
    if not name.isascii() or (text and not all(str(v).isascii() for v in data.ravel())):
        obj.attrs.create(name, data, dtype=data.dtype)
        return
    ftype, mtype = _h5_types(data.dtype)
    space = _scalar_plists()[1] if data.ndim == 0 else h5py.h5s.create_simple(data.shape)
    attr = h5py.h5a.create(obj.id, name.encode("ascii"), ftype, space)
    try:
        attr.write(np.ascontiguousarray(data), mtype=mtype)
    finally:
        attr.close()


def write_value(group: h5py.Group, name: str, value: Any) -> h5py.Dataset:
    """Write one leaf ``value`` as dataset ``name`` of ``group`` (rules in the module doc)."""
    if name in group:
        del group[name]
    return _new_value(group, name, value)


def _new_value(group: h5py.Group, name: str, value: Any) -> h5py.Dataset:
    """:func:`write_value` where ``group`` has no member ``name``."""
    if value is None:
        ds = _scalar_str(group, name, "None")
        _new_attr(ds, "none", True)
        return ds
    if isinstance(value, str):
        return _scalar_str(group, name, value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "US" or value.dtype == object:
            try:
                strings = [str(v) for v in value.ravel()]
            except Exception:  # pragma: no cover - exotic object arrays
                return _write_json(group, name, value.tolist())
            arr = np.array(strings, dtype=object).reshape(value.shape)
            return group.create_dataset(name, data=arr, dtype=STR_DTYPE)
        return group.create_dataset(name, data=value)
    if _is_plain_number(value):
        try:
            scalar = np.asarray(value)
        except OverflowError:  # pragma: no cover - NumPy gives object arrays instead
            return _write_json(group, name, value)
        if scalar.dtype.kind not in "biufc":  # e.g. an int beyond 64 bits
            return _write_json(group, name, value)
        return _scalar_dataset(group, name, scalar)
    if isinstance(value, list | tuple):
        items = list(value)
        if items and all(isinstance(v, str) for v in items):
            return group.create_dataset(name, data=np.array(items, dtype=object), dtype=STR_DTYPE)
        if all(_is_plain_number(v) for v in items):
            try:
                arr = np.asarray(items, dtype=float) if not items else np.asarray(items)
            except OverflowError:  # pragma: no cover - NumPy gives object arrays instead
                return _write_json(group, name, items)
            if arr.dtype.kind not in "biufc":
                return _write_json(group, name, items)
            return group.create_dataset(name, data=arr)
        try:
            arr = np.asarray(items)
        except (ValueError, OverflowError):
            return _write_json(group, name, items)
        if arr.dtype.kind in "biuf":
            return group.create_dataset(name, data=arr)
        return _write_json(group, name, items)
    return _write_json(group, name, value)


def _new_leaf(group: h5py.Group, name: str, value: Any) -> h5py.h5d.DatasetID | h5py.Dataset:
    """:func:`_new_value`, a str or plain-number scalar left as its low-level id (what
    :func:`_new_attr` takes): a tree's leaves get no attribute unless renamed."""
    if isinstance(value, str):
        return _scalar_id(group, name, np.array(value, dtype=STR_DTYPE))
    if _is_plain_number(value):
        try:
            scalar = np.asarray(value)
        except OverflowError:  # pragma: no cover - NumPy gives object arrays instead
            return _new_value(group, name, value)
        if scalar.dtype.kind in "biufc":
            return _scalar_id(group, name, scalar)
    return _new_value(group, name, value)


def _write_json(group: h5py.Group, name: str, value: Any) -> h5py.Dataset:
    try:
        text = json.dumps(value, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"cannot store {name!r} in {group.name}: {type(value).__name__} is not a "
            "str/float/int/bool/None/list/mapping value"
        ) from exc
    ds = _scalar_str(group, name, text)
    _new_attr(ds, "json", True)
    return ds


def _json_default(obj: object) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def write_tree(group: h5py.Group, mapping: Mapping[Any, Any]) -> None:
    """Write the nested ``mapping`` into ``group``: mappings become ``NXcollection`` subgroups.

    Existing members of ``group`` with the same names are replaced.

    Raises
    ------
    ValueError
        Two keys map to the same HDF5 name.
    TypeError
        A leaf value cannot be stored.
    """
    _write_tree(group, mapping, fresh=False)


def _write_tree(group: h5py.Group, mapping: Mapping[Any, Any], *, fresh: bool) -> None:
    """:func:`write_tree`; ``fresh``: ``group`` was just created here (no member to replace)."""
    seen: dict[str, object] = {}
    for key, value in mapping.items():
        name, renamed = _h5_name(key)
        if name in seen:
            raise ValueError(
                f"keys {seen[name]!r} and {key!r} of {group.name} both map to HDF5 name {name!r}"
            )
        seen[name] = key
        if not fresh and name in group:
            del group[name]
        if isinstance(value, Mapping):
            sub = _new_group(group, name)
            _new_attr(sub, "NX_class", "NXcollection")
            _write_tree(sub, value, fresh=True)
            obj: h5py.Group | h5py.Dataset | h5py.h5d.DatasetID = sub
        else:
            obj = _new_leaf(group, name, value)
        if renamed:
            _new_attr(obj, "original_name", str(key))


# --------------------------------------------------------------------------- metadata


@dataclass(frozen=True)
class Field:
    """One column of a :class:`DataStream`.

    Parameters
    ----------
    name : str
        Dataset name (no ``/``).
    units : str
        Units, written as the ``units`` attribute (``""`` for dimensionless).
    dtype : str
        NumPy dtype of the column (``"f8"``, ``"i8"``, ``"bool"`` ...), or ``"str"`` for
        variable-length UTF-8 text.
    long_name : str
        Axis label for plotting; defaults to ``name``.
    """

    name: str
    units: str
    dtype: str = "f8"
    long_name: str = ""

    def __post_init__(self) -> None:
        check_name(self.name, "field name")
        if not isinstance(self.units, str):
            raise TypeError(f"units of field {self.name!r} must be a string, got {self.units!r}")
        self.h5_dtype()  # validate

    def h5_dtype(self) -> np.dtype[Any]:
        """The HDF5/NumPy dtype of the column."""
        if self.dtype == "str":
            return STR_DTYPE
        try:
            dt = np.dtype(self.dtype)
        except TypeError as exc:
            raise ValueError(f"field {self.name!r}: unknown dtype {self.dtype!r}") from exc
        if dt.kind not in "biufc":
            raise ValueError(
                f"field {self.name!r}: dtype {self.dtype!r} is not numeric, bool or 'str'"
            )
        return dt


@functools.lru_cache(maxsize=1)
def source_revision() -> tuple[str, bool]:
    """``(commit, dirty)`` of the git checkout holding this package, or ``("unknown", False)``.

    Runs ``git rev-parse HEAD`` and ``git status`` (read-only, without optional locks) in the
    package's directory with a short timeout; the answer is cached for the process.
    """
    here = Path(__file__).resolve().parent
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0", "GIT_TERMINAL_PROMPT": "0"}

    def git(*args: str) -> str | None:
        try:
            proc = subprocess.run(
                ["git", "--no-optional-locks", *args],
                cwd=here,
                env=env,
                capture_output=True,
                text=True,
                timeout=2.0,
                check=False,
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return proc.stdout if proc.returncode == 0 else None

    head = git("rev-parse", "HEAD")
    commit = head.strip() if head else ""
    if not commit:
        return "unknown", False
    status = git("status", "--porcelain", "--untracked-files=no")
    dirty = True if status is None else bool(status.strip())
    return commit, dirty


def write_metadata(
    f: h5py.File,
    *,
    path: Path,
    start_time: str,
    procedure: str,
    program_version: str,
    simulated_clock: bool,
    snapshot: Callable[[], Mapping[str, Any]],
    sample: Mapping[str, Any],
    settings: Mapping[str, Any],
) -> None:
    """Write the root attributes and ``/entry`` with everything known at the start.

    ``/entry/status`` is ``"running"`` until :func:`write_outcome`. ``snapshot`` (the
    station's) is called once ``/entry`` exists: if it raises, the entry is there for the
    outcome.

    Raises
    ------
    TypeError
        ``snapshot`` is not a mapping, or a value cannot be stored.
    """
    # a new file: every object below is new (made in h5py's low-level calls, no member
    # looked up or replaced; the same objects: tests/labgyro/test_run_writer_layout.py)
    root = {
        "NX_class": "NXroot",
        "default": "entry",
        "file_name": str(path.resolve()),
        "file_time": start_time,
        "creator": "labgyro",
        "HDF5_Version": h5py.version.hdf5_version,
        "h5py_version": h5py.version.version,
    }
    for key, text in root.items():
        _new_attr(f, key, text)

    entry = _new_group(f, "entry")
    _new_attr(entry, "NX_class", "NXentry")
    _new_leaf(entry, "start_time", start_time)
    program = _new_leaf(entry, "program_name", "labgyro")
    commit, dirty = source_revision()
    _new_attr(program, "version", str(program_version))
    _new_attr(program, "git_commit", commit)
    _new_attr(program, "git_dirty", bool(dirty))
    _new_leaf(entry, "procedure", procedure)
    _new_leaf(entry, "status", "running")
    _new_leaf(entry, "clock", "simulated" if simulated_clock else "wall")

    instrument = _new_group(entry, "instrument")
    _new_attr(instrument, "NX_class", "NXinstrument")
    snap = snapshot()
    if not isinstance(snap, Mapping):
        raise TypeError(f"station.snapshot() returned {type(snap).__name__}, not a mapping")
    _write_tree(instrument, snap, fresh=True)

    grp = _new_group(entry, "sample")
    _new_attr(grp, "NX_class", "NXsample")
    _write_tree(grp, sample, fresh=True)
    if "name" in sample:
        write_value(grp, "name", str(sample["name"]))

    grp = _new_group(entry, "settings")
    _new_attr(grp, "NX_class", "NXparameters")
    _write_tree(grp, settings, fresh=True)


def write_outcome(
    entry: h5py.Group,
    *,
    safe_state: Mapping[str, str],
    all_safe: bool,
    status: str,
    reason: str,
    stop: tuple[str, str, float] | None,
    stop_delivered: bool,
    end_time: str,
    duration_s: float,
) -> None:
    """Write how the run ended: safe state, status, reason, stop request, end and duration."""
    if "safe_state" in entry:
        del entry["safe_state"]
    safe = entry.create_group("safe_state")
    safe.attrs["NX_class"] = "NXcollection"
    safe.attrs["all_safe"] = np.bool_(all_safe)
    write_tree(safe, safe_state)
    if "status" in entry:
        entry["status"][()] = status
    else:
        write_value(entry, "status", status)
    write_value(entry, "abort_reason", reason)
    if stop is not None:
        stop_reason, source, at_s = stop
        ds = write_value(entry, "stop_request", stop_reason)
        ds.attrs["source"] = source
        ds.attrs["time_s"] = at_s
        ds.attrs["delivered"] = np.bool_(stop_delivered)
    write_value(entry, "end_time", end_time)
    duration = write_value(entry, "duration_s", float(duration_s))
    duration.attrs["units"] = "s"


# --------------------------------------------------------------------------- NXdata


def _check_nxdata(
    entry: h5py.Group,
    name: str,
    fields: list[Field],
    signal: str,
    axes: list[str],
    title: str,
    path: Path,
) -> None:
    """Every check of :func:`create_nxdata` (ValueError/TypeError), before anything is made."""
    check_name(name, "data name")
    if name in entry:
        raise ValueError(f"/entry/{name} already exists in {path}")
    if not fields:
        raise ValueError(f"data {name!r} needs at least one field")
    for f in fields:
        if not isinstance(f, Field):
            raise TypeError(f"data {name!r}: fields must be Field objects, got {f!r}")
    names = [f.name for f in fields]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"data {name!r}: duplicate field names {dupes}")
    if signal not in names:
        raise ValueError(f"data {name!r}: signal {signal!r} is not one of the fields {names}")
    if not axes:
        raise ValueError(f"data {name!r}: at least one axis is needed")
    for axis in axes:
        if axis not in names:
            raise ValueError(f"data {name!r}: axis {axis!r} is not one of the fields {names}")
        if axis == signal:
            raise ValueError(f"data {name!r}: {axis!r} cannot be both signal and axis")
    if len(set(axes)) != len(axes):
        raise ValueError(f"data {name!r}: duplicate axes {axes}")
    if title and "title" in names:
        raise ValueError(f"data {name!r}: a field named 'title' clashes with the title")


def create_nxdata(
    entry: h5py.Group,
    name: str,
    fields: Sequence[Field],
    *,
    signal: str,
    axes: Sequence[str] | str,
    title: str,
    path: Path,
) -> h5py.Group:
    """Create the NXdata group ``/entry/<name>``: one empty, chunked, resizable 1-D dataset per
    field (``units``, ``long_name``); the first NXdata becomes ``/entry@default``.

    ``path`` (the run file) names the file in messages.

    Raises
    ------
    ValueError, TypeError
        As :meth:`~labgyro.run.Run.create_data`.
    """
    fields = list(fields)
    axes_list = [axes] if isinstance(axes, str) else list(axes)
    _check_nxdata(entry, name, fields, signal, axes_list, title, path)
    group = _new_group(entry, name)
    _new_attr(group, "NX_class", "NXdata")
    _new_attr(group, "signal", signal)
    _new_array_attr(group, "axes", _str_array(tuple(axes_list)))
    for axis in axes_list:
        _new_array_attr(group, f"{axis}_indices", np.array(0, dtype=np.int32))
    if title:
        _new_leaf(group, "title", title)
    for f in fields:
        ds = _new_extendable(group, f.name, f.h5_dtype())
        _new_attr(ds, "units", f.units)
        _new_attr(ds, "long_name", f.long_name or f.name)
    if not h5py.h5a.exists(entry.id, b"default"):
        _new_attr(entry, "default", name)
    return group


def column_array(data: str, field: Field, values: ArrayLike) -> np.ndarray:
    """``values`` as the 1-D array that column ``field`` of the NXdata ``data`` stores."""
    arr = np.asarray(values)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise ValueError(f"{data}: column {field.name!r} must be 1-D, got shape {arr.shape}")
    if field.dtype == "str":
        return np.array([str(v) for v in arr], dtype=object)
    try:
        return arr.astype(field.h5_dtype(), casting="same_kind", copy=False)
    except TypeError as exc:
        raise TypeError(
            f"{data}: column {field.name!r} of dtype {arr.dtype} cannot be stored as {field.dtype}"
        ) from exc


def append_columns(
    group: h5py.Group,
    arrays: Mapping[str, np.ndarray],
    start: int,
    datasets: Mapping[str, h5py.Dataset] | None = None,
) -> int:
    """Extend the datasets of ``group`` from row ``start`` with ``arrays``; the new length.

    ``datasets`` (column -> the group's dataset, kept by a caller that writes the same
    group again and again) spares one HDF5 look-up per column and call.
    """
    stop = start
    for fname, arr in arrays.items():
        ds = datasets[fname] if datasets is not None else group[fname]
        stop = start + len(arr)
        extend_dataset(ds, start, arr)
    return stop


def extend_dataset(ds: h5py.Dataset, start: int, values: np.ndarray) -> None:
    """Resize the 1-D dataset ``ds`` to ``start + len(values)`` rows and write ``values``
    from row ``start``: ``ds.resize(...)`` then ``ds[start:] = values``, in the HDF5 calls
    h5py's low-level API makes for them (a third of the high-level calls' Python, ~35 µs
    instead of ~100 µs per column, which a run pays for every column at every flush).

    Numeric and bool values in the dataset's own dtype (what a run's columns are) go that
    way, byte for byte the same; anything else (text, another dtype) through h5py's
    high-level assignment, which converts it.
    """
    m = len(values)
    stop = start + m
    arr = np.asarray(values)
    if arr.dtype != ds.dtype or arr.dtype.kind not in "biuf" or arr.ndim != 1:
        ds.resize((stop,))
        ds[start:stop] = values
        return
    did = ds.id
    did.set_extent((stop,))
    if m == 0:
        return
    file_space = did.get_space()
    file_space.select_hyperslab((start,), (m,))
    did.write(h5s.create_simple((m,)), file_space, np.ascontiguousarray(arr))


# --------------------------------------------------------------------------- results


def _check_result(name: str, res: Result) -> tuple[Any, str | None, float | None]:
    check_name(name, "result name")
    if not isinstance(res, Result):
        raise TypeError(f"result {name!r} must be a Result, got {res!r}")
    value: Any = res.value
    if isinstance(value, np.generic):
        value = value.item()
    if not isinstance(value, bool | int | float | str):
        raise TypeError(f"result {name!r}: value must be float, int, str or bool, got {value!r}")
    if res.units is not None and not isinstance(res.units, str):
        raise TypeError(f"result {name!r}: units must be str or None")
    error = None
    if res.error is not None:
        try:
            error = float(res.error)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"result {name!r}: error must be a number, got {res.error!r}") from exc
    return value, res.units, error


def check_results(
    results: Mapping[str, Result],
) -> dict[str, tuple[Any, str | None, float | None]]:
    """name -> (value, units, error) of every result, all checked before anything is written.

    Raises
    ------
    ValueError
        A bad name, or two results whose datasets would collide.
    TypeError
        A value that is not float/int/str/bool, or a non-numeric error.
    """
    planned: dict[str, str] = {}
    checked: dict[str, tuple[Any, str | None, float | None]] = {}
    for name, res in results.items():
        value, units, error = _check_result(name, res)
        ds_names = [name] + ([f"{name}_error"] if error is not None else [])
        for ds_name in ds_names:
            if ds_name in planned:
                raise ValueError(
                    f"results {planned[ds_name]!r} and {name!r} both need dataset {ds_name!r}"
                )
            planned[ds_name] = name
        checked[name] = (value, units, error)
    return checked


def write_results(
    entry: h5py.Group, checked: Mapping[str, tuple[Any, str | None, float | None]]
) -> None:
    """Write results checked by :func:`check_results` into ``/entry/results``."""
    group = entry.get("results")
    fresh = group is None  # a group made here: no member to replace, none looked up
    if group is None:
        group = entry.create_group("results")
        group.attrs["NX_class"] = "NXcollection"
    for name, (value, units, error) in checked.items():
        err_name = f"{name}_error"
        if not fresh:
            if err_name in group and "error_of" in group[err_name].attrs:
                del group[err_name]
            if name in group:
                del group[name]
        ds = _new_leaf(group, name, value)  # a new dataset: no attributes yet
        if units is not None:
            _new_attr(ds, "units", units)
        if error is not None:
            if not fresh and err_name in group:
                del group[err_name]
            eds = _new_leaf(group, err_name, error)
            _new_attr(eds, "error_of", name)
            if units is not None:
                _new_attr(eds, "units", units)


# --------------------------------------------------------------------------- logs


def append_log(
    entry: h5py.Group,
    name: str,
    values: np.ndarray,
    times: np.ndarray,
    *,
    units: str,
    long_name: str,
    start_time: str,
) -> None:
    """Append ``values`` at ``times`` to the NXlog ``/entry/logs/<name>``, creating it."""
    logs = entry.get("logs")
    if logs is None:
        logs = entry.create_group("logs")
        logs.attrs["NX_class"] = "NXcollection"
    grp = logs.get(name)
    if grp is None:
        grp = logs.create_group(name)
        grp.attrs["NX_class"] = "NXlog"
        t_ds = grp.create_dataset(
            "time", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,), dtype="f8"
        )
        t_ds.attrs["units"] = "s"
        t_ds.attrs["start"] = start_time
        v_ds = grp.create_dataset(
            "value", shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,), dtype="f8"
        )
        v_ds.attrs["units"] = units
        v_ds.attrs["long_name"] = long_name or name
    else:
        old_units = grp["value"].attrs.get("units", "")
        if old_units != units:
            raise ValueError(f"log {name!r} has units {old_units!r}, not {units!r}")
    append_columns(grp, {"time": times, "value": values}, grp["value"].shape[0])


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


def _member(group: h5py.Group, name: str) -> Any:
    """``group[name]``, or None when there is no such link (no KeyError raised and caught:
    h5py builds its message from HDF5's error stack)."""
    return group[name] if group.id.links.exists(name.encode("utf-8")) else None


def _table_group(entry: h5py.Group, parts: list[str], path: str) -> h5py.Group:
    """``/entry/<path>``, created (with NXcollection parents) if needed."""
    group = entry
    for part in parts:
        sub = _member(group, part)
        if sub is None:
            sub = _new_group(group, part)
            _new_attr(sub, "NX_class", "NXcollection")
        elif not isinstance(sub, h5py.Group):
            raise ValueError(f"table {path!r}: {sub.name} exists and is not a group")
        group = sub
    return group


def _cast_cell(
    path: str, col: str, ds_dtype: np.dtype[Any], text: bool, value: Any, dtype: np.dtype[Any]
) -> Any:
    """``value`` as stored in an existing column of dtype ``ds_dtype`` (``text``: a string
    column; TypeError if it does not fit)."""
    if text:
        if dtype is not STR_DTYPE:
            raise TypeError(f"table {path!r}: column {col!r} holds text, got {value!r}")
        return value
    if dtype is STR_DTYPE or not np.can_cast(dtype, ds_dtype, casting="same_kind"):
        raise TypeError(f"table {path!r}: column {col!r} of dtype {ds_dtype} cannot hold {value!r}")
    return value


def _column_values(
    path: str, col: str, ds: h5py.Dataset, cells: Sequence[tuple[Any, np.dtype[Any]]]
) -> np.ndarray:
    """The cells of one column as the array its dataset ``ds`` stores (TypeError if one
    does not fit); the dataset's dtype is read once per column, not once per cell."""
    ds_dtype = ds.dtype
    text = h5py.check_string_dtype(ds_dtype) is not None
    values = [_cast_cell(path, col, ds_dtype, text, *cell) for cell in cells]
    return np.array(values, dtype=object if text else ds_dtype)


def append_table_row(
    entry: h5py.Group,
    path: str,
    row: Mapping[str, Any],
    units: Mapping[str, str] | None = None,
) -> int:
    """Append one row of scalar columns to ``/entry/<path>``; the row count after it.

    The group (NXcollection) and one extendable 1-D dataset per column are created at the
    first row, each column with a ``units`` attribute when ``units`` names it. Every later row
    must have the same columns. One row of :func:`append_table_rows`.

    Raises
    ------
    ValueError
        A bad path or column name, an empty row, columns that differ from the table's, units
        that differ from a column's, or a path that is not a table.
    TypeError
        A value that is not a float/int/bool/str scalar, or does not fit its column.
    """
    return append_table_rows(entry, path, [row], units)


def _row_cells(path: str, row: Mapping[str, Any]) -> dict[str, tuple[Any, np.dtype[Any]]]:
    """Checked column name -> (value, dtype) of one table row."""
    if not row:
        raise ValueError(f"table {path!r}: a row needs at least one column")
    return {
        check_name(c, f"table {path!r} column"): _table_cell(path, c, v) for c, v in row.items()
    }


def _table_datasets(
    group: h5py.Group,
    path: str,
    cells: Mapping[str, tuple[Any, np.dtype[Any]]],
    units: Mapping[str, str],
) -> dict[str, h5py.Dataset]:
    """The column datasets of a table (created at its first row, in h5py's low-level calls:
    the objects ``create_dataset`` and ``attrs[...]`` made), each looked up once."""
    if len(group) == 0:
        _new_attr(group, "table", True)  # a row table of Run.write_table (Resume copies these)
        created = {}
        for col, (_, dtype) in cells.items():
            ds = _new_extendable(group, col, dtype, TABLE_CHUNK_ROWS)
            if col in units:
                _new_attr(ds, "units", str(units[col]))
            created[col] = ds
        return {c: created[c] for c in sorted(created)}  # made as checked below
    columns = sorted(group)
    datasets = {c: group[c] for c in columns}
    if columns != sorted(cells) or not all(
        isinstance(ds, h5py.Dataset) and ds.ndim == 1 for ds in datasets.values()
    ):
        raise ValueError(
            f"table {path!r}: the row has the columns {sorted(cells)}, the table {columns}"
        )
    for col, unit in units.items():  # units are fixed by the first row
        old = datasets[col].attrs.get("units")
        if old is None or str(old) != str(unit):
            raise ValueError(f"table {path!r}: column {col!r} has units {old!r}, not {unit!r}")
    return datasets


class _TableHandles:
    """The checked column datasets of one table and the units they were checked with
    (kept by a writer between calls: a truth table of 22 columns written every wall second
    otherwise looks up, lists and checks the units of every column each time)."""

    def __init__(self, datasets: dict[str, h5py.Dataset], units: Mapping[str, str]) -> None:
        self.datasets = datasets
        self.columns = sorted(datasets)
        self.units = dict(units)


def append_table_rows(
    entry: h5py.Group,
    path: str,
    rows: Sequence[Mapping[str, Any]],
    units: Mapping[str, str] | None = None,
    handles: dict[str, Any] | None = None,
) -> int:
    """Append rows of scalar columns to ``/entry/<path>`` at once; the row count after them.

    As :func:`append_table_row` for each row in turn, but every column dataset is looked up
    and resized once per call (a table written at every poll costs ~100 HDF5 calls per row
    otherwise). Nothing is written when a row is refused. No rows: nothing to do.
    ``handles`` (a dict the caller keeps, path -> the table's checked datasets) spares the
    look-ups and checks of the datasets on the next call with the same units.

    Raises
    ------
    ValueError, TypeError
        As :func:`append_table_row`, for any of the rows.
    """
    parts = _table_parts(path)
    cell_rows = [_row_cells(path, row) for row in rows]
    if not cell_rows:
        return _table_length(entry, parts)
    cells = cell_rows[0]
    for other in cell_rows[1:]:
        if sorted(other) != sorted(cells):
            raise ValueError(
                f"table {path!r}: rows with the columns {sorted(cells)} and {sorted(other)}"
            )
    datasets = _checked_datasets(entry, parts, path, cells, dict(units or {}), handles)
    columns = {
        c: _column_values(path, c, ds, [r[c] for r in cell_rows]) for c, ds in datasets.items()
    }
    return _extend_table(datasets, columns, len(cell_rows))


def _table_parts(path: object) -> list[str]:
    """The checked member names of a table path ``"a/b/c"``."""
    if not isinstance(path, str):
        raise ValueError(f"table path must be a string, got {path!r}")
    return [check_name(p, f"table path {path!r} part") for p in path.strip("/").split("/")]


def _table_length(entry: h5py.Group, parts: list[str]) -> int:
    """Rows of the table at ``parts`` (0 when there is none yet)."""
    group = entry.get("/".join(parts))
    return len(group[sorted(group)[0]]) if isinstance(group, h5py.Group) and group else 0


def _checked_datasets(
    entry: h5py.Group,
    parts: list[str],
    path: str,
    cells: Mapping[str, tuple[Any, np.dtype[Any]]],
    units: dict[str, str],
    handles: dict[str, Any] | None,
) -> dict[str, h5py.Dataset]:
    """The column datasets of the table ``path`` for a row of ``cells`` (created at its
    first row; checked against the row's columns and ``units``, or taken from ``handles``
    where they were checked with the same units)."""
    unknown_units = sorted(set(units) - set(cells))
    if unknown_units:
        raise ValueError(f"table {path!r}: units given for unknown columns {unknown_units}")
    kept = handles.get(path) if handles is not None else None
    if isinstance(kept, _TableHandles) and kept.units == units:
        if sorted(cells) != kept.columns:
            raise ValueError(
                f"table {path!r}: the row has the columns {sorted(cells)}, the table {kept.columns}"
            )
        return kept.datasets
    datasets = _table_datasets(_table_group(entry, parts, path), path, cells, units)
    if handles is not None:
        handles[path] = _TableHandles(datasets, units)
    return datasets


def _extend_table(
    datasets: Mapping[str, h5py.Dataset], columns: Mapping[str, np.ndarray], m: int
) -> int:
    """Append the ``m`` rows of ``columns`` (checked, in each dataset's dtype) to the
    table's ``datasets``, one resize and one write per column; the row count after them."""
    n = int(next(iter(datasets.values())).shape[0])
    for col, values in columns.items():
        extend_dataset(datasets[col], n, values)
    return n + m


def _column_cells(path: str, col: str, values: Any) -> tuple[np.ndarray, np.dtype[Any]]:
    """A table column given whole: its values as a 1-D array and the dtype of a new column
    (as :func:`_table_cell` gives for each of its cells; TypeError for any other kind)."""
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise ValueError(f"table {path!r}: column {col!r} must be 1-D, got shape {arr.shape}")
    kind = arr.dtype.kind
    if kind == "b":
        return arr, np.dtype(bool)
    if kind in "iu":
        return arr, np.dtype("i8")
    if kind == "f":
        return arr, np.dtype("f8")
    if kind in "UO" and all(isinstance(v, str) for v in arr.tolist()):
        return arr.astype(object), STR_DTYPE
    raise TypeError(
        f"table {path!r}: column {col!r} must hold floats, ints, bools or str, got {arr.dtype}"
    )


def append_table_columns(
    entry: h5py.Group,
    path: str,
    columns: Mapping[str, Any],
    units: Mapping[str, str] | None = None,
    handles: dict[str, Any] | None = None,
) -> int:
    """Append rows given as columns (name -> 1-D sequence, all of one length) to the table
    ``/entry/<path>``; the row count after them.

    The same table and the same stored values as :func:`append_table_rows` with those
    rows, each column's kind checked once rather than each cell's (a truth table of ~25
    columns is written every wall second from hundreds of rows). Nothing is written when a
    column is refused; no rows: nothing to do.

    Raises
    ------
    ValueError
        As :func:`append_table_row`; also a column that is not 1-D or columns of different
        lengths.
    TypeError
        A column that does not hold floats, ints, bools or str, or does not fit its dataset.
    """
    parts = _table_parts(path)
    if not columns:
        raise ValueError(f"table {path!r}: a row needs at least one column")
    given = {
        check_name(c, f"table {path!r} column"): _column_cells(path, c, v)
        for c, v in columns.items()
    }
    lengths = {c: len(a) for c, (a, _) in given.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"table {path!r}: columns of different lengths {lengths}")
    m = next(iter(lengths.values()))
    if m == 0:
        return _table_length(entry, parts)
    cells = {c: (a[0], dtype) for c, (a, dtype) in given.items()}
    datasets = _checked_datasets(entry, parts, path, cells, dict(units or {}), handles)
    stored: dict[str, np.ndarray] = {}
    for col, ds in datasets.items():
        arr, dtype = given[col]
        ds_dtype = ds.dtype  # h5py builds it from the HDF5 type at each read
        text = h5py.check_string_dtype(ds_dtype) is not None
        _cast_cell(path, col, ds_dtype, text, arr[0], dtype)  # the column's kind, once
        stored[col] = arr if text else arr.astype(ds_dtype, copy=False)
    return _extend_table(datasets, stored, m)
