"""matplotlib for the report: imported once, without its generated property lists.

matplotlib builds, at import, a docstring for the ``set`` method of every artist class and
for the methods that document an artist's keyword arguments (``%(Line2D:kwdoc)s``): each
calls :func:`matplotlib.artist.kwdoc`, which inspects every setter of the class and parses
its docstring (8 000 ``inspect.cleandoc`` calls; ~0.12 s of CPU of the ~0.5 s that
importing matplotlib costs a report). A report reads none of those docstrings, so this
module imports the parts of matplotlib the report uses with ``kwdoc`` replaced by a one-line
text and puts the original back at once: the classes, their behaviour and the signatures of
their ``set`` methods are matplotlib's own; only the docstrings built during this import are
shorter. If matplotlib was imported before :mod:`labgyro.report`, nothing changes.
"""

from __future__ import annotations

import matplotlib.artist as _artist

__all__ = [
    "Axes",
    "ErrorbarContainer",
    "Figure",
    "FigureCanvasAgg",
    "Line2D",
    "LogFormatterSciNotation",
    "LogLocator",
    "PathCollection",
    "offset_copy",
    "rc_context",
]

_FULL_KWDOC = _artist.kwdoc


def _short_kwdoc(artist: object) -> str:
    """What the skipped property list says instead."""
    return "(property list not built here: ``matplotlib.artist.kwdoc(cls)`` gives it)"


_artist.kwdoc = _short_kwdoc
try:
    from matplotlib import rc_context
    from matplotlib.axes import Axes
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import PathCollection
    from matplotlib.container import ErrorbarContainer
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator
    from matplotlib.transforms import offset_copy
finally:
    _artist.kwdoc = _FULL_KWDOC
