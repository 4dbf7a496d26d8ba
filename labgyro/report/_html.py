"""The HTML page of a run: one self-contained file (inline CSS, PNGs as data: URIs, no JS).

Beside each PNG the page embeds the series that plot draws (:func:`figure_series`) as a JSON
data block (``<script type='application/json' class='plot-data'>``; data, never executed,
so the CSP still forbids every script).

A Content-Security-Policy meta tag forbids every external resource (``default-src 'none'``,
images only from ``data:``, inline styles only), so a browser refuses anything the page might
try to fetch and the page renders the same offline, attached to a mail or in an archive.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from html import escape
from pathlib import Path
from typing import Any

from labgyro import __version__
from labgyro.report._format import format_plain, format_quantity
from labgyro.report._keys import render_key_section
from labgyro.report._plots import recognise_procedure
from labgyro.report._view import RunView
from labgyro.run import Result, open_run_file, read_table_any, summarize_run

__all__ = ["RenderedPlot", "render_html", "report_title"]

_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

_CSS = """
:root { --fg: #1d232b; --muted: #5b6673; --line: #d9dee4; --bg: #ffffff; --soft: #f4f6f8; }
* { box-sizing: border-box; }
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: var(--fg); background: var(--bg); margin: 0 auto; max-width: 1100px;
       padding: 1.5rem 1.5rem 3rem; }
h1 { font-size: 1.55rem; margin: 0 0 .2rem; }
h2 { font-size: 1.2rem; margin: 2rem 0 .6rem; border-bottom: 1px solid var(--line);
     padding-bottom: .25rem; }
h3 { font-size: 1.02rem; margin: 1.2rem 0 .4rem; }
p.file, footer, figcaption, .muted { color: var(--muted); }
p.file { font-family: ui-monospace, "DejaVu Sans Mono", monospace; font-size: .85rem;
         word-break: break-all; margin: 0; }
table { border-collapse: collapse; margin: .3rem 0 1rem; font-size: .9rem; }
th, td { text-align: left; padding: .28rem .8rem .28rem 0; border-bottom: 1px solid var(--line);
         vertical-align: top; }
