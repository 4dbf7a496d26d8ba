"""``labgyro runs`` (list and filter run files) and ``labgyro summary`` (cross-die page).

Both read the files themselves (identity, status and ``/entry/results`` only, never the
data arrays), also while a run is still writing one. Files that are not run files are
listed apart with the reason, never fatal. ``labgyro summary`` reads a folder in this
process; given a glob, ``--scheduler tcp://HOST:8786`` or ``--workers N`` it reads the files
on Dask (one task per file, :func:`labgyro.cli._batch.map_batch`) and builds the same
cross-die table here. Exit codes: 0 done (also when no run matches), 3 the folder does not
exist or the glob matches no run file (nothing was read).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from labgyro.cli._batch import add_batch_args, map_batch, summary_one
from labgyro.cli._common import EXIT_OK
from labgyro.core import StationConfigError, dumps_strict

__all__ = ["add_runs_parser", "add_summary_parser", "cmd_runs", "cmd_summary", "key_results_of"]


def key_results_of(procedure: str) -> Mapping[str, str]:
    """The registry's summary keys of ``procedure`` (empty for an unknown one)."""
    from procedures import get_procedure

    try:
        return get_procedure(procedure).summary
    except KeyError:
        return {}


def _find(args: argparse.Namespace) -> tuple[list[dict[str, Any]], list[str]]:
    from labgyro.run import find_runs

    root = Path(args.dir)
    if not root.exists():
        raise StationConfigError(str(root), "DIR", "no such folder or file")
    return find_runs(
        root,
        procedure=getattr(args, "procedure", None),
        device=getattr(args, "device", None),
        status=getattr(args, "status", None),
        key_results=key_results_of,
    )


def add_runs_parser(sub: Any) -> None:
    """Add ``labgyro runs`` to the top-level sub-parsers."""
    r = sub.add_parser(
        "runs",
        help="list and filter run files (procedure, die, status, key results)",
        description=(
            "List the labgyro run files under DIR (recursively; *.h5, *.hdf5, *.nxs) with "
            "their start time, procedure, dies, status and key results (value ± one-sigma "
            "error, units), sorted by start time. Reads only each file's identity and "
            "results, so it stays fast on thousands of files; files being written are read "
            "too (status 'interrupted' until they close)."
        ),
        allow_abbrev=False,
    )
    r.add_argument(
        "dir",
        nargs="?",
        default="runs",
        metavar="DIR",
        help="folder (or one file) to search (default: runs)",
    )
    r.add_argument(
        "--procedure",
        metavar="P",
        default=None,
        help="only runs of procedure P (e.g. rate-table; default: all)",
    )
    r.add_argument(
        "--device",
        metavar="D",
        default=None,
        help="only runs that measured die D (catalog id; default: all)",
    )
    r.add_argument(
        "--status",
        metavar="S",
        default=None,
        choices=["completed", "failed", "aborted", "interrupted", "running"],
        help="only runs with status S: completed, failed, aborted, interrupted "
        "(= running) (default: all)",
    )
    r.add_argument(
        "--json", action="store_true", help="print one JSON object {runs: [...], skipped: [...]}"
    )
    r.set_defaults(func=cmd_runs)


def cmd_runs(args: argparse.Namespace) -> int:
    """Print the matching runs (a table, or JSON with ``--json``)."""
    from labgyro.report import run_rows

    runs, skipped = _find(args)
    if args.json:
        print(dumps_strict({"dir": str(args.dir), "runs": runs, "skipped": skipped}))
        return EXIT_OK
    rows = run_rows(runs)
    if not rows:
        print(f"no run files match under {args.dir}")
    widths = [19, 12, 26, 11]
    for row in rows:
        head = "  ".join(c.ljust(w) for c, w in zip(row[:4], widths, strict=True))
        print(f"{head}  {row[4]}\n{'':<{sum(widths) + 8}}  {row[5]}")
    for s in skipped:
        print(f"labgyro runs: skipped {s}", file=sys.stderr)
    return EXIT_OK


def add_summary_parser(sub: Any) -> None:
    """Add ``labgyro summary`` to the top-level sub-parsers."""
    s = sub.add_parser(
        "summary",
        help="cross-die, cross-run table and HTML page of a folder of run files",
        description=(
            "Summarize every run file under DIR (e.g. a characterize folder): one row per die "
            "with the key results of each procedure (f0, Q, Cp, TCF, scale factor, σ_min ...; "
            "per die, never pooled; the latest run when a die has several), then every run "
            "with its status and warnings. Prints the table; --out writes the HTML page. "
            "A glob, --scheduler or --workers reads the files on Dask (batch), one task per "
            "file; the table is the same."
        ),
        allow_abbrev=False,
    )
    s.add_argument(
        "dir",
        metavar="DIR",
        help="folder of run files (searched recursively), or a glob of them (batch on Dask)",
    )
    s.add_argument(
        "--out",
        metavar="FILE.html",
        default=None,
        help="write the HTML page there (default: print the table only)",
    )
    s.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object {dies: {...}, runs: [...], skipped: [...], counts: {...}}",
    )
    add_batch_args(s)
    s.set_defaults(func=cmd_summary)


def _on_dask(args: argparse.Namespace) -> bool:
    """Batch mode: Dask options given, or a target that is neither a folder nor a file."""
    target = Path(args.dir)
    dask_options = args.scheduler is not None or args.workers is not None
    return dask_options or not (target.is_dir() or target.is_file())


def _find_batch(args: argparse.Namespace) -> tuple[list[dict[str, Any]], list[str]]:
    """:func:`_find`'s runs and skipped files, each file read as one Dask task."""
    runs: list[dict[str, Any]] = []
    skipped: list[str] = []
    for r in map_batch(args, args.dir, summary_one):
        if r.ok:
            runs.append(r.value)
        else:
            skipped.append(f"{r.path}: {r.error}")
    runs.sort(key=lambda s: (s["start_time"], s["file"]))
    return runs, skipped


def cmd_summary(args: argparse.Namespace) -> int:
    """Print the per-die table; write the HTML page with ``--out``.

    Raises
    ------
    StationConfigError
        No such folder, or a glob (batch) matching no run file; ``--workers`` < 1.
    """
    from labgyro.report import die_table, format_result, render_summary_html

    runs, skipped = _find_batch(args) if _on_dask(args) else _find(args)
    counts = {"files": len(runs) + len(skipped), "runs": len(runs), "skipped": len(skipped)}
    table = die_table(runs)
    out_path = None
    if args.out:
        out_path = Path(args.out)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        name = Path(args.dir).resolve().name if Path(args.dir).exists() else args.dir
        title = f"labgyro summary: {name}"
        out_path.write_text(render_summary_html(runs, title, skipped), encoding="utf-8")
    if args.json:
        print(
            dumps_strict(
                {
                    "dir": str(args.dir),
                    "html": None if out_path is None else str(out_path),
                    "dies": table.rows,
                    "runs": runs,
                    "skipped": skipped,
                    "counts": counts,
                }
            )
        )
        return EXIT_OK
    for die, cols in table.rows.items():
        print(f"{die}:")
        for col, res in cols.items():
            print(f"  {col:<44} {format_result(res)}")
    print(f"{len(runs)} runs" + (f", {len(skipped)} other files skipped" if skipped else ""))
    if out_path is not None:
        print(f"{'summary':<10} {out_path}")
    return EXIT_OK
