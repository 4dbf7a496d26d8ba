"""Batch mode of ``labgyro analyze``, ``report`` and ``summary``: a folder or a glob of run files.

``labgyro analyze DIR|GLOB [--scheduler tcp://HOST:8786] [--workers N] [--json]`` and
``labgyro report DIR|GLOB ...`` run the per-file command on every run file on Dask
(:func:`labgyro.campaign.map_files`: the cluster of ``--scheduler``, else a LocalCluster of
``--workers`` processes) and print one object ``{"files": [...], "counts": {...}}``; a file
that fails is an entry with its ``error`` and the batch goes on (exit code 4 if any failed).
One plain file keeps the single-file behaviour. :func:`run_batch` is the hook for any other
per-file command: give it a module-level function of one path. A command that combines the
files (``labgyro summary``: one cross-die table) maps its per-file part with
:func:`map_batch` (:func:`summary_one`) and combines the results in this process.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labgyro.cli._common import EXIT_FAILED, EXIT_OK
from labgyro.core import StationConfigError, dumps_strict

if TYPE_CHECKING:
    from labgyro.campaign import FileResult

__all__ = [
    "add_batch_args",
    "analyze_one",
    "is_batch",
    "map_batch",
    "report_one",
    "run_batch",
    "summary_one",
]


def add_batch_args(p: argparse.ArgumentParser) -> None:
    """``--scheduler`` and ``--workers`` of the batch mode."""
    p.add_argument("--scheduler", metavar="ADDR", help="batch: Dask scheduler (tcp://HOST:8786)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="batch: LocalCluster processes [count] (default: cores)",
    )


def is_batch(target: str) -> bool:
    """A folder or a glob (anything but one existing file)."""
    return not Path(target).is_file()


def analyze_one(path: str) -> dict[str, Any]:
    """``labgyro analyze FILE``'s object for one file (an ``error`` key when unreadable)."""
    from labgyro.cli._analyze import analyze_file

    try:
        return analyze_file(path)
    except StationConfigError as exc:
        return {"file": path, "error": str(exc)}


def report_one(path: str) -> dict[str, Any]:
    """``labgyro report FILE``'s object for one file (report beside it, default dpi)."""
    from labgyro.report import RunView, make_report

    rep = make_report(RunView.load(path), None)
    out: dict[str, Any] = rep.to_dict()
    out.setdefault("file", path)
    return out


def summary_one(path: str) -> dict[str, Any]:
    """``labgyro summary``'s reading of one file: identity, status, results, key results.

    Raises
    ------
    FileNotFoundError, ValueError
        Not a run file (the batch lists it as skipped, with the reason).
    """
    from labgyro.cli._runs import key_results_of
    from labgyro.run import summarize_run

    return summarize_run(path, key_results_of)


def map_batch(args: argparse.Namespace, target: str, fn: Callable[[str], Any]) -> list[FileResult]:
    """``fn`` over the run files of ``target`` on Dask (``--scheduler``, else ``--workers``).

    Returns
    -------
    list of FileResult
        One per file, in sorted path order (a file whose ``fn`` raised has its ``error``).

    Raises
    ------
    StationConfigError
        ``target`` matches no run file, or ``--workers`` < 1 (nothing ran).
    """
    from labgyro.campaign import expand_paths, map_files

    if args.workers is not None and args.workers < 1:
        raise StationConfigError("<command line>", "--workers", "must be >= 1")
    try:
        files = expand_paths([target])
    except ValueError as exc:
        raise StationConfigError(target, "FILE", str(exc)) from None
    return map_files(fn, files, scheduler=args.scheduler, workers=args.workers)


def run_batch(args: argparse.Namespace, target: str, fn: Callable[[str], dict[str, Any]]) -> int:
    """Run ``fn`` over the run files of ``target``; print the batch object.

    Raises
    ------
    StationConfigError
        ``target`` matches no run file, or ``--workers`` < 1 (nothing ran).
    """
    results = map_batch(args, target, fn)
    entries = []
    for r in results:
        entry = dict(r.value) if r.ok and isinstance(r.value, dict) else {"file": r.path}
        if not r.ok:
            entry["error"] = r.error
        entries.append(entry)
    bad = [e for e in entries if "error" in e or "analysis_error" in e]
    out = {"files": entries, "counts": {"files": len(entries), "failed": len(bad)}}
    if getattr(args, "json", False):
        print(dumps_strict(out))
    else:
        for e in entries:
            status = e.get("error") or e.get("analysis_error") or e.get("status", "")
            print(f"{e.get('file', '')}  {status}")
        print(f"{len(entries)} files, {len(bad)} failed", file=sys.stderr)
    return EXIT_FAILED if bad else EXIT_OK
