"""One procedure on a fresh simulated bench in this process, its own call timed alone.

``python -m benchmarks._inprocess PROCEDURE --device ID`` builds the simulated bench the
CLI's ``labgyro run PROCEDURE --sim --device ID`` builds (seed 0, the instruments the
procedure's registry entry names), runs the registered procedure at its default settings
(``spec.config_for(ID)``) and measures the CPU time (``time.process_time``, user + system
of this process) and the wall time of that call alone: the procedure's own cost, without
the interpreter's start-up, the imports, the bench's construction and the CLI's JSON. The
first compiled (numba) call of the process is inside it, as it is in the command. It prints
one JSON line: ``lab_s`` (the run file's duration, the run's own clock), ``cpu_s``,
``wall_s``.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["SIM_INSTRUMENTS", "measure"]

#: Instrument of a registry entry -> the ``simulated_station`` option giving it (the CLI's).
SIM_INSTRUMENTS = {"table": "table", "plate": "hotplate", "spectrum": "spectrum"}


def measure(procedure: str, device: str = "cantilever-1", seed: int = 0) -> dict[str, Any]:
    """Run ``procedure`` at its defaults on ``device``; the call's CPU and wall s.

    Parameters
    ----------
    procedure : str
        A registered procedure.
    device : str
        Catalog id of the die.
    seed : int
        Seed of the simulated bench (the CLI's default is 0).

    Returns
    -------
    dict
        ``lab_s``, ``cpu_s``, ``wall_s``.
    """
    from labgyro.run import read_run
    from procedures import get_procedure
    from sim_backend import simulated_station

    spec = get_procedure(procedure)
    wanted = {opt for name, opt in SIM_INSTRUMENTS.items() if name in spec.instruments}
    station = simulated_station(
        [device],
        seed=seed,
        table="table" in wanted,
        hotplate="hotplate" in wanted,
        spectrum="spectrum" in wanted,
    )
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run.h5"
            cfg = spec.config_for(device)
            c0, w0 = time.process_time(), time.perf_counter()
            spec.run(station, cfg, out)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            lab = float(read_run(out).duration_s or 0.0)
    finally:
        station.close()
    return {"lab_s": lab, "cpu_s": cpu, "wall_s": wall}


def _main(argv: list[str]) -> None:
    if len(argv) not in (1, 3) or (len(argv) == 3 and argv[1] != "--device"):
        raise SystemExit("usage: python -m benchmarks._inprocess PROCEDURE [--device ID]")
    device = argv[2] if len(argv) == 3 else "cantilever-1"
    print(json.dumps(measure(argv[0], device)), flush=True)


if __name__ == "__main__":
    _main(sys.argv[1:])
