"""Expensive fixtures built once per test session, whatever the number of xdist workers.

A module- or session-scoped fixture is built by every xdist worker that runs one of its
tests (with ``--dist worksteal`` a module's tests are spread over the workers): the report
browser's ten simulated runs were built twice per suite. :func:`once_per_session` builds the
fixture's *files* once in a directory shared by the session's workers, under a file lock;
the other workers wait for it (idle, not computing) and read what it wrote. What is shared is
files and a strict-JSON value, never Python objects (no pickle).
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

__all__ = ["once_per_session", "session_root"]


def session_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The directory every worker of this test session shares (its own base temp without
    xdist; the parent of the workers' ``popen-gwN`` base temps with it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@contextmanager
def _locked(path: Path) -> Iterator[None]:
    with open(path, "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # blocks (asleep) while another worker builds
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def once_per_session(
    tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], Any]
) -> tuple[Path, Any]:
    """``build(directory)`` once per test session; every caller gets ``(directory, value)``.

    Parameters
    ----------
    tmp_path_factory
        The calling fixture's factory.
    name
        The fixture's directory name (unique in the suite).
    build
        Writes the fixture's files into the (empty) directory it is given and returns a
        JSON-serializable value (paths as strings). It runs in the first worker that asks;
        its failure is every asker's (nothing is recorded, the next one builds again).

    Returns
    -------
    directory : pathlib.Path
        Where ``build`` wrote (read-only for the tests).
    value
        What ``build`` returned, read back from JSON by every worker.
    """
    root = session_root(tmp_path_factory) / "shared-fixtures"
    root.mkdir(exist_ok=True)
    directory = root / name
    done = root / f"{name}.json"
    with _locked(root / f"{name}.lock"):
        if done.exists():
            return directory, json.loads(done.read_text(encoding="utf-8"))
        if directory.exists():  # an earlier build that failed half-way
            shutil.rmtree(directory)
        directory.mkdir()
        value = build(directory)
        done.write_text(json.dumps(value), encoding="utf-8")
        return directory, value
