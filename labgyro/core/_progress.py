"""Progress on stderr for long procedures: a bar in a terminal, plain lines otherwise.

Procedures call ``progress(fraction, message)``; the message carries the current step and
the live values (frequency, temperature, rate, lock state). The ETA is the **wall time**
left, extrapolated from the fraction done (``ETA in 2:31 wall time``: a duration, never a
clock time); when the station's clock is not the wall clock (the simulated bench, where a
5-hour protocol takes minutes) the lab time elapsed and left stand beside it.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO

__all__ = ["ProgressReporter", "format_duration"]

BAR_WIDTH = 24


def format_duration(seconds: float) -> str:
    """``75`` -> ``1:15``, ``4000`` -> ``1:06:40``; NaN -> ``?``."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class ProgressReporter:
    """The ``progress(frac, message)`` callable the CLI hands to procedures.

    Parameters
    ----------
    clock
        The station's clock (lab time).
    quiet
        Print nothing.
    stream
        Where to write (default stderr).
    tty
        Force the bar (True) or plain lines (False); default: whether ``stream`` is a
        terminal.
    """

    def __init__(
        self,
        clock: Any,
        quiet: bool = False,
        stream: TextIO | None = None,
        tty: bool | None = None,
    ) -> None:
        self.clock = clock
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.t0 = clock.now()
        self.wall_t0 = time.monotonic()
        self.lab_is_wall = type(clock).__name__ == "WallClock"
        self.last_frac = -1.0
        self.last_msg = ""
        self.last_draw = -math.inf
        self.width = 0

    def eta_s(self, frac: float) -> float:
        """Lab seconds left, extrapolated from the fraction done."""
        lab = self.clock.now() - self.t0
        return lab * (1.0 - frac) / frac if frac > 0 else math.nan

    def wall_eta_s(self, frac: float) -> float:
        """Wall seconds left, extrapolated from the fraction done."""
        wall = time.monotonic() - self.wall_t0
        return wall * (1.0 - frac) / frac if frac > 0 else math.nan

    def timing(self, frac: float) -> str:
        """``ETA in 0:03 wall time (lab 1:00:00 elapsed, 3:00:00 to go)``; the lab part only
        when the clock is not the wall clock."""
        wall = f"ETA in {format_duration(self.wall_eta_s(frac))} wall time"
        if frac >= 1.0:
            wall = f"took {format_duration(time.monotonic() - self.wall_t0)} wall time"
        if self.lab_is_wall:
            return wall
        lab = self.clock.now() - self.t0
        left = format_duration(self.eta_s(frac))
        return f"{wall} (lab {format_duration(lab)} elapsed, {left} to go)"

    def __call__(self, frac: float, message: str) -> None:
        if self.quiet:
            return
        frac = min(1.0, max(0.0, float(frac)))
        timing = self.timing(frac)
        if self.tty:
            now = time.monotonic()
            if frac < 1.0 and now - self.last_draw < 0.2 and message == self.last_msg:
                return
            self.last_draw = now
            filled = round(BAR_WIDTH * frac)
            bar = "#" * filled + "-" * (BAR_WIDTH - filled)
            line = f"\r[{bar}] {100 * frac:5.1f} %  {timing}  {message}"
            pad = max(0, self.width - len(line))
            self.stream.write(line + " " * pad)
            self.width = len(line)
            if frac >= 1.0:
                self.stream.write("\n")
            self.stream.flush()
        else:
            # plain lines: at most one per 10 %, and one whenever the step changes
            step = message.split(":", 1)[0]
            new_step = step != self.last_msg.split(":", 1)[0]
            if frac >= 1.0 or frac == 0.0 or frac - self.last_frac >= 0.1 or new_step:
                self.last_frac = frac
                print(
                    f"[{100 * frac:5.1f} %] {timing}: {message}",
                    file=self.stream,
                    flush=True,
                )
        self.last_msg = message
