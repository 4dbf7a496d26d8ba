"""Batch analysis: one function over many run files, on Dask distributed.

``map_files(fn, paths)`` runs ``fn(path)`` for every path: on the cluster of ``scheduler``
(``tcp://HOST:PORT``), on a LocalCluster of worker processes when there are several files,
or in this process for one file (or ``workers=1``). ``fn`` must be importable by the
workers (a module-level function). A file whose ``fn`` raises gives an error entry, not a
lost batch; results come back in the order of ``paths``.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["FileResult", "expand_paths", "map_files"]

#: Run files a folder contributes.
RUN_FILE_SUFFIXES = (".h5", ".nxs", ".hdf5")


@dataclass(frozen=True)
class FileResult:
    """``fn(path)``'s value, or the error it raised (``"TypeName: message"``)."""

    path: str
    value: Any = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        """True when ``fn`` returned."""
        return self.error is None


def expand_paths(items: Sequence[str]) -> list[str]:
    """Files, folders (their run files, recursively) and globs → sorted unique files.

    Raises
    ------
    ValueError
        An item matches nothing (a missing file, an empty folder, a glob without match).
    """
    out: list[str] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(
                str(f) for f in p.rglob("*") if f.is_file() and f.suffix in RUN_FILE_SUFFIXES
            )
        elif p.is_file():
            found = [str(p)]
        else:
            found = sorted(f for f in glob.glob(item, recursive=True) if Path(f).is_file())
        if not found:
            raise ValueError(f"{item}: no such file, and no run file in a folder or glob of it")
        out.extend(found)
    return sorted(dict.fromkeys(out))


def _call(fn: Callable[[str], Any], path: str) -> FileResult:
    try:
        return FileResult(path, value=fn(path))
    except Exception as exc:  # one file's error, reported with its path
        return FileResult(path, error=f"{type(exc).__name__}: {exc}")


def map_files(
    fn: Callable[[str], Any],
    paths: Sequence[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
) -> list[FileResult]:
    """``fn(path)`` for every path, in parallel on Dask; results in the order of ``paths``.

    Parameters
    ----------
    fn : callable
        A module-level function of one path (the workers import it by name).
    paths : sequence of str
        Files (see :func:`expand_paths` for folders and globs).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:8786``).
    workers : int, optional
        Worker processes of the LocalCluster used without ``scheduler`` (default the CPU
        count, at most one per file); 1 runs in this process.
    """
    paths = [str(p) for p in paths]
    n = workers or min(os.cpu_count() or 1, len(paths))
    if not scheduler and (len(paths) <= 1 or n <= 1):
        return [_call(fn, p) for p in paths]
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="20s", set_as_default=False)
    else:
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        client = Client(cluster, set_as_default=False)  # map and gather by name: not the default
    try:
        futures = client.map(_call, [fn] * len(paths), paths, pure=False)
        results: list[FileResult] = client.gather(futures)
        return results
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
