"""Time for real clients of the simulated HF2 data server: a speed factor on the wall clock.

A script written for a real HF2 waits with :func:`time.sleep` and times out on
:func:`time.time`; it never touches the bench's :class:`~labgyro.core.SimClock`. A client
connection (``bench.hf2_connection(speed=k)``) therefore maps the client's wall time onto
the bench clock: at every call it receives, the bench clock moves on by ``k`` times the wall
time that passed since the previous call returned (the server's own computing time is not
counted, so a slow simulation makes time run slower, never jump). ``k`` is the *speed factor*.

Where the physics does not allow more than real time, the factor is 1: while the client
holds a raw subscription (``subscribe`` + ``poll``), it reads samples against its own wall
clock (``time.sleep(1); poll(0.1)`` must return 1.1 s of data), so simulated time runs at
1x. Modules (sweeper, data acquisition, PID advisor ...) report in simulated time, so they
run at ``k``.

Procedures on the simulated bench use the shared connection without a speed factor: their
waits go through the SimClock and stay instantaneous (``labgyro.core.SimClock.sleep``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from labgyro.core import Clock, SimClock

__all__ = ["CLIENT_SPEED", "ClientTime"]

#: Speed factor of ``bench.hf2_connection(speed=CLIENT_SPEED)``, the recommended client one.
CLIENT_SPEED = 10.0


class ClientTime:
    """Simulated time of one client connection: ``k`` × the client's wall time.

    Parameters
    ----------
    clock : SimClock
        The bench clock (simulated: a wall-clock bench needs no speed factor).
    speed : float
        Speed factor ``k`` > 0 (simulated seconds per wall second).
    wall : callable, optional
        Monotonic wall clock in seconds (tests pass a fake one).
    """

    def __init__(
        self,
        clock: Clock,
        speed: float,
        wall: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not isinstance(clock, SimClock):
            raise ValueError(
                "a speed factor applies to the simulated clock only; a realtime bench already "
                "follows the wall clock"
            )
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed factor must be a finite number > 0, got {speed!r}")
        self.clock = clock
        self.speed = float(speed)
        self._wall = wall
        self._sleep = sleep
        self._last_wall_s = wall()
        #: Simulated seconds this client's wall time has added to the bench clock.
        self.advanced_s = 0.0

    def sync(self, factor: float) -> None:
        """Move the bench clock on by ``factor`` × the wall time since the last :meth:`done`."""
        now = self._wall()
        dt = max(0.0, now - self._last_wall_s)
        self._last_wall_s = now
        if dt > 0.0:
            self.clock.sleep(factor * dt)
            self.advanced_s += factor * dt

    def done(self) -> None:
        """The call is served: wall time from here on is the client's."""
        self._last_wall_s = self._wall()

    def wait(self, sim_s: float, factor: float) -> None:
        """Block the client as long as ``sim_s`` simulated seconds take at ``factor``."""
        self.sync(factor)
        if sim_s > 0:
            self._sleep(sim_s / factor)
        self.sync(factor)
