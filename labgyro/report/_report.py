""":func:`make_report`: the PNG plots and the HTML page of one run file."""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labgyro.report._html import RenderedPlot, render_html, report_title
from labgyro.report._plots import make_plots
from labgyro.report._series import figure_series
from labgyro.report._ticks import locate_in_view
from labgyro.report._view import RunView

__all__ = ["Report", "default_out_dir", "make_report"]

#: Resolution of the PNG files (a 7.5 in wide figure is 750 px).
DEFAULT_DPI = 100


@dataclass(frozen=True)
class Report:
    """What :func:`make_report` wrote.

    Attributes
    ----------
    run_file : Path
        The run file reported on.
    html : Path
        The self-contained HTML page.
    plots : list of Path
        The PNG files, in the order of the page.
    plot_names : list of str
        Their names (``resonance-sweep``, ``data-sweep``, ...), same order.
    procedure, device, status, message : str
        Identity and outcome of the run (``status`` is ``interrupted`` for a run that never
        closed its file).
    title : str
        Title of the page.
    notes : list of str
        Plots that could not be drawn, and why.
    """

    run_file: Path
    html: Path
    plots: list[Path]
    plot_names: list[str]
    procedure: str
    device: str
    status: str
    message: str
    title: str
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (paths as strings)."""
        return {
            "file": str(self.run_file),
            "html": str(self.html),
            "plots": [str(p) for p in self.plots],
            "plot_names": list(self.plot_names),
            "procedure": self.procedure,
            "device": self.device,
            "status": self.status,
            "message": self.message,
            "title": self.title,
            "notes": list(self.notes),
        }


def default_out_dir(run_file: str | Path) -> Path:
    """``<dir of the run file>/<stem>_report``."""
    p = Path(run_file)
    return p.parent / f"{p.stem}_report"


def make_report(
    run_file: str | Path | RunView, out_dir: str | Path | None = None, *, dpi: int = DEFAULT_DPI
) -> Report:
    """Plot a run file and write its HTML report.

    Writes ``<stem>-<plot>.png`` for every plot and ``<stem>.html`` (the plots embedded, no
    external resources) into ``out_dir`` (default :func:`default_out_dir`), creating it;
    existing files of the same names are replaced.

    Parameters
    ----------
    run_file : str | Path | RunView
        A labgyro run file (completed, failed, aborted or interrupted), or the
        :class:`RunView` of one already read.
    out_dir : str | Path, optional
        Output directory.
    dpi : int
        Resolution of the PNGs.

    Raises
    ------
    FileNotFoundError
        No file at ``run_file``.
    ValueError
        Not a labgyro run file, or ``dpi`` not positive.
    OSError
        Not an HDF5 file, or the output cannot be written.
    """
    if not isinstance(dpi, int) or dpi <= 0:
        raise ValueError(f"dpi must be a positive integer, got {dpi!r}")
    view = run_file if isinstance(run_file, RunView) else RunView.load(run_file)
    path = view.run.path
    out = Path(out_dir) if out_dir is not None else default_out_dir(path)
    out.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    specs, notes = make_plots(view)
    rendered: list[RenderedPlot] = []
    paths: list[Path] = []
    for spec in specs:
        buf = io.BytesIO()
        try:
            locate_in_view(spec.figure)  # no tick made that is never drawn
            spec.figure.savefig(buf, format="png", dpi=dpi)
        except Exception as exc:  # a figure that cannot be drawn costs only itself
            notes.append(f"plot {spec.name} could not be drawn: {type(exc).__name__}: {exc}")
            continue
        png = buf.getvalue()
        png_path = out / f"{stem}-{spec.name}.png"
        png_path.write_bytes(png)
        paths.append(png_path)
        series = figure_series(spec.figure)
        rendered.append(RenderedPlot(spec.name, spec.title, spec.caption, png, series))
    html_path = out / f"{stem}.html"
    html_path.write_text(render_html(view, rendered, notes), encoding="utf-8")
    return Report(
        run_file=path,
        html=html_path,
        plots=paths,
        plot_names=[r.name for r in rendered],
        procedure=view.run.procedure,
        device=view.device,
        status=view.status,
        message=view.message,
        title=report_title(view),
        notes=notes,
    )
