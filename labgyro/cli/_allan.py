"""``labgyro allan``: Allan deviation, confidence intervals and IEEE 952 terms of a rate record.

Reads one numeric series from a CSV file (column by name or 0-based index, header optional),
a ``.npy``/``.npz`` file, or an HDF5 file (any dataset path; for a labgyro run file e.g.
``--dataset /entry/track/frequency``), and prints the analysis of
:func:`labgyro.analysis.allan` as one JSON object (``--json``) or as a table.

The sample rate comes from ``--rate-hz``, else from a ``rate_hz`` attribute of the HDF5
dataset (or its group), else from a uniform time axis: a CSV column named ``time``/``t``/
``time_s``, an ``.npz`` array ``time``, or the HDF5 dataset's NXdata axis or sibling ``time``.
Units: ``--units dps`` (°/s) or ``hz`` (frequency, converted with ``--scale-factor`` Hz per
°/s); by default taken from the HDF5 ``units`` attribute or a CSV header suffix (``_hz``,
``[Hz]``), else °/s. Bad inputs raise :class:`labgyro.StationConfigError` (file, key,
reason) or :class:`ValueError`; ``labgyro``'s ``main`` turns both into exit code 3.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from labgyro.analysis import AllanResult, allan
from labgyro.core import StationConfigError

__all__ = ["LoadedSeries", "add_allan_parser", "cmd_allan", "load_series"]

MIN_SAMPLES = 16
_TIME_NAMES = ("time", "time_s", "t", "timestamp", "time [s]", "time (s)", "t_s")
_HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
_NPY_MAGIC = b"\x93NUMPY"
_UNIFORM_TOL = 1e-2  # relative spread of the time steps accepted as a uniform axis

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LoadedSeries:
    """One series read from a file, with what is known of its rate and units."""

    values: FloatArray
    rate_hz: float | None
    rate_source: str
    units_hint: Literal["dps", "hz"] | None
    source: str
    """What was read: ``"column 'rate'"``, ``"dataset /entry/track/frequency"``, …"""


# ----------------------------------------------------------------------------- helpers
def _units_from_text(text: str) -> Literal["dps", "hz"] | None:
    t = text.strip().lower()
    if t in ("hz", "hertz") or re.search(r"(^|[_\s\[(])hz[\])]?$", t):
        return "hz"
    if t in ("dps", "deg/s", "°/s", "degree/s", "degrees/s", "deg s-1") or re.search(
        r"(_dps|\[deg/s\]|\(deg/s\)|\[°/s\]|\(°/s\))$", t
    ):
        return "dps"
    return None


def _rate_from_time(t: FloatArray, file: str, key: str) -> float:
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise StationConfigError(file, key, "the time axis needs at least 2 values")
    if not np.all(np.isfinite(t)):
        raise StationConfigError(file, key, "the time axis has non-finite values")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise StationConfigError(file, key, "the time axis is not strictly increasing")
    med = float(np.median(dt))
    spread = float(np.max(np.abs(dt - med))) / med
    if spread > _UNIFORM_TOL:
        raise StationConfigError(
            file,
            key,
            f"the time axis is not uniform (steps {dt.min():.6g} to {dt.max():.6g} s); "
            "resample the record or pass --rate-hz",
        )
    return 1.0 / float((t[-1] - t[0]) / (t.size - 1))


def uniform_blocks(t: npt.ArrayLike, y: npt.ArrayLike, period_s: float) -> tuple[FloatArray, int]:
    """Means of ``y`` over consecutive blocks of ``period_s`` of its time axis ``t``.

    A recording polled at irregular times (the HF2 poll timing) becomes a uniform series
    for the Allan deviation; blocks without a sample are filled by linear interpolation
    between their neighbours. Returns the block means and how many blocks were empty.
    """
    tt = np.asarray(t, dtype=np.float64)
    yy = np.asarray(y, dtype=np.float64)
    keep = np.isfinite(tt) & np.isfinite(yy)
    tt, yy = tt[keep], yy[keep]
    idx = np.floor((tt - tt[0]) / period_s).astype(np.int64)
    n = int(idx[-1]) + 1
    counts = np.bincount(idx, minlength=n)
    sums = np.bincount(idx, weights=yy, minlength=n)
    full = counts > 0
    out = np.empty(n)
    out[full] = sums[full] / counts[full]
    empty = int(np.count_nonzero(~full))
    if empty:
        grid = np.arange(n)
        out[~full] = np.interp(grid[~full], grid[full], out[full])
    return out, empty


def _uniform_series(
    t: FloatArray, values: FloatArray, file: str, key: str
) -> tuple[FloatArray, float, str]:
    """``values`` on a uniform time axis: as they are if ``t`` is uniform, else block means
    (see :func:`uniform_blocks`, block = the median step); the rate and what was done."""
    t = np.asarray(t, dtype=np.float64)
    try:
        return values, _rate_from_time(t, file, key), f"time axis {key}"
    except StationConfigError as exc:
        if "not uniform" not in str(exc):
            raise
    dt = np.diff(t)
    period = float(np.median(dt))
    blocks, empty = uniform_blocks(t, values, period)
    note = (
        f"time axis {key} is not uniform (steps {dt.min():.4g} to {dt.max():.4g} s): the "
        f"{values.size} samples were averaged into {blocks.size} uniform blocks of "
        f"{period:.4g} s (the median step; {empty} empty blocks interpolated)"
    )
    return blocks, 1.0 / period, note


def _check_values(values: npt.ArrayLike, file: str, key: str) -> FloatArray:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise StationConfigError(file, key, f"not numeric data ({exc})") from exc
    arr = np.squeeze(arr) if arr.ndim > 1 and 1 in arr.shape else arr
    if arr.ndim != 1:
        raise StationConfigError(
            file, key, f"expected a 1-D series, got shape {arr.shape} (choose one with --column)"
        )
    if arr.size < MIN_SAMPLES:
        raise StationConfigError(
            file,
            key,
            f"too short: {arr.size} sample(s); the Allan deviation needs at least {MIN_SAMPLES}",
        )
    bad = ~np.isfinite(arr)
    if np.any(bad):
        first = int(np.flatnonzero(bad)[0])
        raise StationConfigError(
            file,
            key,
            f"{int(bad.sum())} non-finite value(s) (NaN/inf), the first at sample {first}; "
            "remove or fill them before the analysis",
        )
    return arr


def _column_index(column: str, names: list[str] | None, n_cols: int, file: str) -> int:
    if names is not None:
        lowered = [c.strip().lower() for c in names]
        if column.strip().lower() in lowered:
            return lowered.index(column.strip().lower())
    try:
        idx = int(column)
    except ValueError:
        avail = ", ".join(repr(c) for c in names) if names else f"indices 0..{n_cols - 1}"
        raise StationConfigError(
            file, f"column {column!r}", f"no such column (available: {avail})"
        ) from None
    if not -n_cols <= idx < n_cols:
        raise StationConfigError(
            file, f"column {column!r}", f"index out of range: the file has {n_cols} column(s)"
        )
    return idx % n_cols


# ----------------------------------------------------------------------------- readers
def _read_csv(path: Path, column: str | None, rate_hz: float | None) -> LoadedSeries:
    file = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise StationConfigError(file, "INPUT", f"not a text (CSV) file: {exc}") from exc
    rows = [
        (i + 1, line.strip())
        for i, line in enumerate(text.splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not rows:
        raise StationConfigError(file, "INPUT", "no data lines in the file")
    first = rows[0][1]
    delim: str | None = next((d for d in (",", ";", "\t") if d in first), None)

    def split(line: str) -> list[str]:
        parts = line.split(delim) if delim else line.split()
        return [p.strip().strip('"').strip("'") for p in parts]

    head = split(first)

    def numeric(s: str) -> bool:
        try:
            float(s)
        except ValueError:
            return False
        return True

    names: list[str] | None = None
    data_rows = rows
    if not all(numeric(x) for x in head):
        names = head
        data_rows = rows[1:]
    n_cols = len(head)
    table = np.empty((len(data_rows), n_cols))
    for r, (lineno, line) in enumerate(data_rows):
        fields = split(line)
        if len(fields) != n_cols:
            raise StationConfigError(
                file, f"line {lineno}", f"expected {n_cols} field(s), got {len(fields)}"
            )
        for c, val in enumerate(fields):
            try:
                table[r, c] = float(val) if val else math.nan
            except ValueError:
                col = names[c] if names else str(c)
                raise StationConfigError(
                    file, f"line {lineno}", f"non-numeric value {val!r} in column {col!r}"
                ) from None
    lowered = [c.lower() for c in names] if names else []
    t_idx = next((lowered.index(n) for n in _TIME_NAMES if n in lowered), None)
    if column is not None:
        idx = _column_index(column, names, n_cols, file)
    elif n_cols == 1:
        idx = 0
    elif t_idx is not None and n_cols == 2:
        idx = 1 - t_idx
    else:
        avail = ", ".join(repr(c) for c in names) if names else f"indices 0..{n_cols - 1}"
        raise StationConfigError(
            file, "--column", f"{n_cols} columns; choose one with --column ({avail})"
        )
    label = names[idx] if names else str(idx)
    values = _check_values(table[:, idx], file, f"column {label!r}")
    rate_source = "--rate-hz"
    if rate_hz is None and t_idx is not None and t_idx != idx and names is not None:
        t_name = names[t_idx]
        rate_hz = _rate_from_time(table[:, t_idx], file, f"column {t_name!r}")
        rate_source = f"time column {t_name!r}"
    return LoadedSeries(
        values=values,
        rate_hz=rate_hz,
        rate_source=rate_source,
        units_hint=_units_from_text(label) if names else None,
        source=f"column {label!r}",
    )


def _read_npy(path: Path, column: str | None, rate_hz: float | None) -> LoadedSeries:
    file = str(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise StationConfigError(file, "INPUT", f"not a readable .npy file: {exc}") from exc
    label = "array"
    if arr.dtype.names:
        if column is None:
            raise StationConfigError(
                file,
                "--column",
                f"structured array; choose a field with --column {arr.dtype.names}",
            )
        if column not in arr.dtype.names:
            raise StationConfigError(
                file, f"column {column!r}", f"no such field (available: {arr.dtype.names})"
            )
        arr, label = arr[column], f"field {column!r}"
    elif arr.ndim == 2 and min(arr.shape) > 1:
        if column is None:
            raise StationConfigError(
                file, "--column", f"2-D array {arr.shape}; choose a column index with --column"
            )
        idx = _column_index(column, None, arr.shape[1], file)
        arr, label = arr[:, idx], f"column {idx}"
    values = _check_values(arr, file, label)
    return LoadedSeries(values, rate_hz, "--rate-hz", None, label)


def _read_npz(
    path: Path, column: str | None, dataset: str | None, rate_hz: float | None
) -> LoadedSeries:
    file = str(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise StationConfigError(file, "INPUT", f"not a readable .npz file: {exc}") from exc
    with npz:
        keys = list(npz.keys())
        key = dataset or column
        if key is None:
            data_keys = [k for k in keys if k not in ("time", "t", "time_s", "rate_hz")]
            if len(data_keys) != 1:
                raise StationConfigError(
                    file, "--dataset", f"choose an array with --dataset (available: {keys})"
                )
            key = data_keys[0]
        if key not in keys:
            raise StationConfigError(file, f"array {key!r}", f"no such array (available: {keys})")
        values = _check_values(npz[key], file, f"array {key!r}")
        source = "--rate-hz"
        if rate_hz is None and "rate_hz" in keys:
            rate_hz, source = float(npz["rate_hz"]), "array 'rate_hz'"
        t_key = next((k for k in ("time", "time_s", "t") if k in keys and k != key), None)
        if rate_hz is None and t_key is not None:
            rate_hz = _rate_from_time(npz[t_key], file, f"array {t_key!r}")
            source = f"array {t_key!r}"
    return LoadedSeries(values, rate_hz, source, None, f"array {key!r}")


def _attr_str(v: Any) -> str:
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.size >= 1:
        return _attr_str(v.flat[0])
    return str(v)


def _series_datasets(f: Any) -> list[str]:
    """Paths of the 1-D numeric datasets of ``f`` long enough for an Allan analysis."""
    import h5py

    found: list[str] = []

    def visit(name: str, obj: Any) -> None:
        if (
            isinstance(obj, h5py.Dataset)
            and obj.ndim == 1
            and obj.dtype.kind in "fiu"
            and obj.shape[0] >= MIN_SAMPLES
        ):
            found.append("/" + name)

    f.visititems(visit)
    return found


def _signal_of(group: Any) -> Any:
    sig = group.attrs.get("signal")
    if sig is not None and _attr_str(sig) in group:
        return group[_attr_str(sig)]
    return None


def _default_dataset(f: Any, file: str) -> Any:
    """The series of a file without ``--dataset``: its NeXus default signal, or its only
    1-D numeric dataset."""
    grp: Any = f
    for _ in range(3):  # /@default -> /entry@default -> NXdata@signal
        if "default" not in grp.attrs or _attr_str(grp.attrs["default"]) not in grp:
            break
        grp = grp[_attr_str(grp.attrs["default"])]
        obj = _signal_of(grp)
        if obj is not None:
            return obj
    cands = _series_datasets(f)
    if len(cands) != 1:
        raise StationConfigError(
            file,
            "--dataset",
            "choose the series with --dataset PATH "
            f"(1-D numeric datasets: {', '.join(cands[:20]) or 'none'})",
        )
    return f[cands[0]]


def _named_dataset(f: Any, file: str, dataset: str) -> Any:
    """The dataset ``--dataset`` names (a group: its NeXus signal)."""
    import h5py

    if dataset not in f:
        cands = _series_datasets(f)
        raise StationConfigError(
            file,
            f"dataset {dataset!r}",
            f"no such dataset (1-D numeric datasets: {', '.join(cands[:20]) or 'none'})",
        )
    obj = f[dataset]
    if isinstance(obj, h5py.Group):
        sig = _signal_of(obj)
        if sig is None:
            raise StationConfigError(file, f"dataset {dataset!r}", "is a group, not a dataset")
        obj = sig
    return obj


def _dataset_values(obj: Any, column: str | None, file: str) -> tuple[FloatArray, str]:
    """The checked values of ``obj`` (a field or column of it) and how to name them."""
    key = f"dataset {obj.name}"
    raw = obj[()]
    if raw.dtype.names:
        if column is None or column not in raw.dtype.names:
            raise StationConfigError(
                file, key, f"compound dataset; choose a field with --column {raw.dtype.names}"
            )
        raw = raw[column]
        key = f"{key} field {column!r}"
    elif raw.ndim == 2 and min(raw.shape) > 1:
        if column is None:
            raise StationConfigError(
                file, key, f"2-D dataset {raw.shape}; choose a column index with --column"
            )
        raw = raw[:, _column_index(column, None, raw.shape[1], file)]
    return _check_values(raw, file, key), key


def _dataset_rate(
    obj: Any, values: FloatArray, key: str, file: str
) -> tuple[FloatArray, float | None, str]:
    """The sample rate recorded beside ``obj`` (attribute or time axis) and its source; a
    non-uniform time axis gives block means of ``values`` instead of ``values``."""
    import h5py

    n = values.size
    parent = obj.parent
    for holder, where in ((obj, key), (parent, f"group {parent.name}")):
        if "rate_hz" in holder.attrs:
            rate_hz = float(np.asarray(holder.attrs["rate_hz"]).reshape(-1)[0])
            return values, rate_hz, f"attribute rate_hz of {where}"
    axes = [_attr_str(a) for a in np.atleast_1d(parent.attrs.get("axes", []))]
    for cand in [*axes, "time", "time_s", "t"]:
        if cand in parent and cand != obj.name.rsplit("/", 1)[-1]:
            t_obj = parent[cand]
            if isinstance(t_obj, h5py.Dataset) and t_obj.shape == (n,):
                return _uniform_series(t_obj[()], values, file, f"{t_obj.name}")
    return values, None, "--rate-hz"


def _read_hdf5(
    path: Path, column: str | None, dataset: str | None, rate_hz: float | None
) -> LoadedSeries:
    file = str(path)
    from labgyro.run import open_run_file

    try:
        f = open_run_file(path)
    except (OSError, ValueError) as exc:
        raise StationConfigError(file, "INPUT", f"not a readable HDF5 file: {exc}") from exc
    with f:
        obj = _default_dataset(f, file) if dataset is None else _named_dataset(f, file, dataset)
        values, key = _dataset_values(obj, column, file)
        units_hint = (
            _units_from_text(_attr_str(obj.attrs["units"])) if "units" in obj.attrs else None
        )
        source = "--rate-hz"
        if rate_hz is None:
            values, rate_hz, source = _dataset_rate(obj, values, key, file)
    return LoadedSeries(values, rate_hz, source, units_hint, key)


def _validated(check: Any, p: Path) -> None:
    """``labgyro.run``'s structural check of an input, its refusal as a StationConfigError."""
    from labgyro.run import InputFileError

    try:
        check(p)
    except InputFileError as exc:
        reason = str(exc).removeprefix(f"{p}: ")
        raise StationConfigError(str(p), "INPUT", reason) from None


