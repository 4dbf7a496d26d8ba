"""Cross-run and cross-die tables of run summaries, and their HTML page (``labgyro summary``).

The input is a list of :func:`labgyro.run.summarize_run` dicts (``key_results`` filled from
the procedure registry). :func:`die_table` gives one row per die and one column per
(procedure, result): a multi-die run's results prefixed by the die id go to that die, never
pooled; when a die has several runs of one procedure the latest (by start time) is shown and
the count is noted.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from html import escape
from pathlib import Path
from typing import Any

from labgyro import __version__
from labgyro.report._format import format_quantity

__all__ = ["DieTable", "die_table", "format_result", "render_summary_html", "run_rows"]


def format_result(result: Mapping[str, Any]) -> str:
    """``value ± error units`` of a summary result dict, rounded to its uncertainty."""
    units = result.get("units")
    return format_quantity(
        result.get("value"), None if units in (None, "1") else units, result.get("error")
    )


def _die_of(name: str, devices: Sequence[str]) -> tuple[str | None, str]:
    """The die a result belongs to and its name without the die prefix."""
    for d in devices:
        for prefix in (f"{d}.", f"{d}_", f"{d.replace('-', '_')}_"):
            if name.startswith(prefix):
                return d, name[len(prefix) :]
    return (devices[0], name) if len(devices) == 1 else (None, name)


@dataclass
class DieTable:
    """One row per die, one column per ``procedure: result``.

    Attributes
    ----------
    columns : list of str
        ``"thermal: tcf_ppm_per_c"``, ... in first-seen order.
    rows : dict
        die id -> column -> result dict (``value``, ``units``, ``error``, ``file``).
    counts : dict
        (die, procedure) -> how many runs were found (the latest one is shown).
    """

    columns: list[str] = field(default_factory=list)
    rows: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    counts: dict[tuple[str, str], int] = field(default_factory=dict)


def die_table(runs: Sequence[Mapping[str, Any]]) -> DieTable:
    """The cross-die table of ``runs`` (summaries sorted by start time, latest wins)."""
    table = DieTable()
    for run in runs:
        devices = list(run.get("devices") or [])
        proc = str(run.get("procedure") or "?")
        for die in devices:
            table.counts[(die, proc)] = table.counts.get((die, proc), 0) + 1
        for name, res in (run.get("key_results") or {}).items():
            die, short = _die_of(name, devices)
            if die is None:
                continue
            col = f"{proc}: {short}"
            if col not in table.columns:
                table.columns.append(col)
            table.rows.setdefault(die, {})[col] = {**res, "file": run.get("file", "")}
    for die in sorted({d for run in runs for d in run.get("devices") or []}):
        table.rows.setdefault(die, {})
    return table


def run_rows(runs: Sequence[Mapping[str, Any]], max_results: int = 4) -> list[list[str]]:
    """Text rows ``[start, procedure, devices, status, key results, file]`` of ``runs``."""
    rows = []
    for run in runs:
        keys = list((run.get("key_results") or {}).items())[:max_results]
        text = "; ".join(f"{k} {format_result(v)}" for k, v in keys)
        warn = run.get("warnings") or []
        if warn:
            text += f" [{len(warn)} warning{'s' if len(warn) > 1 else ''}]"
        rows.append(
            [
                str(run.get("start_time", ""))[:19],
                str(run.get("procedure", "")),
                ",".join(run.get("devices") or []) or "-",
                str(run.get("status", "")),
                text or "-",
                str(run.get("file", "")),
            ]
        )
    return rows


_CSS = """
body { font: 15px/1.45 system-ui, "DejaVu Sans", sans-serif; color: #1d232b; margin: 0 auto;
       max-width: 1300px; padding: 1.5rem; }
h1 { font-size: 1.5rem; } h2 { font-size: 1.15rem; margin-top: 2rem; }
table { border-collapse: collapse; font-size: .88rem; margin: .4rem 0 1rem; }
th, td { text-align: left; padding: .25rem .7rem .25rem 0; border-bottom: 1px solid #d9dee4;
         vertical-align: top; }
th { color: #5b6673; } td.num { white-space: nowrap; font-variant-numeric: tabular-nums; }
.warn { color: #b3261e; font-weight: 600; } .muted { color: #5b6673; }
"""


def _die_section(table: DieTable) -> str:
    if not table.columns:
        return "<p class='muted'>No key results in these runs.</p>"
    head = "".join(f"<th>{escape(c)}</th>" for c in table.columns)
    body = []
    for die, cols in table.rows.items():
        cells = []
        for c in table.columns:
            res = cols.get(c)
            if res is None:
                cells.append("<td class='muted'>-</td>")
                continue
            proc = c.split(":", 1)[0]
            n = table.counts.get((die, proc), 1)
            more = f" <span class='muted'>(latest of {n})</span>" if n > 1 else ""
            cells.append(
                f"<td class='num' data-die='{escape(die, quote=True)}' "
                f"data-column='{escape(c, quote=True)}' data-value='{res.get('value')!r}'>"
                f"{escape(format_result(res))}{more}</td>"
            )
        body.append(f"<tr><th scope='row'>{escape(die)}</th>{''.join(cells)}</tr>")
    return (
        f"<table id='dies'><thead><tr><th>die</th>{head}</tr></thead>"
        f"<tbody>{''.join(body)}</tbody></table>"
    )


def render_summary_html(
    runs: Sequence[Mapping[str, Any]],
    title: str,
    skipped: Sequence[str] = (),
    reports: Mapping[str, str] | None = None,
) -> str:
    """The summary page: per-die key results, then every run (with its warnings), then the
    files that are not run files. ``reports`` maps a run file to its report page (links)."""
    links = reports or {}
    rows = []
    for run, cells in zip(runs, run_rows(runs), strict=True):
        page = links.get(str(run.get("file", "")))
        name = Path(cells[5]).name
        file_cell = (
            f"<a href='{escape(page, quote=True)}'>{escape(name)}</a>" if page else escape(name)
        )
        warn = "".join(f"<li class='warn'>{escape(w)}</li>" for w in run.get("warnings") or [])
        status = escape(cells[3]) + (
            f": {escape(str(run['abort_reason']))}" if run.get("abort_reason") else ""
        )
        rows.append(
            "<tr>"
            + "".join(f"<td>{escape(c)}</td>" for c in cells[:3])
            + f"<td>{status}</td><td>{escape(cells[4])}{f'<ul>{warn}</ul>' if warn else ''}</td>"
            f"<td>{file_cell}</td></tr>"
        )
    runs_html = (
        "<table id='runs'><thead><tr><th>start</th><th>procedure</th><th>dies</th><th>status</th>"
        f"<th>key results</th><th>file</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )
    skip = "".join(f"<li>{escape(s)}</li>" for s in skipped)
    when = datetime.now().astimezone().isoformat(timespec="seconds")
    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta http-equiv='Content-Security-Policy' content=\"default-src 'none'; "
        "img-src data:; style-src 'unsafe-inline'\">"
        f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1 id='summary-title'>{escape(title)}</h1>"
        f"<p class='muted'>{len(runs)} runs. Values are the runs' own results, rounded to their "
        "one-sigma uncertainty; per die, never pooled across dies.</p>"
        f"<h2>Key results per die</h2>{_die_section(die_table(runs))}"
        f"<h2>Runs</h2>{runs_html}"
        + (f"<h2>Skipped files</h2><ul id='skipped'>{skip}</ul>" if skip else "")
        + f"<footer class='muted'>labgyro {escape(__version__)}, {escape(when)}</footer>"
        "</body></html>\n"
    )
