"""Reading run files: :func:`read_run` -> :class:`RunFile`, :func:`read_tree`, :func:`read_value`.

A run file is an HDF5 file laid out as NeXus (``NXroot`` / ``NXentry`` / ``NXdata`` ...),
written by :mod:`labgyro.run._writer` under the :class:`~labgyro.run.Run` lifecycle.
:func:`read_tree` gives back the nested mapping :func:`~labgyro.run.write_tree` stored (the
encoding rules are in :mod:`labgyro.run._writer`); :func:`read_run` reads a whole run file
into a :class:`RunFile`, which is what ``labgyro analyze`` works from.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labgyro.run._heap import HeapGuardFile
from labgyro.run._validate import InputFileError, validate_h5

__all__ = [
    "NotARunFileError",
    "Result",
    "RunFile",
    "error_partner",
    "iso_time",
    "json_error_key",
    "open_run_file",
    "read_results",
    "read_run",
    "read_tree",
    "read_value",
    "results_json",
    "window_slices",
]


@dataclass(frozen=True)
class Result:
    """One scalar result of a procedure.

    Parameters
    ----------
    value : float | int | str | bool
        The result.
    units : str | None
        Its units (``None`` for dimensionless, textual or boolean results).
    error : float | None
        Its one-sigma uncertainty, in the same units, if known.
    """

    value: float | int | str | bool
    units: str | None
    error: float | None = None


#: Unit suffixes the error's ``_err`` goes before in the JSON form (``f0_err_hz``).
_ERR_BEFORE = ("_hz", "_f", "_v")


def json_error_key(name: str) -> str:
    """The JSON key of the error of result ``name``: ``f0_hz`` -> ``f0_err_hz``,
    ``cp_f`` -> ``cp_err_f``, ``pull_in_estimate_v`` -> ``pull_in_estimate_err_v``, any
    other ``x`` -> ``x_err``."""
    suffix = next((u for u in _ERR_BEFORE if name.endswith(u)), "")
    return f"{name[: len(name) - len(suffix)]}_err{suffix}"


def results_json(results: Mapping[str, Result], *, groups: Iterable[str] = ()) -> dict[str, Any]:
    """The command line's JSON form of ``results`` (the one conversion from :class:`Result`):
    ``name: value`` and, for a result with an error, ``<stem>_err<unit>: error``
    (``f0_err_hz``, ``cp_err_f``, ``q_err``). A result named ``<group>_<name>`` for one of
    ``groups`` goes into the nested object ``<group>: {name: ...}`` (three-omega's
    ``drive_f0_hz`` -> ``drive: {f0_hz}``).

    Parameters
    ----------
    results : mapping of str to Result
        As :func:`read_run` or a procedure's outcome gives them.
    groups : iterable of str
        Name prefixes whose results are nested under their prefix.

    Returns
    -------
    dict
        JSON-ready values (NaN is left to the strict JSON encoder, which writes ``null``).
    """
    heads = tuple(groups)
    out: dict[str, Any] = {}
    for name, r in results.items():
        target, key = out, name
        head = next((g for g in heads if name.startswith(f"{g}_")), None)
        if head is not None:
            target, key = out.setdefault(head, {}), name[len(head) + 1 :]
        target[key] = r.value
        if r.error is not None:
            target[json_error_key(key)] = r.error
    return out


@dataclass
class RunFile:
    """Everything :func:`read_run` found in a run file.

    ``status`` is the string stored in the file (``"running"``, ``"completed"``, ``"aborted"``
    or ``"failed"``). A file whose status is still ``"running"`` was not closed by its
    :class:`~labgyro.run.Run` (the process was killed or is still running): ``interrupted`` is
    then True.
    """

    path: Path
    procedure: str
    status: str
    interrupted: bool
    start_time: str
    end_time: str | None
    duration_s: float | None
    abort_reason: str
    program_version: str
    git_commit: str
    clock: str
    settings: dict[str, Any] = field(default_factory=dict)
    sample: dict[str, Any] = field(default_factory=dict)
    instrument: dict[str, Any] = field(default_factory=dict)
    results: dict[str, Result] = field(default_factory=dict)
    #: NXdata name -> field name -> 1-D array
    data: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    #: NXdata name -> field name -> units
    units: dict[str, dict[str, str]] = field(default_factory=dict)
    #: NXdata name -> name of its signal field
    signals: dict[str, str] = field(default_factory=dict)
    #: NXdata name -> names of its axis fields
    axes: dict[str, list[str]] = field(default_factory=dict)
    #: NXlog name -> {"time": array (s since start), "value": array, "units": str}
    logs: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: instrument name -> "ok" or the error text of its safe-state call
    safe_state: dict[str, str] = field(default_factory=dict)
    all_safe: bool | None = None
    #: NXdata name -> field name -> the rows flagged partial (``/entry/partial_rows``: the
    #: samples of a step interrupted before a resume, kept in the file, redone after them),
    #: left out of :attr:`data`
    partial: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    #: one dict per resume of the run (``/entry/resumes``): ``start_time``,
    #: ``time_offset_s``, ``previous_status`` ... (see :mod:`labgyro.run._append`)
    resumes: list[dict[str, Any]] = field(default_factory=list)
    #: NXdata name -> how its columns were read when ``read_run(max_rows=...)`` read only
    #: windows of a long group: ``rows`` (in the file), ``read`` (rows in :attr:`data`),
    #: ``windows`` and ``window_rows`` (:func:`window_slices`); empty for a whole read
    windowed: dict[str, dict[str, int]] = field(default_factory=dict)


def iso_time(epoch_s: float) -> str:
    """ISO 8601 text, with the local UTC offset, of POSIX time ``epoch_s``."""
    return datetime.fromtimestamp(epoch_s, tz=UTC).astimezone().isoformat()


# --------------------------------------------------------------------------- reading


class NotARunFileError(ValueError):
    """The file exists but is not a labgyro run file (no ``/entry`` group, not HDF5)."""


def open_run_file(path: str | Path, *, guard_heap: bool = True) -> h5py.File:
    """Open a run file read-only, also while a run is still writing it.

    By default through :class:`~labgyro.run._heap.HeapGuardFile`, so that a corrupted
    global heap (the file's strings) raises :class:`~labgyro.run._heap.CorruptHeapError`
    (an ``OSError``) where libhdf5 would hang. Without the guard, it tries a SWMR read
    without the HDF5 file lock first (the writer's lock does not block readers), then a
    plain read without the lock (files written without SWMR).

    Parameters
    ----------
    path : str | Path
        The run file.
    guard_heap : bool
        False only for a file that :func:`~labgyro.run.validate_h5` checked (every
        collection its strings refer to): :func:`read_run` reads its data that way, at the
        speed of HDF5's own file driver (the guard's Python reads cost ~4 µs each, twice
        the time of reading a 3 h record's columns).

    Raises
    ------
    FileNotFoundError
        No file at ``path``.
    NotARunFileError
        The file is not HDF5.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no run file at {p}" + (" (a folder)" if p.is_dir() else ""))
    if guard_heap:
        raw = HeapGuardFile(p)
        try:
            f = h5py.File(raw, "r")
        except (OSError, ValueError) as exc:  # opening reads no global heap: not HDF5
            raw.close()
            raise NotARunFileError(f"{p} cannot be opened as an HDF5 run file: {exc}") from None
        raw.use_sizes(*f.id.get_create_plist().get_sizes())
        return f
    errors: list[str] = []
    for kwargs in ({"swmr": True, "locking": False}, {"locking": False}, {}):
        try:
            return h5py.File(p, "r", **kwargs)
        except (OSError, ValueError) as exc:
            errors.append(str(exc))
    raise NotARunFileError(f"{p} cannot be opened as an HDF5 run file: {errors[-1]}")


def _attr_str(obj: h5py.HLObject, name: str, default: str = "") -> str:
    value = obj.attrs.get(name, default)
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value.item()
        if isinstance(value, bytes):
            return value.decode("utf-8", "replace")
    return str(value)


def _attr_true(obj: h5py.HLObject, name: str) -> bool:
    value = obj.attrs.get(name, False)
    try:
        return bool(value)
    except ValueError:
        return False


def _is_string_ds(ds: h5py.Dataset) -> bool:
    return h5py.check_string_dtype(ds.dtype) is not None


def read_value(ds: h5py.Dataset) -> Any:
    """The Python value of dataset ``ds`` as written by :func:`write_value`.

    Scalars come back as ``str``/``bool``/``int``/``float``, arrays as (nested) lists.
    """
    if _attr_true(ds, "none"):
        return None
    if _is_string_ds(ds):
        value = ds.asstr()[()]
        if _attr_true(ds, "json"):
            return json.loads(value)
        if isinstance(value, np.ndarray):
            return value.tolist()
        return str(value)
    value = ds[()]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):  # pragma: no cover - fixed-length strings from elsewhere
        return value.decode("utf-8", "replace")
    return value


def read_tree(group: h5py.Group) -> dict[str, Any]:
    """Read ``group`` back into the nested mapping :func:`write_tree` wrote."""
    out: dict[str, Any] = {}
    for name, obj in group.items():
        key = _attr_str(obj, "original_name", name) if "original_name" in obj.attrs else name
        if isinstance(obj, h5py.Group):
            out[key] = read_tree(obj)
        elif isinstance(obj, h5py.Dataset):
            out[key] = read_value(obj)
    return out


def _read_str(group: h5py.Group, name: str, default: str = "") -> str:
    obj = group.get(name)
    if not isinstance(obj, h5py.Dataset):
        return default
    value = read_value(obj)
    return default if value is None else str(value)


def _read_float(group: h5py.Group, name: str) -> float | None:
    obj = group.get(name)
    if not isinstance(obj, h5py.Dataset):
        return None
    try:
        return float(obj[()])
    except (TypeError, ValueError):
        return None


def error_partner(name: str, names: Iterable[str]) -> str | None:
    """The result that holds the error of ``name`` when it is stored as its own result:
    ``tcf_ppm_per_c`` -> ``tcf_err_ppm_per_c`` (``_err`` before the units), or
    ``<name>_err`` / ``<name>_error``."""
    pool = set(names)
    head, sep, tail = name.rpartition(".")
    prefix, short = (head + sep, tail) if sep else ("", name)
    candidates = [f"{name}_err", f"{name}_error"]
    candidates += [
        prefix + short[:i] + "_err" + short[i:] for i, c in enumerate(short) if c == "_" and i
    ]
    return next((c for c in candidates if c in pool and c != name), None)


def read_results(group: h5py.Group) -> dict[str, Result]:
    """The results, each with its error: the ``error_of`` dataset beside it, else the result
    that holds it when it is stored as its own result (:func:`error_partner`:
    ``tcf_err_ppm_per_c`` for ``tcf_ppm_per_c``); a non-finite error is ``None``. The same
    pairing as the catalog (:func:`~labgyro.run.summarize_run`) and the exports, so that a
    result has one shape wherever it is read."""
    return results_of_records(result_records(group))


ResultRecord = tuple[Any, str | None, str | None]
"""One dataset of ``/entry/results``: its value, its ``units`` and ``error_of`` attributes."""


def result_records(group: h5py.Group) -> dict[str, ResultRecord]:
    """Each dataset of a results group, in the file's order: name -> (value as
    :func:`read_value` gives it, ``units`` or None, ``error_of`` or None)."""
    records: dict[str, ResultRecord] = {}
    for name, ds in group.items():
        if not isinstance(ds, h5py.Dataset):
            continue
        if "error_of" in ds.attrs:
            records[name] = (float(ds[()]), None, _attr_str(ds, "error_of"))
            continue
        units = _attr_str(ds, "units") if "units" in ds.attrs else None
        records[name] = (read_value(ds), units, None)
    return records


def results_of_records(records: Mapping[str, ResultRecord]) -> dict[str, Result]:
    """The results of a results group's datasets (:func:`result_records`, in the file's
    order), each with its error, as :func:`read_results` pairs them."""
    values: dict[str, Result] = {}
    errors: dict[str, float] = {}
    for name, (value, units, error_of) in records.items():
        if error_of is not None:
            errors[error_of] = float(value)
        else:
            values[name] = Result(value=value, units=units)
    out: dict[str, Result] = {}
    for name, r in values.items():
        err = errors.get(name)
        if err is None:
            partner = error_partner(name, values)
            paired = values[partner].value if partner is not None else None
            if isinstance(paired, int | float) and not isinstance(paired, bool):
                err = float(paired)
        finite = err is not None and math.isfinite(err)
        out[name] = Result(value=r.value, units=r.units, error=err if finite else None)
    return out


def _read_1d(ds: h5py.Dataset) -> np.ndarray:
    if _is_string_ds(ds):
        return np.asarray(ds.asstr()[()], dtype=object)
    return np.asarray(ds[()])


def _read_rows(ds: h5py.Dataset, rows: slice) -> np.ndarray:
    if _is_string_ds(ds):
        return np.asarray(ds.asstr()[rows], dtype=object)
    return np.asarray(ds[rows])


def _decode_list(value: Any) -> list[str]:
    if isinstance(value, str | bytes):
        value = [value]
    return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in np.ravel(value)]