th { color: var(--muted); font-weight: 600; }
td.num { font-variant-numeric: tabular-nums; white-space: nowrap; }
code { font-family: ui-monospace, "DejaVu Sans Mono", monospace; font-size: .86em; }
.status { border-radius: 8px; padding: .8rem 1rem; margin-top: 1rem; border: 1px solid; }
.status h2 { border: 0; margin: 0 0 .3rem; padding: 0; }
.status p { margin: .2rem 0; }
.badge { display: inline-block; border-radius: 4px; padding: .05rem .5rem; font-weight: 700;
         text-transform: uppercase; letter-spacing: .04em; font-size: .85rem; color: #fff; }
.status-completed { background: #eef8f0; border-color: #9fd3aa; }
.status-completed .badge { background: #2e7d3e; }
.status-failed { background: #fdeeee; border-color: #ecaaaa; }
.status-failed .badge { background: #b3261e; }
.status-aborted { background: #fff5e6; border-color: #f0c98a; }
.status-aborted .badge { background: #b36b00; }
.status-interrupted, .status-unknown, .status-running
  { background: #f1f1f6; border-color: #b9b9cc; }
.status-interrupted .badge, .status-unknown .badge, .status-running .badge
  { background: #55557a; }
.warn { color: #b3261e; font-weight: 600; }
table.key th { color: var(--fg); font-weight: 500; }
table.key td.num { font-weight: 600; font-size: 1rem; }
figure { margin: 1rem 0 2rem; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--line); border-radius: 4px; }
figcaption { font-size: .88rem; margin-top: .3rem; }
details { margin: .4rem 0 1rem; }
summary { cursor: pointer; font-weight: 600; }
ul.notes li { margin: .15rem 0; }
footer { margin-top: 3rem; font-size: .8rem; border-top: 1px solid var(--line);
         padding-top: .5rem; }
"""


@dataclass(frozen=True)
class RenderedPlot:
    """A plot ready for the page: its identity, text, PNG bytes and the series it draws
    (:func:`~labgyro.report.figure_series`; embedded as JSON beside the image)."""

    name: str
    title: str
    caption: str
    png: bytes
    series: list[dict[str, Any]] = field(default_factory=list)


def report_title(view: RunView) -> str:
    """Title of the report: ``labgyro report: <procedure> run on <device>``."""
    proc = view.run.procedure or "unknown procedure"
    device = view.device
    return f"labgyro report: {proc} run on {device}" if device else f"labgyro report: {proc} run"


def _png_size(png: bytes) -> tuple[int, int] | None:
    if len(png) >= 24 and png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR":
        width, height = struct.unpack(">II", png[16:24])
        return int(width), int(height)
    return None


def _recorded_truth(path: Path) -> list[tuple[str, Result]]:
    """The simulated bench's truth at the results (``/entry/sim_truth/<device>/results``, last
    row), as ``sim_<name>`` results (``sim_<device>_<name>`` with several dies)."""
    import h5py

    out: list[tuple[str, Result]] = []
    try:
        with open_run_file(path) as f:
            group = f.get("entry/sim_truth")
            if not isinstance(group, h5py.Group):
                return out
            for device_id, tables in group.items():
                obj = tables.get("results") if isinstance(tables, h5py.Group) else None
                table = read_table_any(obj)  # a matrix table, or a group of columns (older)
                if table is None:
                    continue
                prefix = "sim_" if len(group) == 1 else f"sim_{device_id}_"
                for name in sorted(table):
                    values = table[name]
                    if values.dtype.kind != "f" or values.shape[0] == 0:
                        continue
                    out.append((prefix + name, Result(float(values[-1]), None)))
    except (OSError, ValueError):  # ValueError: a matrix table whose attributes do not fit
        return []
    return out


def _absolute(path: Path) -> Path:
    try:
        return path.resolve()
    except OSError:  # pragma: no cover - e.g. a vanished working directory
        return path


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    for key, value in tree.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            if value:
                yield from _flatten(value, path)
            else:
                yield path, "{}"
        else:
            yield path, value


def _kv_table(rows: Sequence[tuple[str, str]], cls: str = "kv") -> str:
    body = "".join(
        f"<tr><th scope='row'><code>{escape(k)}</code></th><td>{escape(v)}</td></tr>"
        for k, v in rows
    )
    return f"<table class='{cls}'><tbody>{body}</tbody></table>"


def _tree_table(tree: Mapping[str, Any]) -> str:
    rows = [(k, format_plain(v)) for k, v in _flatten(tree)]
    if not rows:
        return "<p class='muted'>(none recorded)</p>"
    return _kv_table(rows)


def _results_table(results: Sequence[tuple[str, Result]]) -> str:
    head = "<thead><tr><th>result</th><th>value</th><th>units</th></tr></thead>"
    rows = []
    for name, res in results:
        value = res.value
        data = f" data-value='{escape(repr(value), quote=True)}'"
        if res.error is not None:
            data += f" data-error='{escape(repr(res.error), quote=True)}'"
        text = format_quantity(value, res.units, res.error)
        rows.append(
            f"<tr id='result-{escape(name, quote=True)}'><th scope='row'><code>{escape(name)}"
            f"</code></th><td class='num'{data}>{escape(text)}</td>"
            f"<td><code>{escape(res.units or '')}</code></td></tr>"
        )
    return f"<table class='results'>{head}<tbody>{''.join(rows)}</tbody></table>"


def _status_section(view: RunView) -> str:
    run = view.run
    status = view.status
    known = {"completed", "failed", "aborted", "interrupted", "running"}
    cls = status if status in known else "unknown"
    parts = [
        f"<section id='status' class='status status-{cls}'>",
        "<h2>Status</h2>",
        f"<p><span class='badge' id='status-badge'>{escape(status)}</span> "
        f"<span id='status-message'>{escape(view.message)}</span></p>",
    ]
    if run.safe_state:
        bad = {k: v for k, v in run.safe_state.items() if v != "ok"}
        summary = (
            "every instrument was put in its safe state"
            if not bad and run.all_safe is not False
            else "NOT every instrument reached its safe state"
        )
        cls_safe = "" if not bad and run.all_safe is not False else " class='warn'"
        parts.append(f"<p{cls_safe}>Safe state: {escape(summary)}.</p>")
        parts.append(_kv_table([(k, v) for k, v in run.safe_state.items()], "safe"))
    elif run.interrupted:
        parts.append(
            "<p class='warn'>No safe-state record: the run did not reach its end; check "
            "the bench.</p>"
        )
    parts.append("</section>")
    return "".join(parts)


def _run_section(view: RunView) -> str:
    run = view.run
    spec = recognise_procedure(run.procedure)
    rows = [
        ("procedure", f"{run.procedure}: {spec.help}" if spec and spec.help else run.procedure),
        ("device", view.device or "-"),
        ("start time", run.start_time or "-"),
        ("end time", run.end_time or "- (not recorded)"),
        ("duration", format_quantity(run.duration_s, "s") if run.duration_s is not None else "-"),
        ("clock", run.clock or "-"),
        ("program version", run.program_version or "-"),
        ("git commit", run.git_commit or "unknown"),
        ("file", str(_absolute(run.path))),
    ]
    return f"<section id='run'><h3>Run</h3>{_kv_table(rows)}</section>"


def _plots_section(plots: Sequence[RenderedPlot]) -> str:
    if not plots:
        return "<section id='plots'><h2>Plots</h2><p class='muted'>No plots.</p></section>"
    figs = []
    for p in plots:
        size = _png_size(p.png)
        dims = f" width='{size[0]}' height='{size[1]}'" if size else ""
        uri = "data:image/png;base64," + base64.b64encode(p.png).decode("ascii")
        data = ""
        if p.series:
            # JSON inside <script>: no "</" can close the element early
            text = json.dumps(p.series, allow_nan=False, separators=(",", ":"))
            text = text.replace("<", "\\u003c")
            data = (
                f"<script type='application/json' class='plot-data' "
                f"data-plot='{escape(p.name, quote=True)}'>{text}</script>"
            )
        figs.append(
            f"<figure id='plot-{escape(p.name, quote=True)}'><h3>{escape(p.title)}</h3>"
            f"<img src='{uri}' alt='{escape(p.title, quote=True)}'{dims}>"
            f"<figcaption>{escape(p.caption)}</figcaption>{data}</figure>"
        )
    return f"<section id='plots'><h2>Plots</h2>{''.join(figs)}</section>"


def _details_section(
    view: RunView, measured: Sequence[tuple[str, Result]], truth: Sequence[tuple[str, Result]]
) -> str:
    """Everything else, collapsed: run identity, all results, simulator truth, settings,
    sample and instrument snapshot."""
    run = view.run
    results = (
        _results_table(measured)
        if measured
        else "<p class='muted'>No results were written (the run did not get that far).</p>"
    )
    parts = [
        "<section id='details'><h2>Details</h2>",
        _run_section(view),
        "<section id='results'><details><summary>All results as stored "
        f"({len(measured)})</summary>{results}</details>",
    ]
    if truth:
        parts += [
            "<details><summary>Simulated bench: true values</summary>",
            "<p class='muted'>What the simulated die really is, for comparison; not measured.</p>",
            _results_table(truth),
            "</details>",
        ]
    n_inst = sum(1 for _ in _flatten(run.instrument))
    parts += [
        "</section>",
        "<section id='settings'><details><summary>Settings</summary>"
        f"{_tree_table(run.settings)}</details></section>",
        "<section id='sample'><details><summary>Device under test "
        f"({escape(view.device or 'unnamed')})</summary>{_tree_table(run.sample)}</details>"
        "</section>",
        "<section id='instrument'><details><summary>Instrument snapshot: every "
        f"instrument setting at the start of the run ({n_inst} values)</summary>"
        f"{_tree_table(run.instrument)}</details></section>",
        "</section>",
    ]
    return "".join(parts)


def render_html(
    view: RunView,
    plots: Sequence[RenderedPlot],
    notes: Sequence[str] = (),
    *,
    generated: datetime | None = None,
) -> str:
    """The complete HTML page of a run (a ``str``; write it as UTF-8).

    Sections, the answer first: key results (value ± uncertainty rounded to it, the
    catalog's value and its conditions, the run's warnings), status (with the abort reason
    or why the run counts as interrupted, and the safe-state outcome), plots, notes (plots
    that could not be drawn), then the details collapsed (run identity, every stored
    result, simulator truth, settings, sample, instrument snapshot).
    """
    run = view.run
    title = report_title(view)
    when = (generated or datetime.now().astimezone()).isoformat(timespec="seconds")
    measured = [(k, r) for k, r in run.results.items() if not k.startswith("sim_")]
    truth = [(k, r) for k, r in run.results.items() if k.startswith("sim_")]
    truth += _recorded_truth(run.path)
    try:
        warnings = summarize_run(run.path)["warnings"]
    except (OSError, ValueError):
        warnings = []
    body = [
        f"<header><h1 id='report-title'>{escape(title)}</h1>",
        f"<p class='file'>{escape(str(_absolute(run.path)))}</p></header>",
        render_key_section(view, warnings),
        _status_section(view),
        _plots_section(plots),
    ]
    if notes:
        items = "".join(f"<li>{escape(n)}</li>" for n in notes)
        body.append(f"<section id='notes'><h2>Notes</h2><ul class='notes'>{items}</ul></section>")
    body.append(_details_section(view, measured, truth))
    body.append(
        f"<footer>Generated by labgyro {escape(__version__)} on {escape(when)} from "
        f"{escape(run.path.name)}.</footer>"
    )
    return (
        "<!DOCTYPE html>\n<html lang='en'>\n<head>\n<meta charset='utf-8'>\n"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>\n"
        f"<meta http-equiv='Content-Security-Policy' content=\"{_CSP}\">\n"
        "<meta name='generator' content='labgyro report'>\n"
        f"<title>{escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + "\n</body>\n</html>\n"
    )
