"""Session hooks of the whole test suite.

At the end of a session that ran the whole suite (``python -m pytest -q``: no file, ``-k`` or
``-m`` selection), the controller (not an xdist worker) writes the suite's wall time, test
counts and worker count to ``.suite-time.json`` at the repository root (git-ignored), where
``python -m benchmarks`` reads it (:func:`benchmarks.speed.suite_time`).

OpenBLAS runs one thread per test process unless the environment says otherwise
(``OPENBLAS_NUM_THREADS``, set here before numpy is imported, inherited by the xdist workers
and by every process a test starts): the suite already runs one worker per CPU, and each
worker's BLAS threads (one per CPU by default) only oversubscribe the cores. Measured, A/B
twice at a load of ~9 on 2 cores: the fit-heavy analysis files (Allan, rate-table analysis,
resonance fits) 22.0/22.4 s -> 19.7/19.6 s of CPU; the simulator's files unchanged within
their noise.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import time
from pathlib import Path

import pytest

# before numpy is imported (pytest and its plugins do not import it): see the module's notes
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: Where the suite's time is written (beside pyproject.toml).
SUITE_FILE = Path(__file__).resolve().parent.parent / ".suite-time.json"
_START: list[float] = []


def _whole_suite(config: pytest.Config) -> bool:
    """True when the session selects every test of ``testpaths``."""
    args = [a for a in config.args if not a.startswith("-")]
    roots = {str(config.rootpath / p) for p in config.getini("testpaths")} | {str(config.rootpath)}
    same = all(str((config.invocation_params.dir / a).resolve()) in roots for a in args)
    return same and not config.getoption("keyword") and not config.getoption("markexpr")


def pytest_sessionstart(session: pytest.Session) -> None:
    _START.append(time.perf_counter())


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    config = session.config
    if hasattr(config, "workerinput") or not _START or not _whole_suite(config):
        return
    workers = getattr(config.option, "numprocesses", None)
    stats = getattr(config.pluginmanager.get_plugin("terminalreporter"), "stats", {})
    tests = {r.nodeid for k in ("passed", "failed", "skipped", "error") for r in stats.get(k, [])}
    failed = {r.nodeid for k in ("failed", "error") for r in stats.get(k, [])}
    record = {
        "duration_s": time.perf_counter() - _START[0],
        "tests": len(tests),  # the controller's count: an xdist controller collects nothing
        "failed": len(failed),
        "exitstatus": int(exitstatus),
        "workers": workers if workers is not None else 0,
        "cpus": os.cpu_count(),
        "finished": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }
    with contextlib.suppress(OSError):  # a read-only checkout: the figure is not recorded
        SUITE_FILE.write_text(json.dumps(record, default=str) + "\n", encoding="utf-8")