def load_series(
    path: str | Path,
    *,
    column: str | None = None,
    dataset: str | None = None,
    rate_hz: float | None = None,
) -> LoadedSeries:
    """Read one numeric series from a CSV, NPY/NPZ or HDF5 file (see the module docstring).

    Raises
    ------
    StationConfigError
        Missing file, column or dataset; non-numeric, non-finite or too short data; no usable
        time axis.
    """
    p = Path(path)
    file = str(p)
    if not p.exists():
        raise StationConfigError(file, "INPUT", "file not found")
    if p.is_dir():
        raise StationConfigError(file, "INPUT", "is a directory, not a data file")
    with p.open("rb") as fh:
        magic = fh.read(8)
    ext = p.suffix.lower()
    from labgyro.run import validate_h5, validate_npz  # h5py only when a file is read

    if magic.startswith(_HDF5_MAGIC) or ext in (".h5", ".hdf5", ".hdf", ".nxs", ".he5"):
        _validated(validate_h5, p)  # hostile structure refused in one line (exit 3)
        return _read_hdf5(p, column, dataset, rate_hz)
    if magic.startswith(_NPY_MAGIC) or ext == ".npy":
        return _read_npy(p, column, rate_hz)
    if magic.startswith(b"PK") or ext == ".npz":
        _validated(validate_npz, p)
        return _read_npz(p, column, dataset, rate_hz)
    return _read_csv(p, column, rate_hz)


