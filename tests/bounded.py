"""A call with a time limit that a hang inside a C library cannot escape.

libhdf5 can loop forever inside one C call (a corrupted global heap: docs/decisions.md,
"Corrupted run files: a read that cannot hang"); a signal handler never runs there and a
thread cannot stop it, so a test of such a file must not make the call in its own process.
:func:`call_bounded` makes it in a forked child (no new interpreter, no imports: a few ms),
which sends back what it returned or raised as strict JSON (never pickle) and is killed
(SIGKILL: a hung reader ignores SIGTERM's Python handler) when the time is up; the test
then fails saying so instead of blocking the suite.
"""

from __future__ import annotations

import json
import os
import select
import signal
import time
import traceback
from collections.abc import Callable
from typing import Any

__all__ = ["CallHungError", "call_bounded"]


class CallHungError(AssertionError):
    """The call did not return within its time limit (its child was killed)."""


def _child(fn: Callable[[], Any], fd: int) -> None:
    try:
        out: dict[str, Any] = {"value": fn()}
    except BaseException as exc:  # everything goes back to the parent, which judges it
        out = {
            "error": type(exc).__name__,
            "message": str(exc),
            "traceback": traceback.format_exc(),
        }
    data = json.dumps(out, default=repr).encode()
    while data:
        data = data[os.write(fd, data) :]


def call_bounded(fn: Callable[[], Any], timeout_s: float = 60.0) -> dict[str, Any]:
    """Call ``fn()`` in a forked child, at most ``timeout_s`` seconds of wall time.

    Returns
    -------
    dict
        ``{"value": ...}`` (what ``fn`` returned, through JSON; ``repr`` of anything JSON
        cannot hold) or ``{"error": type name, "message": str, "traceback": str}``.

    Raises
    ------
    CallHungError
        ``fn`` did not return in time (the child is killed and reaped).
    """
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into the test runner
        code = 0
        try:
            os.close(read_fd)
            _child(fn, write_fd)
        except BaseException:
            code = 1
        finally:
            os._exit(code)
    os.close(write_fd)
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([read_fd], [], [], left)[0]:
                os.kill(pid, signal.SIGKILL)
                name = getattr(fn, "__name__", repr(fn))
                raise CallHungError(f"{name} did not return in {timeout_s} s")
            chunk = os.read(read_fd, 65536)
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(read_fd)
        os.waitpid(pid, 0)
    if not chunks:
        raise AssertionError("the child ended without an answer (it crashed)")
    result: dict[str, Any] = json.loads(b"".join(chunks))
    return result
