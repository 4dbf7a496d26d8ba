"""Appending to an existing run file: what a resumed :class:`~labgyro.run.Run` writes.

A resumed run opens its file in place (``h5py.File(path, "r+")``) and never rewrites what
the earlier sessions recorded: their rows, time axes, ``start_time``, logs, suspensions and
tables stay bit-identical. What it does write:

* ``/entry/resumes/resume_<k>`` (NXcollection, one per resume): the session's
  ``start_time``, its ``time_offset_s`` (the run time at which it started: 1 s after the
  latest time in the file), how the file read before it (``previous_status``,
  ``previous_abort_reason``, ``previous_end_time``, ``previous_duration_s``,
  ``previous_stop_request``, ``previous_safe_state`` as JSON), the session's settings and
  instrument snapshot (JSON), and at its end ``status`` and ``end_time``;
* ``/entry/status`` back to ``running`` (the earlier outcome datasets ``end_time``,
  ``duration_s``, ``abort_reason``, ``stop_request`` moved into the resume record), the
  ``resumed_*`` keys of ``/entry/settings`` updated;
* ``/entry/partial_rows`` (a row table: ``data``, ``start``, ``stop``, ``session``,
  ``reason``): rows ``start:stop`` of the NXdata ``data`` recorded by an interrupted step,
  kept in place and redone after them. :func:`~labgyro.run.read_run` leaves them out of
  ``RunFile.data`` and gives them in ``RunFile.partial``.

New samples go on the same time axis after the offset, so every axis stays monotonic.

A file left by a killed process (``/entry/status`` still ``running``) is first copied, group
by group and dataset by dataset (every value within each dataset's extent, every attribute
with its dtype, the same chunks, maximum shape and fill value), into a fresh file that then
replaces it (:func:`rebuild_unclosed`): HDF5 does not promise that a file whose writer died
can be written again, only that it reads. A resumed thermal run met "bad heap index" writing
into the global heap of its strings, and ``H5Ocopy`` fails on the same file: it copies whole
chunks, and a chunk flushed after the dataset's last extent may hold string references to
heap objects that were never written; the copy reads within the extent only. A file closed by
its run is appended to as it is.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labgyro.run._matrix import is_table_matrix, read_table_matrix
from labgyro.run._nexus import read_tree
from labgyro.run._writer import Field, write_tree, write_value

__all__ = [
    "PARTIAL_TABLE",
    "RESUMES_GROUP",
    "last_time_s",
    "rebuild_unclosed",
    "reopen_entry",
    "reopen_nxdata",
    "write_resume_outcome",
]

#: The row table listing the partial rows of the NXdata groups.
PARTIAL_TABLE = "partial_rows"
#: The group holding one record per resume.
RESUMES_GROUP = "resumes"
#: The outcome datasets of ``/entry`` that a resume moves into its record.
_OUTCOME = ("end_time", "duration_s", "abort_reason", "stop_request")


def _max_of(ds: h5py.Dataset) -> float:
    """The largest finite value of a 1-D numeric dataset (-inf if none)."""
    if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or ds.dtype.kind not in "fiu":
        return -math.inf
    values = np.asarray(ds[()], dtype=float)
    values = values[np.isfinite(values)]
    return float(values.max()) if values.size else -math.inf


def last_time_s(entry: h5py.Group) -> float:
    """The latest run time recorded in ``entry`` (s; 0 if none): every NXdata ``time``
    column, every log's and the suspensions' times, every row table's ``time_s`` (a
    matrix table's ``time_s`` column too), and the
    earlier ``duration_s``."""
    latest = 0.0
    found: list[float] = []

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset) and name.rsplit("/", 1)[-1] in (
            "time",
            "time_s",
            "end_time",
        ):
            found.append(_max_of(obj))
        elif is_table_matrix(obj) and obj.shape[0]:  # a matrix table's time_s column
            times = read_table_matrix(obj).get("time_s")
            if times is not None:
                finite = times[np.isfinite(times)]
                found.append(float(finite.max()) if finite.size else -math.inf)

    entry.visititems(visit)
    duration = entry.get("duration_s")
    if isinstance(duration, h5py.Dataset) and duration.shape == ():
        value = float(np.asarray(duration[()], dtype=float))
        found.append(value if math.isfinite(value) else -math.inf)
    for value in found:
        latest = max(latest, value)
    return latest


def _json(value: Any) -> str:
    return json.dumps(value, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


def reopen_entry(
    f: h5py.File,
    *,
    start_time: str,
    time_offset_s: float,
    settings: Mapping[str, Any],
    snapshot: Mapping[str, Any],
) -> tuple[str, int]:
    """Prepare ``/entry`` of an existing run file for a resumed session.

    Returns the file's own ``start_time`` (kept) and the number of this resume (1, 2 ...).

    Raises
    ------
    ValueError
        The file has no ``/entry`` group or no ``start_time``.
    """
    entry = f.get("entry")
    if not isinstance(entry, h5py.Group) or "start_time" not in entry:
        raise ValueError(f"{f.filename} has no /entry with a start_time: not a run file")
    file_start = entry["start_time"][()]
    file_start = file_start.decode() if isinstance(file_start, bytes) else str(file_start)
    resumes = entry.require_group(RESUMES_GROUP)
    resumes.attrs["NX_class"] = "NXcollection"
    k = 1
    while f"resume_{k}" in resumes:
        k += 1
    rec = resumes.create_group(f"resume_{k}")
    rec.attrs["NX_class"] = "NXcollection"
    write_value(rec, "start_time", start_time)
    offset = write_value(rec, "time_offset_s", float(time_offset_s))
    offset.attrs["units"] = "s"
    status = entry.get("status")
    write_value(rec, "previous_status", _text(status))
    for name in _OUTCOME:
        ds = entry.get(name)
        if isinstance(ds, h5py.Dataset):
            write_value(rec, f"previous_{name}", _text(ds) if ds.dtype.kind in "OSU" else ds[()])
            del entry[name]
    safe = entry.get("safe_state")
    if isinstance(safe, h5py.Group):
        write_value(rec, "previous_safe_state", _json(read_tree(safe)))
    write_value(rec, "settings", _json(dict(settings)))
    write_value(rec, "instrument", _json(dict(snapshot)))
    write_value(entry, "status", "running")
    grp = entry.get("settings")
    if isinstance(grp, h5py.Group):
        write_tree(grp, {key: v for key, v in settings.items() if key.startswith("resumed_")})
    return file_start, k


def _text(ds: Any) -> str:
    if not isinstance(ds, h5py.Dataset):
        return ""
    value = ds[()]
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def write_resume_outcome(entry: h5py.Group, k: int, *, status: str, end_time: str) -> None:
    """The end of resume ``k``'s session in its record."""
    rec = entry.get(f"{RESUMES_GROUP}/resume_{k}")
    if isinstance(rec, h5py.Group):
        write_value(rec, "status", status)
        write_value(rec, "end_time", end_time)


