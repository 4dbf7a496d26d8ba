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
    dev.sigouts[0].on(0)
    lab = float(np.asarray(rec["timestamp"])[-1]) / 210e6 - float(lab0)
    return {"lab_s": lab, "wall_s": wall, "cpu_s": cpu, "points": float(rec["grid"].size)}


def add_rows(suite: Any, row: Callable[..., Any], section: str) -> None:
    """The benchmark's row of RESULTS.md (``suite.add(row(section, figure, value, ...))``)."""
    for speed in (10.0, 50.0):
        fig = raw_toolkit_sweep(speed)
        suite.add(
            row(
                section,
                f"raw zhinst-toolkit sweeper client, wall-clock waits, speed factor {speed:g} "
                f"(cantilever-1, {int(fig['points'])} points, bandwidthcontrol 2)",
                f"{fig['lab_s']:.1f} s lab in {fig['wall_s']:.1f} s wall "
                f"({fig['cpu_s']:.1f} s CPU)",
                "the sweep's duration on a real HF2 (its settling + averaging)",
                f"{fig['lab_s'] / fig['wall_s']:.2g}x faster",
                f"CPU-bound limit {fig['lab_s'] / max(fig['cpu_s'], 1e-9):.2g}x; a speed "
                "factor above it gains nothing",
            )
        )


if __name__ == "__main__":
    print(raw_toolkit_sweep())
