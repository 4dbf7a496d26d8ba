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


#: Every artist class's ``set`` signature, as text, after importing what the report uses.
_SIGNATURES = """
import inspect, json, sys
if sys.argv[1] == "report":
    import labgyro.report
    from labgyro.report._mpl import _DeferredSetSignature
import matplotlib.artist as artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

def subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from subclasses(sub)

classes = sorted(set(subclasses(artist.Artist)), key=lambda c: f"{c.__module__}.{c.__qualname__}")
deferred = 0
for c in classes:
    behind = getattr(c.set, "__wrapped__", None)
    deferred += sys.argv[1] == "report" and isinstance(behind, _DeferredSetSignature)
sigs = {f"{c.__module__}.{c.__qualname__}": str(inspect.signature(c.set)) for c in classes}
print(json.dumps({
    "sigs": sigs,
    "deferred": deferred,
    "wrapped_left": sum(hasattr(c.set, "__wrapped__") for c in classes),
    "line_doc_full": "linewidth or lw" in (Line2D.set.__doc__ or ""),
}))
"""


def test_set_signatures_are_matplotlibs_own_built_on_first_use() -> None:
    """The ``set`` signature of every artist class, after the report's import, is the one
    matplotlib builds in a process that imported it without the report (built on first
    use: ``inspect.signature`` follows the deferred one, which then removes itself and
    leaves matplotlib's full docstring)."""

    def child(mode: str) -> dict[str, object]:
        out = subprocess.run(
            [sys.executable, "-c", _SIGNATURES, mode],
            capture_output=True,
            text=True,
            check=True,
            cwd=_ROOT,
        )
        got: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
        return got

    plain, report = child("plain"), child("report")
    assert isinstance(report["deferred"], int) and report["deferred"] > 50
    assert plain["deferred"] == 0
    plain_sigs, report_sigs = plain["sigs"], report["sigs"]
    assert isinstance(plain_sigs, dict) and isinstance(report_sigs, dict)
    assert len(plain_sigs) > 50
    assert {k: report_sigs[k] for k in plain_sigs} == plain_sigs
    assert "linewidth" in plain_sigs["matplotlib.lines.Line2D"]
    assert report["wrapped_left"] == 0 and report["line_doc_full"] is True


def _axis_figure(log: bool) -> object:
    import numpy as np

    from labgyro.report import new_figure, set_log_scale

    fig, (ax,) = new_figure()
    x = np.linspace(0.013, 0.987, 50) if not log else np.geomspace(3e-4, 7e2, 50)
    ax.plot(x, x**2 + 0.31, "o-")
    ax.set_xlabel("x (s)")
    if log:
        set_log_scale(ax, "x")
        set_log_scale(ax, "y")
    return fig


def test_in_view_locators_draw_the_same_ticks_and_make_fewer() -> None:
    """:func:`locate_in_view`: the figure's PNG is pixel for pixel matplotlib's own, its
    axes draw the same tick locations and labels, and fewer ticks are made (those outside
    the view no longer are), on linear and log axes."""
    import io

    import numpy as np
    from PIL import Image

    from labgyro.report import InViewLocator, locate_in_view

    def drawn(fig: object, wrap: bool) -> tuple[np.ndarray, list[tuple[float, str]], int]:
        if wrap:
            locate_in_view(fig)  # type: ignore[arg-type]
        buf = io.BytesIO()
        fig.savefig(buf, format="png")  # type: ignore[attr-defined]
        ticks, made = [], 0
        for ax in fig.axes:  # type: ignore[attr-defined]
            for axis in (ax.xaxis, ax.yaxis):
                made += len(axis.majorTicks) + len(axis.minorTicks)
                for t in axis._update_ticks():
                    ticks.append((round(float(t.get_loc()), 12), t.label1.get_text()))
        return np.asarray(Image.open(buf)), sorted(ticks), made

    for log in (False, True):
        theirs, ours = drawn(_axis_figure(log), False), drawn(_axis_figure(log), True)
        assert np.array_equal(theirs[0], ours[0])
        assert ours[1] == theirs[1] and len(ours[1]) > 8
        assert ours[2] < theirs[2]
    fig = _axis_figure(False)
    locate_in_view(fig)  # type: ignore[arg-type]
    locate_in_view(fig)  # type: ignore[arg-type]  # once: not wrapped twice
    loc = fig.axes[0].xaxis.get_major_locator()  # type: ignore[attr-defined]
    assert isinstance(loc, InViewLocator) and not isinstance(loc.base, InViewLocator)
    fig.axes[0].set_xlim(0.0, 1.0)  # type: ignore[attr-defined]
    assert np.allclose(loc(), [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])  # the ends of the view kept
    fig.axes[0].set_xlim(0.05, 0.95)  # type: ignore[attr-defined]
    assert len(loc.base()) == len(loc()) + 2  # the base's step beyond each end dropped
