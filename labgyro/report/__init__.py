"""Plots and a self-contained HTML report of a run file (``labgyro report``).

:func:`make_report` reads a run file, draws its plots (PNG, matplotlib on the Agg canvas) and
writes one HTML page with the run's status and message, identity, results with their
uncertainties, the plots (embedded as ``data:`` URIs), settings, sample and instrument
snapshot; the page needs no network, no other file and no JavaScript.

Which plots: every NXdata group generically (signal vs axis, error bars, model and residuals
when the group has them), every NXlog, and the specific plots of the registry
:data:`PLOTTERS`, keyed on the run's procedure name (``"*"``: every run). Add one with
:func:`register_plotter`::

    from labgyro.report import PlotSpec, RunView, new_figure, register_plotter

    @register_plotter("rate-table")
    def my_plot(view: RunView) -> list[PlotSpec]:
        if not view.has("rate", "rate_dps", "f_split_hz"):
            return []
        fig, (ax,) = new_figure()
        ax.plot(view.numeric("rate", "rate_dps"), view.numeric("rate", "f_split_hz"), "o")
        return [PlotSpec("split", "Split vs rate", fig, "caption", kind="rate-table")]
"""

from __future__ import annotations

from labgyro.report import _mpl as _mpl  # first: matplotlib without its property docstrings
from labgyro.report import _plotters as _plotters  # registers the procedure plotters
from labgyro.report import _plotters_content as _plotters_content  # and the "*" ones
from labgyro.report._folder import FolderReport, report_folder, report_run
from labgyro.report._format import display_units, format_plain, format_quantity
from labgyro.report._html import RenderedPlot, render_html, report_title
from labgyro.report._keys import KeyRow, human_name, key_rows
from labgyro.report._live import LIVE_JS, LIVE_PAGE, live_state
from labgyro.report._plots import (
    ANY_PROCEDURE,
    MAX_LINE_POINTS,
    PLOTTERS,
    PlainLogFormatter,
    PlotSpec,
    Plotter,
    envelope,
    make_plots,
    new_figure,
    per_die_views,
    plain_power,
    plot_log,
    plot_nxdata,
    plotters_for,
    recognise_procedure,
    register_plotter,
    set_log_scale,
    text_box,
)
from labgyro.report._plotters import resonance_plot
from labgyro.report._plotters_content import linear_fit
from labgyro.report._report import Report, default_out_dir, make_report
from labgyro.report._series import figure_series
from labgyro.report._summary import (
    DieTable,
    die_table,
    format_result,
    render_summary_html,
    run_rows,
)
from labgyro.report._ticks import InViewLocator, locate_in_view
from labgyro.report._view import DISPLAY_MAX_ROWS, RunView

__all__ = [
    "ANY_PROCEDURE",
    "DISPLAY_MAX_ROWS",
    "LIVE_JS",
    "LIVE_PAGE",
    "MAX_LINE_POINTS",
    "PLOTTERS",
    "DieTable",
    "FolderReport",
    "InViewLocator",
    "KeyRow",
    "PlainLogFormatter",
    "PlotSpec",
    "Plotter",
    "RenderedPlot",
    "Report",
    "RunView",
    "default_out_dir",
    "die_table",
    "display_units",
    "envelope",
    "figure_series",
    "format_plain",
    "format_quantity",
    "format_result",
    "human_name",
    "key_rows",
    "linear_fit",
    "live_state",
    "locate_in_view",
    "make_plots",
    "make_report",
    "new_figure",
    "per_die_views",
    "plain_power",
    "plot_log",
    "plot_nxdata",
    "plotters_for",
    "recognise_procedure",
    "register_plotter",
    "render_html",
    "render_summary_html",
    "report_folder",
    "report_run",
    "report_title",
    "resonance_plot",
    "run_rows",
    "set_log_scale",
    "text_box",
]