def _same_dtype(ds: h5py.Dataset, f: Field) -> bool:
    if f.dtype == "str":
        return h5py.check_string_dtype(ds.dtype) is not None
    return bool(ds.dtype == f.h5_dtype())


def reopen_nxdata(
    entry: h5py.Group, name: str, fields: Sequence[Field], path: Path
) -> tuple[h5py.Group, int, int]:
    """The existing NXdata ``/entry/<name>`` for appending: the group, the rows every column
    has and the rows the longest has (a process killed inside an append leaves columns of
    different lengths: the shorter ones are extended, with the fill value, to the longest).

    Raises
    ------
    ValueError
        Not an NXdata group, or its columns are not ``fields`` (names and dtypes).
    """
    group = entry[name]
    if not isinstance(group, h5py.Group) or group.attrs.get("NX_class") != "NXdata":
        raise ValueError(f"/entry/{name} of {path} exists and is not an NXdata group")
    bad = [
        f.name
        for f in fields
        if not isinstance(group.get(f.name), h5py.Dataset) or not _same_dtype(group[f.name], f)
    ]
    if bad:
        raise ValueError(
            f"/entry/{name} of {path}: its columns {bad} are missing or of another type; "
            "it cannot be appended to"
        )
    lengths = [int(group[f.name].shape[0]) for f in fields]
    shortest, longest = min(lengths), max(lengths)
    if shortest != longest:
        for f in fields:
            group[f.name].resize((longest,))
    return group, shortest, longest


def _unclosed(path: Path) -> bool:
    """Whether the run file at ``path`` was left ``running`` (its writer died)."""
    with h5py.File(path, "r", locking=False) as f:
        status = f.get("entry/status")
        return isinstance(status, h5py.Dataset) and _text(status) == "running"


#: Rows per slice when a rebuilt dataset is copied (bounded memory for long recordings).
_COPY_ROWS = 1 << 20


def _copy_attrs(src: h5py.HLObject, dst: h5py.HLObject) -> None:
    for name in src.attrs:
        dst.attrs.create(name, src.attrs[name], dtype=src.attrs.get_id(name).dtype)


def _copy_dataset(ds: h5py.Dataset, parent: h5py.Group, name: str) -> None:
    """``ds`` into ``parent/name``: its values within its extent, dtype, chunks, maximum
    shape, fill value and attributes."""
    kw: dict[str, Any] = {"dtype": ds.dtype, "chunks": ds.chunks, "maxshape": ds.maxshape}
    if ds.fillvalue is not None and ds.dtype.kind not in "OSUV":
        kw["fillvalue"] = ds.fillvalue
    out = parent.create_dataset(name, shape=ds.shape, **kw)
    if ds.ndim == 0:
        out[()] = ds[()]
    elif ds.size:
        for start in range(0, ds.shape[0], _COPY_ROWS):
            stop = min(start + _COPY_ROWS, ds.shape[0])
            out[start:stop] = ds[start:stop]
    _copy_attrs(ds, out)


def _copy_group(src: h5py.Group, dst: h5py.Group) -> None:
    _copy_attrs(src, dst)
    for name in src:
        obj = src[name]
        if isinstance(obj, h5py.Group):
            _copy_group(obj, dst.create_group(name))
        elif isinstance(obj, h5py.Dataset):
            _copy_dataset(obj, dst, name)


def rebuild_unclosed(path: Path) -> bool:
    """Copy a run file whose writer died into a fresh file that replaces it (module docs);
    True if it was rebuilt. Every value (within each dataset's extent) and attribute stays
    what it was; the copy replaces the file atomically, and nothing changes if the copy
    fails (e.g. no space: ``OSError``)."""
    path = Path(path)
    if not _unclosed(path):
        return False
    tmp = path.with_name(f".{path.name}.rebuilt-{os.getpid()}")
    try:
        with h5py.File(path, "r", locking=False) as src, h5py.File(tmp, "w") as dst:
            _copy_group(src, dst)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
    return True
