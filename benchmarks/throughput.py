"""Data throughput: sustained HDF5 logging of demodulator samples.

The product path is :class:`labgyro.run.Run` / :class:`~labgyro.run.DataStream` with the
crash-safety setting the procedures use (``flush_interval_s = 1.0``: the file is flushed at
most one wall second after an append, so a killed run loses at most the last second) and the
row layout of :func:`procedures.run_zero_rate` (time, frequency, rate, amplitude as ``f8``,
lock flag ``i1``: 33 bytes per sample), appended one poll (``poll_s`` = 1 s at 1.8 kSa/s = 1800
rows) at a time, as fast as the disk takes it. Also measured: a flush after every append
(``flush_interval_s = 0``, what a real-time run polling once a second ends up doing). The
anchor is raw h5py on the same data and the same disk: the same resizable chunked datasets
(1024 rows per chunk), ``resize`` + slice write per poll, no flush until close.

The file size per hour at 1.8 kSa/s is that of the product file after one lab hour of polls
(metadata and chunk padding included).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labgyro.core import SimClock
from labgyro.run import Field, Run

__all__ = ["logging_rate", "resume_cost"]

#: The row layout of procedures.run_zero_rate (its _FIELDS).
FIELDS = [
    Field("time", "s"),
    Field("frequency", "Hz"),
    Field("rate", "deg/s"),
    Field("amplitude", "V"),
    Field("locked", "1", dtype="i1"),
]


class _Station:
    """The least a Run needs of a station: a snapshot and a safe state."""

    def snapshot(self) -> dict[str, Any]:
        return {"station": "benchmark (no instruments)"}

    def safe_state(self) -> dict[str, str | None]:
        return {}


def _polls(rate_hz: float, poll_s: float, n_polls: int) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(0)
    n = round(rate_hz * poll_s)
    out: list[dict[str, np.ndarray]] = []
    for k in range(n_polls):
        t = (k * n + np.arange(n)) / rate_hz
        f = 40174.0 + 1e-3 * rng.standard_normal(n)
        out.append(
            {
                "time": t,
                "frequency": f,
                "rate": (f - 40174.0) * 360.0,
                "amplitude": 3.9e-4 + 1e-8 * rng.standard_normal(n),
                "locked": np.ones(n, dtype=np.int8),
            }
        )
    return out


def _product(path: Path, polls: list[dict[str, np.ndarray]], flush_s: float) -> float:
    t0 = time.perf_counter()
    with Run(
        path,
        procedure="throughput",
        station=_Station(),
        clock=SimClock(),
        sample={"name": "none"},
        settings={"flush_interval_s": flush_s},
        program_version="benchmark",
        flush_interval_s=flush_s,
        handle_sigint=False,
    ) as run:
        stream = run.create_data("zero_rate", FIELDS, signal="frequency", axes=["time"])
        for p in polls:
            stream.append(**p)
    return time.perf_counter() - t0


def _raw(path: Path, polls: list[dict[str, np.ndarray]]) -> float:
    t0 = time.perf_counter()
    with h5py.File(path, "w") as h5:
        g = h5.create_group("zero_rate")
        ds = {
            f.name: g.create_dataset(
                f.name, shape=(0,), maxshape=(None,), chunks=(1024,), dtype=f.h5_dtype()
            )
            for f in FIELDS
        }
        n = 0
        for p in polls:
            m = len(p["time"])
            for name, d in ds.items():
                d.resize((n + m,))
                d[n : n + m] = p[name]
            n += m
    return time.perf_counter() - t0


def logging_rate(
    rate_hz: float = 1800.0, poll_s: float = 1.0, lab_hours: float = 1.0, repeats: int = 3
) -> dict[str, Any]:
    """Samples/s and MB/s of the three writers on ``lab_hours`` of polls (best of repeats)."""
    n_polls = round(lab_hours * 3600.0 / poll_s)
    polls = _polls(rate_hz, poll_s, n_polls)
    n_rows = sum(len(p["time"]) for p in polls)
    row_bytes = sum(f.h5_dtype().itemsize for f in FIELDS)
    best: dict[str, float] = {}
    size = 0
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeats):
            for name, fn in (
                ("product", lambda p: _product(p, polls, 1.0)),
                ("flush_every_poll", lambda p: _product(p, polls, 0.0)),
                ("raw", lambda p: _raw(p, polls)),
            ):
                path = Path(tmp) / f"{name}{k}.h5"
                wall = fn(path)
                best[name] = min(best.get(name, float("inf")), wall)
                if name == "product":
                    size = path.stat().st_size
                path.unlink()
    out: dict[str, Any] = {
        "rows": n_rows,
        "row_bytes": row_bytes,
        "file_mb_per_hour": size / 1e6 / lab_hours,
        "payload_mb_per_hour": row_bytes * rate_hz * 3600.0 / 1e6,
    }
    for name, wall in best.items():
        out[f"{name}_sps"] = n_rows / wall
        out[f"{name}_mbps"] = n_rows * row_bytes / wall / 1e6
    out["ratio"] = out["product_sps"] / out["raw_sps"]
    out["ratio_flush_every_poll"] = out["flush_every_poll_sps"] / out["raw_sps"]
    out["realtime_factor"] = out["product_sps"] / rate_hz
    return out


def _reopen_s(path: Path) -> tuple[float, float]:
    """Wall and CPU seconds of a resumed session's open and close (``Run(append=True)``)."""
    w0, c0 = time.perf_counter(), time.process_time()
    with Run(
        path, procedure="throughput", station=_Station(), clock=SimClock(),
        sample={"name": "none"}, settings={}, program_version="benchmark",
        handle_sigint=False, append=True,
    ) as run:  # fmt: skip
        run.create_data("zero_rate", FIELDS, signal="frequency", axes=["time"])
    return time.perf_counter() - w0, time.process_time() - c0


def resume_cost(lab_minutes: float = 10.0, rate_hz: float = 1800.0) -> dict[str, Any]:
    """What a resume costs before its first sample, on a zero-rate file of ``lab_minutes``:
    opening a file its run closed (append in place), opening one its writer left ``running``
    (killed: rebuilt dataset by dataset first), and the anchor, a byte copy of the file (the
    ``FILE.h5.orig`` backup every resume makes)."""
    polls = _polls(rate_hz, 1.0, round(lab_minutes * 60.0))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "zr.h5"
        _product(path, polls, 1.0)
        size = path.stat().st_size
        w0, c0 = time.perf_counter(), time.process_time()
        shutil.copy2(path, Path(tmp) / "zr.h5.orig")
        copy = (time.perf_counter() - w0, time.process_time() - c0)
        closed = _reopen_s(path)
        with h5py.File(path, "a") as f:  # what a SIGKILL leaves: status still "running"
            f["entry/status"][()] = "running"
        killed = _reopen_s(path)
    return {
        "rows": sum(len(p["time"]) for p in polls),
        "file_mb": size / 1e6,
        "closed_wall_s": closed[0],
        "closed_cpu_s": closed[1],
        "killed_wall_s": killed[0],
        "killed_cpu_s": killed[1],
        "copy_wall_s": copy[0],
        "copy_cpu_s": copy[1],
    }
