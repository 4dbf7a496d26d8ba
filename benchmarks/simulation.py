"""Simulation speed: simulated lab time per wall-clock second.

* ``stream``: demodulator samples at 1.8 kSa/s on the simulated bench (DC-biased drive at
  resonance, thermomechanical, electronic and frequency noise on), the path of a zero-rate
  recording; target >= 500 (a 3-hour recording in about 20 s).
* :func:`protocol`: a procedure as the CLI runs it (default settings), each in a fresh child
  process whose own peak resident memory (:func:`benchmarks._child.peak_rss_mb`, ``VmHWM``;
  not ``ru_maxrss``, which a child inherits from the benchmark process on Linux) is that
  protocol's peak; the ``baseline`` protocol (interpreter, imports, a simulated bench,
  nothing run, in its own child too) is the anchor of the memory figures.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

from benchmarks._child import run_child
from sim_backend import simulated_station


def _best_and_median(fn: Callable[[], tuple[float, float]], repeats: int) -> dict[str, float]:
    ratios = []
    lab = wall = 0.0
    for _ in range(repeats):
        lab, wall = fn()
        ratios.append(lab / wall)
    return {
        "lab_s": lab,
        "wall_s": wall,
        "ratio_median": statistics.median(ratios),
        "ratio_best": max(ratios),
    }


def stream(seconds: float = 60.0, repeats: int = 5) -> dict[str, float]:
    """Seconds of 1.8 kSa/s demodulator samples simulated per wall second."""

    def once() -> tuple[float, float]:
        st = simulated_station(["cantilever-1"], seed=1)
        assert st.hf2ta is not None
        st.hf2ta.configure(0, current_gain_v_per_a=1e6)
        st.hf2.configure_demod(0, input=0, osc=0, tc_s=2.5e-3, rate_hz=1800.0, order=4)
        truth = st.bench.truth("cantilever-1")
        assert truth is not None
        st.set_drive("cantilever-1", vdc_v=2.25, vac_pk_v=0.01)
        f0 = st.bench.truth("cantilever-1").f0_hz
        st.hf2.set_oscillator(0, f0)
        st.clock.sleep(0.5)
        t0 = time.perf_counter()
        rec = st.hf2.record([0], seconds, poll_s=1.0)
        wall = time.perf_counter() - t0
        assert abs(rec[0].x_v.size - 1800 * seconds) <= 2
        return seconds, wall

    return _best_and_median(once, repeats)


def protocol(protocol: str, **spec: Any) -> dict[str, Any]:
    """Lab time / wall time and peak memory of one protocol, in a fresh child process.

    Returns the child's figures (:func:`benchmarks._child.run_child`) with ``ratio`` (lab s
    per wall s) added, or ``skipped`` / ``error`` when the protocol could not run.
    """
    fig = run_child({"protocol": protocol, **spec})
    if "lab_s" in fig:
        fig["ratio"] = fig["lab_s"] / fig["wall_s"]
    return fig
