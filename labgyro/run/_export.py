"""Run files as pandas and xarray objects, and their export to CSV, Parquet and netCDF.

One result shape everywhere: every scalar result is a row ``name, value, error, units``
(:func:`results_frame`), the same :class:`~labgyro.run.Result` that
:func:`~labgyro.run.read_run` gives. The recorded series (NXdata groups) become one
:class:`pandas.DataFrame` each (:func:`data_frames`, units in ``frame.attrs["units"]``), and
the whole file one :class:`xarray.Dataset` (:func:`run_dataset`: results as scalar variables
with ``units`` and ``uncertainty`` attributes, each series on its own dimension).

pandas, pyarrow, xarray and h5netcdf are optional dependencies (``pip install
'labgyro[export]'``), imported only when these functions run.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labgyro.run._catalog import summarize_run
from labgyro.run._nexus import RunFile, read_run

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    import xarray as xr

__all__ = ["EXPORT_FORMATS", "data_frames", "export_run", "results_frame", "run_dataset"]

#: Formats of :func:`export_run`.
EXPORT_FORMATS = ("csv", "parquet", "netcdf")


def _pandas() -> Any:
    try:
        import pandas
    except ImportError as exc:  # pragma: no cover - installed with the export extra
        raise ImportError(
            f"run export needs pandas ({exc}); install it with pip install 'labgyro[export]'"
        ) from exc
    return pandas


def _identity(rf: RunFile) -> dict[str, Any]:
    return {
        "file": str(rf.path),
        "procedure": rf.procedure,
        "status": "interrupted" if rf.interrupted else rf.status,
        "start_time": rf.start_time,
        "device": str(rf.sample.get("id", rf.sample.get("name", "")) or ""),
    }


def results_frame(path: str | Path) -> pd.DataFrame:
    """The results of a run file: index ``name``, columns ``value``, ``error``, ``units``.

    ``error`` is the one-sigma uncertainty in the same units (NaN where none was stored);
    ``units`` is ``""`` for dimensionless results. ``frame.attrs`` holds the file,
    procedure, status, devices and warnings.
    """
    pd = _pandas()
    summary = summarize_run(path)
    rows = [
        {
            "name": name,
            "value": r["value"],
            "error": math.nan if r["error"] is None else r["error"],
            "units": r["units"] or "",
        }
        for name, r in summary["results"].items()
    ]
    frame = pd.DataFrame(rows, columns=["name", "value", "error", "units"]).set_index("name")
    frame.attrs = {k: summary[k] for k in ("file", "procedure", "status", "devices", "warnings")}
    return frame


def data_frames(path: str | Path) -> dict[str, pd.DataFrame]:
    """Every NXdata group of a run file as a DataFrame (axes first; units in ``attrs["units"]``).

    Columns of unequal length (a group cut short by an interrupted run) are padded with NaN
    to the longest one; ``frame.attrs["lengths"]`` gives each column's recorded length.
    """
    pd = _pandas()
    rf = read_run(path)
    out: dict[str, Any] = {}
    for group, columns in rf.data.items():
        if not columns:
            continue
        n = max(len(c) for c in columns.values())
        cols: dict[str, Any] = {}
        axes = [a for a in rf.axes.get(group, []) if a in columns]
        signal = [rf.signals[group]] if rf.signals.get(group) in columns else []
        order = list(dict.fromkeys([*axes, *signal, *columns]))
        for name in order:  # axes first, then the signal, then the rest
            arr = columns[name]
            if arr.dtype.kind in "biuf" and len(arr) < n:
                arr = np.concatenate([arr.astype(np.float64), np.full(n - len(arr), np.nan)])
            elif len(arr) < n:
                arr = np.concatenate([arr.astype(object), np.full(n - len(arr), None)])
            cols[name] = arr
        frame = pd.DataFrame(cols)
        frame.attrs = {
            "units": dict(rf.units.get(group, {})),
            "signal": rf.signals.get(group, ""),
            "axes": list(rf.axes.get(group, [])),
            "lengths": {k: len(v) for k, v in columns.items()},
            **_identity(rf),
        }
        out[group] = frame
    return out


def run_dataset(path: str | Path) -> xr.Dataset:
    """The whole run file as one :class:`xarray.Dataset`.

    Results are scalar variables named as in the file, with ``units`` and ``uncertainty``
    (one sigma, same units; absent when none was stored) attributes; textual results are
    in ``attrs["text_results"]`` (JSON). Each series is ``<group>.<field>`` on dimension
    ``<group>.index`` with its ``units`` and ``long_name``-free attributes.
    """
    import xarray as xr

    summary = summarize_run(path)
    rf = read_run(path)
    variables: dict[str, Any] = {}
    text: dict[str, Any] = {}
    for name, r in summary["results"].items():
        value = r["value"]
        if isinstance(value, bool) or not isinstance(value, int | float):
            text[name] = value
            continue
        attrs: dict[str, Any] = {"units": r["units"] or ""}
        if r["error"] is not None:
            attrs["uncertainty"] = float(r["error"])
        variables[name] = xr.Variable((), float(value), attrs)
    for group, columns in rf.data.items():
        for field, arr in columns.items():
            if arr.dtype.kind not in "biuf":
                continue
            units = rf.units.get(group, {}).get(field, "")
            variables[f"{group}.{field}"] = xr.Variable(
                (f"{group}.{field}.index",) if _ragged(columns) else (f"{group}.index",),
                np.asarray(arr),
                {"units": units},
            )
    ident = _identity(rf)
    ident["devices"] = json.dumps(summary["devices"])
    ident["warnings"] = json.dumps(summary["warnings"])
    ident["text_results"] = json.dumps(text, default=str)
    return xr.Dataset(variables, attrs=ident)


def _ragged(columns: dict[str, np.ndarray]) -> bool:
    return len({len(c) for c in columns.values()}) > 1


def export_run(path: str | Path, fmt: str, out: str | Path) -> list[Path]:
    """Write a run file's results and series as ``fmt`` under ``out``; return the files.

    ``csv`` and ``parquet``: ``out`` is a folder with ``results.<ext>`` (``name, value,
    error, units``) and one ``<group>.<ext>`` per series; CSV headers carry the units
    (``frequency [Hz]``), Parquet files keep them in their schema metadata. ``netcdf``:
    ``out`` is one file (:func:`run_dataset`, written with h5netcdf).

    Raises
    ------
    ValueError
        Unknown ``fmt``.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(
            f"unknown export format {fmt!r}: choose one of {', '.join(EXPORT_FORMATS)}"
        )
    target = Path(out)
    if fmt == "netcdf":
        target.parent.mkdir(parents=True, exist_ok=True)
        import dask

        # in-memory arrays, written here: never through a dask scheduler another part of the
        # process left configured (xarray asks dask for its write lock; a closed distributed
        # client left behind made it fail "no Client active")
        with dask.config.set(scheduler="synchronous"):
            run_dataset(path).to_netcdf(target, engine="h5netcdf")
        return [target]
    target.mkdir(parents=True, exist_ok=True)
    written = [_write_table(_flat_results(path), target / f"results.{fmt}", fmt, {})]
    for group, frame in data_frames(path).items():
        units = frame.attrs.get("units", {})
        written.append(_write_table(frame, target / f"{group}.{fmt}", fmt, units))
    return written


