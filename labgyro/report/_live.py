"""The live state of a run file, read while it is written (``labgyro watch``).

:func:`live_state` opens the file for a SWMR read without the HDF5 lock (so the writer's
lock does not keep it out), reads the identity, status, results and suspensions, and the
last part of the series a scientist follows — the tracked frequency, the plate temperature,
a procedure's main NXdata signal — each decimated to a min/max envelope, plus the Allan
deviation so far when the file has one. :data:`LIVE_PAGE` is the page that polls it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labgyro.report._format import display_units, format_quantity
from labgyro.report._plots import envelope
from labgyro.run import open_run_file, summarize_run

__all__ = ["LIVE_JS", "LIVE_PAGE", "live_state"]

#: Samples of each series sent to the page (the tail of the record).
TAIL_SAMPLES = 200_000
#: Points of each series on the page (min/max envelope).
PAGE_POINTS = 600

#: Series followed live: (group, axis, signal, label).
_SERIES = (
    ("track", "time", "frequency", "tracked drive frequency"),
    ("track", "time", "frequency_sense", "tracked sense frequency"),
    ("zero_rate", "time", "frequency", "tracked frequency (zero rate)"),
    ("blocks", "time", "frequency", "block means of the tracked frequency"),
    ("steps", "rate_dps", "f_drive_hz", "drive frequency per rate step"),
    ("plateaus", "temp_c", "f0_hz", "resonance per plateau"),
    ("allan", "tau", "adev", "Allan deviation so far"),
)


def _tail(group: h5py.Group, axis: str, signal: str) -> tuple[np.ndarray, np.ndarray] | None:
    if axis not in group or signal not in group:
        return None
    x_ds, y_ds = group[axis], group[signal]
    for ds in (x_ds, y_ds):
        if hasattr(ds, "refresh"):
            ds.refresh()  # SWMR: see what the writer flushed since the last read
    n = min(x_ds.shape[0], y_ds.shape[0])
    if n == 0 or x_ds.dtype.kind not in "biuf" or y_ds.dtype.kind not in "biuf":
        return None
    start = max(0, n - TAIL_SAMPLES)
    return np.asarray(x_ds[start:n], dtype=float), np.asarray(y_ds[start:n], dtype=float)


def _per_die(
    grp: h5py.Group, got: tuple[np.ndarray, np.ndarray], group: str, signal: str, label: str
) -> list[tuple[str, str, tuple[np.ndarray, np.ndarray]]]:
    """``(id, label, (x, y))`` of each die of a multi-die group (a ``device`` column), never
    pooled; the group itself when it has no such column."""
    dev = grp.get("device")
    if not isinstance(dev, h5py.Dataset) or dev.shape[0] < got[1].size or got[1].size == 0:
        return [(f"{group}-{signal}", label, got)]
    start = max(0, dev.shape[0] - TAIL_SAMPLES)
    names = np.asarray([d.decode() if isinstance(d, bytes) else str(d) for d in dev[start:]])
    names = names[: got[1].size]
    return [
        (f"{group}-{signal}-{die}", f"{label}, {die}", (got[0][names == die], got[1][names == die]))
        for die in dict.fromkeys(names.tolist())
    ]


def _series(entry: h5py.Group) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for group, axis, signal, label in _SERIES:
        grp = entry.get(group)
        got = _tail(grp, axis, signal) if isinstance(grp, h5py.Group) else None
        if got is None or not isinstance(grp, h5py.Group):
            continue
        # the whole record's count (the page draws its last TAIL_SAMPLES); a die's part of a
        # multi-die group counts what the tail holds of it
        total = min(grp[axis].shape[0], grp[signal].shape[0])
        for sid, slabel, part in _per_die(grp, got, group, signal, label):
            n = total if part[1].size == got[1].size else int(part[1].size)
            out.append(_one_series(grp, axis, signal, sid, slabel, part, log=group == "allan", n=n))
    out += _log_series(entry)
    return out


def _one_series(
    grp: h5py.Group,
    axis: str,
    signal: str,
    sid: str,
    label: str,
    got: tuple[np.ndarray, np.ndarray],
    *,
    log: bool,
    n: int,
) -> dict[str, Any]:
    """One followed series for the page: decimated points, units, count (``n``: the
    record's samples so far, of which the tail ``got`` is drawn) and last value."""
    x, y = envelope(*got, max_points=PAGE_POINTS)
    keep = np.isfinite(x) & np.isfinite(y)
    units = display_units(str(grp[signal].attrs.get("units", "")))
    x_units = display_units(str(grp[axis].attrs.get("units", "")))
    last = float(got[1][-1]) if got[1].size else math.nan
    return {
        "id": sid,
        "label": label,
        "x_label": f"{axis} ({x_units})" if x_units else axis,
        "units": units,
        "n": n,
        "tail": int(got[1].size),
        "last": format_quantity(last, units or None),
        "x": x[keep].tolist(),
        "y": y[keep].tolist(),
        "log": log,
    }


def _log_series(entry: h5py.Group) -> list[dict[str, Any]]:
    """The plate and probe temperatures logged so far."""
    out: list[dict[str, Any]] = []
    logs = entry.get("logs")
    if isinstance(logs, h5py.Group):
        for name in ("plate_temp", "probe_temp"):
            grp = logs.get(name)
            got = _tail(grp, "time", "value") if isinstance(grp, h5py.Group) else None
            if got is None:
                continue
            x, y = envelope(*got, max_points=PAGE_POINTS)
            out.append(
                {
                    "id": f"log-{name}",
                    "label": name.replace("_", " ") + " (°C)",
                    "x_label": "time since the start (s)",
                    "units": "°C",
                    "n": int(got[1].size),
                    "tail": int(got[1].size),
                    "last": format_quantity(float(got[1][-1]), "°C"),
                    "x": x.tolist(),
                    "y": y.tolist(),
                    "log": False,
                }
            )
    return out


def _suspensions(entry: h5py.Group) -> list[str]:
    grp = entry.get("suspensions")
    if not isinstance(grp, h5py.Group):
        return []
    return [f"{name}" for name in grp]


def live_state(path: str | Path) -> dict[str, Any]:
    """What the live page shows of the run file at ``path``, now.

    Returns
    -------
    dict
        ``summary`` (:func:`~labgyro.run.summarize_run`), ``series`` (each with ``label``,
        ``units``, ``n`` samples so far, ``last`` value and decimated ``x``/``y``),
        ``suspensions``, ``read_at`` (POSIX time) and ``file_mtime``.
    """
    p = Path(path)
    summary = summarize_run(p)
    with open_run_file(p) as f:
        entry = f["entry"]
        series = _series(entry)
        suspensions = _suspensions(entry)
    results = {
        k: format_quantity(v["value"], v["units"], v["error"])
        for k, v in list(summary["results"].items())[:40]
    }
    return {
        "summary": {k: v for k, v in summary.items() if k not in ("results", "key_results")},
        "results": results,
        "series": series,
        "suspensions": suspensions,
        "read_at": time.time(),
        "file_mtime": p.stat().st_mtime,
    }


LIVE_PAGE = """<!DOCTYPE html>
<html lang='en'><head><meta charset='utf-8'>
<meta http-equiv='Content-Security-Policy'
 content="default-src 'none'; connect-src 'self'; script-src 'self'; style-src 'unsafe-inline'">
<title>labgyro watch</title>
<style>
body { font: 15px/1.4 system-ui, "DejaVu Sans", sans-serif; margin: 0 auto; max-width: 1100px;
       padding: 1rem; color: #1d232b; }
.badge { padding: .1rem .5rem; border-radius: 4px; color: #fff; background: #55557a; }
.completed { background: #2e7d3e; } .failed { background: #b3261e; }
.aborted { background: #b36b00; }
svg { border: 1px solid #d9dee4; background: #fff; } .muted { color: #5b6673; }
.warn { color: #b3261e; } figure { margin: .5rem 0 1.2rem; }
</style></head><body>
<h1 id='title'>labgyro watch</h1>
<p><span id='status' class='badge'>…</span> <span id='message'></span></p>
<p class='muted'>Updated <span id='updates'>0</span> times; last read <span id='read-at'>-</span>.
The page reads the run file once a second (SWMR, no file lock).</p>
<ul id='warnings'></ul>
<div id='plots'></div>
<h2>Results so far</h2><table id='results'></table>
<script src='/live.js'></script>
</body></html>
"""

LIVE_JS = """'use strict';
let updates = 0;
function poly(s, w, h) {
  const xs = s.x, ys = s.log ? s.y.map(v => Math.log10(Math.max(v, 1e-300))) : s.y;
  if (xs.length < 1) return '';
  const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const sx = v => 50 + (w - 60) * (x1 > x0 ? (v - x0) / (x1 - x0) : 0.5);
  const sy = v => h - 25 - (h - 40) * (y1 > y0 ? (v - y0) / (y1 - y0) : 0.5);
  return xs.map((v, i) => sx(v).toFixed(1) + ',' + sy(ys[i]).toFixed(1)).join(' ');
}
function draw(s) {
  const id = 'plot-' + s.id;
  let fig = document.getElementById(id);
  if (!fig) {
    fig = document.createElement('figure'); fig.id = id;
    fig.innerHTML = "<h3></h3><svg width='900' height='220' xmlns='http://www.w3.org/2000/svg'>" +
      "<polyline fill='none' stroke='#1f77b4' stroke-width='1'/><text x='50' y='215'" +
      " font-size='11'></text></svg><figcaption class='muted'></figcaption>";
    document.getElementById('plots').appendChild(fig);
  }
  fig.querySelector('h3').textContent = s.label + ': ' + s.last;
  fig.querySelector('polyline').setAttribute('points', poly(s, 900, 220));
  fig.querySelector('polyline').dataset.points = String(s.x.length);
  fig.dataset.n = String(s.n);
  fig.querySelector('text').textContent = s.x_label;
  fig.querySelector('figcaption').textContent = s.n + ' samples so far' +
    (s.log ? ' (log scale)' : '') + (s.tail < s.n ? '; the last ' + s.tail + ' drawn' : '; drawn') +
    ' as a min/max envelope of ' + s.x.length + ' points';
}
async function tick() {
  try {
    const r = await fetch('/state.json', {cache: 'no-store'});
    const st = await r.json();
    if (st.waiting || st.unreadable) {
      document.getElementById('message').textContent = st.waiting ||
        ('cannot read the file (yet): ' + st.unreadable);
      return;
    }
    const sm = st.summary;
    document.getElementById('title').textContent =
      'labgyro watch: ' + sm.procedure + ' on ' + sm.devices.join(', ');
    const badge = document.getElementById('status');
    badge.textContent = sm.stored_status; badge.className = 'badge ' + sm.stored_status;
    document.getElementById('message').textContent = sm.abort_reason || '';
    document.getElementById('warnings').innerHTML = '';
    for (const w of sm.warnings.concat(st.suspensions.map(s => 'suspension ' + s))) {
      const li = document.createElement('li'); li.className = 'warn'; li.textContent = w;
      document.getElementById('warnings').appendChild(li);
    }
    st.series.forEach(draw);
    const tb = document.getElementById('results'); tb.innerHTML = '';
    for (const [k, v] of Object.entries(st.results)) {
      const tr = document.createElement('tr');
      tr.innerHTML = '<th></th><td></td>';
      tr.children[0].textContent = k; tr.children[1].textContent = v; tb.appendChild(tr);
    }
    updates += 1;
    document.getElementById('updates').textContent = String(updates);
    document.getElementById('read-at').textContent = new Date(st.read_at * 1000).toISOString();
    if (sm.stored_status !== 'running') {  // the run has closed its file: nothing more to read
      clearInterval(timer);
      document.getElementById('message').textContent =
        (sm.abort_reason ? sm.abort_reason + ' ' : '') + '(final: the run has closed its file)';
    }
  } catch (e) {
    document.getElementById('message').textContent = 'cannot read the file: ' + e;
  }
}
const timer = setInterval(tick, 1000); tick();
"""
