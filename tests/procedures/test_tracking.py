"""The tracking block's held rows (:class:`procedures.blocks.HeldRows`): a few polls per
append while the station clock runs ahead of the wall clock, every poll at once otherwise."""

from __future__ import annotations

from typing import Any

import numpy as np

from labgyro.core import SimClock
from procedures.blocks import HeldRows


class _Stream:
    """A data stream's append, recorded."""

    def __init__(self) -> None:
        self.calls: list[dict[str, np.ndarray]] = []

    def append(self, **columns: Any) -> None:
        self.calls.append({k: np.asarray(v) for k, v in columns.items()})


def _poll_rows(k: int) -> dict[str, np.ndarray]:
    t = k + np.arange(3) / 3.0
    return {"time": t, "frequency": 40e3 + 0.01 * t, "locked": np.ones(3, dtype=np.int8)}


def test_polls_are_appended_together_on_a_fast_clock_with_the_same_rows() -> None:
    """1 s polls on a simulated clock (no wall time passes) with a 4 s hold: the first
    poll at once (the run's first rows at its start), then one append per 4 polls (the
    rest at the flush), two streams appended together, their columns the polls'
    concatenated in order, dtypes kept."""
    clock = SimClock()
    held = HeldRows(clock, hold_lab_s=4.0, hold_wall_s=3600.0)
    rows, means = _Stream(), _Stream()
    for k in range(10):
        clock.sleep(1.0)
        held.add(rows, **_poll_rows(k))  # type: ignore[arg-type]
        if k % 2:
            held.add(means, time=np.array([k - 1.0]), frequency=np.array([40e3 + k]))  # type: ignore[arg-type]
        held.poll_done()
        assert len(rows.calls) == 1 + k // 4
    held.flush()
    held.flush()  # nothing held: no empty append
    assert len(rows.calls) == 4 and len(means.calls) == 3 and held.appends == 7
    assert [c["time"].size for c in rows.calls] == [3, 12, 12, 3]
    for name in ("time", "frequency", "locked"):
        got = np.concatenate([c[name] for c in rows.calls])
        want = np.concatenate([_poll_rows(k)[name] for k in range(10)])
        np.testing.assert_array_equal(got, want)
        assert got.dtype == want.dtype
    np.testing.assert_array_equal(
        np.concatenate([c["time"] for c in means.calls]), [0.0, 2.0, 4.0, 6.0, 8.0]
    )


def test_every_poll_is_appended_at_once_when_wall_time_passes_as_on_a_real_bench() -> None:
    """Wall time at least ``hold_wall_s`` per poll (a real bench's 0.1-1 s polls against
    the default 0.05 s): each poll's rows are appended at its own poll, as one append."""
    clock = SimClock()
    held = HeldRows(clock, hold_lab_s=4.0, hold_wall_s=0.0)
    rows = _Stream()
    for k in range(3):
        clock.sleep(1.0)
        held.add(rows, **_poll_rows(k))  # type: ignore[arg-type]
        held.poll_done()
        assert len(rows.calls) == k + 1
        np.testing.assert_array_equal(rows.calls[-1]["time"], _poll_rows(k)["time"])


def test_scalars_and_arrays_of_held_polls_join_as_one_row_each() -> None:
    """A poll's scalar column counts as one row (as :meth:`DataStream.append` takes it)."""
    clock = SimClock()
    held = HeldRows(clock, hold_lab_s=4.0, hold_wall_s=3600.0)
    rows = _Stream()
    held.add(rows, time=0.0, frequency=np.array([1.0]))  # type: ignore[arg-type]
    held.poll_done()  # the first poll at once
    held.add(rows, time=1.0, frequency=np.array([2.0]))  # type: ignore[arg-type]
    held.add(rows, time=np.array([2.0, 3.0]), frequency=np.array([3.0, 4.0]))  # type: ignore[arg-type]
    held.flush()
    assert [c["time"].tolist() for c in rows.calls] == [0.0, [1.0, 2.0, 3.0]]
    assert rows.calls[1]["frequency"].tolist() == [2.0, 3.0, 4.0]
