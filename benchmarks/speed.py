"""Where the scientist waits (issue 19): each figure a ratio measured in the same run.

* :func:`startup`: wall time of ``labgyro --version``, ``--help`` and ``devices`` (a fresh
  interpreter each, best of ``repeats``) against a bare ``python -c pass`` of the same
  interpreter, measured alternately in the same loop; target <= 0.3 s.
* :func:`procedure_speed`: a procedure as the scientist runs it, ``labgyro run NAME --sim``
  in a child process, at its default and at its thesis-faithful settings (:data:`RUNS`):
  lab seconds (the run file's ``duration_s``, the run's own clock) per wall second and per
  CPU second (user + system of the child: the fair figure on a shared machine) of the whole
  command, start-up included; target >= 200x. :func:`start_up_cpu` measures the start-up's
  CPU (the imports of ``labgyro run`` and the simulator, and numba's load of the compiled
  kernels) so that the procedure's own ratio, lab s per (CPU s − start-up CPU s), is given
  beside it. Long records are shortened (the
  rate per lab second is what is measured, not the total); each row says how.
  ``python -m benchmarks.speed [PROCEDURE[:SETTINGS] ...]`` runs single rows and prints them.
* :func:`sim_startup`: the start-up share of a ``labgyro run NAME --sim`` command: the
  child's CPU up to its first simulated step (imports, station, bench) against the whole
  command's, and the heavy modules it had imported by then and at its end (a probe that
  notes the first call of the simulated HF2's stepper); :func:`import_floor_cpu` the CPU of
  importing only the third-party modules such a run needs, measured beside it.
* :func:`in_process_speed`: every row of :data:`IN_PROCESS_RUNS` (each procedure at its
  default and thesis-faithful settings, the 1 h zero-rate, ``characterize``) run in
  process: a child (:data:`_IN_PROCESS_CHILD`) imports the CLI and the simulator, calls
  every compiled kernel once (numba's load, untimed), then times ``labgyro.cli.main`` —
  the start-up left out, as a campaign or a script calling the procedures pays it once —
  lab s per CPU s of the command (``time.process_time`` of the child: the fair figure on a
  shared machine) and per wall s; for ``characterize`` each step's CPU from its
  ``index.json`` (``python -m benchmarks.speed --in-process [PROCEDURE[:SETTINGS] ...]``);
  target >= 200x, streaming (zero-rate) >= 500x. The child's start-up and numba-load CPU
  are returned beside it; :func:`start_up_cpu` measures them alone (the figure the whole
  commands' rows subtract).
* :func:`report_times`: ``labgyro report FILE`` on the run file of every registered
  procedure (:data:`REPORT_RUNS`: written first on the simulated bench; the 3 h zero-rate
  record at full length; a characterize folder in one process), wall and CPU, a fresh
  process each, best of 3; target <= 2 s per run file. The checkout's bytecode is compiled
  first (:func:`compile_bytecode`), as an install and ``.ci/run`` do.
  ``python -m benchmarks.speed report [FILE | PROCEDURE ...] [REPEATS]`` runs those rows.
* :func:`suite_time`: the test suite's wall time as the suite wrote it
  (``tests/conftest.py`` writes :data:`SUITE_FILE` at the end of every session), with the
  number of tests and workers it ran with; target <= 5 min for the whole suite.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "BYTECODE_PACKAGES",
    "IN_PROCESS_RUNS",
    "QUICK_RUNS",
    "REPORT_RUNS",
    "RUNS",
    "SUITE_FILE",
    "ProcedureRun",
    "cold_compile_cpu",
    "compile_bytecode",
    "import_floor_cpu",
    "in_process_median",
    "in_process_note",
    "in_process_speed",
    "procedure_speed",
    "report_run_file",
    "report_text",
    "report_time",
    "report_times",
    "sim_startup",
    "start_up_cpu",
    "startup",
    "steps_text",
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
    ProcedureRun(
        "track",
        "thesis-faithful",
        (*_C1, "--dual", "--duration-s", "60"),
        "60 s record, both modes tracked (PLL 0 and 1)",
    ),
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
        (*_C1, "--agc-3w", "--duration-s", "600"),
        "600 s of the 3 h, 3w with the amplitude PID (AGC)",
    ),
    ProcedureRun("match-modes", "default", _C1),
    ProcedureRun("characterize", "default", _C1, "the whole default sequence on one die"),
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


#: Every row run in process (:func:`in_process_speed`): each procedure at its default and
#: thesis-faithful settings (:data:`RUNS`: track --dual, the circular rate table with 120 s
#: dwells, zero-rate --agc-3w, characterize) and the 1 h zero-rate.
IN_PROCESS_RUNS: tuple[ProcedureRun, ...] = (
    *RUNS,
    ProcedureRun(
        "zero-rate",
        "default",
        (*_C1, "--duration-s", "3600"),
        "1 h of the 3 h (the lock's sweeps amortised as in the full record)",
    ),
)


def _child_figure(code: str, *args: str) -> tuple[dict[str, Any], str, int]:
    """Run ``python -c CODE ARGS`` (the in-process and fixed-cost children) and read the JSON
    of its last stdout line: (the figure, {} if none; the last stderr line or the exit code,
    for an error row; the exit code)."""
    proc = subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True, text=True, timeout=3600.0, check=False, cwd=ROOT,
    )  # fmt: skip
    lines = proc.stdout.strip().splitlines()
    try:
        fig: dict[str, Any] = json.loads(lines[-1]) if lines else {}
    except json.JSONDecodeError:
        fig = {}
    err = proc.stderr.strip().splitlines()
    return fig, (err[-1] if err else f"exit code {proc.returncode}"), proc.returncode


def in_process_speed(run: ProcedureRun, out_dir: Path) -> dict[str, Any]:
    """Run ``labgyro run PROCEDURE --sim ARGS`` in process, in a fresh child that imports
    and warms the compiled kernels first (:data:`_IN_PROCESS_CHILD`); lab s per CPU s
    and per wall s of the command alone.

    Returns ``lab_s``, ``cpu_s``, ``wall_s`` (the command, start-up and numba load
    excluded), ``cpu_ratio``, ``ratio`` (lab / wall), ``status``, ``rc``, ``steps`` (for
    ``characterize``: each step's ``step``, ``lab_time_s``, ``cpu_time_s``,
    ``wall_time_s``), ``start_cpu_s`` (the child's interpreter and imports),
    ``numba_load_cpu_s`` (its warm-up of the kernels) and ``numba_missed`` (kernels the run
    still loaded for other types); ``error`` instead when the child failed or wrote no run
    file.
    """
    # one file per row: two rows of one procedure and settings differ in their arguments
    # (the 600 s and the 1 h zero-rate read the first one's file as their own)
    tag = hashlib.sha256("\0".join(run.args).encode()).hexdigest()[:8]
    out = out_dir / f"inproc-{run.procedure}-{run.settings}-{tag}"
    if run.procedure == "characterize":
        argv = ["characterize", "--sim", *run.args, "--out", str(out), "--quiet"]
    else:
        out = out.with_suffix(".h5")
        argv = ["run", run.procedure, "--sim", *run.args, "--out", str(out), "--quiet"]
    fig, error, rc = _child_figure(_IN_PROCESS_CHILD, str(out), *argv)
    if not fig or not fig.get("lab_s") or fig.get("rc") != 0:
        return {"error": error, "rc": rc}
    fig["cpu_ratio"] = fig["lab_s"] / fig["cpu_s"] if fig["cpu_s"] > 0 else float("nan")
    fig["ratio"] = fig["lab_s"] / fig["wall_s"] if fig["wall_s"] > 0 else float("nan")
    return fig


#: An in-process row whose command took less CPU than this is measured ``SHORT_REPEATS``
#: times (a fresh child each) and reported by its median: a 0.2–0.3 s command's single
#: figure spread by ±20 % between children on a quiet host (ring-down 0.20–0.27 s).
SHORT_CPU_S = 3.0
SHORT_REPEATS = 3


def in_process_median(
    run: ProcedureRun, out_dir: Path, repeats: int = SHORT_REPEATS
) -> dict[str, Any]:
    """:func:`in_process_speed`, and for a short command (under :data:`SHORT_CPU_S` of CPU)
    ``repeats - 1`` more children: the child of the median CPU, with ``cpu_runs_s`` (every
    child's CPU s, sorted). A failed child is returned as it is."""
    first = in_process_speed(run, out_dir)
    if "error" in first or first["cpu_s"] >= SHORT_CPU_S or repeats <= 1:
        return {**first, "cpu_runs_s": [first.get("cpu_s")]} if "error" not in first else first
    figs = [first]
    for i in range(1, repeats):
        again = out_dir / f"repeat-{i}"  # a run file of its own: the first one's is kept
        again.mkdir(exist_ok=True)
        fig = in_process_speed(run, again)
        if "error" in fig:
            return fig
        figs.append(fig)
    figs.sort(key=lambda f: float(f["cpu_s"]))
    return {**figs[len(figs) // 2], "cpu_runs_s": [float(f["cpu_s"]) for f in figs]}


def steps_text(steps: list[dict[str, Any]]) -> str:
    """``characterize``'s steps as ``step lab s / CPU s``, one after the other."""
    parts = []
    for st in steps:
        cpu = st.get("cpu_time_s")
        cpu_text = f"{cpu:.1f} s CPU" if isinstance(cpu, int | float) else "CPU not recorded"
        parts.append(f"{st.get('step')} {float(st.get('lab_time_s') or 0):.0f} s lab / {cpu_text}")
    return "; ".join(parts)


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _wall(
    cmd: list[str], timeout_s: float = 3600.0
) -> tuple[float, subprocess.CompletedProcess[str]]:
    wall, _cpu, proc = _timed(cmd, timeout_s)
    return wall, proc


def _timed(
    cmd: list[str], timeout_s: float = 3600.0
) -> tuple[float, float, subprocess.CompletedProcess[str]]:
    """(wall s, the child's CPU s, the finished process)."""
    cpu0 = _children_cpu_s()
    t0 = time.perf_counter()
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=timeout_s, check=False, cwd=ROOT
    )
    return time.perf_counter() - t0, _children_cpu_s() - cpu0, proc


#: The start-up of the in-process rows' child and of :func:`start_up_cpu`'s: what a ``--sim``
#: command imports before it runs anything, then every compiled kernel called once with
#: tiny arguments (:func:`sim_backend.warm_kernels`: numba's target and the kernels' cached
#: machine code loaded). ``start_cpu`` is the CPU so far (interpreter and imports),
#: ``numba_cpu`` the warm-up's. The registry is lazy (a protocol's module is imported at its
#: spec's first use): ``registered_procedures()`` imports every protocol module here, with
#: the rest of the start-up, so that a timed command does not pay its module's import
#: (~0.09 s for all ten), as a campaign or a script calling the procedures pays it once.
#: pyvisa and its pure-Python backend (the simulated analyzer's session, ~0.07 s) are imported
#: here for the same reason: once per process, like zhinst.toolkit, not per spectrum run
#: (engineer spectrum3 measured them; the whole-command rows keep them).
_START_UP_CODE = """
import json, time
import h5py, scipy.optimize, zhinst.toolkit, pyvisa, pyvisa_py
import labgyro.cli, labgyro.run, labgyro.station, procedures, sim_backend
procedures.registered_procedures()
start_cpu = time.process_time()
numba_cpu = sum(sim_backend.warm_kernels().values())
"""
#: Child of :func:`start_up_cpu`: the start-up alone, nothing run.
_START_UP_CHILD = _START_UP_CODE + (
    "print(json.dumps({'imports_cpu_s': start_cpu, 'numba_load_cpu_s': numba_cpu}))"
)
#: Child of :func:`in_process_speed`: after the start-up, ``labgyro.cli.main(ARGV)`` timed
#: with ``time.process_time`` (user + system) and the wall clock — the command as typed:
#: its simulated station and bench, the run, its analysis, its JSON (to a buffer) — then
#: the kernels' signatures compared with the warm-up's (a kernel the run still loaded for
#: other types is named in ``numba_missed``: its load is inside the run's CPU).
_IN_PROCESS_CHILD = (
    _START_UP_CODE
    + """
import contextlib, io, sys
from pathlib import Path
from labgyro.cli import main
from labgyro.run import read_run
out, argv = Path(sys.argv[1]), sys.argv[2:]
before = sim_backend.kernel_signatures()
c0, w0 = time.process_time(), time.perf_counter()
with contextlib.redirect_stdout(io.StringIO()):
    rc = main(argv)
cpu, wall = time.process_time() - c0, time.perf_counter() - w0
after = sim_backend.kernel_signatures()
files = sorted(out.glob("*.h5")) if out.is_dir() else ([out] if out.exists() else [])
runs = [read_run(f) for f in files]
steps = []
if (out / "index.json").is_file():
    index = json.loads((out / "index.json").read_text())
    for rec in index.get("steps", []):
        steps.append({k: rec.get(k) for k in ("step", "lab_time_s", "cpu_time_s", "wall_time_s")})
print(json.dumps({"rc": rc, "cpu_s": cpu, "wall_s": wall,
                  "lab_s": sum(float(r.duration_s or 0.0) for r in runs),
                  "status": "/".join(sorted({r.status for r in runs})), "steps": steps,
                  "start_cpu_s": start_cpu, "numba_load_cpu_s": numba_cpu,
                  "numba_missed": sorted(k for k, n in after.items() if n > before.get(k, 0))}))
"""
)


#: Child of :func:`fixed_cost`: after the start-up, ``labgyro.cli.main(ARGV)`` with public
#: callables wrapped to count their CPU, each exclusive of the wrapped calls inside it (a
#: stack per thread: the simulated analyzer's server thread steps the HF2 too).
_FIXED_COST_CHILD = (
    _START_UP_CODE
    + """
import contextlib, io, sys, threading
from pathlib import Path
import labgyro.run
from labgyro.cli import main
parts = dict.fromkeys(("station", "run_open", "results", "run_close", "truth", "simulation"), 0.0)
local = threading.local()
def wrap(owner, attr, part):
    inner = getattr(owner, attr)
    def timed(*a, **k):
        stack = local.__dict__.setdefault("stack", [])
        stack.append(0.0)
        c0 = time.process_time()
        try:
            return inner(*a, **k)
        finally:
            spent = time.process_time() - c0
            nested = stack.pop()
            parts[part] += spent - nested
            if stack:
                stack[-1] += spent
    setattr(owner, attr, timed)
wrap(sim_backend, "simulated_station", "station")
wrap(labgyro.run.Run, "__enter__", "run_open")
wrap(labgyro.run.Run, "write_results", "results")
wrap(labgyro.run.Run, "__exit__", "run_close")
wrap(sim_backend.TruthRecorder, "__call__", "truth")
wrap(sim_backend.SimHF2LI, "advance", "simulation")
wrap(sim_backend.SimHF2LI, "run_advance_hooks", "simulation")
c0 = time.process_time()
with contextlib.redirect_stdout(io.StringIO()):
    rc = main(sys.argv[1:])
cpu = time.process_time() - c0
lab = labgyro.run.read_run(Path(sys.argv[sys.argv.index("--out") + 1])).duration_s
print(json.dumps({"rc": rc, "cpu_s": cpu, "lab_s": lab, "parts": parts}))
"""
)


def fixed_cost(run: ProcedureRun, out_dir: Path) -> dict[str, Any]:
    """What a run pays besides simulating, in parts (issue 19, a run's fixed cost).

    A child starts as the in-process rows' (:func:`in_process_speed`: imports, numba's
    kernels loaded) and runs ``labgyro.cli.main`` once with these public callables timed,
    each exclusive of the others inside it: ``station`` (``sim_backend.simulated_station``:
    the bench, the toolkit session, the station), ``run_open`` (``Run.__enter__``: the file,
    its metadata and the station's snapshot), ``results`` and ``run_close`` (``Run``'s
    ``write_results`` and ``__exit__``), ``truth`` (the simulator's truth recorder, a run
    subscriber), ``simulation`` (``SimHF2LI.advance`` and ``run_advance_hooks``: the physics
    and the simulated modules' points, which the sweeper runs from its own calls through
    the hooks, in batches, outside any advance). ``other`` is the rest
    of the command's CPU: the parser, the procedure's own code, the drivers and the toolkit,
    the fits, the JSON. Returns ``cpu_s``, ``lab_s``, ``parts`` (with ``other``) and
    ``fixed_s`` (everything but ``simulation``), or ``error``.
    """
    out = out_dir / f"fixed-{run.procedure}-{run.settings}.h5"
    argv = ["run", run.procedure, "--sim", *run.args, "--out", str(out), "--quiet"]
    fig, error, _rc = _child_figure(_FIXED_COST_CHILD, *argv)
    if not fig or fig.get("rc") != 0:
        return {"error": error}
    parts = fig["parts"]
    parts["other"] = fig["cpu_s"] - sum(parts.values())
    fig["fixed_s"] = fig["cpu_s"] - parts["simulation"]
    return fig


#: The short runs whose fixed cost :func:`fixed_cost` splits (the default settings).
FIXED_COST_RUNS = tuple(r for r in RUNS if r.procedure in ("sweep", "ringdown", "spectrum"))


def fixed_cost_text(fig: dict[str, Any]) -> str:
    """``fixed_cost``'s parts as ``name s``, largest first."""
    parts = sorted(fig["parts"].items(), key=lambda kv: -kv[1])
    return ", ".join(f"{k.replace('_', ' ')} {v:.3f} s" for k, v in parts)


def start_up_cpu(repeats: int = 3) -> dict[str, float]:
    """Least CPU s of the start-up of a ``labgyro run --sim`` process, in parts.

    A child imports what such a command imports before it runs anything (the CLI, the
    procedures, the simulator, zhinst-toolkit, h5py, scipy.optimize) and calls every
    compiled kernel once (:func:`sim_backend.warm_kernels`), as the in-process rows' child
    does.

    Returns
    -------
    dict
        ``imports_cpu_s`` (the interpreter and the imports), ``numba_load_cpu_s`` (numba's
        target and the kernels' cached code loaded), ``total_cpu_s`` (their sum), each the
        least of ``repeats`` children.
    """
    got = []
    for _ in range(repeats):
        proc = subprocess.run(
            [sys.executable, "-c", _START_UP_CHILD],
            capture_output=True, text=True, timeout=600, check=True, cwd=ROOT,
        )  # fmt: skip
        got.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    imports = min(g["imports_cpu_s"] for g in got)
    numba = min(g["numba_load_cpu_s"] for g in got)
    return {"imports_cpu_s": imports, "numba_load_cpu_s": numba, "total_cpu_s": imports + numba}


#: Child of :func:`cold_compile_cpu`: every kernel compiled into an empty numba cache.
_COLD_COMPILE_CHILD = """
import json, time
import sim_backend
c0 = time.process_time()
per_kernel = sim_backend.warm_kernels()
print(json.dumps({"total_cpu_s": time.process_time() - c0, "per_kernel": per_kernel}))
"""


def cold_compile_cpu() -> dict[str, Any]:
    """CPU s of compiling every simulator kernel on an empty numba cache: what a fresh
    checkout's first ``--sim`` command pays once (``cache=True`` keeps the machine code for
    every later process). A child with ``NUMBA_CACHE_DIR`` set to a new temporary folder.

    Returns
    -------
    dict
        ``total_cpu_s`` and ``per_kernel`` (kernel name -> CPU s of its first call).
    """
    with tempfile.TemporaryDirectory() as cache:
        proc = subprocess.run(
            [sys.executable, "-c", _COLD_COMPILE_CHILD],
            capture_output=True, text=True, timeout=900, check=True, cwd=ROOT,
            env={**os.environ, "NUMBA_CACHE_DIR": cache},
        )  # fmt: skip
    got: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return got


#: Top-level modules a simulated run must not import unless it uses them (report, Dask ...).
HEAVY_UNUSED = (
    "scipy.signal",
    "scipy.stats",
    "matplotlib",
    "pandas",
    "pyarrow",
    "dask",
    "distributed",
    "bokeh",
    "xarray",
)

#: Child of :func:`sim_startup`: ``main(argv)`` with the simulated HF2's stepper wrapped so
#: that its first call notes the CPU so far; one JSON line on stdout at exit.
_FIRST_STEP_PROBE = """
import atexit, contextlib, io, json, resource, sys
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
heavy = sys.argv.pop(1).split(",")
for name in sys.argv.pop(1).split(","):  # the third-party modules a run needs, first
    __import__(name)
seen = {"third_party_cpu_s": cpu()}
def loaded():
    return sorted(m for m in heavy if m in sys.modules)
def report():
    seen.update(end_cpu_s=cpu(), imported_at_end=loaded())
    sys.__stdout__.write(json.dumps(seen) + chr(10))
atexit.register(report)
from sim_backend import SimHF2LI
step = SimHF2LI._advance_to
def first(self, *a, **k):
    if "first_step_cpu_s" not in seen:
        seen.update(first_step_cpu_s=cpu(), imported_at_first_step=loaded(),
                    modules_at_first_step=len(sys.modules))
    return step(self, *a, **k)
SimHF2LI._advance_to = first
from labgyro.cli import main
seen["before_main_cpu_s"] = cpu()
with contextlib.redirect_stdout(io.StringIO()):
    rc = main(sys.argv[1:])
seen["rc"] = rc
sys.exit(rc)
"""


def sim_startup(
    args: tuple[str, ...] = ("sweep", "--device", "cantilever-1"), *, out_dir: Path
) -> dict[str, Any]:
    """The start-up share of ``labgyro run ARGS --sim`` (one child process).

    Returns ``first_step_cpu_s`` (the child's CPU, user + system, when the simulated HF2
    first steps: imports, station and bench built), ``end_cpu_s`` (the whole command),
    ``share`` (their ratio), ``imported_at_first_step`` and ``imported_at_end`` (which of
    :data:`HEAVY_UNUSED` it had imported), ``modules_at_first_step``, ``rc`` and ``command``;
    the parts of the first figure: ``third_party_cpu_s`` (the child imports
    :data:`NEEDED_THIRD_PARTY` first: the interpreter and those modules),
    ``before_main_cpu_s`` (then the simulator and the CLI's package) — the rest, to the first
    step, is ``labgyro.cli.main``'s: the run command's and the procedures' modules, the
    station and bench built, the run's file opened and its preparation.
    """
    out = out_dir / f"startup-{args[0]}.h5"
    argv = ["run", args[0], "--sim", *args[1:], "--out", str(out), "--overwrite", "--quiet"]
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            _FIRST_STEP_PROBE,
            ",".join(HEAVY_UNUSED),
            ",".join(NEEDED_THIRD_PARTY),
            *argv,
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=ROOT,
    )
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        err = proc.stderr.strip().splitlines()
        raise RuntimeError(f"labgyro {' '.join(argv)}: {err[-1] if err else proc.returncode}")
    got: dict[str, Any] = json.loads(lines[-1])
    got["share"] = got["first_step_cpu_s"] / got["end_cpu_s"]
    got["command"] = "labgyro " + " ".join(argv[:3] + list(args[1:]))
    return got


#: The third-party modules a simulated run needs before its first step (the HF2 is a
#: zhinst-toolkit session, the stepper numba, the bench's flicker basis scipy.optimize).
NEEDED_THIRD_PARTY = ("numpy", "h5py", "pydantic", "yaml", "zhinst.toolkit", "numba",
                      "scipy.optimize")  # fmt: skip


def import_floor_cpu(repeats: int = 3) -> float:
    """Least CPU s of a child that imports only :data:`NEEDED_THIRD_PARTY`: the part of a
    simulated run's start-up that this project's import structure cannot remove."""
    code = "import " + ", ".join(NEEDED_THIRD_PARTY)
    return min(_timed([sys.executable, "-c", code])[1] for _ in range(repeats))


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

    Returns ``lab_s`` (the run file's duration, lab clock; for ``characterize`` the sum over
    its run files), ``wall_s`` and ``cpu_s`` (the whole command), ``ratio`` (lab / wall),
    ``cpu_ratio`` (lab / CPU), ``status``, ``rc`` and ``file`` (a run file); ``error``
    instead when the command failed or wrote no run file.
    """
    from labgyro.run import read_run

    out = out_dir / f"{run.procedure}-{run.settings}.h5"
    if run.procedure == "characterize":
        out = out_dir / f"{run.procedure}-{run.settings}"
        cmd = _labgyro("characterize", "--sim", *run.args, "--out", str(out), "--quiet")
    else:
        cmd = _labgyro("run", run.procedure, "--sim", *run.args, "--out", str(out), "--quiet")
    wall, cpu, proc = _timed(cmd)
    files = sorted(out.glob("*.h5")) if out.is_dir() else ([out] if out.exists() else [])
    if not files:
        err = proc.stderr.strip().splitlines()
        return {"error": err[-1] if err else f"exit code {proc.returncode}", "rc": proc.returncode}
    runs = [read_run(f) for f in files]
    lab = sum(float(rf.duration_s or 0.0) for rf in runs)
    statuses = sorted({rf.status for rf in runs})
    return {
        "lab_s": lab,
        "wall_s": wall,
        "cpu_s": cpu,
        "ratio": lab / wall,
        "cpu_ratio": lab / cpu if cpu > 0 else float("nan"),
        "status": "/".join(statuses),
        "rc": proc.returncode,
        "file": files[0],
    }


#: The run files the report rows report on: one of every registered procedure on the
#: simulated bench (short settings where the report's cost does not depend on them: it is
#: per plot drawn and per row read, not per lab second), the 3 h zero-rate record at full
#: length (19.4 M rows, 672 MB: read in windows) and a characterize folder (one process
#: for the folder, ``labgyro report DIR``).
REPORT_RUNS: tuple[ProcedureRun, ...] = (
    ProcedureRun("sweep", "default", _C1),
    ProcedureRun("three-omega", "default", _C1),
    ProcedureRun("softening", "default", _C1),
    ProcedureRun("ringdown", "default", _C1),
    ProcedureRun("track", "default", (*_C1, "--duration-s", "60"), "60 s record"),
    ProcedureRun("spectrum", "default", _C1),
    ProcedureRun("match-modes", "default", _C1),
    ProcedureRun("rate-table", "default", _C1),
    ProcedureRun("thermal", "default", (*_C1, "--device", "crab-leg-2"), "two dies"),
    ProcedureRun("zero-rate", "default", _C1, "the default 3 h record, 19.4 M rows"),
    ProcedureRun(
        "characterize",
        "default",
        (*_C1, "--zero-rate-s", "300", "--rate-dwell-s", "5", "--thermal-temps", "22", "60",
         "100"),
        "the folder (7 run files) in one process; 300 s zero-rate, 5 s dwells, 3 plateaus",
    ),
)  # fmt: skip


#: The checkout's packages whose bytecode :func:`compile_bytecode` writes.
BYTECODE_PACKAGES = ("labgyro", "procedures", "sim_backend", "drivers", "benchmarks")


def compile_bytecode(root: Path = ROOT) -> int:
    """Compile the checkout's modules into ``__pycache__`` (what ``pip install`` and
    ``.ci/run`` do); the number of packages whose compilation failed.

    With ``PYTHONDONTWRITEBYTECODE`` set (as on these machines) a module edited after its
    last compiled copy is compiled again, in memory, by every process that imports it: a
    fresh ``labgyro report`` process paid ~0.35 s of CPU for it (40 stale modules in a
    checkout after a day of merges), a figure of the checkout's history, not of the report.
    """
    import compileall

    return sum(
        not compileall.compile_dir(str(root / pkg), quiet=2)
        for pkg in BYTECODE_PACKAGES
        if (root / pkg).is_dir()
    )


def report_time(run_file: Path, repeats: int = 2) -> dict[str, Any]:
    """Best-of-``repeats`` wall and CPU time (user + system: the fair figure on a shared
    machine) of ``labgyro report FILE`` (or of a folder: every run file in one process and
    its index), a fresh process each.

    Returns ``wall_s``, ``cpu_s``, ``rc`` (of the last repeat), ``file`` (its name),
    ``plots`` (PNG files written), ``reports`` (pages: 1, or a folder's run files) and
    ``size_mb`` (the run file, or the folder's run files).
    """
    best = best_cpu = float("inf")
    rc = plots = pages = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            out = Path(tmp) / f"r{i}"
            wall, cpu, proc = _timed(_labgyro("report", str(run_file), "--out", str(out)))
            best, best_cpu, rc = min(best, wall), min(best_cpu, cpu), proc.returncode
            plots = len(list(out.rglob("*.png")))
            pages = len([p for p in out.rglob("*.html") if p.name != "index.html"])
    files = sorted(run_file.rglob("*.h5")) if run_file.is_dir() else [run_file]
    size = sum(f.stat().st_size for f in files) / 1e6
    return {
        "wall_s": best,
        "cpu_s": best_cpu,
        "rc": rc,
        "file": run_file.name,
        "plots": plots,
        "reports": pages,
        "size_mb": size,
    }


def report_run_file(run: ProcedureRun, out_dir: Path) -> Path | str:
    """Write the run file (a folder for ``characterize``) of one :data:`REPORT_RUNS` row
    on the simulated bench; its path, or why it could not be written."""
    out = out_dir / f"report-{run.procedure}"
    if run.procedure == "characterize":
        cmd = _labgyro("characterize", "--sim", *run.args, "--out", str(out), "--quiet")
    else:
        out = out.with_suffix(".h5")
        cmd = _labgyro("run", run.procedure, "--sim", *run.args, "--out", str(out), "--quiet")
    _, _, proc = _timed(cmd)
    if not out.exists() or (out.is_dir() and not any(out.glob("*.h5"))):
        err = proc.stderr.strip().splitlines()
        return err[-1] if err else f"exit code {proc.returncode}"
    return out


def report_times(
    out_dir: Path, runs: tuple[ProcedureRun, ...] = REPORT_RUNS, repeats: int = 3
) -> list[dict[str, Any]]:
    """:func:`report_time` of the run file of every row of ``runs`` (written first, by
    :func:`report_run_file`); each dict adds ``procedure`` and ``note``, or has ``error``.
    The checkout's bytecode is compiled first (:func:`compile_bytecode`)."""
    compile_bytecode()
    out: list[dict[str, Any]] = []
    for run in runs:
        made = report_run_file(run, out_dir)
        row: dict[str, Any] = {"procedure": run.procedure, "note": run.note}
        if isinstance(made, str):
            out.append({**row, "error": made})
            continue
        out.append({**row, **report_time(made, repeats)})
    return out


def report_text(r: dict[str, Any], repeats: int = 3) -> str:
    """One line of a report row: what was reported, wall and CPU s, plots, size, exit code."""
    if "error" in r:
        return f"{r['procedure']}: error {r['error']}"
    what = f"a folder of {r['reports']} run files" if r["reports"] > 1 else "one run file"
    note = f"; {r['note']}" if r.get("note") else ""
    return (
        f"labgyro report of {what} ({r['file']}, fresh process, best of {repeats}{note}): "
        f"{r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU, {r['plots']} plots, "
        f"{r['size_mb']:.1f} MB, exit {r['rc']}"
    )


def _report_row(argv: list[str]) -> None:
    """``report [FILE | PROCEDURE ...] [REPEATS]``: the report rows alone. A FILE (or
    folder) is reported as it is; PROCEDURE names select rows of :data:`REPORT_RUNS`
    (all of them without one), whose run files are written first."""
    repeats = int(argv[-1]) if argv and argv[-1].isdigit() else 3
    names = [a for a in argv if not a.isdigit()]
    if names and Path(names[0]).exists():
        compile_bytecode()
        print(report_text(report_time(Path(names[0]), repeats), repeats), flush=True)
        return
    runs = tuple(r for r in REPORT_RUNS if not names or r.procedure in names)
    with tempfile.TemporaryDirectory() as tmp:
        for run in runs:
            (r,) = report_times(Path(tmp), (run,), repeats)
            print(report_text(r, repeats), flush=True)


def suite_time(path: Path = SUITE_FILE) -> dict[str, Any] | None:
    """The last test session's figures as the suite wrote them, or None (never run here)."""
    if not path.exists():
        return None
    data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return data


def _selected(table: tuple[ProcedureRun, ...], argv: list[str]) -> list[ProcedureRun]:
    """The rows of ``table`` named ``PROCEDURE[:SETTINGS]`` in ``argv`` (all without names)."""
    wanted = [a.split(":") for a in argv]
    return [
        r
        for r in table
        if not wanted or any(w[0] == r.procedure and w[1:] in ([], [r.settings]) for w in wanted)
    ]


def in_process_note(fig: dict[str, Any]) -> str:
    """What an in-process figure leaves out, with its own numbers: the child's start-up
    (interpreter and imports) and numba's load of the kernels (called once, untimed), and
    the kernels the run still loaded for argument types the warm-up did not give."""
    text = (
        f"labgyro.cli.main timed in a child after its start-up ({fig['start_cpu_s']:.2f} s "
        f"CPU: interpreter, imports) and numba's load of the compiled kernels "
        f"({fig['numba_load_cpu_s']:.2f} s CPU: every kernel called once, untimed), both "
        "excluded; the CLI's simulated station and bench, the run, its analysis and JSON "
        "included"
    )
    if fig.get("numba_missed"):
        text += (
            "; WARNING: the run still loaded kernels the warm-up did not give its types "
            f"({', '.join(fig['numba_missed'])}): their load is inside the run's CPU"
        )
    return text


def _main_in_process(argv: list[str]) -> None:
    """Print each :data:`IN_PROCESS_RUNS` row named in ``argv`` as one line."""
    with tempfile.TemporaryDirectory() as tmp:
        for r in _selected(IN_PROCESS_RUNS, argv):
            f = in_process_speed(r, Path(tmp))
            if "error" in f:
                print(f"{r.procedure} ({r.settings}): error {f['error']}", flush=True)
                continue
            steps = f" [{steps_text(f['steps'])}]" if f.get("steps") else ""
            print(
                f"{r.procedure} ({r.settings}; {r.note or 'full run'}; in process): "
                f"{f['lab_s']:.0f} s lab, {f['cpu_s']:.2f} s CPU, {f['wall_s']:.1f} s wall -> "
                f"{f['cpu_ratio']:.1f}x CPU, {f['ratio']:.1f}x wall; status {f['status']}"
                f"{steps}; {in_process_note(f)}",
                flush=True,
            )


def _main(argv: list[str]) -> None:
    """Run the rows named ``PROCEDURE[:SETTINGS]`` (all of :data:`RUNS` without names) and
    print each as one line: lab s, wall s, CPU s, the ratios, the procedure's own ratio.
    With ``--in-process`` first, the rows of :data:`IN_PROCESS_RUNS` in process; with
    ``--fixed-cost`` first, :data:`FIXED_COST_RUNS` split by :func:`fixed_cost`;
    ``report [FILE | PROCEDURE ...] [REPEATS]`` runs the report rows (:func:`_report_row`)."""
    if argv[:1] == ["report"]:
        _report_row(argv[1:])
        return
    if argv[:1] == ["--in-process"]:
        _main_in_process(argv[1:])
        return
    if argv[:1] == ["--fixed-cost"]:
        with tempfile.TemporaryDirectory() as tmp:
            for r in _selected(FIXED_COST_RUNS, argv[1:]):
                f = fixed_cost(r, Path(tmp))
                if "error" in f:
                    print(f"{r.procedure}: error {f['error']}", flush=True)
                    continue
                print(
                    f"{r.procedure} ({r.settings}): {f['lab_s']:.0f} s lab, {f['cpu_s']:.3f} s "
                    f"CPU, of which {f['fixed_s']:.3f} s not simulating: {fixed_cost_text(f)}",
                    flush=True,
                )
        return
    rows = _selected(RUNS, argv)
    su = start_up_cpu()
    base = su["total_cpu_s"]
    print(
        f"start-up of labgyro run --sim: {base:.2f} s CPU (imports {su['imports_cpu_s']:.2f} s, "
        f"numba's load of the kernels {su['numba_load_cpu_s']:.2f} s)",
        flush=True,
    )
    with tempfile.TemporaryDirectory() as tmp:
        for r in rows:
            f = procedure_speed(r, Path(tmp))
            if "error" in f:
                print(f"{r.procedure} ({r.settings}): error {f['error']}", flush=True)
                continue
            own = f["lab_s"] / max(f["cpu_s"] - base, 1e-9)
            print(
                f"{r.procedure} ({r.settings}; {r.note or 'full run'}): {f['lab_s']:.0f} s lab, "
                f"{f['wall_s']:.1f} s wall, {f['cpu_s']:.2f} s CPU -> {f['ratio']:.1f}x wall, "
                f"{f['cpu_ratio']:.1f}x CPU, {own:.1f}x CPU without start-up; "
                f"status {f['status']}, exit {f['rc']}",
                flush=True,
            )


if __name__ == "__main__":
    _main(sys.argv[1:])
