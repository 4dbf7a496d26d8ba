"""The tracking block: a recording of PLL-tracked modes in chunks (one per poll), each chunk's
lock and input-overload state (from the :class:`LockGuard` when the run has suspenders), the
good / flagged / unlocked time, the checkpoint after every chunk where a guarded run suspends;
and block means of a tracked frequency carried across chunks."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.zurich import DemodStream, DemodSubscription
from labgyro.core import Clock
from labgyro.run import DataStream, Run
from labgyro.station import Station
from procedures.blocks._lock import Lock, LockGuard
from procedures.blocks._overload import overload_guard

__all__ = [
    "BlockMeans",
    "HeldRows",
    "TrackedChunk",
    "TrackedRecording",
]

#: :class:`HeldRows`' defaults: rows of polls are appended together while less than
#: HOLD_LAB_S of station-clock time has passed since the last append (below the truth
#: recorder's 5 s ``max_pending_s``, so that its rows still go in batches) and less than
#: HOLD_WALL_S of wall time (a real bench's poll, 0.1–1 s, always appends at once)
HOLD_LAB_S = 4.0
HOLD_WALL_S = 0.05


@dataclass(frozen=True)
class TrackedChunk:
    """One poll of the tracked detectors.

    ``streams`` are in the order of the locks; ``locked`` is each PLL's lock flag at the
    poll, ``overload`` the HF2 input overload (False without a guard); ``good``: every PLL
    locked and no overload (always True without a guard: nothing is left out).
    """

    duration_s: float
    streams: list[DemodStream]
    locked: list[bool]
    overload: bool
    good: bool

    def size(self) -> int:
        """Samples every stream has (the shortest stream's length)."""
        return min(s.time_s.size for s in self.streams)

    def mode_frequency_hz(self, k: int, lock: Lock, m: int) -> np.ndarray:
        """The ``m`` first samples of mode ``k``'s frequency: the detector runs at harmonic ×
        the oscillator, the mode at divisor × the oscillator."""
        return self.streams[k].freq_hz[:m] * (lock.probe.divisor / lock.probe.harmonic)

    def columns(self, locks: Sequence[Lock], t0_s: float, suffixes: Sequence[str]) -> dict:
        """Sample columns of the chunk: ``time`` since ``t0_s``; per mode ``frequency``,
        ``amplitude`` (R) and ``locked`` with its suffix; ``overload``."""
        m = self.size()
        row: dict[str, np.ndarray] = {"time": self.streams[0].time_s[:m] - t0_s}
        for k, (r, lk, sfx) in enumerate(zip(self.streams, locks, suffixes, strict=False)):
            row["frequency" + sfx] = self.mode_frequency_hz(k, lk, m)
            row["amplitude" + sfx] = np.hypot(r.x_v[:m], r.y_v[:m])
            row["locked" + sfx] = np.full(m, int(self.locked[k]), dtype=np.int8)
        row["overload"] = np.full(m, int(self.overload), dtype=np.int8)
        return row


class TrackedRecording:
    """Record the detectors of ``locks`` until ``duration_s`` is in, one chunk per poll.

    The detectors are subscribed once, at the first :meth:`record`, and polled window after
    window (:meth:`~drivers.zurich.HF2LI.stream`); a checkpoint that suspended the run
    unsubscribes them (what was sampled meanwhile is not data), and :meth:`close` (or the end
    of a ``with`` block) ends the subscription.

    Without a guard the recording lasts ``duration_s`` of station-clock time; with one,
    ``duration_s`` of good chunks (flagged ones are still returned to be written, and the
    :meth:`checkpoint` after them suspends the run until the loops are back, or fails it).

    Parameters
    ----------
    station, run : Station, Run
        The bench and the open run (its checkpoints).
    locks : sequence of Lock
        The tracked modes (their PLLs and detectors).
    guard : LockGuard or None
        The suspenders' lock and overload conditions, or None (plain lock flags).
    duration_s, poll_s : float
        What to record and the chunk length.
    suspend_timeout_s : float
        More flagged time than this, although every checkpoint found the loops in band,
        fails the recording with ``flag_error(flagged_s)``.
    flag_error : callable
        The exception raised then (given the flagged seconds).
    """

    def __init__(
        self,
        station: Station,
        run: Run,
        locks: Sequence[Lock],
        guard: LockGuard | None,
        *,
        duration_s: float,
        poll_s: float,
        suspend_timeout_s: float,
        flag_error: Callable[[float], BaseException],
    ) -> None:
        self.station = station
        self.run = run
        self.locks = list(locks)
        self.guard = guard
        self.duration_s = duration_s
        self.poll_s = poll_s
        self.suspend_timeout_s = suspend_timeout_s
        self.flag_error = flag_error
        self.t_begin_s = station.clock.now()
        self.total_s = self.locked_s = self.unlocked_s = 0.0
        self.good_s = self.flagged_s = 0.0
        self._stream: DemodSubscription | None = None

    def elapsed_s(self) -> float:
        """Station-clock time since the recording started."""
        return self.station.clock.now() - self.t_begin_s

    def done_s(self) -> float:
        """Recorded so far: good time with a guard, elapsed time without."""
        return self.good_s if self.guard is not None else self.elapsed_s()

    def finished(self) -> bool:
        """Whether ``duration_s`` is in."""
        return self.done_s() >= self.duration_s - 1e-12

    def record(
        self, between: Callable[[], object] | None = None, every_s: float | None = None
    ) -> TrackedChunk:
        """Stream one chunk of every detector, then read the lock and overload state.

        Parameters
        ----------
        between : callable or None
            Called every ``every_s`` of station-clock time within the chunk, before the
            stream is read (another instrument's poll between two reads of the HF2): the
            subscription keeps every sample meanwhile, the chunk is read at its end as a
            whole. None (the default): the chunk is read in one stream poll, as it was.
        every_s : float or None
            The period of ``between`` (s); needed with ``between``.
        """
        hf2 = self.station.hf2
        chunk = min(self.poll_s, self.duration_s - self.done_s())
        demods = [lk.demod for lk in self.locks]
        with overload_guard(self.station, {lk.probe.input: lk.probe.output for lk in self.locks}):
            if self._stream is None or not self._stream.is_open:
                self._stream = hf2.stream(demods).open()  # once, not per poll
            rest = chunk
            if between is not None:
                if every_s is None or not every_s > 0:
                    raise ValueError(f"every_s must be > 0 with between, got {every_s}")
                clk = self.station.clock
                t_end = clk.now() + chunk
                while t_end - clk.now() > every_s + 1e-9:
                    clk.sleep(every_s)
                    between()
                rest = max(t_end - clk.now(), 1e-6)  # a wall clock may oversleep
            rec = self._stream.poll(rest)
        if self.guard is not None:
            ok, over = self.guard.poll()
        else:
            status, _ = hf2.loops.poll_status([lk.pll for lk in self.locks])  # one get
            ok, over = [st.locked for st in status], False
        good = self.guard is None or (all(ok) and not over)
        return TrackedChunk(chunk, [rec[dm] for dm in demods], list(ok), over, good)

    def account(self, c: TrackedChunk) -> None:
        """Count the chunk's time as locked / unlocked and good / flagged."""
        self.total_s += c.duration_s
        if all(c.locked):
            self.locked_s += c.duration_s
        else:
            self.unlocked_s += c.duration_s
        if c.good:
            self.good_s += c.duration_s
        else:
            self.flagged_s += c.duration_s

    def checkpoint(self, where: str) -> bool:
        """With a guard, the run's checkpoint (where it suspends); True if it suspended.

        Raises ``flag_error`` first when flagged chunks exceed ``suspend_timeout_s`` (flags
        that never last to a checkpoint: an intermittent lock or input).
        """
        if self.guard is None:
            return False
        if self.flagged_s > self.suspend_timeout_s:
            raise self.flag_error(self.flagged_s)
        before = len(self.run.suspensions)
        try:
            self.run.checkpoint(where)
        except BaseException:
            self.close()
            raise
        suspended = len(self.run.suspensions) > before
        if suspended:
            self.close()  # the suspension's samples are not data: the next poll subscribes anew
        return suspended

    def close(self) -> None:
        """Unsubscribe the detectors (the next :meth:`record` subscribes them again)."""
        stream, self._stream = self._stream, None
        if stream is not None and stream.is_open:
            stream.close()

    def __enter__(self) -> TrackedRecording:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
            return
        with contextlib.suppress(Exception):  # the recording's error is the one to report
            self.close()


class BlockMeans:
    """Means of consecutive blocks of ``n`` samples, carried across polls of one segment;
    :meth:`gap` drops the partial block (the next poll starts a new segment)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.rest = np.zeros(0)
        self.rest_t = np.zeros(0)
        self.means: list[np.ndarray] = []
        self.segments = 0
        self._open = False

    def add(self, x: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add samples ``x`` at times ``t``; the completed blocks' means and start times."""
        if not self._open and x.size:
            self.segments += 1
            self._open = True
        buf = np.concatenate([self.rest, x])
        buf_t = np.concatenate([self.rest_t, t])
        k = buf.size // self.n
        out = buf[: k * self.n].reshape(k, self.n).mean(axis=1)
        starts = buf_t[: k * self.n : self.n]
        self.rest, self.rest_t = buf[k * self.n :], buf_t[k * self.n :]
        self.means.append(out)
        return out, starts

    def gap(self) -> None:
        """The series breaks here: the partial block is dropped."""
        self.rest, self.rest_t = np.zeros(0), np.zeros(0)
        self._open = False

    def series(self) -> np.ndarray:
        """Every completed block's mean, in order."""
        return np.concatenate(self.means) if self.means else np.zeros(0)


class HeldRows:
    """The rows of a recording's data streams, appended to the run a few polls at a time
    while the station clock runs far ahead of the wall clock (a simulated bench).

    :meth:`add` keeps a poll's columns for a stream; :meth:`poll_done` appends everything
    kept — per stream, the columns concatenated in order: the same datasets as one append
    per poll — at the first poll, then once ``hold_lab_s`` of station-clock time or
    ``hold_wall_s`` of wall time has passed since the last append. On a real bench (the
    two clocks alike) a poll of 0.1 s or more passes the wall limit, so every poll is
    appended at once, as before. On a simulated bench at hundreds of lab seconds per wall
    second a 1 s poll's appends cost ~0.3–0.5 ms of CPU (the checks, the disk-space count,
    the run's subscribers: a truth row per append), a fifth of the poll; held, a few polls
    share them, and the run's truth tables get a row per append. What is held is at most
    ``hold_wall_s`` of wall time: a killed process loses that on top of the run's unflushed
    rows (the run flushes once a wall second). :meth:`flush` appends what is held (when the
    recording ends or breaks, also on an error: the rows taken are data).

    Parameters
    ----------
    clock : Clock
        The station's clock (lab time).
    hold_lab_s, hold_wall_s : float
        Station-clock and wall time after the last append beyond which :meth:`poll_done`
        appends.
    """

    def __init__(
        self, clock: Clock, hold_lab_s: float = HOLD_LAB_S, hold_wall_s: float = HOLD_WALL_S
    ) -> None:
        self.clock = clock
        self.hold_lab_s = float(hold_lab_s)
        self.hold_wall_s = float(hold_wall_s)
        self.appends = 0  # appends made to the streams
        self._held: dict[int, tuple[DataStream, list[dict[str, Any]]]] = {}
        self._lab_s = clock.now()
        self._wall_s = time.monotonic()

    def add(self, stream: DataStream, **columns: Any) -> None:
        """Keep one poll's columns for ``stream`` (as :meth:`DataStream.append` takes
        them)."""
        self._held.setdefault(id(stream), (stream, []))[1].append(columns)

    def poll_done(self) -> None:
        """Append every kept row if the hold is over (call it once per poll)."""
        if (
            not self.appends  # the first poll at once: the first rows (and truth) at the start
            or self.clock.now() - self._lab_s >= self.hold_lab_s - 1e-9
            or time.monotonic() - self._wall_s >= self.hold_wall_s
        ):
            self.flush()

    def flush(self) -> None:
        """Append every kept row now, stream by stream in the order they were first kept."""
        held, self._held = self._held, {}
        self._lab_s, self._wall_s = self.clock.now(), time.monotonic()
        for stream, rows in held.values():
            if len(rows) == 1:
                stream.append(**rows[0])
            else:
                stream.append(**{k: _joined([r[k] for r in rows]) for k in rows[0]})
            self.appends += 1


def _joined(parts: list[Any]) -> np.ndarray:
    """One column of several polls' rows in order (a scalar counts as one row)."""
    if all(isinstance(a, np.ndarray) and a.ndim == 1 for a in parts):
        return np.concatenate(parts)
    return np.concatenate([np.atleast_1d(a) for a in parts])
