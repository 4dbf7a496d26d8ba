"""Tick locations inside the view only: the report's axes make no tick they never draw.

matplotlib's locators return tick locations beyond the view (:class:`~matplotlib.ticker.
MaxNLocator` one step past each end, a log locator whole decades past them), and an axis
builds a ``Tick`` (two tick marks, a grid line, two labels: five artists) for every location
before it keeps, at each draw, only those inside the view. Over the 41 figures of the
reports of one run file of every procedure, 1077 ticks were made and 711 drawn; a tick
costs ~1 ms of CPU to make, about a third of a figure's first draw is making its ticks.

:class:`InViewLocator` wraps an axis's locator and drops the locations matplotlib would not
draw (outside the view interval, compared in the axis's scale, with a tolerance looser than
matplotlib's own, so that every tick matplotlib draws is kept); the ticks, labels and grid
drawn are the same. :func:`locate_in_view` wraps every locator of a figure just before it is
drawn, after every plotter has set its scales and locators.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labgyro.report._mpl import Figure, Locator

__all__ = ["InViewLocator", "locate_in_view"]

#: Tolerance (a fraction of the view's span, in the axis's scale) of "inside the view":
#: matplotlib draws a tick within 1e-10 of the span outside; this keeps a looser margin.
_VIEW_RTOL = 1e-6


class InViewLocator(Locator):
    """The locations of ``base`` inside its axis's view interval (see the module).

    Parameters
    ----------
    base : Locator
        The locator whose locations are filtered; its other methods (``tick_values``,
        ``view_limits``, ``nonsingular``) are used as they are.
    """

    def __init__(self, base: Any) -> None:
        self.base = base

    def set_axis(self, axis: Any) -> None:
        """Attach this locator and its base to ``axis``."""
        super().set_axis(axis)
        self.base.set_axis(axis)

    def __call__(self) -> Any:
        """The base's locations that lie inside the view."""
        locs = np.asarray(self.base(), dtype=np.float64)
        axis: Any = self.axis
        if axis is None or locs.size == 0:
            return locs
        scale = axis.get_transform()
        lo_t, hi_t = sorted(float(v) for v in scale.transform(np.asarray(axis.get_view_interval())))
        if not (np.isfinite(lo_t) and np.isfinite(hi_t)):
            return locs
        tol = (hi_t - lo_t) * _VIEW_RTOL
        with np.errstate(invalid="ignore", divide="ignore"):
            locs_t = np.asarray(scale.transform(locs), dtype=np.float64)
        keep = np.isfinite(locs_t) & (locs_t >= lo_t - tol) & (locs_t <= hi_t + tol)
        return locs[keep]

    def tick_values(self, vmin: float, vmax: float) -> Any:
        """The base's locations for ``[vmin, vmax]`` (unfiltered: matplotlib's own use)."""
        return self.base.tick_values(vmin, vmax)

    def view_limits(self, vmin: float, vmax: float) -> Any:
        """The base's view limits."""
        return self.base.view_limits(vmin, vmax)

    def nonsingular(self, v0: float, v1: float) -> Any:
        """The base's nonsingular range."""
        return self.base.nonsingular(v0, v1)


def locate_in_view(fig: Figure) -> None:
    """Wrap the major and minor locators of every axis of ``fig`` in
    :class:`InViewLocator` (once), just before the figure is drawn."""
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            for get, put in (
                (axis.get_major_locator, axis.set_major_locator),
                (axis.get_minor_locator, axis.set_minor_locator),
            ):
                loc = get()
                if not isinstance(loc, InViewLocator):
                    put(InViewLocator(loc))
