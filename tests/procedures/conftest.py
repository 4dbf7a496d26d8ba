"""Test hooks into a running procedure, through the station's run subscribers or by
wrapping the poll itself (a recording that holds its polls' rows: track, a dwell).

A procedure appends one chunk to its recording after every poll; a subscriber on that
data group runs right after the append, i.e. at the clock time the next poll starts. The
hooks below give tests what the procedures' old ``during`` arguments gave (the time since
the recording started at each poll), without a test hook in a production signature. The
call before the very first poll (t = 0) has no append before it and is not made. A hook
serves the next run opened on the station and leaves with its close.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from labgyro.station import Station


def on_track_poll(
    station: Station, poll_s: float, fn: Callable[[float], None], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``fn(t_s)`` after every poll of a track recording (``TrackedRecording.record`` on
    ``station``), ``t_s`` the time since lock (``poll_s``: the run's ``TrackConfig.poll_s``,
    its first chunk).

    The track's polls hold their rows a few polls at a time on the simulated bench
    (``HeldRows``), so no run subscriber sees each poll when it is made: the hook wraps the
    poll itself (for the test, through ``monkeypatch``), as :func:`on_dwell_poll` does.
    ``t_s`` is a difference of clock readings, the record's time axis at the poll (what a
    bench change made in ``fn`` takes effect at: the simulated HF2 has run up to it and no
    further), but not exactly a multiple of ``poll_s``: ~1e-13 s below it on some benches
    (cantilever-1, seed 3: 0.04999999999999716 at the first poll, 0.3499999999999801 at
    the seventh, below 0.3 at the sixth). A test that steps at
    ``int(t_s / period)`` then steps one poll late; compare with a tolerance. A suspension
    adds its duration to ``t_s`` (no call is made while the run is suspended).
    """
    from procedures.blocks import TrackedRecording

    start: list[float] = []
    record = TrackedRecording.record

    def hooked(self: TrackedRecording, *args: Any, **kwargs: Any) -> Any:
        chunk = record(self, *args, **kwargs)
        if self.station is station:
            now = station.clock.now()
            if not start:
                start.append(now - poll_s)
            fn(now - start[0])
        return chunk

    monkeypatch.setattr(TrackedRecording, "record", hooked)


def on_dwell_poll(
    station: Station,
    poll_s: float,
    fn: Callable[[int, float, float], None],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``fn(step, rate_dps, t_s)`` after every table poll of every rate-table dwell
    (``TableMotion.poll`` of phase 2, every ``poll_s``: ``RateTableConfig.poll_s``),
    ``t_s`` the time since the dwell started (``poll_s`` at its first table poll).

    A dwell's table polls between two reads of the HF2 (every ``hf2_poll_s``) hold their
    rows until the next read, so no run subscriber sees them when they are made: the hook
    wraps the poll itself (for the test, through ``monkeypatch``). At such a poll the
    simulated HF2 has run only up to its last read: a bench change made in ``fn`` takes
    effect from there.
    """
    from procedures.blocks import PHASE_DWELL, TableMotion

    starts: dict[int, float] = {}
    poll = TableMotion.poll

    def hooked(self: TableMotion, phase: int, step: int, *, hold: bool = False) -> float:
        v = poll(self, phase, step, hold=hold)
        if phase == PHASE_DWELL and self.clock is station.clock:
            now = station.clock.now()
            starts.setdefault(step, now - poll_s)
            fn(step, self.commanded_dps, now - starts[step])
        return v

    monkeypatch.setattr(TableMotion, "poll", hooked)
