"""The tracking block: a recording of PLL-tracked modes in chunks (one per poll), each chunk's
lock and input-overload state (from the :class:`LockGuard` when the run has suspenders), the
good / flagged / unlocked time, the checkpoint after every chunk where a guarded run suspends;
and block means of a tracked frequency carried across chunks."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from drivers.zurich import DemodStream, DemodSubscription
from labgyro.run import Run
from labgyro.station import Station
from procedures.blocks._lock import Lock, LockGuard
from procedures.blocks._overload import overload_guard

__all__ = [
    "BlockMeans",
    "TrackedChunk",
    "TrackedRecording",
]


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