def read_run(path: str | Path, *, max_rows: int | None = None) -> RunFile:
    """Read the run file at ``path``.

    Parameters
    ----------
    path : str | Path
        The run file.
    max_rows : int, optional
        Read at most about this many rows of an NXdata group (for display: a report of a
        3 h zero-rate record): a longer group is read as evenly spaced windows of
        consecutive rows (:func:`window_slices`), the same rows of every column, and
        :attr:`RunFile.windowed` says how. None (the default) reads every row, as every
        analysis needs.

    Raises
    ------
    FileNotFoundError
        No file at ``path``.
    ValueError
        The file has no ``/entry`` NXentry group (not a labgyro run file), or is refused by
        :func:`~labgyro.run.validate_h5` (an ``InputFileError``: dangling or external links,
        huge declared datasets, a bad ``rate_hz``).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no run file at {path}")
    validate_h5(path)  # its checks before any data is read
    try:
        return _read_run(path, max_rows)
    except (KeyError, IndexError, TypeError, RuntimeError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise InputFileError(f"{path}: cannot read it as a run file: {exc}") from None


def _read_run(path: Path, max_rows: int | None = None) -> RunFile:
    with open_run_file(path, guard_heap=False) as f:  # validate_h5 checked its heap
        entry = f.get("entry")
        if not isinstance(entry, h5py.Group):
            raise ValueError(f"{path} is not a labgyro run file: it has no /entry group")
        status = _read_str(entry, "status", "unknown")
        program = entry.get("program_name")
        run = RunFile(
            path=path,
            procedure=_read_str(entry, "procedure"),
            status=status,
            interrupted=status == "running",
            start_time=_read_str(entry, "start_time"),
            end_time=_read_str(entry, "end_time") if "end_time" in entry else None,
            duration_s=_read_float(entry, "duration_s"),
            abort_reason=_read_str(entry, "abort_reason"),
            program_version=_attr_str(program, "version") if program is not None else "",
            git_commit=(
                _attr_str(program, "git_commit", "unknown") if program is not None else "unknown"
            ),
            clock=_read_str(entry, "clock"),
        )
        for attr, group_name in (
            ("settings", "settings"),
            ("sample", "sample"),
            ("instrument", "instrument"),
        ):
            grp = entry.get(group_name)
            if isinstance(grp, h5py.Group):
                setattr(run, attr, read_tree(grp))
        results = entry.get("results")
        if isinstance(results, h5py.Group):
            run.results = read_results(results)
        safe = entry.get("safe_state")
        if isinstance(safe, h5py.Group):
            run.safe_state = {k: str(read_value(v)) for k, v in safe.items()}
            if "all_safe" in safe.attrs:
                run.all_safe = bool(safe.attrs["all_safe"])
        windows: dict[str, list[slice]] = {}
        for name, grp in entry.items():
            if not isinstance(grp, h5py.Group) or _attr_str(grp, "NX_class") != "NXdata":
                continue
            _read_nxdata(run, name, grp, max_rows, windows)
        _split_partial(entry, run, windows)
        resumes = entry.get("resumes")
        if isinstance(resumes, h5py.Group):
            names = [k for k in resumes if n_suffix(k) and isinstance(resumes[k], h5py.Group)]
            names.sort(key=lambda k: int(k.rsplit("_", 1)[-1]))
            run.resumes = [read_tree(resumes[k]) for k in names]
        logs = entry.get("logs")
        if isinstance(logs, h5py.Group):
            for name, grp in logs.items():
                if isinstance(grp, h5py.Group) and "time" in grp and "value" in grp:
                    run.logs[name] = {
                        "time": _read_1d(grp["time"]),
                        "value": _read_1d(grp["value"]),
                        "units": _attr_str(grp["value"], "units"),
                    }
    return run


def window_slices(rows: int, max_rows: int) -> list[slice]:
    """Evenly spaced windows of consecutive rows, about ``max_rows`` in all, of a group of
    ``rows`` rows (one window of everything when ``rows <= max_rows``).

    The windows are ``max_rows // 1024`` (at least 1) blocks of 1024 rows, the length of a
    streamed dataset's chunk (fewer rows when ``max_rows`` is small), their starts spread
    evenly from the first row to the last window: contiguous reads of a chunked dataset
    cost a small share of reading it all, where a strided read touches every chunk.
    Consecutive rows keep a record's local noise band, which a min/max envelope of them
    shows.
    """
    if max_rows < 1:
        raise ValueError(f"max_rows must be positive, got {max_rows}")
    if rows <= max_rows:
        return [slice(0, rows)]
    width = min(1024, max_rows)
    count = max(1, max_rows // width)
    starts = np.linspace(0, rows - width, count).round().astype(np.int64)
    return [slice(int(a), int(a) + width) for a in np.unique(starts)]


def _read_nxdata(
    run: RunFile,
    name: str,
    grp: h5py.Group,
    max_rows: int | None,
    windows: dict[str, list[slice]],
) -> None:
    """One NXdata group into ``run``: every row, or the windows of a group longer than
    ``max_rows`` (recorded in ``run.windowed`` and ``windows``)."""
    fields = {k: ds for k, ds in grp.items() if isinstance(ds, h5py.Dataset) and ds.ndim == 1}
    rows = max((ds.shape[0] for ds in fields.values()), default=0)
    cut = window_slices(rows, max_rows) if max_rows is not None and rows > max_rows else None
    columns: dict[str, np.ndarray] = {}
    for fname, ds in fields.items():
        if cut is not None:  # the same rows of every column (a short one: those it has)
            columns[fname] = np.concatenate([_read_rows(ds, sl) for sl in cut])
        else:
            columns[fname] = _read_1d(ds)
    if cut is not None:
        windows[name] = cut
        run.windowed[name] = {
            "rows": rows,
            "read": sum(sl.stop - sl.start for sl in cut),
            "windows": len(cut),
            "window_rows": cut[0].stop - cut[0].start,
        }
    run.data[name] = columns
    run.units[name] = {k: _attr_str(ds, "units") for k, ds in fields.items()}
    run.signals[name] = _attr_str(grp, "signal")
    run.axes[name] = _decode_list(grp.attrs["axes"]) if "axes" in grp.attrs else []


def n_suffix(name: str) -> bool:
    """True for ``resume_<k>`` names (k a number)."""
    head, _, tail = name.rpartition("_")
    return head == "resume" and tail.isdigit()


def partial_ranges(entry: h5py.Group) -> dict[str, list[tuple[int, int]]]:
    """NXdata name -> the ``(start, stop)`` row ranges that ``/entry/partial_rows`` flags."""
    table = entry.get("partial_rows")
    out: dict[str, list[tuple[int, int]]] = {}
    if not isinstance(table, h5py.Group) or not all(
        isinstance(table.get(c), h5py.Dataset) and table[c].ndim == 1
        for c in ("data", "start", "stop")
    ):
        return out
    names = [v.decode() if isinstance(v, bytes) else str(v) for v in table["data"][()]]
    starts = np.asarray(table["start"][()], dtype=np.int64)
    stops = np.asarray(table["stop"][()], dtype=np.int64)
    for name, start, stop in zip(names, starts, stops, strict=False):
        out.setdefault(name, []).append((int(start), int(stop)))
    return out


def _split_partial(
    entry: h5py.Group, run: RunFile, windows: Mapping[str, list[slice]] | None = None
) -> None:
    """Move the rows flagged partial out of ``run.data`` into ``run.partial`` (of a group
    read in windows, the flagged rows among those read)."""
    for name, ranges in partial_ranges(entry).items():
        columns = run.data.get(name)
        if not columns:
            continue
        cut = (windows or {}).get(name)
        n = run.windowed[name]["rows"] if cut else max(len(v) for v in columns.values())
        flagged = np.zeros(n, dtype=bool)
        for start, stop in ranges:
            flagged[max(start, 0) : max(stop, 0)] = True
        if cut:
            flagged = np.concatenate([flagged[sl] for sl in cut])
        run.partial[name] = {}
        for fname, values in columns.items():
            mask = flagged[: len(values)]
            run.partial[name][fname] = values[mask]
            columns[fname] = values[~mask]
