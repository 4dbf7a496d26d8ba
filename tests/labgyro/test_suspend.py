"""Suspenders: a run pauses at its checkpoints while a condition is out of band."""

from __future__ import annotations

import math
import os
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.core import SimClock
from labgyro.run import (
    Field,
    Run,
    RunAborted,
    StopRequested,
    Suspender,
    SuspendTimeout,
    flag_suspender,
    read_run,
    read_suspensions,
    threshold_suspender,
)


class FakeStation:
    def __init__(self) -> None:
        self.calls: list[str] = []

    def snapshot(self) -> dict[str, Any]:
        return {"plate": {"setpoint_c": 85.0}}

    def safe_state(self) -> dict[str, str | None]:
        self.calls.append("safe_state")
        return {"plate": None}


def make_run(path: Path, station: FakeStation, clock: SimClock) -> Run:
    return Run(
        path,
        procedure="thermal",
        station=station,
        clock=clock,
        sample={"name": "die"},
        settings={},
        program_version="0.0",
    )


def plate(clock: SimClock, hot: Callable[[float], bool]) -> Callable[[], float]:
    """A plate temperature reader: 90 °C while ``hot(t)``, else 85 °C."""
    return lambda: 90.0 if hot(clock.now()) else 85.0


def steps(run: Run, clock: SimClock, n: int, dt: float = 20.0) -> list[float]:
    """A procedure: ``n`` steps of ``dt`` s, a checkpoint and a data row before each."""
    data = run.create_data("steps", [Field("t", "s"), Field("k", "1")], signal="k", axes=["t"])
    starts = []
    for k in range(n):
        run.checkpoint(f"step {k}")
        starts.append(clock.now())
        data.append(t=clock.now(), k=float(k))
        clock.sleep(dt)
    return starts


def test_out_of_band_then_recovers_the_run_goes_on(tmp_path: Path) -> None:
    path = tmp_path / "recover.h5"
    clock = SimClock(start_epoch=1.7e9)
    station = FakeStation()
    reader = plate(clock, lambda t: 100.0 <= t < 160.0)
    with make_run(path, station, clock) as run:
        run.add_suspender(
            threshold_suspender(
                "plate temperature",
                reader,
                84.0,
                86.0,
                units="degC",
                resume_after_s=30.0,
                timeout_s=600.0,
                poll_s=5.0,
            )
        )
        starts = steps(run, clock, 10)
    # steps 0-4 at 0..80 s; step 5 waits at 100 s until 160 s + 30 s in band
    assert starts[:5] == [0.0, 20.0, 40.0, 60.0, 80.0]
    assert starts[5] == pytest.approx(190.0)
    assert starts[9] == pytest.approx(270.0)
    assert run.status == "completed"
    assert station.calls == ["safe_state"]

    (s,) = read_suspensions(path)
    assert s.name == "plate temperature"
    assert s.start_s == pytest.approx(100.0)
    assert s.end_s == pytest.approx(190.0)
    assert s.duration_s == pytest.approx(90.0)
    assert s.value == 90.0
    assert s.message == "plate temperature 90 degC above 86 degC"
    assert s.outcome == "resumed"
    assert run.suspensions == (s,)

    rf = read_run(path)
    assert rf.status == "completed"
    np.testing.assert_array_equal(rf.data["steps"]["k"], np.arange(10.0))
    with h5py.File(path, "r") as f:
        grp = f["entry/suspensions"]
        assert grp.attrs["NX_class"] == "NXlog"
        assert grp["time"].attrs["units"] == "s"
        assert grp["duration"][0] == pytest.approx(90.0)
        assert list(grp.attrs["suspenders"]) == ["plate temperature"]


def test_never_recovers_suspend_timeout_fails_the_run(tmp_path: Path) -> None:
    path = tmp_path / "timeout.h5"
    clock = SimClock()
    station = FakeStation()
    reader = plate(clock, lambda t: t >= 40.0)
    done: list[float] = []
    with pytest.raises(SuspendTimeout) as excinfo, make_run(path, station, clock) as run:
        run.add_suspender(
            threshold_suspender(
                "plate temperature",
                reader,
                high=86.0,
                units="degC",
                resume_after_s=30.0,
                timeout_s=120.0,
                poll_s=7.0,
            )
        )
        done = steps(run, clock, 10)
    assert done == []  # steps() never returned
    exc = excinfo.value
    assert isinstance(exc, RunAborted) and not isinstance(exc, KeyboardInterrupt)
    assert exc.name == "plate temperature"
    assert clock.now() == pytest.approx(160.0)  # 40 s + the 120 s timeout, not a poll later
    assert station.calls == ["safe_state"]
    assert run.status == "failed"
    rf = read_run(path)
    assert rf.status == "failed"
    assert rf.abort_reason == (
        "SuspendTimeout: suspender 'plate temperature' stayed out of band for 120 s "
        "(timeout 120 s): plate temperature 90 degC above 86 degC"
    )
    (s,) = read_suspensions(path)
    assert (s.start_s, s.end_s, s.outcome) == (40.0, 160.0, "timeout")
    np.testing.assert_array_equal(rf.data["steps"]["k"], [0.0, 1.0])


