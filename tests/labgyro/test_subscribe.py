"""Tests of Run.subscribe (RunEvent delivery) and Run.write_table."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.core import SimClock
from labgyro.run import (
    Field,
    Result,
    Run,
    RunEvent,
    RunStateError,
    RunSubscriber,
    StopRequested,
    read_run,
    read_tree,
)
from labgyro.run import __all__ as run_all


class Station:
    def snapshot(self) -> dict[str, Any]:
        return {"hf2li": {"serial": "dev1"}}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


def make_run(path: Path, **kwargs: Any) -> Run:
    return Run(
        path,
        procedure="toy",
        station=Station(),
        clock=SimClock(start_epoch=1_700_000_000.0),
        sample={"name": "G7"},
        settings={"n": 3},
        program_version="0.1.0",
        **kwargs,
    )


class Recorder:
    def __init__(self) -> None:
        self.events: list[RunEvent] = []

    def __call__(self, event: RunEvent) -> None:
        self.events.append(event)

    @property
    def kinds(self) -> list[str]:
        return [e.kind for e in self.events]


def _body(run: Run) -> None:
    data = run.create_data(
        "rate", [Field("t", "s"), Field("rate", "deg/s")], signal="rate", axes=["t"]
    )
    data.append(t=[0.0, 1.0], rate=[0.1, 0.2])
    data.append(t=2.0, rate=0.3)
    run.write_results({"arw": Result(0.12, "deg/sqrt(h)")})


def test_exported() -> None:
    for name in ("RunEvent", "RunSubscriber"):
        assert name in run_all
    sub: RunSubscriber = Recorder()
    assert callable(sub)


def test_events_in_order_on_normal_exit(tmp_path: Path) -> None:
    rec = Recorder()
    run = make_run(tmp_path / "a.nxs")
    run.subscribe(rec)
    with run:
        assert rec.kinds == ["open"]
        _body(run)
    assert rec.kinds == ["open", "append", "append", "results", "close"]
    assert all(e.run is run for e in rec.events)
    first, second = rec.events[1], rec.events[2]
    assert first.name == "rate" and second.name == "rate"
    np.testing.assert_allclose(first.data["rate"], [0.1, 0.2])
    np.testing.assert_allclose(second.data["t"], [2.0])
    assert rec.events[3].data["arw"] == Result(0.12, "deg/sqrt(h)")
    assert rec.events[-1].status == "completed"
    assert rec.events[0].status is None and rec.events[0].name is None


@pytest.mark.parametrize(
    ("exc", "status"),
    [
        (ValueError("boom"), "failed"),
        (KeyboardInterrupt(), "aborted"),
    ],
)
def test_close_carries_final_status_on_exceptions(
    tmp_path: Path, exc: BaseException, status: str
) -> None:
    rec = Recorder()
    run = make_run(tmp_path / "b.nxs")
    run.subscribe(rec)
    with pytest.raises(type(exc)), run:
        _body(run)
        raise exc
    assert rec.kinds == ["open", "append", "append", "results", "close"]
    assert rec.events[-1].status == status == read_run(run.path).status


def test_close_on_stop_requested(tmp_path: Path) -> None:
    rec = Recorder()
    run = make_run(tmp_path / "c.nxs", handle_sigint=False)
    run.subscribe(rec)
    with pytest.raises(StopRequested), run:
        stream = run.create_data("d", [Field("t", "s"), Field("x", "V")], signal="x", axes=["t"])
        run.request_stop("operator")
        stream.append(t=0.0, x=1.0)  # written, delivered, then the implicit checkpoint
    assert rec.kinds == ["open", "append", "close"]
    assert rec.events[-1].status == "aborted"


def test_subscribe_while_open_gets_open_at_once(tmp_path: Path) -> None:
    rec = Recorder()
    with make_run(tmp_path / "d.nxs") as run:
        run.subscribe(rec)
        assert rec.kinds == ["open"]
        _body(run)
    assert rec.kinds == ["open", "append", "append", "results", "close"]
    with pytest.raises(RunStateError):
        run.subscribe(Recorder())


def test_no_close_without_open(tmp_path: Path) -> None:
    class Broken(Station):
        def snapshot(self) -> dict[str, Any]:
            raise RuntimeError("no snapshot")

    rec = Recorder()
    run = Run(
        tmp_path / "e.nxs",
        procedure="toy",
        station=Broken(),
        clock=SimClock(),
        sample={},
        settings={},
        program_version="0",
    )
    run.subscribe(rec)
    with pytest.raises(RuntimeError), run:
        pass
    assert rec.kinds == []


def test_raising_subscriber_is_detached_and_logged(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    calls: list[str] = []

    def bad(event: RunEvent) -> None:
        calls.append(event.kind)
        if event.kind == "append":
            raise RuntimeError("subscriber bug")

    rec = Recorder()
    run = make_run(tmp_path / "f.nxs")
    run.subscribe(bad)
    run.subscribe(rec)
    with caplog.at_level(logging.ERROR, logger="labgyro.run"), run:
        _body(run)
    assert calls == ["open", "append"]  # detached at its first failure
    assert rec.kinds == ["open", "append", "append", "results", "close"]
    assert run.status == "completed"
    assert any("detached" in r.getMessage() for r in caplog.records)
    rf = read_run(run.path)
    assert rf.status == "completed"
    np.testing.assert_allclose(rf.data["rate"]["rate"], [0.1, 0.2, 0.3])


def test_raising_at_close_still_finishes(tmp_path: Path) -> None:
    def bad(event: RunEvent) -> None:
        if event.kind == "close":
            raise RuntimeError("late bug")

    run = make_run(tmp_path / "g.nxs")
    run.subscribe(bad)
    with run:
        _body(run)
    assert read_run(run.path).status == "completed"


def test_subscribe_rejects_non_callable(tmp_path: Path) -> None:
    with pytest.raises(TypeError):
        make_run(tmp_path / "h.nxs").subscribe(42)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- write_table


def test_write_table_layout_and_read_back(tmp_path: Path) -> None:
    path = tmp_path / "t.nxs"
    with make_run(path) as run:
        run.write_table(
            "sim_truth/rate",
            {"t": 0.0, "f_hz": 24_000.5, "n": 1, "ok": True, "mode": "drive"},
            units={"t": "s", "f_hz": "Hz"},
        )
        run.write_table(
            "sim_truth/rate", {"t": 1.0, "f_hz": 24_001.0, "n": 2, "ok": False, "mode": "sense"}
        )
    with h5py.File(path, "r") as f:
        grp = f["/entry/sim_truth/rate"]
        assert grp.attrs["NX_class"] == "NXcollection"
        assert f["/entry/sim_truth"].attrs["NX_class"] == "NXcollection"
        assert grp["t"].maxshape == (None,)
        assert grp["t"].attrs["units"] == "s"
        assert grp["f_hz"].attrs["units"] == "Hz"
        assert "units" not in grp["n"].attrs
        np.testing.assert_allclose(grp["f_hz"][()], [24_000.5, 24_001.0])
        assert grp["n"].dtype.kind == "i"
        assert grp["ok"].dtype == np.dtype(bool)
        assert list(grp["mode"].asstr()[()]) == ["drive", "sense"]
        tree = read_tree(f["/entry/sim_truth"])
    assert tree["rate"]["n"] == [1, 2]
    assert tree["rate"]["ok"] == [True, False]
    assert read_run(path).status == "completed"


def test_write_table_from_a_subscriber(tmp_path: Path) -> None:
    def truth(event: RunEvent) -> None:
        if event.kind == "append":
            n = len(event.data["t"])
            event.run.write_table(f"sim_truth/{event.name}", {"rows": n})
        elif event.kind == "close":
            event.run.write_table("sim_truth/closing", {"status": str(event.status)})

    path = tmp_path / "s.nxs"
    run = make_run(path)
    run.subscribe(truth)
    with run:
        _body(run)
    with h5py.File(path, "r") as f:
        assert list(f["/entry/sim_truth/rate/rows"][()]) == [2, 1]
        assert list(f["/entry/sim_truth/closing/status"].asstr()[()]) == ["completed"]


def test_write_table_validation(tmp_path: Path) -> None:
    run = make_run(tmp_path / "v.nxs")
    with pytest.raises(RunStateError):
        run.write_table("x", {"a": 1.0})
    with run:
        run.write_table("x", {"a": 1.0, "b": 2})
        with pytest.raises(ValueError, match="columns"):
            run.write_table("x", {"a": 1.0})
        with pytest.raises(TypeError):
            run.write_table("x", {"a": "text", "b": 1})
        with pytest.raises(TypeError):
            run.write_table("x", {"a": 1.0, "b": 2.5})  # float into an int column
        with pytest.raises(TypeError):
            run.write_table("y", {"a": [1.0, 2.0]})  # type: ignore[dict-item]
        with pytest.raises(ValueError):
            run.write_table("y", {})
        with pytest.raises(ValueError):
            run.write_table("a//b", {"a": 1.0})
        with pytest.raises(ValueError, match="units"):
            run.write_table("x", {"a": 1.0, "b": 3}, units={"a": "V"})
        run.write_table("x", {"a": 3, "b": True})  # int into float, bool into int: same kind
    with h5py.File(run.path, "r") as f:
        np.testing.assert_allclose(f["/entry/x/a"][()], [1.0, 3.0])
        assert "y" not in f["/entry"]
