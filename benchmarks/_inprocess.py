"""One ``labgyro run PROCEDURE --sim ...`` command in this process, its procedure timed alone.

``python -m benchmarks._inprocess PROCEDURE ARGS...`` runs the command as the CLI does
(:func:`labgyro.cli.main`: parser, simulated station, the run, its JSON) with the registered
procedure's ``run`` wrapped so that the CPU time (``time.process_time``, user + system of this
process) and the wall time of that call alone are measured: the procedure's own cost,
without the interpreter's start-up, the imports and the JSON printed after it (the simulated
bench is built before the call, the station closed after it). It prints one JSON line:
``lab_s`` (the run file's duration, the run's own clock), ``cpu_s``, ``wall_s``, ``rc``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import sys
import tempfile
import time
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any

__all__ = ["measure"]


def measure(procedure: str, args: list[str]) -> dict[str, Any]:
    """Run ``labgyro run procedure --sim *args`` here; the procedure call's CPU and wall s.

    Parameters
    ----------
    procedure : str
        A registered procedure (not ``characterize``: it is a command, not a procedure).
    args : list of str
        Options after ``--sim``.

    Returns
    -------
    dict
        ``lab_s``, ``cpu_s``, ``wall_s``, ``rc``; ``error`` instead when no run file was
        written.
    """
    from labgyro.cli import main
    from labgyro.run import read_run
    from procedures import get_procedure, register_procedure, unregister_procedure

    spec = get_procedure(procedure)
    spent: dict[str, float] = {}

    def timed(*a: Any, **kw: Any) -> Any:
        c0, w0 = time.process_time(), time.perf_counter()
        try:
            return spec.run(*a, **kw)
        finally:
            spent["cpu_s"] = time.process_time() - c0
            spent["wall_s"] = time.perf_counter() - w0

    unregister_procedure(procedure)
    register_procedure(dataclasses.replace(spec, run=timed))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run.h5"
            with redirect_stdout(io.StringIO()):
                rc = main(["run", procedure, "--sim", *args, "--out", str(out), "--quiet"])
            if not out.exists() or "cpu_s" not in spent:
                return {"error": f"no run file (exit code {rc})", "rc": rc}
            lab = float(read_run(out).duration_s or 0.0)
    finally:
        unregister_procedure(procedure)
        register_procedure(spec)
    return {"lab_s": lab, "cpu_s": spent["cpu_s"], "wall_s": spent["wall_s"], "rc": rc}


if __name__ == "__main__":
    print(json.dumps(measure(sys.argv[1], sys.argv[2:])), flush=True)
