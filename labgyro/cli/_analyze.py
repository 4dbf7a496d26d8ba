"""``labgyro analyze FILE.h5``: re-analyze a run file with its procedure's registered analysis."""

from __future__ import annotations

import argparse
from typing import Any

from labgyro.cli._batch import add_batch_args, analyze_one, is_batch, run_batch
from labgyro.cli._common import EXIT_FAILED, EXIT_OK, emit
from labgyro.core import StationConfigError

__all__ = ["add_analyze_parser", "analyze_file", "cmd_analyze"]


def add_analyze_parser(sub: Any) -> None:
    """Add ``labgyro analyze`` to the top-level sub-parsers."""
    a = sub.add_parser("analyze", help="re-analyze a run file (or a folder/glob of them)")
    a.add_argument("file", metavar="FILE.h5", help="run file, or a folder or glob (batch)")
    a.add_argument("--json", action="store_true", help="print one JSON object")
    add_batch_args(a)
    a.set_defaults(func=cmd_analyze)


def _analysis(procedure: str) -> Any:
    """The registered re-analysis of ``procedure`` (None: unknown, or it has none)."""
    from procedures import get_procedure

    try:
        return get_procedure(procedure).analyze
    except KeyError:
        return None


def cmd_analyze(args: argparse.Namespace) -> int:
    """Print the file's identity and status and its procedure's re-analysis."""
    if is_batch(args.file):
        return run_batch(args, args.file, analyze_one)
    out = analyze_file(args.file)
    emit(out, args.json)
    return EXIT_OK if "analysis_error" not in out else EXIT_FAILED


def analyze_file(path: str) -> dict[str, Any]:
    """The re-analysis object of one run file (``analysis_error`` when it has none)."""
    from labgyro.run import read_run

    try:
        rf = read_run(path)
    except (FileNotFoundError, ValueError, OSError) as exc:
        raise StationConfigError(str(path), "FILE", str(exc)) from None
    out: dict[str, Any] = {
        "file": str(rf.path),
        "procedure": rf.procedure,
        "status": "interrupted" if rf.interrupted else rf.status,
        "device": rf.sample.get("name", ""),
    }
    if rf.abort_reason:
        out["abort_reason"] = rf.abort_reason
    fn = _analysis(rf.procedure)
    if fn is None:
        out["analysis_error"] = f"no analysis for procedure {rf.procedure!r}"
    else:
        try:
            out.update(fn(rf))
        except (ValueError, KeyError) as exc:
            out["analysis_error"] = f"{type(exc).__name__}: {exc}"
    return out
