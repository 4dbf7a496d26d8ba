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
import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

__all__ = ["dask_config_restored", "once_per_session", "session_root"]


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


#: The keys of dask's global config that a default ``distributed.Client`` sets while it lives
#: (``scheduler``) or clears at its close (``get``).
DASK_CLIENT_KEYS = ("scheduler", "get")


def _dask_settings() -> dict[str, Any]:
    """The :data:`DASK_CLIENT_KEYS` set in dask's global config ({} before dask is imported:
    its defaults set none of them)."""
    config = sys.modules.get("dask.config")
    if config is None:
        return {}
    return {k: config.config[k] for k in DASK_CLIENT_KEYS if k in config.config}


def _restore_dask_settings(before: Mapping[str, Any]) -> None:
    config = sys.modules["dask.config"]
    for key in DASK_CLIENT_KEYS:
        if key in before:
            config.config[key] = before[key]
        else:
            config.config.pop(key, None)


@contextmanager
def dask_config_restored(what: str) -> Iterator[None]:
    """Dask's scheduler settings as they were when the block began, whatever it left.

    Two default ``distributed.Client`` objects of one process that are closed in the order
    they were made leave ``scheduler="dask.distributed"`` behind: each records the value it
    replaced, the first closes while the second is still the global client (and resets
    nothing), the second then restores what it found, the first one's setting. A later
    ``dask.compute`` in the same process then fails "Requested dask.distributed scheduler but
    no Client active" (decisions.md, the integration of the second 2026-12-25 session).

    Parameters
    ----------
    what
        The block's name, for the error.

    Raises
    ------
    AssertionError
        At the block's end, after the settings are restored, when it changed them (an
        exception of the block itself propagates, the settings restored).
    """
    before = _dask_settings()
    try:
        yield
    finally:  # restored on every exit; reported only where the block itself did not raise
        after = _dask_settings()
        if after != before:
            _restore_dask_settings(before)
    if after != before:
        raise AssertionError(
            f"{what} left dask's config changed (restored): {before} -> {after}; a default "
            "distributed.Client outlived another, or one was not closed "
            "(give a helper client set_as_default=False)"
        )
