"""The series a figure draws, as data: what the page embeds beside each plot's PNG.

:func:`figure_series` walks a finished matplotlib figure and returns, for every panel, what
is drawn on it — each line (a fit, a model, a decimated record), each error-bar series and
each scatter — with its legend label, its points and the panel's axis labels. The HTML page
embeds them as JSON (``<script type='application/json' class='plot-data'>``, not executed),
so a reader (or a browser test) checks *what was plotted per die and per mode* from the page
itself, not only that an image loads.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from labgyro.report._mpl import ErrorbarContainer, Figure, Line2D, PathCollection

__all__ = ["SIGNIFICANT_DIGITS", "figure_series"]

#: Significant digits of the embedded points (a 40 kHz resonance keeps its µHz).
SIGNIFICANT_DIGITS = 12


def _numbers(values: Any) -> list[float | None]:
    arr: np.ndarray = np.ma.filled(np.ma.asarray(values, dtype=float), np.nan).ravel()
    return [
        float(f"{v:.{SIGNIFICANT_DIGITS}g}") if math.isfinite(v) else None for v in arr.tolist()
    ]


def _label(artist: Any) -> str:
    label = str(artist.get_label() or "")
    return "" if label.startswith("_") else label


def _entry(kind: str, label: str, x: Any, y: Any) -> dict[str, Any]:
    return {"kind": kind, "label": label, "x": _numbers(x), "y": _numbers(y)}


def _panel(ax: Any) -> dict[str, Any]:
    series: list[dict[str, Any]] = []
    used: set[int] = set()
    for cont in ax.containers:
        if isinstance(cont, ErrorbarContainer) and cont.lines and cont.lines[0] is not None:
            line: Line2D = cont.lines[0]
            used.add(id(line))
            used.update(id(cap) for cap in cont.lines[1] or ())
            series.append(_entry("errorbar", _label(cont), line.get_xdata(), line.get_ydata()))
    for line in ax.get_lines():
        if id(line) in used:
            continue
        series.append(_entry("line", _label(line), line.get_xdata(), line.get_ydata()))
    for coll in ax.collections:
        if isinstance(coll, PathCollection):
            xy = np.asarray(coll.get_offsets(), dtype=float).reshape(-1, 2)
            series.append(_entry("scatter", _label(coll), xy[:, 0], xy[:, 1]))
    return {
        "title": ax.get_title(),
        "x_label": ax.get_xlabel(),
        "y_label": ax.get_ylabel(),
        "x_scale": ax.get_xscale(),
        "y_scale": ax.get_yscale(),
        "series": series,
    }


def figure_series(fig: Figure) -> list[dict[str, Any]]:
    """Every panel of ``fig`` with the series drawn on it.

    Parameters
    ----------
    fig : Figure
        A drawn figure (its artists hold the data).

    Returns
    -------
    list of dict
        One dict per panel with data: ``title``, ``x_label``, ``y_label``, ``x_scale``,
        ``y_scale`` and ``series``, a list of ``{"kind": "line"|"errorbar"|"scatter",
        "label": legend label ("" for none), "x": [...], "y": [...]}`` in the plotted units
        (non-finite points as ``None``). Panels without data (a text box) are left out.
    """
    panels = [_panel(ax) for ax in fig.get_axes()]
    return [p for p in panels if p["series"]]
