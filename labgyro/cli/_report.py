"""``labgyro report``: PNG plots and one self-contained HTML report of a run file.

``labgyro report FILE.h5 [--out DIR] [--json]`` writes ``<stem>-<plot>.png`` and
``<stem>.html`` into ``DIR`` (default ``<stem>_report/`` beside the run file) and prints where
(one JSON object with ``--json``). ``labgyro report DIR`` (or ``DIR/index.json``) reports
every run file under ``DIR`` into ``DIR/report/`` and writes ``index.html`` with the
cross-die key results and a link to every page (exit 4 if one could not be reported). Any
run file is accepted, whatever its status; a run whose
process was killed is reported ``interrupted``. A file that is missing or not a labgyro run
file raises :class:`labgyro.StationConfigError` (``labgyro``'s ``main``: exit code 3).

matplotlib (and :mod:`labgyro.report`) is imported only when the command runs, so building
the parser costs nothing.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from labgyro.cli._batch import add_batch_args, is_batch, report_one, run_batch
from labgyro.core import LabgyroError, StationConfigError

__all__ = ["add_report_parser", "cmd_report", "main"]


def add_report_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``report`` sub-command to ``subparsers`` (its ``func`` is :func:`cmd_report`)."""
    r = subparsers.add_parser(
        "report",
        help="plots and a self-contained HTML report of a run file",
        description=(
            "Plot a run file (every NXdata group, plus the procedure's own plots: resonance "
            "fit, 3ω spectrum, softening curve, ring-down, tracked frequency, Allan deviation "
            "...) and write one HTML page with the run's status, settings, instrument "
            "snapshot, results with uncertainties and the plots embedded (no external "
            "resources, no JavaScript)."
        ),
        allow_abbrev=False,
    )
    r.add_argument(
        "file",
        metavar="FILE.h5",
        help="labgyro run file, or a folder of them (or its index.json): every run file "
        "reported in this process and an index.html linking them; with --scheduler or "
        "--workers, or a glob: batch on Dask, each report beside its file",
    )
    r.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="output directory (default: <stem>_report/ beside the run file; report/ in a folder)",
    )
    r.add_argument(
        "--dpi", type=int, default=100, help="resolution of the PNGs [dots per inch] (default 100)"
    )
    r.add_argument("--json", action="store_true", help="print one JSON object")
    add_batch_args(r)
    r.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> int:
    """Run ``labgyro report``; return 0 once the report is written.

    Raises
    ------
    StationConfigError
        The run file is missing, not HDF5 or not a labgyro run file.
    ValueError
        A bad ``--dpi``.
    LabgyroError
        matplotlib is not installed.
    OSError
        The output directory cannot be written.
    """
    try:
        from labgyro.report import RunView, make_report
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise LabgyroError(
            f"labgyro report needs matplotlib ({exc}); install it with 'pip install matplotlib'"
        ) from exc
    if args.dpi <= 0:
        raise ValueError(f"--dpi must be a positive integer, got {args.dpi}")
    target = Path(args.file)
    on_dask = getattr(args, "scheduler", None) is not None or getattr(args, "workers", None)
    if (target.is_dir() or target.name == "index.json") and not on_dask:
        return _report_folder(args, target)
    if is_batch(args.file):  # a folder or a glob: every file, on Dask (labgyro.cli._batch)
        if args.out is not None or args.dpi != 100:
            raise ValueError("batch report: each report goes beside its file (no --out/--dpi)")
        return run_batch(args, args.file, report_one)
    try:
        view = RunView.load(args.file)
    except (FileNotFoundError, ValueError, OSError) as exc:
        reason = str(exc)
        if "unable to lock file" in reason:
            reason += " (a run is still writing this file: report it once the run has ended)"
        raise StationConfigError(str(args.file), "FILE", reason) from None
    rep = make_report(view, args.out, dpi=args.dpi)
    for note in rep.notes:
        print(f"labgyro report: note: {note}", file=sys.stderr)
    out: dict[str, Any] = rep.to_dict()
    if getattr(args, "json", False):
        print(json.dumps(out))
    else:
        print(f"{'report':<10} {rep.html}")
        print(f"{'plots':<10} {len(rep.plots)} PNG files in {rep.html.parent}")
        print(f"{'status':<10} {rep.status}" + (f": {rep.message}" if rep.message else ""))
    sys.stdout.flush()
    return 0


def _report_folder(args: argparse.Namespace, target: Path) -> int:
    """Every run file of a folder (or of an ``index.json``'s folder), and ``index.html``."""
    from labgyro.cli._runs import key_results_of
    from labgyro.report import report_folder

    try:
        rep = report_folder(target, args.out, dpi=args.dpi, key_results=key_results_of)
    except FileNotFoundError as exc:
        raise StationConfigError(str(args.file), "FILE", str(exc)) from None
    for path, why in rep.failed.items():
        print(f"labgyro report: {path}: not reported: {why}", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps(rep.to_dict()))
    else:
        print(f"{'index':<10} {rep.index}")
        print(f"{'reports':<10} {len(rep.reports)} run files ({len(rep.failed)} failed)")
        if rep.seconds:
            print(f"{'slowest':<10} {max(rep.seconds.values()):.2f} s of wall time per report")
    sys.stdout.flush()
    return 0 if not rep.failed else 4


def main(argv: Sequence[str] | None = None) -> int:
    """``labgyro report FILE.h5 ...``: the sub-command on its own."""
    p = argparse.ArgumentParser(prog="labgyro")
    sub = p.add_subparsers(dest="command", required=True)
    add_report_parser(sub)
    args = p.parse_args(["report", *(sys.argv[1:] if argv is None else argv)])
    try:
        rc: int = args.func(args)
        return rc
    except (StationConfigError, ValueError) as exc:
        print(f"labgyro: refused: {exc}", file=sys.stderr)
        return 3
    except (LabgyroError, RuntimeError, OSError) as exc:
        print(f"labgyro: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 4


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
