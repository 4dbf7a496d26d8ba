"""A fine sweep's settings as one value, and the sweep-and-fit block that takes it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from drivers.zurich import SweepResult
from labgyro.analysis import ResonanceFit
from labgyro.station import Station
from procedures.blocks._probe import Probe
from procedures.blocks._sweeps import fine_sweep

__all__ = [
    "FineSweep",
    "sweep_fit",
]


@dataclass(frozen=True)
class FineSweep:
    """How a fine sweep runs (see :func:`procedures.blocks.fine_sweep`).

    Attributes
    ----------
    points : int
        Points per sweep.
    span_linewidths : float
        Span in linewidths (f0/Q).
    inaccuracy : float
        Residual mechanical transient allowed before a point is averaged.
    avg_tc : float
        Averaging per point, in filter time constants.
    max_refinements : int
        Re-centred, re-spanned sweeps allowed when the fit disagrees with the assumptions.
    """

    points: int = 121
    span_linewidths: float = 10.0
    inaccuracy: float = 1e-3
    avg_tc: float = 10.0
    max_refinements: int = 2


def sweep_fit(
    station: Station,
    probe: Probe,
    center_hz: float,
    q_guess: float,
    how: FineSweep,
    *,
    where: str,
    progress: Callable[[float], None] | None = None,
) -> tuple[ResonanceFit, dict[int, SweepResult]]:
    """:func:`~procedures.blocks.fine_sweep` around ``center_hz`` (mechanical) with ``how``."""
    return fine_sweep(
        station,
        probe,
        center_hz,
        q_guess,
        points=how.points,
        span_linewidths=how.span_linewidths,
        inaccuracy=how.inaccuracy,
        avg_tc=how.avg_tc,
        max_refinements=how.max_refinements,
        where=where,
        progress=progress,
    )