# ----------------------------------------------------------------------------- command
def add_allan_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``allan`` sub-command to ``subparsers`` (its ``func`` is :func:`cmd_allan`)."""
    a = subparsers.add_parser(
        "allan",
        help="Allan deviation, confidence intervals and IEEE 952 noise terms of a record",
        description=(
            "Overlapping Allan deviation of a rate (deg/s) or frequency (Hz) record with "
            "chi-square confidence intervals (Greenhall EDF, noise type identified per tau), "
            "IEEE 952 read-offs and a weighted fit of Q, N, B, K, R."
        ),
    )
    a.add_argument("input", metavar="INPUT", help="CSV, .npy/.npz or HDF5 file")
    a.add_argument(
        "--rate-hz",
        type=float,
        default=None,
        metavar="R",
        help="sample rate [Hz] (default: from the input file)",
    )
    a.add_argument("--column", default=None, metavar="C", help="CSV column (name or 0-based index)")
    a.add_argument(
        "--dataset",
        default=None,
        metavar="PATH",
        help="HDF5 dataset (e.g. /entry/track/frequency) or .npz array",
    )
    a.add_argument(
        "--units",
        choices=("hz", "dps"),
        default=None,
        help="units of the series (default: from the file's units, else dps)",
    )
    a.add_argument(
        "--scale-factor",
        type=float,
        default=None,
        metavar="HZ_PER_DPS",
        help="scale factor for --units hz [Hz/(°/s)] (default: a run file's "
        "scale_factor_hz_per_dps result; required for other frequency data)",
    )
    a.add_argument(
        "--confidence",
        type=float,
        default=0.683,
        metavar="P",
        help="two-sided confidence of the intervals, 0..1 or percent [1] (default 0.683)",
    )
    a.add_argument(
        "--taus",
        choices=("octave", "decade", "log"),
        default="octave",
        help="spacing of the averaging times (default octave)",
    )
    a.add_argument("--json", action="store_true", help="print one JSON object")
    a.set_defaults(func=cmd_allan)


def _confidence(p: float) -> float:
    if not math.isfinite(p):
        raise ValueError(f"--confidence must be a number in (0, 1) or a percentage, got {p!r}")
    q = p / 100.0 if 1.0 < p < 100.0 else p
    if not 0.0 < q < 1.0:
        raise ValueError(f"--confidence must be in (0, 1) or a percentage in (1, 100), got {p!r}")
    return q


def _run_file_scale_factor(path: str | Path) -> tuple[float | None, str]:
    """The scale factor a labgyro run file used (its ``scale_factor_hz_per_dps`` result)."""
    from labgyro.run import summarize_run

    try:
        res = summarize_run(path)["results"].get("scale_factor_hz_per_dps")
    except (OSError, ValueError):
        return None, ""
    value = res.get("value") if res else None
    if isinstance(value, int | float) and math.isfinite(value) and value != 0:
        return float(value), "the run file's scale_factor_hz_per_dps result"
    return None, ""


def analyse_file(args: argparse.Namespace) -> tuple[AllanResult, dict[str, Any]]:
    """Load ``args.input`` and run :func:`labgyro.analysis.allan`; return it and the JSON dict."""
    confidence = _confidence(float(args.confidence))
    if args.rate_hz is not None and not (math.isfinite(args.rate_hz) and args.rate_hz > 0):
        raise ValueError(f"--rate-hz must be > 0, got {args.rate_hz!r}")
    sf = getattr(args, "scale_factor", None)
    if sf is not None and not (math.isfinite(sf) and sf != 0.0):
        raise ValueError(f"--scale-factor must be finite and non-zero, got {sf!r}")
    loaded = load_series(
        args.input, column=args.column, dataset=getattr(args, "dataset", None), rate_hz=args.rate_hz
    )
    if loaded.rate_hz is None:
        raise StationConfigError(
            str(args.input),
            "--rate-hz",
            "no sample rate: pass --rate-hz, or give the file a time axis "
            "(CSV column 'time', HDF5 attribute rate_hz or a sibling 'time' dataset)",
        )
    if not (math.isfinite(loaded.rate_hz) and loaded.rate_hz > 0):
        raise StationConfigError(
            str(args.input), loaded.rate_source, f"bad sample rate {loaded.rate_hz!r}"
        )
    units: Literal["dps", "hz"] = args.units or loaded.units_hint or "dps"
    sf_source = "--scale-factor"
    if units == "hz" and sf is None:
        sf, sf_source = _run_file_scale_factor(args.input)
    if units == "hz" and sf is None:
        why = "" if args.units else f" (the units of {loaded.source} say Hz)"
        raise ValueError(
            f"frequency data{why} need --scale-factor HZ_PER_DPS to be converted to rate; "
            "pass --units dps to analyse the numbers as deg/s"
        )
    res = allan(
        loaded.values,
        loaded.rate_hz,
        taus=getattr(args, "taus", "octave") or "octave",
        units=units,
        scale_factor_hz_per_dps=sf if units == "hz" else None,
        confidence=confidence,
    )
    out: dict[str, Any] = {
        "file": str(args.input),
        "source": loaded.source,
        "rate_source": loaded.rate_source,
        **({"scale_factor_source": sf_source} if units == "hz" else {}),
        **res.to_dict(units="dps"),
    }
    return res, out


def _print_table(res: AllanResult, out: dict[str, Any]) -> None:
    def fmt(v: Any, err: Any = None) -> str:
        if v is None:
            return "-"
        s = f"{v:.4g}"
        return s if err is None else f"{s} ± {err:.2g}"

    print(f"file                       {out['file']} ({out['source']})")
    print(
        f"samples                    {out['n_samples']} at {out['rate_hz']:.6g} Hz "
        f"({out['rate_source']})"
    )
    if out["input_units"] == "hz":
        print(f"scale factor               {out['scale_factor_hz_per_dps']:.6g} Hz per deg/s")
    rows = [
        ("quantization Q", "deg", "quantization_deg"),
        ("ARW N", "deg/sqrt(h)", "arw_deg_per_sqrt_h"),
        ("bias instability B", "deg/h", "bias_instability_deg_per_h"),
        ("RRW K", "deg/h/sqrt(h)", "rrw_deg_per_h_per_sqrt_h"),
        ("rate ramp R", "deg/h^2", "rate_ramp_deg_per_h2"),
    ]
    print(f"{'term':<21} {'units':<14} {'IEEE 952 read-off':>22} {'weighted fit':>22}")
    fit = out["fit"]
    for label, unit, key in rows:
        ro = fmt(out[key], out[f"{key}_err"])
        ft = fmt(fit[key], fit[f"{key}_err"])
        print(f"{label:<21} {unit:<14} {ro:>22} {ft:>22}")
    edge = (
        " (at the end of the tau range: an upper bound)" if out["bias_instability_at_edge"] else ""
    )
    print(f"bias instability tau       {fmt(out['bias_instability_tau_s'])} s{edge}")
    print(f"convention                 {out['convention']}")
    pct = 100.0 * out["confidence"]
    print(
        f"\n{'tau_s':>12} {'adev_deg/s':>12} {f'lower({pct:.3g}%)':>13} "
        f"{f'upper({pct:.3g}%)':>13} {'edf':>9} {'alpha':>5}"
    )
    for i, tau in enumerate(out["tau_s"]):
        print(
            f"{tau:>12.5g} {out['adev'][i]:>12.5g} {out['adev_lower'][i]:>13.5g} "
            f"{out['adev_upper'][i]:>13.5g} {out['edf'][i]:>9.4g} {out['alpha'][i]:>5d}"
        )


def cmd_allan(args: argparse.Namespace) -> int:
    """Run ``labgyro allan``: print one JSON object (``--json``) or a table; return 0.

    Raises
    ------
    StationConfigError
        The input file, column, dataset, data or time axis is unusable.
    ValueError
        Bad option values (confidence, rate, units without a scale factor, …).
    """
    res, out = analyse_file(args)
    if getattr(args, "json", False):
        print(json.dumps(out))
    else:
        _print_table(res, out)
    sys.stdout.flush()
    return 0
