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

Every test leaves dask's scheduler setting (``dask.config``'s ``scheduler``/``get``) as it
found it (the autouse fixture ``_dask_config_kept``): a test that changes it gets it restored
and fails at teardown, instead of a later test of the same xdist worker failing "Requested
dask.distributed scheduler but no Client active".
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.shared import dask_config_restored

# before numpy is imported (pytest and its plugins do not import it): see the module's notes
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

#: Where the suite's time is written (beside pyproject.toml).
SUITE_FILE = Path(__file__).resolve().parent.parent / ".suite-time.json"
_START: list[float] = []


#: Tests run first, in this order (a node id, or a file's path for all of its tests, which keep
#: their order and their module fixtures); every other test keeps its collection order. With
#: ``--dist worksteal`` each worker starts on a contiguous half of the list and an idle one
#: steals from the *end* of the other's queue: a long test that a worker reaches last keeps
#: the other one idle for its whole length. The README's first command, as printed, is the
#: suite's longest test by far (85 s of CPU of the suite's ~500 s, quiet machine, 2026-12-25):
#: it was reached after 60 % of its worker's queue and ran 329 s of wall time at a load of
#: ~7, most of it with the other worker done or stealing the last short tests.
RUN_FIRST: tuple[str, ...] = (
    "tests/e2e/test_readme_commands.py::test_readme_command_exits_0"
    "[labgyro characterize --sim --device cantilever-1]",
)


def pytest_collection_modifyitems(
    session: pytest.Session, config: pytest.Config, items: list[pytest.Item]
) -> None:
    """:data:`RUN_FIRST` to the front, the rest in collection order (a stable sort: every
    worker of a session sorts its identical collection the same way)."""

    def rank(item: pytest.Item) -> int:
        for i, first in enumerate(RUN_FIRST):
            if item.nodeid == first or item.nodeid.startswith(first + "::"):
                return i
        return len(RUN_FIRST)

    items.sort(key=rank)


@pytest.fixture(autouse=True)
def _dask_config_kept(request: pytest.FixtureRequest) -> Iterator[None]:
    """Every test leaves dask's scheduler setting as it found it: restored, and the test
    fails at its teardown, when it did not (:func:`tests.shared.dask_config_restored`)."""
    with dask_config_restored(request.node.nodeid):
        yield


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
