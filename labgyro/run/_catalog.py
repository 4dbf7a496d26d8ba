"""A catalog of run files: fast per-file summaries, found under a folder, filtered.

:func:`open_run_file` opens a run file for reading while its writer may still hold it (SWMR
read without the HDF5 file lock, falling back to a plain read for files written without
SWMR). :func:`summarize_run` reads only a file's identity, status and ``/entry/results``
(never its data arrays), so that listing thousands of files stays fast; :func:`find_runs`
walks a folder and filters on procedure, device and status. Both are per-file functions
that a batch scheduler can map over files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labgyro.run._nexus import NotARunFileError, error_partner, open_run_file, read_value

__all__ = [
    "RUN_SUFFIXES",
    "NotARunFileError",
    "error_partner",
    "find_runs",
    "iter_run_files",
    "open_run_file",
    "result_key",
    "summarize_run",
]

#: File name endings taken for run files when a folder is walked.
RUN_SUFFIXES = (".h5", ".hdf5", ".nxs")


def result_key(dotted: str) -> str:
    """The ``/entry/results`` name of a registry key (``drive.f0_hz`` -> ``drive_f0_hz``)."""
    return dotted.replace(".", "_")


def _text(group: h5py.Group, name: str, default: str = "") -> str:
    obj = group.get(name)
    if not isinstance(obj, h5py.Dataset):
        return default
    value = read_value(obj)
    return default if value is None else str(value)


def _float(group: h5py.Group, name: str) -> float | None:
    obj = group.get(name)
    if not isinstance(obj, h5py.Dataset) or obj.shape != ():
        return None
    try:
        value = float(obj[()])
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _as_list(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            try:
                return [str(v) for v in json.loads(text)]
            except ValueError:
                return [text]
        return [text] if text else []
    if isinstance(value, np.ndarray | list | tuple):
        return [v for item in value for v in _as_list(item)]
    return [str(value)]


def _warnings(entry: h5py.Group) -> list[str]:
    """Every warning the file records (``/entry/warnings``, ``/entry/results/warnings``,
    ``*_warnings`` results, or a ``warnings`` attribute), in order, without repeats; a
    stored text holds one warning per line."""
    found: list[str] = []
    results = entry.get("results")
    for group in (entry, results):
        if not isinstance(group, h5py.Group):
            continue
        if "warnings" in group.attrs:
            found += _as_list(group.attrs["warnings"])
        for name, obj in group.items():
            if name == "warnings" or name.endswith("_warnings"):
                if isinstance(obj, h5py.Dataset):
                    found += _as_list(read_value(obj))
                elif isinstance(obj, h5py.Group):
                    found += [w for ds in obj.values() for w in _as_list(read_value(ds))]
    lines = [ln.strip() for text in found for ln in str(text).splitlines()]
    return list(dict.fromkeys(ln for ln in lines if ln))


def _results(entry: h5py.Group) -> dict[str, dict[str, Any]]:
    group = entry.get("results")
    if not isinstance(group, h5py.Group):
        return {}
    values: dict[str, dict[str, Any]] = {}
    errors: dict[str, float] = {}
    for name, ds in group.items():
        if not isinstance(ds, h5py.Dataset) or name == "warnings" or name.endswith("_warnings"):
            continue
        if "error_of" in ds.attrs:
            target = ds.attrs["error_of"]
            target = target.decode() if isinstance(target, bytes) else str(target)
            errors[target] = float(ds[()])
            continue
        value = read_value(ds)
        units = ds.attrs.get("units")
        if isinstance(units, bytes):
            units = units.decode()
        values[name] = {"value": value, "units": None if units is None else str(units)}
    for name, entry_value in values.items():
        err = errors.get(name)
        entry_value["error"] = err if err is not None and math.isfinite(err) else None
    for name, entry_value in values.items():
        if entry_value["error"] is None:
            partner = error_partner(name, values)
            if partner is not None:
                err_value = values[partner]["value"]
                if isinstance(err_value, int | float) and math.isfinite(err_value):
                    entry_value["error"] = float(err_value)
    return values


def _devices(entry: h5py.Group) -> list[str]:
    settings = entry.get("settings")
    if isinstance(settings, h5py.Group):
        for key in ("devices", "device"):
            if key in settings:
                ids = _as_list(read_value(settings[key]))
                if ids:
                    return ids
    sample = entry.get("sample")
    if isinstance(sample, h5py.Group):
        for key in ("id", "name"):
            text = _text(sample, key)
            if text:
                return [text]
    return []


def summarize_run(
    path: str | Path,
    key_results: Mapping[str, str] | Callable[[str], Mapping[str, str]] | None = None,
) -> dict[str, Any]:
    """Identity, status and results of one run file, without reading its data arrays.

    Parameters
    ----------
    path : str | Path
        A run file (any status; it may still be being written).
    key_results : mapping or callable, optional
        Registry summary keys (``{"drive.f0_hz": "Hz"}``), or a function of the procedure
        name giving them: the ``key_results`` entry then holds those results present in
        the file (per-die prefixed ones too).

    Returns
    -------
    dict
        ``file``, ``procedure``, ``devices`` (list), ``status`` (``interrupted`` for a file
        still marked running), ``stored_status``, ``start_time``, ``end_time``,
        ``duration_s``, ``abort_reason``, ``results`` (name -> ``{value, units, error}``),
        ``key_results`` (same shape), ``warnings`` (list of str).

    Raises
    ------
    FileNotFoundError, NotARunFileError
        No file, not HDF5, or no ``/entry`` group.
    """
    p = Path(path)
    with open_run_file(p) as f:
        entry = f.get("entry")
        if not isinstance(entry, h5py.Group):
            raise NotARunFileError(f"{p} is not a labgyro run file: it has no /entry group")
        stored = _text(entry, "status", "unknown")
        results = _results(entry)
        out: dict[str, Any] = {
            "file": str(p),
            "procedure": _text(entry, "procedure"),
            "devices": _devices(entry),
            "status": "interrupted" if stored == "running" else stored,
            "stored_status": stored,
            "start_time": _text(entry, "start_time"),
            "end_time": _text(entry, "end_time") or None,
            "duration_s": _float(entry, "duration_s"),
            "abort_reason": _text(entry, "abort_reason"),
            "results": results,
            "warnings": _warnings(entry),
        }
    keys = key_results(out["procedure"]) if callable(key_results) else key_results
    out["key_results"] = _pick(results, keys or {}, out["devices"])
    return out


def _pick(
    results: Mapping[str, dict[str, Any]], keys: Mapping[str, str], devices: list[str]
) -> dict[str, dict[str, Any]]:
    """The results named by ``keys``, also as ``<die>.<key>`` or ``<die>_<key>`` (multi-die
    runs: one entry per die, never pooled)."""
    picked: dict[str, dict[str, Any]] = {}
    prefixes = [f"{d}{sep}" for d in devices for sep in (".", "_")]
    prefixes += [f"{d.replace('-', '_')}_" for d in devices]
    for dotted in keys:
        name = result_key(dotted)
        for candidate in [name, *(p + name for p in prefixes)]:
            if candidate in results and candidate not in picked:
                picked[candidate] = results[candidate]
    return picked


def iter_run_files(root: str | Path) -> Iterator[Path]:
    """Every file under ``root`` (recursively, sorted) whose name ends in :data:`RUN_SUFFIXES`;
    ``root`` itself if it is a file."""
    r = Path(root)
    if r.is_file():
        yield r
        return
    if not r.is_dir():
        raise FileNotFoundError(f"no folder or file at {r}")
    yield from sorted(p for p in r.rglob("*") if p.suffix.lower() in RUN_SUFFIXES and p.is_file())


def find_runs(
    root: str | Path | Iterable[str | Path],
    *,
    procedure: str | None = None,
    device: str | None = None,
    status: str | None = None,
    key_results: Callable[[str], Mapping[str, str]] | None = None,
) -> tuple[list[dict[str, Any]], list[str]]:
    """Summaries of the run files under ``root`` that match every given filter.

    Parameters
    ----------
    root : path or iterable of paths
        A folder (walked recursively), a run file, or several.
    procedure, device, status : str, optional
        Keep runs of this procedure, that measured this die, with this status
        (``interrupted`` matches files still marked running).
    key_results : callable, optional
        Procedure name -> its registry summary keys (see :func:`summarize_run`).

    Returns
    -------
    runs : list of dict
        One :func:`summarize_run` dict per matching file, sorted by start time.
    skipped : list of str
        Files that are not run files, and why.
    """
    roots = [root] if isinstance(root, str | Path) else list(root)
    runs: list[dict[str, Any]] = []
    skipped: list[str] = []
    for r in roots:
        for path in iter_run_files(r):
            try:
                summary = summarize_run(path, key_results)
            except (OSError, ValueError, KeyError) as exc:
                skipped.append(f"{path}: {exc}")
                continue
            if procedure is not None and summary["procedure"] != procedure:
                continue
            if device is not None and device not in summary["devices"]:
                continue
            if status is not None and status not in (summary["status"], summary["stored_status"]):
                continue
            runs.append(summary)
    runs.sort(key=lambda s: (s["start_time"], s["file"]))
    return runs, skipped
