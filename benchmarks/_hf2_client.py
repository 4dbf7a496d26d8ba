"""Speed of a raw zhinst-toolkit client on the simulated HF2 (a script that waits on the wall
clock), against the time the same sweep takes on a real HF2.

The client is written as for a real instrument: ``Session(..., connection=...)``, the toolkit's
sweeper module, ``wait_done`` sleeping on the wall clock. Its connection is
``bench.hf2_connection(speed=k)``. The anchor is the sweep's own duration on the instrument
(settling and averaging of every point, from the first point's start to the last point's
timestamp), which a real HF2 cannot beat; ``ratio`` = that lab time / the client's wall time.
The CPU seconds the process spent give the load-independent bound (lab time / CPU time).

Run alone: ``python -m benchmarks._hf2_client``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from zhinst.toolkit import Session

from sim_backend import SimBench

__all__ = ["add_rows", "raw_toolkit_sweep"]

#: Sweep of the benchmark: cantilever-1's drive mode at 5 V bias, 81 points over 400 Hz.
#: Speed factor of the row's client connection (simulated time = SPEED × the client's wall time).
SPEED = 50.0
SWEEP = {"start_hz": 39.9e3, "stop_hz": 40.3e3, "points": 81}


def raw_toolkit_sweep(speed: float = 10.0, seed: int = 0) -> dict[str, float]:
    """One toolkit sweep by a wall-clock client at speed factor ``speed``.

    Returns
    -------
    dict
        ``lab_s`` (the sweep's duration on the instrument), ``wall_s`` (the client's),
        ``cpu_s`` (this process's CPU time meanwhile), ``points``, ``speed``.
    """
    bench = SimBench(seed=seed)
    conn: Any = bench.hf2_connection(speed=speed)  # a ziDAQServer stand-in
    session = Session("localhost", connection=conn)
    dev = session.connect_device(bench.hf2_serial)
    with session.set_transaction():
        dev.sigouts[0].range(1.0)
        dev.sigouts[0].offset(5.0 / bench.tabor.gain_v_per_v)
        dev.sigouts[0].amplitudes[6](0.05 / bench.tabor.gain_v_per_v)
        dev.sigouts[0].enables[6](1)
        dev.sigouts[0].on(1)
        dev.demods[0].timeconstant(0.005)
        dev.demods[0].rate(1800)
        dev.demods[0].enable(1)
    sw = session.modules.sweeper
    sw.device(dev)
    sw.gridnode(dev.oscs[0].freq)
    sw.start(SWEEP["start_hz"])
    sw.stop(SWEEP["stop_hz"])
    sw.samplecount(SWEEP["points"])
    sw.bandwidthcontrol(2)
    sw.settling.inaccuracy(1e-3)
    sw.averaging.tc(5)
    sw.averaging.sample(5)
    sw.subscribe(dev.demods[0].sample)
    lab0 = dev.status.time()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    sw.execute()
    sw.wait_done(timeout=600.0, sleep_time=0.2)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    rec = sw.read()[dev.demods[0].sample][0][0]
    rate_hz = float(dev.demods[0].rate())
    dev.sigouts[0].on(0)
    lab = float(np.asarray(rec["timestamp"])[-1]) / 210e6 - float(lab0)
    return {
        "lab_s": lab,
        "hf2_s": real_hf2_sweep_s(rec, rate_hz, avg_samples=5, avg_tc=5.0),
        "wall_s": wall,
        "cpu_s": cpu,
        "points": float(rec["grid"].size),
    }


def real_hf2_sweep_s(rec: Any, rate_hz: float, *, avg_samples: int, avg_tc: float) -> float:
    """What the same sweep takes on a real HF2, from the sweeper's own per-point record.

    The vendor's sweeper waits, at every point, its reported ``settling`` time, then averages
    over the longest of ``averaging/sample`` samples at the demodulator rate and
    ``averaging/tc`` time constants (the point's reported ``tc``): the sum over the points is
    the sweep's duration on the instrument, without its per-point host round trips (a lower
    bound of a real HF2's time, so the ratio is a lower bound too). It is computed from the
    record's settling and tc columns, not from the simulated clock.
    """
    settle_s = np.asarray(rec["settling"], dtype=float)
    tc_s = np.asarray(rec["tc"], dtype=float)
    window_s = np.maximum(avg_samples / rate_hz, avg_tc * tc_s)
    return float(np.sum(settle_s + window_s))


def add_rows(suite: Any, row: Callable[..., Any], section: str) -> None:
    """The benchmark's row of RESULTS.md (``suite.add(row(section, figure, value, ...))``):
    one sweep at :data:`SPEED`, its ratio to a real HF2's duration of the same
    sweep (by wall time, and by CPU time: the figure a loaded machine does not blur)."""
    speed = SPEED
    fig = raw_toolkit_sweep(speed)
    suite.add(
        row(
            section,
            f"raw zhinst-toolkit sweeper client, wall-clock waits, speed factor {speed:g} "
            f"(cantilever-1, {int(fig['points'])} points, bandwidthcontrol 2)",
            f"{fig['hf2_s']:.1f} s on a real HF2 ({fig['lab_s']:.1f} s simulated) in "
            f"{fig['wall_s']:.1f} s wall, {fig['cpu_s']:.1f} s CPU",
            "the sweep's duration on a real HF2: Σ per point settling + averaging, from the "
            "sweeper's record (a lower bound: no host round trips)",
            f"{fig['hf2_s'] / fig['wall_s']:.2g}x faster by wall time, "
            f"{fig['hf2_s'] / max(fig['cpu_s'], 1e-9):.2g}x by CPU time",
            f"speed factor {speed:g} caps the wall ratio; CPU time bounds it on a quiet machine",
        )
    )


if __name__ == "__main__":
    print(raw_toolkit_sweep(SPEED))
