"""Reports of a whole folder (a characterize or thermal campaign) and its index page.

:func:`report_run` is the per-file function (one run file -> its HTML page and PNGs) that a
batch scheduler can map over files; :func:`report_folder` reports every run file under a
folder in this one process and writes ``index.html``: the cross-die summary of
:func:`~labgyro.report.render_summary_html` with a link to every run's page. A folder's
``index.json`` (written by ``labgyro characterize``) or any other file given in place of the
folder stands for the folder it is in.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labgyro.report._report import Report, make_report
from labgyro.report._summary import render_summary_html
from labgyro.run import find_runs

__all__ = ["FolderReport", "report_folder", "report_run"]


def report_run(path: str | Path, out: str | Path | None = None, *, dpi: int = 100) -> Report:
    """The report of one run file (see :func:`~labgyro.report.make_report`)."""
    return make_report(path, out, dpi=dpi)


@dataclass
class FolderReport:
    """What :func:`report_folder` wrote.

    Attributes
    ----------
    index : Path
        The index page.
    reports : list of Report
        One per run file, in start-time order.
    failed : dict
        Run file -> why its report could not be written.
    skipped : list of str
        Files that are not run files, and why.
    seconds : dict
        Run file -> wall seconds its report took.
    """

    index: Path
    reports: list[Report] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "index": str(self.index),
            "reports": [r.to_dict() for r in self.reports],
            "failed": dict(self.failed),
            "skipped": list(self.skipped),
            "seconds": dict(self.seconds),
        }


def report_folder(
    root: str | Path,
    out_dir: str | Path | None = None,
    *,
    dpi: int = 100,
    key_results: Callable[[str], Mapping[str, str]] | None = None,
) -> FolderReport:
    """Report every run file under ``root`` into ``out_dir`` and write ``index.html``.

    Parameters
    ----------
    root : str | Path
        A folder (searched recursively), or a file in it (``index.json``).
    out_dir : str | Path, optional
        Where the pages go (default ``<root>/report``), one sub-folder per run file.
    dpi : int
        Resolution of the PNGs.
    key_results : callable, optional
        Procedure name -> its registry summary keys, for the index's per-die table.

    Raises
    ------
    FileNotFoundError
        ``root`` does not exist.
    """
    base = Path(root)
    if base.is_file():
        base = base.parent
    if not base.is_dir():
        raise FileNotFoundError(f"no folder at {root}")
    out = Path(out_dir) if out_dir is not None else base / "report"
    out.mkdir(parents=True, exist_ok=True)
    runs, skipped = find_runs(base, key_results=key_results)
    runs = [r for r in runs if out not in Path(r["file"]).parents]
    result = FolderReport(index=out / "index.html", skipped=skipped)
    links: dict[str, str] = {}
    for run in runs:
        path = Path(run["file"])
        rel = path.relative_to(base)
        sub = out / rel.parent / f"{path.stem}_report"
        t0 = time.perf_counter()
        try:
            rep = make_report(path, sub, dpi=dpi)
        except (OSError, ValueError, KeyError) as exc:
            result.failed[str(path)] = f"{type(exc).__name__}: {exc}"
            continue
        result.seconds[str(path)] = time.perf_counter() - t0
        result.reports.append(rep)
        links[str(path)] = str(rep.html.relative_to(out))
    title = f"labgyro reports: {base.resolve().name}"
    notes = [*skipped, *(f"{k}: report failed: {v}" for k, v in result.failed.items())]
    result.index.write_text(render_summary_html(runs, title, notes, links), encoding="utf-8")
    return result
