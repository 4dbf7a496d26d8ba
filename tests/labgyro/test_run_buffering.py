"""Appended rows are kept in memory between flushes and written at the flush: the file
gets every row, in order, once per flush interval (one resize per column for all the
appends of the interval), before a read, through ``Run.entry`` and when the run closes;
and a table's checked datasets are reused between writes."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from labgyro.core import SimClock
from labgyro.run import DataStream, Field, Run, read_run


class _Station:
    def snapshot(self) -> dict[str, object]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


def _run(path: Path, flush_interval_s: float) -> Run:
    return Run(
        path, procedure="buffer", station=_Station(), clock=SimClock(), sample={},
        settings={}, program_version="t", flush_interval_s=flush_interval_s,
    )  # fmt: skip


def _rows_in_file(stream: DataStream) -> int:
    """Rows in the stream's dataset itself (the writer's own view of the file)."""
    return int(stream._group["t"].shape[0])


def test_rows_wait_for_the_flush_and_all_reach_the_file(tmp_path: Path) -> None:
    path = tmp_path / "b.h5"
    with _run(path, flush_interval_s=3600.0) as run:
        d = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
        for k in range(5):
            t = np.arange(k * 10, (k + 1) * 10, dtype=float)
            d.append(x=np.cos(t), t=t)
        assert len(d) == 50
        assert _rows_in_file(d) == 0  # kept in memory: the interval has not passed
        run.flush(force=True)
        assert _rows_in_file(d) == 50  # one write for the five appends
        d.append(x=[1.0], t=[50.0])
        np.testing.assert_array_equal(d.read("t"), np.arange(51, dtype=float))  # read sees all
        d.append(x=[2.0], t=[51.0])
        assert run.entry["d/t"].shape == (52,)  # a direct reader of /entry too
        d.append(x=[3.0], t=[52.0])  # written when the run closes
    rf = read_run(path)
    t = np.asarray(rf.data["d"]["t"])
    np.testing.assert_array_equal(t, np.arange(53, dtype=float))
    np.testing.assert_array_equal(np.asarray(rf.data["d"]["x"])[:50], np.cos(t[:50]))


def test_a_zero_interval_writes_every_append_at_once(tmp_path: Path) -> None:
    path = tmp_path / "z.h5"
    with _run(path, flush_interval_s=0.0) as run:
        d = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
        for k in range(3):
            d.append(x=[float(k)], t=[float(k)])
            assert _rows_in_file(d) == k + 1


def test_an_aborted_run_keeps_the_rows_appended_before(tmp_path: Path) -> None:
    path = tmp_path / "a.h5"
    with pytest.raises(RuntimeError, match="boom"), _run(path, 3600.0) as run:
        d = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
        d.append(x=np.ones(7), t=np.arange(7.0))
        raise RuntimeError("boom")
    rf = read_run(path)
    assert rf.status == "failed" and len(rf.data["d"]["t"]) == 7


def test_table_datasets_are_reused_and_still_checked(tmp_path: Path) -> None:
    path = tmp_path / "t.h5"
    with _run(path, 0.0) as run:
        for k in range(3):
            run.write_table_rows("sim/tab", [{"a": float(k), "b": k}], units={"a": "V"})
        with pytest.raises(ValueError, match="columns"):
            run.write_table_rows("sim/tab", [{"a": 1.0}], units={"a": "V"})
        with pytest.raises(ValueError, match="units"):
            run.write_table_rows("sim/tab", [{"a": 1.0, "b": 1}], units={"a": "mV"})
        with pytest.raises(TypeError, match="cannot hold"):
            run.write_table_rows("sim/tab", [{"a": 1.0, "b": 1.5}], units={"a": "V"})
        run.write_table("sim/tab", {"a": 9.0, "b": 9}, units={"a": "V"})
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["entry/sim/tab/a"][()], [0.0, 1.0, 2.0, 9.0])
        np.testing.assert_array_equal(f["entry/sim/tab/b"][()], [0, 1, 2, 9])
        assert f["entry/sim/tab/a"].attrs["units"] == "V"


def _counting_flushes(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """HDF5 flushes of every file from now on (one entry per ``h5py.File.flush``)."""
    calls: list[int] = []
    original = h5py.File.flush

    def counted(self: h5py.File) -> None:
        calls.append(1)
        original(self)

    monkeypatch.setattr(h5py.File, "flush", counted)
    return calls


FIELDS = [Field("x", "V"), Field("t", "s")]


def test_data_groups_made_in_a_deferred_block_are_flushed_once_at_its_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each create_data forces a flush; inside ``flushes_deferred`` (nested too) they are
    one flush when the outer block ends."""
    path = tmp_path / "deferred.h5"
    with _run(path, flush_interval_s=3600.0) as run:
        calls = _counting_flushes(monkeypatch)
        run.create_data("a", FIELDS, signal="x", axes=["t"])
        assert len(calls) == 1  # alone: flushed at once
        with run.flushes_deferred():
            run.create_data("b", FIELDS, signal="x", axes=["t"])
            with run.flushes_deferred():
                run.create_data("c", FIELDS, signal="x", axes=["t"])
            run.create_data("d", FIELDS, signal="x", axes=["t"])
            assert len(calls) == 1
        assert len(calls) == 2
        with run.flushes_deferred():
            pass  # nothing forced: no flush
        assert len(calls) == 2


def test_a_deferred_block_that_raises_leaves_the_flush_to_the_run_exit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "raised.h5"
    with _run(path, flush_interval_s=3600.0) as run:
        calls = _counting_flushes(monkeypatch)
        with pytest.raises(ZeroDivisionError), run.flushes_deferred():
            run.create_data("b", FIELDS, signal="x", axes=["t"])
            _ = 1 / 0
        assert calls == []
        run.create_data("c", FIELDS, signal="x", axes=["t"])  # no longer deferred
        assert len(calls) == 1
    assert {"b", "c"} <= set(read_run(path).data)  # the run's exit flushed and closed it
