"""labgyro.core: bounded retries with exponential backoff on a clock."""

from __future__ import annotations

import errno
import time
from collections.abc import Callable

import pytest

from labgyro.core import InstrumentError, SimClock, retry


def failing(n_failures: int, exc: Callable[[int], Exception], value: object = 42) -> Callable:
    """A call that fails ``n_failures`` times (``exc(k)`` for the k-th), then returns."""
    calls: list[int] = []

    def call() -> object:
        calls.append(len(calls) + 1)
        if len(calls) <= n_failures:
            raise exc(len(calls))
        return value

    call.calls = calls  # type: ignore[attr-defined]
    return call


@pytest.fixture(autouse=True)
def _no_wall_sleep(monkeypatch: pytest.MonkeyPatch) -> None:
    def forbidden(_s: float) -> None:  # pragma: no cover - a failure
        raise AssertionError("retry must wait on the clock, not time.sleep")

    monkeypatch.setattr(time, "sleep", forbidden)


def test_succeeds_after_two_failures_with_exponential_backoff() -> None:
    clock = SimClock()
    seen: list[tuple[int, str, float, float]] = []
    call = failing(2, lambda k: TimeoutError(f"no reply #{k}"))

    def on_retry(attempt: int, err: Exception, wait_s: float) -> None:
        seen.append((attempt, str(err), wait_s, clock.now()))

    assert retry(call, attempts=5, backoff_s=0.5, clock=clock, on_retry=on_retry) == 42
    assert call.calls == [1, 2, 3]  # type: ignore[attr-defined]
    assert seen == [(1, "no reply #1", 0.5, 0.0), (2, "no reply #2", 1.0, 0.5)]
    assert clock.now() == pytest.approx(1.5)


def test_gives_up_after_n_attempts_with_the_last_error() -> None:
    clock = SimClock()
    call = failing(99, lambda k: InstrumentError("hf2li", "/dev8/demods/0/sample", f"timeout {k}"))
    with pytest.raises(InstrumentError) as excinfo:
        retry(call, attempts=3, backoff_s=0.1, clock=clock, retry_on=(InstrumentError,))
    exc = excinfo.value
    assert str(exc) == "hf2li: /dev8/demods/0/sample: timeout 3 (gave up after 3 attempts)"
    assert exc.instrument == "hf2li" and exc.command == "/dev8/demods/0/sample"
    assert call.calls == [1, 2, 3]  # type: ignore[attr-defined]
    assert clock.now() == pytest.approx(0.1 + 0.2)  # no wait after the last attempt


def test_oserror_with_errno_keeps_its_form() -> None:
    clock = SimClock()
    call = failing(99, lambda k: OSError(errno.EIO, "Input/output error"))
    with pytest.raises(OSError) as excinfo:
        retry(call, attempts=2, backoff_s=0.0, clock=clock)
    assert excinfo.value.errno == errno.EIO
    assert str(excinfo.value) == "[Errno 5] Input/output error (gave up after 2 attempts)"


def test_message_that_cannot_change_gets_a_note() -> None:
    class OddError(OSError):
        def __str__(self) -> str:
            return "odd"

    with pytest.raises(OddError) as excinfo:
        retry(failing(9, lambda k: OddError(1, 2, 3)), attempts=2, backoff_s=0, clock=SimClock())
    assert "gave up after 2 attempts" in excinfo.value.__notes__


def test_single_attempt_and_empty_message() -> None:
    with pytest.raises(ConnectionError, match=r"^gave up after 1 attempt$"):
        retry(failing(1, lambda k: ConnectionError()), attempts=1, backoff_s=1.0, clock=SimClock())


def test_other_errors_propagate_at_once() -> None:
    clock = SimClock()
    call = failing(1, lambda k: ValueError("bad reply 'ERR 12'"))
    with pytest.raises(ValueError, match=r"^bad reply 'ERR 12'$"):
        retry(call, attempts=5, backoff_s=1.0, clock=clock)
    assert call.calls == [1]  # type: ignore[attr-defined]
    assert clock.now() == 0.0


def test_a_stop_request_is_never_retried() -> None:
    from labgyro.run import StopRequested

    call = failing(1, lambda k: StopRequested("Ctrl-C", "checkpoint", "ctrl-c"))
    with pytest.raises(StopRequested):
        retry(call, attempts=5, backoff_s=1.0, clock=SimClock(), retry_on=(Exception,))
    assert call.calls == [1]  # type: ignore[attr-defined]


def test_factor_and_cap() -> None:
    clock = SimClock()
    waits: list[float] = []
    call = failing(5, lambda k: TimeoutError())
    retry(
        call,
        attempts=6,
        backoff_s=1.0,
        factor=3.0,
        max_backoff_s=10.0,
        clock=clock,
        on_retry=lambda a, e, w: waits.append(w),
    )
    assert waits == [1.0, 3.0, 9.0, 10.0, 10.0]
    assert clock.now() == pytest.approx(33.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"attempts": 0},
        {"attempts": 1.5},
        {"attempts": True},
        {"backoff_s": -1.0},
        {"backoff_s": float("nan")},
        {"factor": 0.5},
        {"max_backoff_s": -1.0},
    ],
)
def test_bad_arguments(kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {"attempts": 3, "backoff_s": 0.1, **kwargs}
    with pytest.raises(ValueError):
        retry(lambda: 1, clock=SimClock(), **args)  # type: ignore[arg-type]


def test_retry_on_must_be_exception_types() -> None:
    with pytest.raises(TypeError, match="retry_on"):
        retry(lambda: 1, attempts=2, backoff_s=0, clock=SimClock(), retry_on=(42,))  # type: ignore[arg-type]
