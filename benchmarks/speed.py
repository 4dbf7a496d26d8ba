"""Where the scientist waits (issue 19): each figure a ratio measured in the same run.

* :func:`startup`: wall time of ``labgyro --version``, ``--help`` and ``devices`` (a fresh
  interpreter each, best of ``repeats``) against a bare ``python -c pass`` of the same
  interpreter, measured alternately in the same loop; target <= 0.3 s.
* :func:`procedure_speed`: a procedure as the scientist runs it, ``labgyro run NAME --sim``
  in a child process, at its default and at its thesis-faithful settings (:data:`RUNS`):
  lab seconds (the run file's ``duration_s``, the run's own clock) per wall second of the
  whole command (start-up included); target >= 200x. Long records are shortened (the rate
  per lab second is what is measured, not the total); each row says how.
* :func:`report_time`: ``labgyro report FILE`` on one of those run files; target <= 2 s.
* :func:`suite_time`: the test suite's wall time as the suite wrote it
  (``tests/conftest.py`` writes :data:`SUITE_FILE` at the end of every session), with the
  number of tests and workers it ran with; target <= 5 min for the whole suite.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "QUICK_RUNS",
    "RUNS",
    "SUITE_FILE",
    "ProcedureRun",
    "procedure_speed",
    "report_time",
    "startup",
    "suite_time",
]

ROOT = Path(__file__).resolve().parent.parent
#: Where the test suite writes its wall time (``tests/conftest.py``); git-ignored.
SUITE_FILE = ROOT / ".suite-time.json"


@dataclass(frozen=True)
class ProcedureRun:
    """One ``labgyro run`` command of the speed table.

    Attributes
    ----------
    procedure : str
        Registered procedure name.
    settings : str
        ``"default"`` or ``"thesis-faithful"``.
    args : tuple of str
        Options after ``--sim`` (device and settings).
    note : str
        How the run differs from the full one (shortened records, fewer rates).
    """

    procedure: str
    settings: str
    args: tuple[str, ...]
    note: str = ""


_C1 = ("--device", "cantilever-1")
_RT_FAITHFUL = ("--mismatch-hz", "0", "--drive", "circular")
#: Every procedure at its default settings and, where the thesis needs other settings, at
#: those (issue 19): the full figures.
RUNS: tuple[ProcedureRun, ...] = (
    ProcedureRun("sweep", "default", _C1),
    ProcedureRun("three-omega", "default", _C1),
    ProcedureRun("softening", "default", _C1),
    ProcedureRun("ringdown", "default", _C1),
    ProcedureRun("track", "default", (*_C1, "--duration-s", "60"), "60 s record"),
    ProcedureRun("spectrum", "default", _C1),
    ProcedureRun("rate-table", "default", _C1),
    ProcedureRun(
        "rate-table",
        "thesis-faithful",
        (*_C1, *_RT_FAITHFUL, "--dwell-s", "120", "--rates", "0", "1500", "0", "-1500", "0"),
        "5 of the cycle's steps, 120 s dwells",
    ),
    ProcedureRun("thermal", "default", (*_C1, "--device", "crab-leg-2")),
    ProcedureRun("zero-rate", "default", (*_C1, "--duration-s", "600"), "600 s of the 3 h"),
    ProcedureRun(
        "zero-rate",
        "thesis-faithful",
        (*_C1, "--agc-3w", "--duration-s", "120"),
        "120 s of the 3 h, 3w with the amplitude PID (AGC)",
    ),
    ProcedureRun("match-modes", "default", _C1),
)
#: ``--quick``: the slowest paths only, shortened further (minutes on a loaded machine).
QUICK_RUNS: tuple[ProcedureRun, ...] = (
    ProcedureRun("sweep", "default", _C1),
    ProcedureRun(
        "rate-table",
        "thesis-faithful",
        (*_C1, *_RT_FAITHFUL, "--dwell-s", "10", "--rates", "0", "1500", "0", "-1500", "0"),
        "5 steps, 10 s dwells (the full row: 120 s)",
    ),
    ProcedureRun("zero-rate", "default", (*_C1, "--duration-s", "300"), "300 s of the 3 h"),
    ProcedureRun(
        "zero-rate",
        "thesis-faithful",
        (*_C1, "--agc-3w", "--duration-s", "60"),
        "60 s of the 3 h, 3w with the amplitude PID (AGC)",
    ),
)


def _wall(
    cmd: list[str], timeout_s: float = 3600.0
) -> tuple[float, subprocess.CompletedProcess[str]]:
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=timeout_s, check=False, cwd=ROOT
    )
    return time.perf_counter() - t0, proc


def _labgyro(*args: str) -> list[str]:
    return [sys.executable, "-m", "labgyro.cli", *args]


def startup(repeats: int = 5) -> list[dict[str, Any]]:
    """Best-of-``repeats`` wall time of each start-up command and of a bare interpreter.

    Returns one dict per command: ``command``, ``wall_s``, ``bare_s`` (``python -c pass``,
    measured alternately in the same loop), ``ratio`` (wall / bare), ``rc``.
    """
    commands = (["--version"], ["--help"], ["devices"])
    best = {c[0]: float("inf") for c in commands}
    bare = float("inf")
    rcs: dict[str, int] = {}
    for _ in range(repeats):
        bare = min(bare, _wall([sys.executable, "-c", "pass"])[0])
        for cmd in commands:
            wall, proc = _wall(_labgyro(*cmd))
            best[cmd[0]] = min(best[cmd[0]], wall)
            rcs[cmd[0]] = proc.returncode
    return [
        {"command": f"labgyro {c}", "wall_s": w, "bare_s": bare, "ratio": w / bare, "rc": rcs[c]}
        for c, w in best.items()
    ]


def procedure_speed(run: ProcedureRun, out_dir: Path) -> dict[str, Any]:
    """Run ``labgyro run PROCEDURE --sim ARGS`` in a child; lab s per wall s.

    Returns ``lab_s`` (the run file's duration, lab clock), ``wall_s`` (the whole command),
    ``ratio``, ``status``, ``rc`` and ``file`` (the run file); ``error`` instead when the
    command failed or wrote no run file.
    """
    from labgyro.run import read_run

    out = out_dir / f"{run.procedure}-{run.settings}.h5"
    wall, proc = _wall(
        _labgyro("run", run.procedure, "--sim", *run.args, "--out", str(out), "--quiet")
    )
    if not out.exists():
        err = proc.stderr.strip().splitlines()
        return {"error": err[-1] if err else f"exit code {proc.returncode}", "rc": proc.returncode}
    rf = read_run(out)
    lab = float(rf.duration_s or 0.0)
    return {
        "lab_s": lab,
        "wall_s": wall,
        "ratio": lab / wall,
        "status": rf.status,
        "rc": proc.returncode,
        "file": out,
    }


def report_time(run_file: Path, repeats: int = 2) -> dict[str, Any]:
    """Best-of-``repeats`` wall time of ``labgyro report FILE`` (a fresh process each)."""
    best = float("inf")
    rc = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            wall, proc = _wall(_labgyro("report", str(run_file), "--out", f"{tmp}/r{i}"))
            best, rc = min(best, wall), proc.returncode
    return {"wall_s": best, "rc": rc, "file": run_file.name}


def suite_time(path: Path = SUITE_FILE) -> dict[str, Any] | None:
    """The last test session's figures as the suite wrote them, or None (never run here)."""
    if not path.exists():
        return None
    data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return data
