"""Suspenders: pause a run while a condition is out of band, resume when it is back.

A :class:`Suspender` is a named condition (a callable returning ``(ok, value, message)``)
with a recovery time and a timeout. Added to a run with
:meth:`~labgyro.run.Run.add_suspender`, it is evaluated at every
:meth:`~labgyro.run.Run.checkpoint`. When one is out of band the checkpoint does not return:
it records the suspension in the file, polls on the run's clock until every suspender has
been back in band for its ``resume_after_s``, closes the record and returns, so the
procedure goes on where it stopped. A suspension lasting ``timeout_s`` raises
:class:`~labgyro.run.SuspendTimeout` (the run ends ``failed``, the message names the
condition).

Instruments are read only through the callables given to the factories
(:func:`threshold_suspender`, :func:`flag_suspender`): this module knows no driver.

File layout (``/entry/suspensions``, an NXlog with one row per suspension):

========== ====== ===============================================================
field      units  meaning
========== ====== ===============================================================
time       s      start, in seconds since the run started (NXlog time axis)
end_time   s      end (NaN while the suspension lasts: a killed run shows it open)
duration   s      ``end_time - time`` (NaN while it lasts)
name              the suspender's name
value             the reading that started it (NaN when not a number)
message           the condition's message at the start
outcome           ``active``, ``resumed``, ``timeout``, ``stopped``, ``interrupted``
                  (a KeyboardInterrupt) or ``error`` (an exception in a condition)
========== ====== ===============================================================
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labgyro.run._writer import STR_DTYPE

__all__ = [
    "Condition",
    "Suspender",
    "Suspension",
    "SuspensionWatch",
    "flag_suspender",
    "read_suspensions",
    "threshold_suspender",
]

_log = logging.getLogger(__name__)

#: A suspender's condition: ``() -> (ok, value, message)``.
Condition = Callable[[], tuple[bool, Any, str]]

#: Name of the suspension record under ``/entry``.
GROUP = "suspensions"

_FIELDS: tuple[tuple[str, Any, str], ...] = (
    ("time", "f8", "s"),
    ("end_time", "f8", "s"),
    ("duration", "f8", "s"),
    ("name", STR_DTYPE, ""),
    ("value", "f8", ""),
    ("message", STR_DTYPE, ""),
    ("outcome", STR_DTYPE, ""),
)


def _nonneg(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    if value < 0:
        raise ValueError(f"{what} must be >= 0, got {value}")
    return float(value)


@dataclass(frozen=True)
class Suspender:
    """A condition that must hold for a run to go on.

    Parameters
    ----------
    name : str
        Names the condition in logs, in the file and in :class:`SuspendTimeout`.
    condition : callable
        ``() -> (ok, value, message)``: ``ok`` True when in band, ``value`` the reading
        (recorded when it is a number), ``message`` what an operator should read
        (e.g. ``"plate temperature 63.1 degC above 60 degC"``). Exceptions propagate: the
        run fails with them (give the driver its own retries).
    timeout_s : float or None
        Longest a suspension may last, from the first out-of-band reading to the resume;
        reaching it raises :class:`SuspendTimeout`. ``None`` waits for ever; ``0`` fails at
        the first out-of-band reading. Otherwise it must exceed ``resume_after_s``.
    resume_after_s : float
        How long the condition must hold, without a break, before the run resumes.
    poll_s : float
        Clock time between two evaluations while suspended (> 0).
    interval_s : float
        Least clock time between two evaluations at checkpoints while in band (0: at every
        checkpoint); for conditions that are slow to read.
    """

    name: str
    condition: Condition
    timeout_s: float | None
    resume_after_s: float = 0.0
    poll_s: float = 1.0
    interval_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ValueError(f"a suspender needs a non-empty name, got {self.name!r}")
        if not callable(self.condition):
            raise TypeError(f"suspender {self.name!r}: condition must be callable")
        resume = _nonneg(self.resume_after_s, f"suspender {self.name!r}: resume_after_s")
        if self.timeout_s is not None:
            timeout = _nonneg(self.timeout_s, f"suspender {self.name!r}: timeout_s")
            if 0 < timeout <= resume:
                raise ValueError(
                    f"suspender {self.name!r}: timeout_s ({timeout} s) must exceed "
                    f"resume_after_s ({resume} s), or no suspension could ever end well"
                )
        if _nonneg(self.poll_s, f"suspender {self.name!r}: poll_s") == 0:
            raise ValueError(f"suspender {self.name!r}: poll_s must be > 0")
        _nonneg(self.interval_s, f"suspender {self.name!r}: interval_s")

    def check(self) -> tuple[bool, Any, str]:
        """Evaluate the condition once; ``(ok, value, message)``.

        Raises
        ------
        TypeError
            The condition did not return a 3-tuple.
        """
        out = self.condition()
        if not isinstance(out, tuple) or len(out) != 3:
            raise TypeError(
                f"suspender {self.name!r}: condition must return (ok, value, message), got {out!r}"
            )
        ok, value, message = out
        return bool(ok), value, str(message)


def _limit_text(value: float, units: str) -> str:
    return f"{value:g} {units}".rstrip()


def threshold_suspender(
    name: str,
    read: Callable[[], float],
    low: float | None = None,
    high: float | None = None,
    *,
    timeout_s: float | None,
    resume_after_s: float = 0.0,
    poll_s: float = 1.0,
    interval_s: float = 0.0,
    units: str = "",
) -> Suspender:
    """A suspender that holds while ``low <= read() <= high`` (either bound may be None).

    A NaN reading is out of band. Example: the plate within 0.5 °C of its set point for 60 s
    before the run goes on, failing after 30 min::

        threshold_suspender("plate temperature", plate.read_temperature_c, 84.5, 85.5,
                            units="degC", resume_after_s=60, timeout_s=1800)
    """
    if low is None and high is None:
        raise ValueError(f"suspender {name!r}: give low, high or both")
    for bound, what in ((low, "low"), (high, "high")):
        if bound is not None and (isinstance(bound, bool) or not math.isfinite(bound)):
            raise ValueError(f"suspender {name!r}: {what} must be a finite number, got {bound!r}")
    if low is not None and high is not None and low > high:
        raise ValueError(f"suspender {name!r}: low ({low}) is above high ({high})")

    def condition() -> tuple[bool, Any, str]:
        value = float(read())
        shown = _limit_text(value, units)
        if math.isnan(value):
            return False, value, f"{name} reads NaN"
        if low is not None and value < low:
            return False, value, f"{name} {shown} below {_limit_text(low, units)}"
        if high is not None and value > high:
            return False, value, f"{name} {shown} above {_limit_text(high, units)}"
        return True, value, f"{name} {shown} in band"

    return Suspender(
        name,
        condition,
        timeout_s=timeout_s,
        resume_after_s=resume_after_s,
        poll_s=poll_s,
        interval_s=interval_s,
    )


def flag_suspender(
    name: str,
    read: Callable[[], bool],
    *,
    ok_when: bool = True,
    timeout_s: float | None,
    resume_after_s: float = 0.0,
    poll_s: float = 1.0,
    interval_s: float = 0.0,
) -> Suspender:
    """A suspender that holds while ``bool(read()) == ok_when``.

    Examples: ``flag_suspender("PLL locked", pll.locked, timeout_s=30)``;
    ``flag_suspender("HF2 input overload", hf2.input_overloaded, ok_when=False,
    resume_after_s=1, timeout_s=60)``.
    """
    want = bool(ok_when)

    def condition() -> tuple[bool, Any, str]:
        value = bool(read())
        if value == want:
            return True, value, f"{name}: {value}"
        return False, value, f"{name}: {value} (needs {want})"

    return Suspender(
        name,
        condition,
        timeout_s=timeout_s,
        resume_after_s=resume_after_s,
        poll_s=poll_s,
        interval_s=interval_s,
    )


@dataclass
class Suspension:
    """One suspension, as recorded in the run file.

    Times are seconds since the run started; ``end_s`` is NaN while it lasts.
    """

    name: str
    start_s: float
    value: float
    message: str
    end_s: float = math.nan
    outcome: str = "active"

    @property
    def duration_s(self) -> float:
        """``end_s - start_s`` (NaN while the suspension lasts)."""
        return self.end_s - self.start_s


def _as_float(value: Any) -> float:
    if isinstance(value, bool | np.bool_):
        return float(value)
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


class _Record:
    """Writes :class:`Suspension` rows into ``/entry/suspensions``."""

    def __init__(self, entry: h5py.Group, start_iso: str) -> None:
        grp = entry.get(GROUP)
        if grp is None:
            grp = entry.create_group(GROUP)
            grp.attrs["NX_class"] = "NXlog"
            grp.attrs["description"] = (
                "one row per suspension of the run: a condition out of band paused it"
            )
            for fname, dtype, units in _FIELDS:
                ds = grp.create_dataset(
                    fname, shape=(0,), maxshape=(None,), chunks=(64,), dtype=dtype
                )
                if units:
                    ds.attrs["units"] = units
            grp["time"].attrs["start"] = start_iso
        elif not isinstance(grp, h5py.Group) or any(f not in grp for f, _, _ in _FIELDS):
            raise ValueError(f"/entry/{GROUP} exists and is not a suspension record")
        self._grp = grp

    def watched(self, names: list[str]) -> None:
        self._grp.attrs.create("suspenders", names, dtype=STR_DTYPE)

    def start(self, s: Suspension) -> int:
        row = int(self._grp["time"].shape[0])
        values = {
            "time": s.start_s,
            "end_time": math.nan,
            "duration": math.nan,
            "name": s.name,
            "value": s.value,
            "message": s.message,
            "outcome": s.outcome,
        }
        for fname, value in values.items():
            ds = self._grp[fname]
            ds.resize((row + 1,))
            ds[row] = value
        return row

    def end(self, row: int, s: Suspension) -> None:
        self._grp["end_time"][row] = s.end_s
        self._grp["duration"][row] = s.duration_s
        self._grp["outcome"][row] = s.outcome


@dataclass
class _Episode:
    suspender: Suspender
    record: Suspension
    row: int
    last_value: Any
    last_message: str
    in_band_since: float | None = None


@dataclass
class WatchState:
    """What :meth:`SuspensionWatch.poll` found."""

    #: Suspensions still open, in start order.
    active: list[Suspension] = field(default_factory=list)
    #: The suspension that reached its timeout (its suspender, its latest reading).
    timed_out: tuple[Suspender, Suspension, str] | None = None
    #: Clock seconds to wait before the next poll (when ``active``).
    wait_s: float = 0.0

    @property
    def suspended(self) -> bool:
        """True while at least one suspension is open."""
        return bool(self.active)


class SuspensionWatch:
    """The suspenders of one run, their open suspensions and their record.

    The run drives it: :meth:`poll` at a checkpoint, then, while :attr:`WatchState.suspended`,
    wait ``wait_s`` on the clock and poll again. Writing into the file goes through
    ``write(fn)``, which runs ``fn`` under the run's lock, flushes and returns its result;
    ``open_record()`` (called inside ``write``) opens the record on first use.
    """

    def __init__(
        self, open_record: Callable[[], _Record], write: Callable[[Callable[[], Any]], Any]
    ) -> None:
        self._open_record = open_record
        self._write = write
        self._record: _Record | None = None
        self._suspenders: dict[str, Suspender] = {}
        self._last_checked: dict[str, float] = {}
        self._active: dict[str, _Episode] = {}
        self.history: list[Suspension] = []

    @property
    def suspenders(self) -> tuple[Suspender, ...]:
        """The suspenders, in the order they were added."""
        return tuple(self._suspenders.values())

    def __bool__(self) -> bool:
        return bool(self._suspenders)

    def _rec(self) -> _Record:
        if self._record is None:
            self._record = self._open_record()
        return self._record

    def add(self, s: Suspender) -> None:
        """Watch ``s`` (names are unique)."""
        if not isinstance(s, Suspender):
            raise TypeError(f"expected a Suspender, got {s!r}")
        if s.name in self._suspenders:
            raise ValueError(f"a suspender named {s.name!r} is already watched")
        self._suspenders[s.name] = s
        names = list(self._suspenders)
        self._write(lambda: self._rec().watched(names))

    def remove(self, name: str) -> None:
        """Stop watching the suspender ``name`` (KeyError if unknown)."""
        if name in self._active:
            raise RuntimeError(f"suspender {name!r} is suspending the run; cannot remove it")
        del self._suspenders[name]
        self._last_checked.pop(name, None)

    def poll(self, now_s: float) -> WatchState:
        """Evaluate the suspenders at clock time ``now_s`` (s since the run started)."""
        for s in list(self._suspenders.values()):
            ep = self._active.get(s.name)
            if ep is None and now_s - self._last_checked.get(s.name, -math.inf) < s.interval_s:
                continue
            ok, value, message = s.check()
            self._last_checked[s.name] = now_s
            if not ok:
                if ep is None:
                    self._start(s, now_s, value, message)
                else:
                    ep.in_band_since = None
                    ep.last_value, ep.last_message = value, message
            elif ep is not None:
                if ep.in_band_since is None:
                    ep.in_band_since = now_s
                if now_s - ep.in_band_since >= s.resume_after_s:
                    self._end(ep, now_s, "resumed")
        state = WatchState(active=[ep.record for ep in self._active.values()])
        for ep in list(self._active.values()):
            timeout = ep.suspender.timeout_s
            if timeout is not None and now_s - ep.record.start_s >= timeout:
                self._end(ep, now_s, "timeout")
                state.timed_out = (ep.suspender, ep.record, ep.last_message)
                return state
        if self._active:
            state.wait_s = self._next_wait(now_s)
        return state

    def close_all(self, now_s: float, outcome: str) -> None:
        """End every open suspension with ``outcome`` (the checkpoint is left by an error)."""
        for ep in list(self._active.values()):
            self._end(ep, now_s, outcome)

    def _next_wait(self, now_s: float) -> float:
        """The poll interval, shortened to land on the nearest resume or timeout instant."""
        wait = min(ep.suspender.poll_s for ep in self._active.values())
        for ep in self._active.values():
            s = ep.suspender
            if ep.in_band_since is not None:
                wait = min(wait, ep.in_band_since + s.resume_after_s - now_s)
            if s.timeout_s is not None:
                wait = min(wait, ep.record.start_s + s.timeout_s - now_s)
        return max(wait, 1e-6)

    def _start(self, s: Suspender, now_s: float, value: Any, message: str) -> None:
        rec = Suspension(s.name, now_s, _as_float(value), message)
        row = int(self._write(lambda: self._rec().start(rec)))
        self._active[s.name] = _Episode(s, rec, row, value, message)
        self.history.append(rec)
        limit = "waits for ever" if s.timeout_s is None else f"fails after {s.timeout_s:g} s"
        _log.warning(
            "run suspended: %s (resumes once in band for %g s, %s)",
            message,
            s.resume_after_s,
            limit,
        )

    def _end(self, ep: _Episode, now_s: float, outcome: str) -> None:
        del self._active[ep.suspender.name]
        ep.record.end_s = now_s
        ep.record.outcome = outcome
        self._write(lambda: self._rec().end(ep.row, ep.record))
        if outcome == "resumed":
            _log.warning(
                "run resumed: %s back in band (suspended %.6g s)",
                ep.suspender.name,
                ep.record.duration_s,
            )
        else:
            _log.error(
                "suspension by %s ended: %s after %.6g s (%s)",
                ep.suspender.name,
                outcome,
                ep.record.duration_s,
                ep.last_message,
            )


def read_suspensions(source: str | os.PathLike[str] | h5py.File | h5py.Group) -> list[Suspension]:
    """The suspensions recorded in a run file (a path, an open file or its ``/entry``).

    Returns an empty list when the run had none.
    """
    if isinstance(source, str | os.PathLike):
        with h5py.File(Path(source), "r") as f:
            return read_suspensions(f)
    entry = source.get("entry", source)
    grp = entry.get(GROUP)
    if not isinstance(grp, h5py.Group):
        return []
    n = int(grp["time"].shape[0])
    cols = {
        fname: (grp[fname].asstr()[()] if dtype is STR_DTYPE else grp[fname][()])
        for fname, dtype, _ in _FIELDS
    }
    return [
        Suspension(
            name=str(cols["name"][i]),
            start_s=float(cols["time"][i]),
            value=float(cols["value"][i]),
            message=str(cols["message"][i]),
            end_s=float(cols["end_time"][i]),
            outcome=str(cols["outcome"][i]),
        )
        for i in range(n)
    ]