def _flat_results(path: str | Path) -> pd.DataFrame:
    """Results as a table of plain columns: numeric ``value`` (NaN for a textual result),
    ``error``, ``units`` and ``text`` (the textual or boolean value, else empty)."""
    frame = results_frame(path).reset_index()
    numeric = [isinstance(v, int | float) and not isinstance(v, bool) for v in frame["value"]]
    frame["text"] = ["" if ok else str(v) for ok, v in zip(numeric, frame["value"], strict=True)]
    frame["value"] = [
        float(v) if ok else math.nan for ok, v in zip(numeric, frame["value"], strict=True)
    ]
    return frame


def _write_table(frame: pd.DataFrame, dest: Path, fmt: str, units: dict[str, str]) -> Path:
    if fmt == "csv":
        named = frame.rename(
            columns={
                c: f"{c} [{units[c]}]" for c in frame.columns if units.get(c, "") not in ("", "1")
            }
        )
        named.to_csv(dest, index=False)
        return dest
    import pyarrow as pa
    import pyarrow.parquet as pq

    clean = frame.copy()
    clean.attrs = {}
    for c in clean.columns:
        if clean[c].dtype == object:
            clean[c] = clean[c].map(lambda v: None if v is None else str(v))
    table = pa.Table.from_pandas(clean, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"labgyro.units"] = json.dumps(units).encode()
    pq.write_table(table.replace_schema_metadata(meta), dest)
    return dest
