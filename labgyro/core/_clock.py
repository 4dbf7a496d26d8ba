"""One clock for procedures and simulators.

Procedures never call :func:`time.sleep`: they wait through the station's clock. On the
real bench that is a :class:`WallClock`; on the simulated bench it is a :class:`SimClock`,
whose :meth:`~SimClock.sleep` advances simulated time at once, so a 4-hour protocol runs in
seconds while every emulator sees a consistent time line.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "SimClock", "WallClock"]


@runtime_checkable
class Clock(Protocol):
    """What procedures and simulators may ask of time."""

    def now(self) -> float:
        """Monotonic time in seconds (origin arbitrary, fixed for the clock's life)."""
        ...

    def epoch(self) -> float:
        """Calendar time (POSIX seconds) that corresponds to :meth:`now`."""
        ...

    def sleep(self, duration_s: float) -> None:
        """Wait ``duration_s`` seconds of this clock's time."""
        ...

    @property
    def simulated(self) -> bool:
        """True when time is simulated (waiting costs no wall time)."""
        ...


class WallClock:
    """The real clock: monotonic time, :func:`time.sleep` for waiting."""

    def __init__(self) -> None:
        self._t0_mono = time.monotonic()
        self._t0_epoch = time.time()

    def now(self) -> float:
        """Seconds since the clock was made."""
        return time.monotonic() - self._t0_mono

    def epoch(self) -> float:
        """Calendar time now."""
        return self._t0_epoch + self.now()

    def sleep(self, duration_s: float) -> None:
        """Sleep in wall time; negative durations are an error."""
        if duration_s < 0:
            raise ValueError(f"cannot sleep a negative duration ({duration_s} s)")
        time.sleep(duration_s)

    @property
    def simulated(self) -> bool:
        """Always False."""
        return False


class SimClock:
    """Simulated time: :meth:`sleep` advances it instantly.

    Parameters
    ----------
    start_epoch : float, optional
        Calendar time of ``now() == 0``; defaults to the wall calendar time at creation
        (so file timestamps look right), fixed thereafter.
    """

    def __init__(self, start_epoch: float | None = None) -> None:
        self._t_s = 0.0
        self._start_epoch = time.time() if start_epoch is None else float(start_epoch)
        self._lock = threading.Lock()

    def now(self) -> float:
        """Simulated seconds since creation."""
        return self._t_s

    def epoch(self) -> float:
        """Calendar time of the simulated now."""
        return self._start_epoch + self._t_s

    def sleep(self, duration_s: float) -> None:
        """Advance simulated time by ``duration_s`` (must be >= 0)."""
        if duration_s < 0:
            raise ValueError(f"cannot sleep a negative duration ({duration_s} s)")
        with self._lock:
            self._t_s += float(duration_s)

    def advance_to(self, t_s: float) -> None:
        """Move time forward to ``t_s`` (no-op when already past it)."""
        with self._lock:
            self._t_s = max(self._t_s, float(t_s))

    @property
    def simulated(self) -> bool:
        """Always True."""
        return True
