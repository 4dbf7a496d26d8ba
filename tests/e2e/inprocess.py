"""The ``labgyro`` command run in the test's own process, for tests that need no process
boundary: ``labgyro.cli.main(argv)`` — what the installed entry point calls — in ``cwd``,
with stdout and stderr captured, as a :class:`subprocess.CompletedProcess`.

A fresh interpreter per command cost ~2–3 s of CPU of imports (issue 19); the tests where
the process is the point (signals, kills, the installed entry point, an exit at interpreter
shutdown) keep :func:`subprocess.run`.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
from pathlib import Path

__all__ = ["labgyro_in_process"]


def labgyro_in_process(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``labgyro ARGS`` through ``labgyro.cli.main`` in ``cwd``; its exit code and output.

    Parameters
    ----------
    *args
        The command line after ``labgyro``.
    cwd
        Working directory of the command (relative paths, the default ``runs/``).

    Returns
    -------
    subprocess.CompletedProcess
        ``returncode`` (``main``'s, or argparse's ``SystemExit`` code), ``stdout``,
        ``stderr``; ``args`` is the command line.
    """
    from labgyro.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = Path.cwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main(list(args))
            except SystemExit as exc:  # argparse: --help (0), a bad command line (2)
                rc = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess(["labgyro", *args], rc, out.getvalue(), err.getvalue())