def test_flapping_condition_restarts_the_recovery_time(tmp_path: Path) -> None:
    clock = SimClock()
    # out of band 10-20 s, back in 20-30 s (shorter than resume_after_s), out 30-50 s
    hot = [(10.0, 20.0), (30.0, 50.0)]
    reader = plate(clock, lambda t: any(a <= t < b for a, b in hot))
    with make_run(tmp_path / "flap.h5", FakeStation(), clock) as run:
        run.add_suspender(
            threshold_suspender(
                "plate", reader, 84.0, 86.0, resume_after_s=15.0, timeout_s=300.0, poll_s=1.0
            )
        )
        starts = steps(run, clock, 3, dt=10.0)
    assert starts == [0.0, pytest.approx(65.0), pytest.approx(75.0)]
    (s,) = run.suspensions
    assert (s.start_s, s.end_s) == (pytest.approx(10.0), pytest.approx(65.0))


def test_two_suspenders_resume_when_both_hold(tmp_path: Path) -> None:
    path = tmp_path / "two.h5"
    clock = SimClock()
    pll_locked = lambda: not (5.0 <= clock.now() < 12.0)  # noqa: E731
    overload = lambda: 8.0 <= clock.now() < 25.0  # noqa: E731
    with make_run(path, FakeStation(), clock) as run:
        run.add_suspender(flag_suspender("PLL locked", pll_locked, timeout_s=60.0, poll_s=0.5))
        run.add_suspender(
            flag_suspender(
                "HF2 input overload",
                overload,
                ok_when=False,
                resume_after_s=2.0,
                timeout_s=60.0,
                poll_s=0.5,
            )
        )
        starts = steps(run, clock, 3, dt=6.0)
    # step 1 at 6 s: PLL unlocked (5-12 s); the overload starts at 8 s while suspended
    # and clears at 25 s; + 2 s in band -> 27 s
    assert starts == [0.0, pytest.approx(27.0), pytest.approx(33.0)]
    recs = {s.name: s for s in read_suspensions(path)}
    assert recs["PLL locked"].start_s == 6.0 and recs["PLL locked"].end_s == 12.0
    assert recs["PLL locked"].message == "PLL locked: False (needs True)"
    assert recs["PLL locked"].value == 0.0
    assert recs["HF2 input overload"].start_s == 8.0
    assert recs["HF2 input overload"].end_s == pytest.approx(27.0)
    assert recs["HF2 input overload"].message == "HF2 input overload: True (needs False)"
    assert all(s.outcome == "resumed" for s in recs.values())


def test_an_open_suspension_is_in_the_file_while_it_lasts(tmp_path: Path) -> None:
    clock = SimClock()
    seen: list[tuple[float, str]] = []
    holder: dict[str, Run] = {}

    def condition() -> tuple[bool, Any, str]:
        t = clock.now()
        run = holder["run"]
        if "suspensions" in run.entry and run.entry["suspensions/time"].shape[0]:
            grp = run.entry["suspensions"]
            seen.append((float(grp["end_time"][0]), grp["outcome"].asstr()[0]))
        return (t < 3.0 or t >= 6.0), t, f"t = {t}"

    with make_run(tmp_path / "open.h5", FakeStation(), clock) as run:
        holder["run"] = run
        run.add_suspender(Suspender("clock", condition, timeout_s=None, poll_s=1.0))
        steps(run, clock, 3, dt=2.0)
    assert len(seen) == 2  # the polls at 5 s and 6 s saw the open record
    assert all(math.isnan(end) and out == "active" for end, out in seen)
    (s,) = run.suspensions
    assert (s.start_s, s.end_s, s.outcome) == (4.0, 6.0, "resumed")


def test_ctrl_c_while_suspended_stops_the_run(tmp_path: Path) -> None:
    if sys.platform == "win32":  # pragma: no cover
        pytest.skip("needs POSIX SIGINT")
    path = tmp_path / "stop.h5"
    clock = SimClock()
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)

    def condition() -> tuple[bool, Any, str]:
        if clock.now() >= 30.0:
            os.kill(os.getpid(), signal.SIGINT)  # the operator gives up waiting
        return clock.now() < 10.0, clock.now(), "never again"

    try:
        with (
            pytest.raises(StopRequested, match="while suspended"),
            make_run(path, FakeStation(), clock) as run,
        ):
            run.add_suspender(Suspender("cond", condition, timeout_s=3600.0, poll_s=5.0))
            steps(run, clock, 5)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert clock.now() == pytest.approx(35.0)
    assert read_run(path).status == "aborted"
    (s,) = read_suspensions(path)
    assert (s.start_s, s.end_s, s.outcome) == (20.0, 35.0, "stopped")


