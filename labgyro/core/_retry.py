"""Bounded retries with exponential backoff, waiting on a :class:`~labgyro.core.Clock`.

For idempotent queries only (reading a node, a temperature, a position): a command that
changes the instrument's state must not be repeated blindly. Waiting goes through the
station's clock, never :func:`time.sleep`, so a simulated bench retries in no wall time::

    temp = retry(lambda: plate.query("IN_PV_1"), attempts=3, backoff_s=0.2,
                 clock=station.clock, retry_on=(InstrumentError, OSError))
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TypeVar

from labgyro.core._clock import Clock

__all__ = ["retry"]

_log = logging.getLogger(__name__)

T = TypeVar("T")

#: Exceptions retried when ``retry_on`` is not given: transport failures (``OSError``
#: covers ``TimeoutError``, ``ConnectionError`` and serial/socket errors).
DEFAULT_RETRY_ON: tuple[type[Exception], ...] = (OSError,)


def _mark(exc: BaseException, text: str) -> None:
    """Put ``text`` into ``str(exc)`` where the exception type allows it, else as a note."""
    if isinstance(exc, OSError) and exc.strerror is not None:
        exc.strerror = f"{exc.strerror} ({text})"
    elif len(exc.args) == 1 and isinstance(exc.args[0], str):
        exc.args = (f"{exc.args[0]} ({text})",)
    elif not exc.args:
        exc.args = (text,)
    if text not in str(exc):
        exc.add_note(text)


def retry(
    call: Callable[[], T],
    *,
    attempts: int,
    backoff_s: float,
    clock: Clock,
    retry_on: tuple[type[Exception], ...] = DEFAULT_RETRY_ON,
    factor: float = 2.0,
    max_backoff_s: float = math.inf,
    on_retry: Callable[[int, Exception, float], None] | None = None,
    what: str = "",
) -> T:
    """Call ``call()`` until it returns, at most ``attempts`` times.

    After the k-th failure (k < ``attempts``) it waits
    ``min(backoff_s * factor**(k - 1), max_backoff_s)`` on ``clock``: with the defaults
    ``backoff_s``, ``2 * backoff_s``, ``4 * backoff_s`` ...

    Parameters
    ----------
    call : callable
        The idempotent operation, without arguments (use a lambda or functools.partial).
    attempts : int
        Total number of calls allowed (>= 1; 1 means no retry).
    backoff_s : float
        Wait after the first failure, in clock seconds (>= 0).
    clock : Clock
        What to wait on (the station's clock).
    retry_on : tuple of exception types
        Failures worth retrying; any other exception propagates at once. A
        :class:`KeyboardInterrupt` (hence a run's ``StopRequested``) is never retried.
    factor : float
        Growth of the wait from one failure to the next (>= 1).
    max_backoff_s : float
        Longest single wait.
    on_retry : callable, optional
        ``on_retry(attempt, error, wait_s)`` before each wait (``attempt`` is the number of
        the call that failed, from 1). Exceptions it raises propagate.
    what : str
        Names the operation in log lines (defaults to the callable's name).

    Returns
    -------
    The value returned by the first successful call.

    Raises
    ------
    Exception
        The error of the last attempt, itself (same type and attributes), its message
        extended with ``"gave up after N attempts"`` (or, for a type whose message cannot
        be changed, with a note saying so).
    ValueError
        Bad ``attempts``, ``backoff_s``, ``factor`` or ``max_backoff_s``.
    """
    if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
        raise ValueError(f"attempts must be an integer >= 1, got {attempts!r}")
    if not (math.isfinite(backoff_s) and backoff_s >= 0):
        raise ValueError(f"backoff_s must be a finite number >= 0, got {backoff_s!r}")
    if not (math.isfinite(factor) and factor >= 1):
        raise ValueError(f"factor must be a finite number >= 1, got {factor!r}")
    if not (max_backoff_s >= 0):  # also rejects NaN
        raise ValueError(f"max_backoff_s must be >= 0, got {max_backoff_s!r}")
    if not isinstance(retry_on, tuple) or not all(
        isinstance(t, type) and issubclass(t, BaseException) for t in retry_on
    ):
        raise TypeError(f"retry_on must be a tuple of exception types, got {retry_on!r}")
    name = what or getattr(call, "__name__", repr(call))
    for attempt in range(1, attempts + 1):
        try:
            return call()
        except retry_on as exc:
            if isinstance(exc, KeyboardInterrupt):
                raise
            if attempt == attempts:
                noun = "attempt" if attempts == 1 else "attempts"
                _mark(exc, f"gave up after {attempts} {noun}")
                raise
            wait_s = min(backoff_s * factor ** (attempt - 1), max_backoff_s)
            _log.info(
                "%s failed (attempt %d of %d): %s: %s; retrying in %.3g s",
                name,
                attempt,
                attempts,
                type(exc).__name__,
                exc,
                wait_s,
            )
            if on_retry is not None:
                on_retry(attempt, exc, wait_s)
            clock.sleep(wait_s)
    raise AssertionError("unreachable")  # pragma: no cover
