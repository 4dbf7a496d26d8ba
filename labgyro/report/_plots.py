"""Plots of a run file: the plotter registry, figure helpers and the generic plots.

Every NXdata group of a run file is plotted generically (:func:`plot_nxdata`: signal vs its
first axis, with error bars when an errors field exists and a residual panel when a model
field exists), and every NXlog (:func:`plot_log`). On top, *plotters* registered for the run's
procedure (recognised by its name in the procedure registry, :func:`recognise_procedure`)
draw the nicer, specific plots (resonance fit, 3ω spectrum, ...). A plotter is a
function ``(RunView) -> list[PlotSpec]``; it returns ``[]`` when the file does not hold what it
draws. Register one with::

    @register_plotter("rate-table")
    def rate_table_plot(view: RunView) -> list[PlotSpec]: ...

Plotters registered under ``"*"`` (:data:`ANY_PROCEDURE`) run for every file and recognise
their data by name. Figures are :class:`matplotlib.figure.Figure` objects on the Agg canvas
(no pyplot, no global backend state).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from labgyro.report._format import display_units
from labgyro.report._mpl import (
    Axes,
    Figure,
    FigureCanvasAgg,
    LogFormatterSciNotation,
    LogLocator,
    offset_copy,
    rc_context,
)
from labgyro.report._view import FloatArray, RunView
from procedures import ProcedureSpec, get_procedure

__all__ = [
    "ANY_PROCEDURE",
    "PLOTTERS",
    "PlainLogFormatter",
    "PlotSpec",
    "Plotter",
    "finite",
    "log_scale",
    "log_spaced",
    "make_plots",
    "new_figure",
    "plain_power",
    "plot_log",
    "plot_nxdata",
    "plotters_for",
    "recognise_procedure",
    "register_plotter",
    "segment_labels",
    "segments",
    "set_log_scale",
    "si_scale",
    "text_box",
    "thin_log_minor_ticks",
]

#: Registry key of plotters that run for every procedure.
ANY_PROCEDURE = "*"

#: Names of a field holding the errors of the signal ``s`` (NeXus ``s_errors`` first).
_ERROR_NAMES = ("{s}_errors", "errors", "{s}_err", "{s}_error", "{s}_sigma", "{s}_std")
#: Names of a field holding a model (fit) of the signal ``s``.
_MODEL_NAMES = ("{s}_fit", "{s}_model", "fit", "model")

#: Largest number of segments drawn as separate lines (more: the data are drawn as points).
_MAX_SEGMENTS = 40

#: Distance of the bottom panel's x label below the panel (inches): tick (3.5 pt), pad
#: (3.5 pt), a tick label (10 pt, a mathtext power a little more) and the label pad.
XLABEL_BELOW_IN = 0.30


@dataclass
class PlotSpec:
    """One plot of the report.

    Attributes
    ----------
    name : str
        Short identifier, unique in the report; the PNG file is ``<run stem>-<name>.png``.
    title : str
        Heading of the plot in the report.
    figure : Figure
        The matplotlib figure.
    caption : str
        What the plot shows (plain text).
    kind : str
        ``"generic"`` for the NXdata/NXlog plots, else the plotter's kind (``"resonance"``...).
    covers : tuple of str
        Names of the generic plots this one makes redundant (``"data-sweep"``,
        ``"data-plateaus-cantilever-1"``): it draws every point of that group's signal
        against the same axis (shifted or in other units at most), so :func:`make_plots`
        does not draw them again and says so in this plot's caption.
    """

    name: str
    title: str
    figure: Figure
    caption: str = ""
    kind: str = "generic"
    covers: tuple[str, ...] = ()


Plotter = Callable[[RunView], list[PlotSpec]]

#: procedure name (or ``"*"``) -> plotters, in registration order.
PLOTTERS: dict[str, list[Plotter]] = {}


def register_plotter(*procedures: str) -> Callable[[Plotter], Plotter]:
    """Decorator: register a plotter for the named procedures (none given: ``"*"``)."""

    def deco(fn: Plotter) -> Plotter:
        for proc in procedures or (ANY_PROCEDURE,):
            todo = PLOTTERS.setdefault(proc, [])
            if fn not in todo:
                todo.append(fn)
        return fn

    return deco


def recognise_procedure(procedure: str) -> ProcedureSpec | None:
    """The registry's entry of a run file's ``procedure`` (None: not a registered one)."""
    try:
        return get_procedure(procedure)
    except KeyError:
        return None


def plotters_for(procedure: str) -> list[Plotter]:
    """The plotters of ``procedure`` followed by those of ``"*"`` (each once)."""
    out: list[Plotter] = []
    for fn in [*PLOTTERS.get(procedure, []), *PLOTTERS.get(ANY_PROCEDURE, [])]:
        if fn not in out:
            out.append(fn)
    return out


# --------------------------------------------------------------------------- helpers


def new_figure(
    rows: int = 1,
    *,
    height_ratios: Sequence[float] | None = None,
    size: tuple[float, float] = (7.5, 4.5),
    sharex: bool = True,
) -> tuple[Figure, list[Axes]]:
    """A figure on the Agg canvas with ``rows`` stacked axes.

    Margins are fixed in inches (room for tick labels, an axis label and a title) rather
    than computed by a layout engine at every draw: the constrained layout cost about 40 %
    of a report's time. So are the titles' height (``axes.titley``) and the bottom x
    label's distance below its panel (:data:`XLABEL_BELOW_IN`): placing them from the tick
    labels' extents at every draw cost about a fifth of a figure's drawing.
    """
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    width, height = size
    fig.subplots_adjust(
        left=0.95 / width,
        right=1.0 - 0.2 / width,
        bottom=0.55 / height,
        top=1.0 - 0.4 / height,
        hspace=0.35 / max(1.0, height / rows),
    )
    with rc_context({"axes.titley": 1.0}):  # a fixed title height: no layout per draw
        grid = fig.subplots(
            rows,
            1,
            sharex=sharex,
            squeeze=False,
            gridspec_kw={"height_ratios": list(height_ratios)} if height_ratios else None,
        )
    axes: list[Axes] = [grid[i, 0] for i in range(rows)]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    # the bottom panel's x label at a fixed distance below it (room for the tick labels),
    # rather than placed from every tick label's extent at each draw
    below = offset_copy(axes[-1].transAxes, fig=fig, y=-XLABEL_BELOW_IN, units="inches")
    axes[-1].xaxis.set_label_coords(0.5, 0.0, transform=below)
    return fig, axes


def segments(x: FloatArray) -> tuple[list[slice], bool]:
    """Split ``x`` where it runs backwards (a new sweep, a new repeat).

    Returns the slices and whether the data look like a scatter (too many reversals to be
    repeated sweeps), in which case a single slice is returned.
    """
    n = int(x.size)
    if n < 3:
        return [slice(0, n)], False
    d = np.diff(x)
    moving = d[np.isfinite(d) & (d != 0)]
    if moving.size == 0:
        return [slice(0, n)], False
    direction = 1.0 if float(np.median(moving)) >= 0 else -1.0
    breaks = (np.flatnonzero(np.sign(d) == -direction) + 1).tolist()
    if not breaks:
        return [slice(0, n)], False
    if len(breaks) + 1 > _MAX_SEGMENTS:
        return [slice(0, n)], True
    edges = [0, *breaks, n]
    return [slice(a, b) for a, b in itertools.pairwise(edges) if b > a], False


#: Most points a line is drawn with; longer series are drawn as their min/max envelope.
MAX_LINE_POINTS = 4000


def envelope(
    x: FloatArray, y: FloatArray, max_points: int = MAX_LINE_POINTS
) -> tuple[FloatArray, FloatArray]:
    """``(x, y)`` decimated to at most ``max_points`` by a min/max envelope.

    The series is cut into ``max_points // 2`` consecutive bins of near-equal length (as
    ``numpy.array_split``); each bin contributes its minimum and its maximum (in their order), so
    spikes and the noise band stay visible while a 1 M-sample recording costs a few
    thousand line vertices. A bin without a finite value gives a gap (NaN). Shorter series
    are returned as they are.
    """
    n = int(y.size)
    if n <= max_points or x.size != n:
        return x, y
    bins = max(1, max_points // 2)
    edges = (np.arange(bins + 1) * n) // bins  # bins of near-equal length (array_split's)
    width = int(np.max(np.diff(edges)))
    idx_grid = edges[:-1, None] + np.arange(width)[None, :]
    inside = idx_grid < edges[1:, None]
    grid = np.where(inside, y[np.minimum(idx_grid, n - 1)], np.nan).astype(np.float64)
    has = np.isfinite(grid).any(axis=1)
    grid[~has] = 0.0  # a bin without a finite value: any index, a gap below
    lo, hi = np.nanargmin(grid, axis=1), np.nanargmax(grid, axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    idx = np.column_stack([edges[:-1] + first, edges[:-1] + second]).ravel()
    xs = x[np.minimum(idx, n - 1)].astype(np.float64)
    ys = y[np.minimum(idx, n - 1)].astype(np.float64)
    gap = np.repeat(~has, 2)
    ys[gap] = np.nan
    return xs, ys


def log_scale(values: FloatArray) -> bool:
    """Whether positive ``values`` spanning more than three decades want a log axis."""
    v = values[np.isfinite(values)]
    if v.size < 2 or float(np.min(v)) <= 0:
        return False
    return float(np.max(v)) / float(np.min(v)) > 1e3


#: Decades of a log axis above which its minor ticks are at 2 and 5 only (not 2, 3, ... 9).
THIN_MINOR_DECADES = 3.0


def thin_log_minor_ticks(ax: Axes, axis: str, values: FloatArray) -> None:
    """Minor ticks at 2 and 5 of each decade on a log ``axis`` ("x" or "y") of ``ax`` whose
    positive ``values`` span more than :data:`THIN_MINOR_DECADES` decades.

    Eight minor ticks per decade there are a tick every few millimetres, and each is a
    matplotlib ``Tick`` (two markers, a grid line, two labels): on the 3 h Allan plot they
    were 80 of its 92 ticks and about 40 % of its drawing.
    """
    v = values[np.isfinite(values) & (values > 0)]
    if v.size < 2 or math.log10(float(v.max()) / float(v.min())) <= THIN_MINOR_DECADES:
        return
    target = ax.xaxis if axis == "x" else ax.yaxis
    target.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 5.0)))


#: Superscript digits and sign of a power's exponent.
_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
#: A log tick label as matplotlib's :class:`~matplotlib.ticker.LogFormatterSciNotation`
#: writes it: ``$\mathdefault{10^{-4}}$``, ``$\mathdefault{2\times10^{-4}}$`` (a sign first).
_MATHTEXT_POWER = re.compile(
    r"^\$\\mathdefault\{(-?)(?:([0-9.]+)\\times)?([0-9]+)\^\{(-?[0-9]+)\}\}\$$"
)


def plain_power(label: str) -> str:
    r"""A log axis's mathtext tick label as plain text with Unicode superscripts.

    ``$\mathdefault{10^{-4}}$`` -> ``10⁻⁴``, ``$\mathdefault{2\times10^{3}}$`` -> ``2×10³``;
    any other label (empty, plain, other mathtext) is returned unchanged.
    """
    m = _MATHTEXT_POWER.match(label)
    if m is None:
        return label
    sign, coeff, base, exponent = m.groups()
    sign = "−" if sign else ""
    head = f"{coeff}×" if coeff else ""
    return f"{sign}{head}{base}{exponent.translate(_SUPERSCRIPT)}"


class PlainLogFormatter(LogFormatterSciNotation):
    """matplotlib's log tick labels, the same ticks labelled with the same powers, written
    with Unicode superscripts (:func:`plain_power`) rather than mathtext.

    A mathtext label costs a report its mathtext parser (a pyparsing grammar built at the
    first label, ~0.06-0.1 s of CPU) and a layout per label; a plain string is laid out by
    the font as any other text.
    """

    def __call__(self, x: float, pos: int | None = None) -> str:
        return plain_power(str(super().__call__(x, pos)))


def set_log_scale(ax: Axes, axis: str) -> None:
    """A log scale on ``axis`` ("x" or "y") of ``ax``, its tick labels by
    :class:`PlainLogFormatter` (major and minor, as matplotlib's log scale sets them)."""
    target = ax.xaxis if axis == "x" else ax.yaxis
    (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
    target.set_major_formatter(PlainLogFormatter(10.0))
    target.set_minor_formatter(PlainLogFormatter(10.0, labelOnlyBase=False))


def log_spaced(x: FloatArray) -> bool:
    """Whether positive, sorted ``x`` grows by a factor per step (octave taus), not by a step."""
    v = x[np.isfinite(x)]
    if v.size < 3 or float(np.min(v)) <= 0:
        return False
    ratios = v[1:] / v[:-1]
    return float(np.median(np.abs(np.log(ratios)))) >= math.log(1.1)


def _find(view: RunView, group: str, patterns: Sequence[str], signal: str, n: int) -> str | None:
    for pat in patterns:
        name = pat.format(s=signal)
        if name == signal:
            continue
        arr = view.numeric(group, name)
        if arr is not None and arr.size == n:
            return name
    return None


def _model_field(view: RunView, group: str, signal: str, n: int) -> str | None:
    """The field that models ``signal`` (same units, and values on the signal's scale: a
    fitted line's absolute value is not a model of residuals)."""
    found = _find(view, group, _MODEL_NAMES, signal, n)
    if found is not None and _on_scale(view, group, signal, found):
        return found
    units = view.units(group, signal)
    for name in view.run.data.get(group, {}):
        if (
            name != signal
            and (name.endswith("_model") or name.endswith("_fit"))
            and view.units(group, name) == units
        ):
            arr = view.numeric(group, name)
            if arr is not None and arr.size == n and _on_scale(view, group, signal, name):
                return name
    return None


def _on_scale(view: RunView, group: str, signal: str, model: str) -> bool:
    """Whether ``model`` lies on the scale of ``signal`` (within ten of its spans)."""
    y, m = view.numeric(group, signal), view.numeric(group, model)
    if y is None or m is None or not np.isfinite(y).any() or not np.isfinite(m).any():
        return False
    span = float(np.nanmax(y) - np.nanmin(y)) or float(np.nanmax(np.abs(y))) or 1.0
    return bool(abs(float(np.nanmedian(m)) - float(np.nanmedian(y))) <= 10.0 * span)


def text_box(ax: Axes, lines: Sequence[str], loc: str = "upper right") -> None:
    """A small framed text box of ``lines`` in a corner of ``ax``."""
    if not lines:
        return
    x = 0.98 if "right" in loc else 0.02
    y = 0.96 if "upper" in loc else 0.04
    ax.text(
        x,
        y,
        "\n".join(lines),
        transform=ax.transAxes,
        ha="right" if "right" in loc else "left",
        va="top" if "upper" in loc else "bottom",
        fontsize=8,
        bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"},
    )


# --------------------------------------------------------------------------- generic plots


def _constant(values: FloatArray | None, sl: slice) -> float | None:
    if values is None or values.size <= (sl.stop or 0) - 1:
        return None
    part = values[sl]
    if part.size == 0 or not np.all(part == part[0]) or not np.isfinite(part[0]):
        return None
    return float(part[0])


def _bias_labels(view: RunView, n: int) -> list[str] | None:
    """``V_dc = ...`` of each step's sweep: the stored sweeps of a bias series, one per step
    of its NXdata holding ``vdc`` (the softening steps)."""
    for grp, fields in view.run.data.items():
        vdc = view.numeric(grp, "vdc") if "vdc" in fields else None
        if vdc is not None and vdc.size == n and np.all(np.isfinite(vdc)):
            units = display_units(view.units(grp, "vdc")) or "V"
            return [f"V_dc = {v:.3g} {units}" for v in vdc]
    return None


def segment_labels(view: RunView, group: str, segs: Sequence[slice]) -> list[str]:
    """Legend labels of the segments (repeated sweeps) of NXdata ``group``.

    A segment is named by what distinguishes it, when the file says so: its plateau
    (``plateau`` index field, with the setpoint of the run's ``temps_c``), its pass
    (``direction``: +1 up, -1 down) or, for a series of sweeps at several DC biases (as many
    segments as the run's ``vdc`` steps), its bias ``V_dc = 3.0 V``; otherwise its number,
    ``r (1)``.
    """
    signal = view.run.signals.get(group, "")
    fields = view.run.data.get(group, {})
    plateau = view.numeric(group, "plateau") if "plateau" in fields else None
    direction = view.numeric(group, "direction") if "direction" in fields else None
    temps = view.run.settings.get("temps_c")
    temps_c = [float(t) for t in temps] if isinstance(temps, list | tuple | np.ndarray) else []
    biases = _bias_labels(view, len(segs)) if "vdc" not in fields else None
    out = []
    for k, sl in enumerate(segs):
        p, d = _constant(plateau, sl), _constant(direction, sl)
        if p is not None:
            i = int(p)
            at = f": {temps_c[i]:g} °C" if 0 <= i < len(temps_c) else ""
            out.append(f"plateau {i + 1}{at}")
        elif biases is not None:
            out.append(biases[k])
        elif d is not None and d in (1.0, -1.0):
            out.append(f"{signal}, {'up' if d > 0 else 'down'} pass {k + 1}")
        else:
            out.append(f"{signal} ({k + 1})")
    return out


def plot_nxdata(view: RunView, group: str) -> PlotSpec | str:
    """Generic plot of NXdata ``group``: signal vs first axis; a note (str) if impossible.

    Error bars come from a field ``<signal>_errors`` (NeXus), ``errors``, ``<signal>_err``,
    ``<signal>_error``, ``<signal>_sigma`` or ``<signal>_std``; a model overlay and a residual
    panel from ``<signal>_fit``, ``<signal>_model``, ``fit``, ``model`` or any ``*_model`` /
    ``*_fit`` field in the signal's units. Data whose axis runs backwards (repeated sweeps)
    are drawn one line per segment; a signal spanning over three decades gets a log axis, and
    so does an axis that also grows by a factor per point (octave taus).
    """
    run = view.run
    signal = run.signals.get(group, "")
    if not signal or signal not in run.data.get(group, {}):
        return f"/entry/{group}: no signal field; not plotted"
    y = view.numeric(group, signal)
    if y is None:
        return f"/entry/{group}: signal {signal!r} is not numeric; not plotted"
    if y.size == 0:
        return f"/entry/{group}: no data recorded; not plotted"
    axis, x, x_label = _first_axis(view, group, y.size)
    err_name = _find(view, group, _ERROR_NAMES, signal, y.size)
    err = view.numeric(group, err_name) if err_name else None
    model_name = _model_field(view, group, signal, y.size)
    model = view.numeric(group, model_name) if model_name else None

    units = view.units(group, signal)
    # V, A, Hz, s, F data far from 1 get an SI prefix (log axes keep the file's units)
    sc, shown_units = (1.0, units) if log_scale(y) else si_scale(y, units)
    y = y * sc
    err = err * sc if err is not None else None
    model = model * sc if model is not None else None

    rows = 2 if model is not None else 1
    fig, axes = new_figure(rows, height_ratios=[3, 1] if rows == 2 else None)
    ax = axes[0]
    segs, scatter = segments(x)
    few = y.size <= 60
    style = "o" if scatter or model is not None else ("o-" if few else "-")
    seg_labels = segment_labels(view, group, segs)
    for k, sl in enumerate(segs):
        label = seg_labels[k] if len(segs) > 1 else signal
        color = f"C{k % 10}" if len(segs) > 1 else "C0"
        if err is not None:
            ax.errorbar(
                x[sl],
                y[sl],
                yerr=err[sl],
                fmt=style,
                ms=3,
                lw=1,
                capsize=2,
                color=color,
                label=label,
            )
        elif style == "-":
            ax.plot(*envelope(x[sl], y[sl]), style, lw=1, color=color, label=label)
        else:
            ax.plot(x[sl], y[sl], style, ms=3, lw=1, color=color, label=label)
    if model is not None and model_name is not None:
        for k, sl in enumerate(segs):
            ax.plot(x[sl], model[sl], "-", color="C3", lw=1.5, label=model_name if k == 0 else None)
        _residual_panel(axes[1], x, y - model, err, "o" if few or scatter else ".", shown_units)
    if (len(segs) > 1 and len(segs) <= 10) or model is not None:
        ax.legend(fontsize=8)
    ax.set_ylabel(view.label(group, signal, units=shown_units))
    axes[-1].set_xlabel(x_label)
    if log_scale(x) and log_spaced(x):
        set_log_scale(ax, "x")
        thin_log_minor_ticks(ax, "x", x)
    if log_scale(y):
        set_log_scale(ax, "y")
        thin_log_minor_ticks(ax, "y", y)
    title = view.title(group)
    ax.set_title(f"/entry/{group}: {title}" if title != group else f"/entry/{group}")
    what = f"{signal} vs {axis or 'sample index'}"
    extras = []
    if err_name:
        extras.append(f"error bars: {err_name}")
    if model_name:
        extras.append(f"model: {model_name}, residuals below")
    if len(segs) > 1:
        extras.append(f"{len(segs)} segments")
    if style == "-" and y.size > MAX_LINE_POINTS:
        extras.append(f"drawn as its min/max envelope in at most {MAX_LINE_POINTS} points")
    read_note = view.read_note(group)
    if read_note:
        extras.append(read_note)
    points = view.rows(group) if read_note else y.size
    caption = f"NXdata /entry/{group}: {what}, {points} points" + (
        f" ({'; '.join(extras)})" if extras else ""
    )
    return PlotSpec(
        name=f"data-{group}", title=f"Data: {title}", figure=fig, caption=caption, kind="generic"
    )


def plot_log(view: RunView, name: str) -> PlotSpec | str:
    """Generic plot of NXlog ``name``: value vs time since the start of the run."""
    log = view.run.logs[name]
    t = np.asarray(log["time"], dtype=np.float64)
    v = np.asarray(log["value"], dtype=np.float64)
    if v.size == 0:
        return f"/entry/logs/{name}: no values logged; not plotted"
    fig, (ax,) = new_figure(1, size=(7.5, 3.2))
    ax.plot(*envelope(t, v), "o-" if v.size <= 60 else "-", ms=3, lw=1)
    units = str(log.get("units", ""))
    label = view.log_long_names.get(name, name)
    ax.set_ylabel(f"{label} ({units})" if units else label)
    ax.set_xlabel("time since the start of the run (s)")
    ax.set_title(f"/entry/logs/{name}")
    return PlotSpec(
        name=f"log-{name}",
        title=f"Log: {label}",
        figure=fig,
        caption=f"NXlog /entry/logs/{name}: {v.size} values",
        kind="generic",
    )


# --------------------------------------------------------------------------- all plots


def per_die_views(view: RunView, group: str) -> list[tuple[str, RunView]]:
    """One view per die of a group with a textual ``device`` column (a two-die thermal
    run's plateaus): each holds only that die's rows of ``group``, so that nothing is ever
    fitted or drawn across dies. ``[("", view)]`` for a single-die group."""
    cols = view.run.data.get(group, {})
    dev = cols.get("device")
    if dev is None or np.asarray(dev).dtype.kind in "biuf":
        return [("", view)]
    ids = [str(d) for d in np.asarray(dev)]
    dies = list(dict.fromkeys(ids))
    if len(dies) < 2:
        return [(dies[0] if dies else "", view)]
    out = []
    for die in dies:
        mask = np.asarray([d == die for d in ids])
        sub = {k: np.asarray(v)[mask] if len(v) == mask.size else v for k, v in cols.items()}
        run = dataclasses.replace(view.run, data={**view.run.data, group: sub})
        out.append((die, dataclasses.replace(view, run=run)))
    return out


def make_plots(view: RunView) -> tuple[list[PlotSpec], list[str]]:
    """Every plot of a run: the registered plotters', then the generic ones.

    A plotter that raises does not stop the report: its error becomes a note. A generic
    plot that a specific one covers (:attr:`PlotSpec.covers`) is not drawn. Returns the
    plots (names made unique) and the notes.
    """
    plots: list[PlotSpec] = []
    notes: list[str] = []
    for fn in plotters_for(view.run.procedure):
        try:
            plots.extend(fn(view))
        except Exception as exc:  # a broken plot must not cost the whole report
            notes.append(f"plot {fn.__name__} failed: {type(exc).__name__}: {exc}")
    covered = {name: p for p in plots for name in p.covers}
    for group in view.run.data:
        for die, die_view in per_die_views(view, group):
            generic = f"data-{group}-{die}" if die else f"data-{group}"
            if generic in covered:  # drawn in full by a specific plot: not twice
                on = f" (die {die})" if die else ""
                covered[generic].caption += (
                    f" Every point of /entry/{group}{on} is drawn here, so it has no generic "
                    "plot of its own."
                )
                continue
            try:
                got = plot_nxdata(die_view, group)
            except Exception as exc:
                got = f"/entry/{group}: plot failed: {type(exc).__name__}: {exc}"
            if isinstance(got, str):
                notes.append(got)
                continue
            if die:  # a multi-die table: one plot per die, never a line across dies
                got.name, got.title = f"{got.name}-{die}", f"{got.title}, {die}"
                got.caption += f"; die {die} only"
            plots.append(got)
    for name in view.run.logs:
        try:
            logged = plot_log(view, name)
        except Exception as exc:
            logged = f"/entry/logs/{name}: plot failed: {type(exc).__name__}: {exc}"
        if isinstance(logged, str):
            notes.append(logged)
        else:
            plots.append(logged)
    seen: set[str] = set()
    for p in plots:
        base = "".join(c if c.isalnum() or c in "-_." else "_" for c in p.name) or "plot"
        name, k = base, 2
        while name in seen:
            name, k = f"{base}-{k}", k + 1
        seen.add(name)
        p.name = name
    return plots, notes


def finite(*arrays: FloatArray) -> npt.NDArray[np.bool_]:
    """Mask of the indices where every array is finite."""
    mask = np.ones(arrays[0].shape, dtype=bool)
    for a in arrays:
        mask &= np.isfinite(a)
    return mask


def si_scale(values: FloatArray, units: str) -> tuple[float, str]:
    """Factor and prefixed units that bring ``values`` (in V, A, Hz, s, F) to 1..1000."""
    v = np.abs(values[np.isfinite(values)])
    if units not in ("V", "A", "Hz", "s", "F") or v.size == 0 or float(np.max(v)) == 0:
        return 1.0, units
    exp3 = math.floor(math.log10(float(np.max(v))) / 3.0) * 3
    prefixes = {-15: "f", -12: "p", -9: "n", -6: "µ", -3: "m", 0: ""}
    exp3 = min(max(exp3, -15), 0)
    return 10.0 ** (-exp3), f"{prefixes[exp3]}{units}"


def _first_axis(view: RunView, group: str, size: int) -> tuple[str | None, FloatArray, str]:
    """The group's first axis of the signal's length: (name, values, label); the sample
    index when it has none."""
    axis = next(
        (
            a
            for a in view.run.axes.get(group, [])
            if (arr := view.numeric(group, a)) is not None and arr.size == size
        ),
        None,
    )
    if axis is None:
        return None, np.arange(size, dtype=np.float64), "sample index"
    return axis, np.asarray(view.numeric(group, axis), dtype=np.float64), view.label(group, axis)


def _residual_panel(
    res: Any, x: FloatArray, r: FloatArray, err: FloatArray | None, style: str, units: str
) -> None:
    """Residuals (data − model) below the data, with the data's error bars."""
    if err is not None:
        res.errorbar(x, r, yerr=err, fmt="o", ms=3, capsize=2, color="C0")
    else:
        res.plot(x, r, style, ms=3, color="C0")
    res.axhline(0.0, color="C3", lw=1)
    res.set_ylabel(f"residual ({units})" if units else "residual")
