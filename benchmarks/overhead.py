"""Controller overhead: a sweep in real time against the waits the physics imposes.

On ``simulated_station(..., realtime=True)`` the bench follows the wall clock
(:class:`labgyro.core.WallClock`), as a real one does. A small :func:`procedures.run_sweep`
(``points`` points, centred on a previously fitted resonance, no coarse search, no
re-centring) must wait, by its own settings (:func:`procedures.blocks.timing` for the
mode's f0 and Q, and the HF2 sweeper's rule):

* once, before the sweep: ``settle`` (the mechanical transient to ``settle_inaccuracy``);
* per point: ``max(settle, Q⁻¹(order, inaccuracy) · tc)`` of settling (the filter's step
  error, regularized incomplete gamma) plus ``max(avg_samples / rate, avg_tc · tc)`` of
  averaging.

Their sum is the physical limit of the run's wall time (ratio 1.0); the figure is the wall
time of the whole run (run file, configuration, sweep, fit, results) over it. The sweep-only
ratio (from the progress reports around the fine sweep and fit) is given beside it.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from sim_backend import simulated_station

__all__ = ["realtime_sweep"]

#: Samples averaged per point by the fine sweep (procedures.blocks.fine_sweep).
FINE_AVG_SAMPLES = 8


def required_wait_s(f0_hz: float, q: float, points: int, cfg: Any) -> float:
    """Sum of the settling and averaging a fine sweep of ``cfg`` must wait (module docs)."""
    from procedures.blocks import timing
    from sim_backend.zi._sweeper import settling_tcs

    tc, settle, rate = timing(f0_hz, q, cfg.settle_inaccuracy)
    per_point = max(settle, settling_tcs(cfg.order, cfg.settle_inaccuracy) * tc) + max(
        FINE_AVG_SAMPLES / rate, cfg.avg_tc * tc
    )
    return settle + points * per_point


def realtime_sweep(
    device: str = "cantilever-1", points: int = 21, repeats: int = 3
) -> dict[str, Any]:
    """Median over ``repeats`` of wall time / required waits of a real-time sweep."""
    from procedures import SweepConfig, run_sweep

    # locate once on a simulated-time bench (fast): the real-time runs start centred
    st = simulated_station([device], seed=0)
    with tempfile.TemporaryDirectory() as tmp:
        loc = run_sweep(st, SweepConfig(device), Path(tmp) / "locate.h5")
        cfg = SweepConfig(
            device,
            points=points,
            center_hz=loc.fit.f0_hz,
            q_guess=loc.fit.q,
            max_refinements=0,
        )
        need = required_wait_s(loc.fit.f0_hz, loc.fit.q, points, cfg)
        walls, sweeps = [], []
        for k in range(repeats):
            rt = simulated_station([device], seed=10 + k, realtime=True)
            marks: dict[str, float] = {}

            def progress(frac: float, msg: str, marks: dict[str, float] = marks) -> None:
                if msg.startswith("fine sweep around"):
                    marks["start"] = time.perf_counter()
                if frac >= 1.0:
                    marks["end"] = time.perf_counter()

            t0 = time.perf_counter()
            run_sweep(rt, cfg, Path(tmp) / f"rt{k}.h5", progress=progress)
            walls.append(time.perf_counter() - t0)
            sweeps.append(marks["end"] - marks["start"])
    wall = statistics.median(walls)
    sweep = statistics.median(sweeps)
    return {
        "device": device,
        "points": points,
        "required_s": need,
        "wall_s": wall,
        "sweep_wall_s": sweep,
        "ratio": wall / need,
        "sweep_ratio": sweep / need,
        "overhead_s": wall - need,
    }