def test_error_in_a_condition_fails_the_run_and_closes_the_record(tmp_path: Path) -> None:
    path = tmp_path / "err.h5"
    clock = SimClock()

    def condition() -> tuple[bool, Any, str]:
        if clock.now() >= 12.0:
            raise OSError("plate: no answer to IN_PV_1")
        return clock.now() < 5.0, 0.0, "x"

    with pytest.raises(OSError, match="no answer"), make_run(path, FakeStation(), clock) as run:
        run.add_suspender(Suspender("plate", condition, timeout_s=100.0, poll_s=4.0))
        steps(run, clock, 3, dt=10.0)
    assert read_run(path).status == "failed"
    (s,) = read_suspensions(path)
    assert (s.start_s, s.end_s, s.outcome) == (10.0, 14.0, "error")


def test_interval_limits_reads_while_in_band(tmp_path: Path) -> None:
    clock = SimClock()
    reads: list[float] = []

    def read() -> float:
        reads.append(clock.now())
        return 85.0

    with make_run(tmp_path / "interval.h5", FakeStation(), clock) as run:
        run.add_suspender(
            threshold_suspender("plate", read, 80.0, 90.0, timeout_s=None, interval_s=10.0)
        )
        for _ in range(30):
            run.checkpoint()
            clock.sleep(1.0)
    assert reads == [0.0, 10.0, 20.0]


def test_remove_suspender_and_duplicates(tmp_path: Path) -> None:
    clock = SimClock()
    s = flag_suspender("PLL locked", lambda: False, timeout_s=1.0)
    with make_run(tmp_path / "rm.h5", FakeStation(), clock) as run:
        run.add_suspender(s)
        with pytest.raises(ValueError, match="already watched"):
            run.add_suspender(flag_suspender("PLL locked", lambda: True, timeout_s=1.0))
        run.remove_suspender("PLL locked")
        run.checkpoint()  # PLL off: no longer a reason to wait
        assert run.suspenders == ()
        with pytest.raises(KeyError):
            run.remove_suspender("PLL locked")
    assert run.suspensions == ()


def test_zero_timeout_fails_at_the_first_bad_reading(tmp_path: Path) -> None:
    clock = SimClock()
    with (
        pytest.raises(SuspendTimeout, match="over-temperature"),
        make_run(tmp_path / "zero.h5", FakeStation(), clock) as run,
    ):
        run.add_suspender(
            flag_suspender("plate over-temperature", lambda: True, ok_when=False, timeout_s=0)
        )
        run.checkpoint()
    assert clock.now() == 0.0


def test_validation() -> None:
    ok: Callable[[], tuple[bool, Any, str]] = lambda: (True, 1.0, "")  # noqa: E731
    with pytest.raises(ValueError, match="must exceed"):
        Suspender("a", ok, timeout_s=10.0, resume_after_s=10.0)
    with pytest.raises(ValueError, match="poll_s"):
        Suspender("a", ok, timeout_s=None, poll_s=0.0)
    with pytest.raises(ValueError, match="non-empty name"):
        Suspender(" ", ok, timeout_s=None)
    with pytest.raises(ValueError, match="finite"):
        Suspender("a", ok, timeout_s=math.inf)
    with pytest.raises(ValueError, match="low, high or both"):
        threshold_suspender("t", lambda: 1.0, timeout_s=None)
    with pytest.raises(ValueError, match="above high"):
        threshold_suspender("t", lambda: 1.0, 2.0, 1.0, timeout_s=None)
    with pytest.raises(TypeError, match=r"\(ok, value, message\)"):
        bad: Any = lambda: True  # noqa: E731
        Suspender("a", bad, timeout_s=None).check()
    nan = threshold_suspender("t", lambda: math.nan, 0.0, 1.0, timeout_s=None)
    assert nan.check()[0] is False and "NaN" in nan.check()[2]


def test_add_suspender_needs_a_running_run(tmp_path: Path) -> None:
    run = make_run(tmp_path / "x.h5", FakeStation(), SimClock())
    from labgyro.run import RunStateError

    with pytest.raises(RunStateError):
        run.add_suspender(flag_suspender("f", lambda: True, timeout_s=None))
    with pytest.raises(RunStateError):
        run.checkpoint()


@pytest.fixture(autouse=True)
def _no_wall_sleep(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Suspensions wait on the run's clock, never in wall time."""
    import time

    from labgyro.run import source_revision

    source_revision()  # cached: its git subprocess polls with time.sleep

    def forbidden(_s: float) -> None:  # pragma: no cover - a failure
        raise AssertionError("time.sleep called")

    monkeypatch.setattr(time, "sleep", forbidden)
    yield
