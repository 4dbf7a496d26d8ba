"""Retries of idempotent queries, on :func:`labgyro.core.retry`.

Only queries (a reading, a read-back, a status word) go through :func:`retry_query`; a
command that changes the instrument's state is sent once, whatever happens to its reply.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, TypeVar

from drivers.transport._errors import QUERY_RETRY_ON
from labgyro.core import Clock, InstrumentError, retry

__all__ = ["AttemptsNote", "retry_query"]

T = TypeVar("T")

AttemptsNote = Literal["core", "reason", "reason_if_retried"]
"""How the error of the last attempt says that the query was given up.

``"core"``: :func:`labgyro.core.retry`'s ``(gave up after N attempts)`` in the message;
``"reason"``: ``(after N attempts)`` appended to the error's ``reason`` (and its message);
``"reason_if_retried"``: the same, only when there was more than one attempt.
"""


def retry_query(
    call: Callable[[], T],
    *,
    attempts: int,
    backoff_s: float,
    clock: Clock,
    what: str,
    retry_on: tuple[type[Exception], ...] = QUERY_RETRY_ON,
    on_retry: Callable[[int, Exception, float], None] | None = None,
    note: AttemptsNote = "core",
) -> T:
    """Run one idempotent query, ``attempts`` times at most, with back-off on ``clock``.

    Parameters
    ----------
    call : callable
        One attempt of the query (send, read, parse), without arguments.
    attempts : int
        Total number of attempts (``retries + 1``).
    backoff_s : float
        Wait after the first failure, doubled after each further one (clock seconds).
    clock : Clock
        The station clock the waits go through.
    what : str
        Names the query in log lines (``"soloist VFBK"``).
    retry_on : tuple of exception types
        Failures worth another attempt (default: link, reply and timeout errors).
    on_retry : callable, optional
        ``on_retry(attempt, error, wait_s)`` after a failed attempt that will be retried.
    note : {"core", "reason", "reason_if_retried"}
        How the final error names the number of attempts (see :data:`AttemptsNote`).

    Returns
    -------
    The value of the first attempt that succeeded.

    Raises
    ------
    Exception
        The error of the last attempt (one outside ``retry_on`` at once, unchanged).
    """
    try:
        return retry(
            call,
            attempts=attempts,
            backoff_s=backoff_s,
            clock=clock,
            retry_on=retry_on,
            on_retry=on_retry,
            what=what,
        )
    except InstrumentError as exc:
        if note != "core" and isinstance(exc, retry_on):
            _note_in_reason(exc, attempts, always=note == "reason")
        raise


def _note_in_reason(exc: InstrumentError, attempts: int, *, always: bool) -> None:
    """Replace the core's mark by ``(after N attempts)`` in ``reason`` and the message."""
    if always or attempts > 1:
        exc.reason = f"{exc.reason} (after {attempts} attempts)"
    exc.args = (f"{exc.instrument}: {exc.command}: {exc.reason}",)
