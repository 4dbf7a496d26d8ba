"""Tests of labgyro.report's matplotlib import (:mod:`labgyro.report._mpl`): the report
imports matplotlib without building its artists' property docstrings, and changes nothing
else."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]

#: Run in a fresh interpreter: matplotlib imported first by labgyro.report (in the test
#: process another test may have imported it already).
_CHILD = """
import json
import labgyro.report
import matplotlib.artist as artist
from matplotlib.lines import Line2D
from labgyro.report import new_figure
fig, (ax,) = new_figure()
(line,) = ax.plot([0.0, 1.0], [1.0, 2.0])
line.set(linewidth=3.0, color="C3")  # set() validates and applies as matplotlib's own
try:
    line.set(no_such_property=1)
    rejected = False
except AttributeError:
    rejected = True
import io
buf = io.BytesIO()
fig.savefig(buf, format="png")
print(json.dumps({
    "kwdoc_restored": artist.kwdoc.__module__ == "matplotlib.artist",
    "full_kwdoc": "linewidth" in artist.kwdoc(Line2D),
    "set_doc_short": "linewidth or lw" not in (Line2D.set.__doc__ or ""),
    "signature_has_linewidth": "linewidth" in str(__import__("inspect").signature(Line2D.set)),
    "lw": line.get_linewidth(), "rejected": rejected, "png": buf.getvalue()[:4].hex(),
}))
"""


def test_report_imports_matplotlib_without_its_property_docstrings() -> None:
    """The artists' ``set`` docstrings built while the report imports matplotlib are the
    short text; ``kwdoc`` itself is matplotlib's again afterwards, ``set`` keeps its
    signature, applies properties and rejects unknown ones, and a figure draws."""
    out = subprocess.run(
        [sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True, cwd=_ROOT
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {
        "kwdoc_restored": True,
        "full_kwdoc": True,
        "set_doc_short": True,
        "signature_has_linewidth": True,
        "lw": 3.0,
        "rejected": True,
        "png": "89504e47",
    }


def test_kwdoc_is_matplotlibs_own_in_this_process_too() -> None:
    """Whatever imported matplotlib first, ``matplotlib.artist.kwdoc`` is the original
    once the report is imported, and the report's figures are matplotlib's classes."""
    import matplotlib.artist as artist
    from matplotlib.axes import Axes
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from labgyro.report import new_figure

    assert artist.kwdoc.__module__ == "matplotlib.artist" and artist.kwdoc.__name__ == "kwdoc"
    assert "agg_filter" in artist.kwdoc(artist.Artist)
    fig, (ax,) = new_figure()
    assert isinstance(fig, Figure) and isinstance(ax, Axes)
    assert isinstance(fig.canvas, FigureCanvasAgg)


def test_plain_power_writes_matplotlibs_log_labels_in_superscripts() -> None:
    from labgyro.report import plain_power

    assert plain_power(r"$\mathdefault{10^{-4}}$") == "10⁻⁴"
    assert plain_power(r"$\mathdefault{10^{0}}$") == "10⁰"
    assert plain_power(r"$\mathdefault{10^{12}}$") == "10¹²"
    assert plain_power(r"$\mathdefault{2\times10^{3}}$") == "2×10³"
    assert plain_power(r"$\mathdefault{-10^{2}}$") == "−10²"
    for other in ("", "0.5", r"$\alpha$", r"$\mathdefault{10^{x}}$"):
        assert plain_power(other) == other


def test_log_axes_label_the_same_ticks_as_matplotlib_without_mathtext() -> None:
    """The report's log axes (:func:`set_log_scale`) label exactly the ticks matplotlib's
    own log scale labels, with the same powers, as plain text (no ``$``: no mathtext)."""
    import io

    import numpy as np

    from labgyro.report import new_figure, set_log_scale

    def labels(ours: bool, lo: float, hi: float) -> list[tuple[float, str]]:
        fig, (ax,) = new_figure()
        x = np.geomspace(lo, hi, 30)
        ax.plot(x, 1.0 / np.sqrt(x))
        if ours:
            set_log_scale(ax, "x")
            set_log_scale(ax, "y")
        else:
            ax.set_xscale("log")
            ax.set_yscale("log")
        fig.savefig(io.BytesIO(), format="png")
        out = []
        for axis in (ax.xaxis, ax.yaxis):
            for tick in [*axis.get_major_ticks(), *axis.get_minor_ticks()]:
                if tick.label1.get_visible() and tick.label1.get_text():
                    out.append((round(float(tick.get_loc()), 12), tick.label1.get_text()))
        return sorted(out)

    from labgyro.report import plain_power

    for lo, hi in ((0.1, 100.0), (2.0, 9.0), (1e-7, 1e-2)):
        theirs, ours = labels(False, lo, hi), labels(True, lo, hi)
        assert ours and [loc for loc, _ in ours] == [loc for loc, _ in theirs]
        assert [t for _, t in ours] == [plain_power(t) for _, t in theirs]
        assert not any("$" in t for _, t in ours)
