"""Two-stage Ctrl-C of a run, with real SIGINTs sent to this process (and to a CLI child)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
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
    read_run,
)
from labgyro.run._interrupt import (
    ABANDON_MESSAGE,
    CLEANUP_MESSAGE,
    IMMEDIATE_MESSAGE,
    STOP_MESSAGE,
    TwoStageSigint,
)

pytestmark = pytest.mark.skipif(
    not hasattr(signal, "SIGINT") or sys.platform == "win32", reason="needs POSIX SIGINT"
)

REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def python_sigint() -> Iterator[None]:
    """Python's own Ctrl-C handler, whatever the test runner inherited (e.g. SIG_IGN)."""
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


class FakeStation:
    def __init__(self, on_safe: Any = None) -> None:
        self.calls: list[str] = []
        self._on_safe = on_safe

    def snapshot(self) -> dict[str, Any]:
        return {"hf2li": {"amplitude_v": 0.1}}

    def safe_state(self) -> dict[str, str | None]:
        self.calls.append("safe_state")
        if self._on_safe is not None:
            self._on_safe()
        self.calls.append("safe_state done")
        return {"hf2li": None}


def make_run(path: Path, station: FakeStation, clock: SimClock, **kw: Any) -> Run:
    return Run(
        path,
        procedure="test",
        station=station,
        clock=clock,
        sample={"name": "die"},
        settings={},
        program_version="0.0",
        **kw,
    )


def ctrl_c() -> None:
    """Send SIGINT to this process and give Python the chance to run its handler."""
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.01)  # the Python-level handler runs here at the latest


def _str(ds: h5py.Dataset) -> str:
    return str(ds.asstr()[()])


# --------------------------------------------------------------------------- first press


def test_first_ctrl_c_stops_at_the_next_checkpoint(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "stop.h5"
    station = FakeStation()
    clock = SimClock(start_epoch=1.7e9)
    done: list[int] = []
    with pytest.raises(StopRequested) as excinfo, make_run(path, station, clock) as run:
        assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler
        for k in range(10):
            run.checkpoint(f"step {k}")
            if k == 3:
                ctrl_c()  # no exception here: the step goes on to its end
                assert run.stop_requested
                assert run.stop_reason == "Ctrl-C"
            clock.sleep(1.0)
            done.append(k)
    assert done == [0, 1, 2, 3]
    exc = excinfo.value
    assert isinstance(exc, RunAborted) and isinstance(exc, KeyboardInterrupt)
    assert exc.where == "checkpoint 'step 4'" and exc.source == "ctrl-c"
    assert station.calls == ["safe_state", "safe_state done"]
    assert run.status == "aborted"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    rf = read_run(path)
    assert rf.status == "aborted"
    assert rf.abort_reason == (
        "StopRequested: stopped by user at a checkpoint (checkpoint 'step 4'): Ctrl-C"
    )
    assert rf.all_safe is True
    with h5py.File(path, "r") as f:
        req = f["entry/stop_request"]
        assert _str(req) == "Ctrl-C"
        assert req.attrs["source"] == "ctrl-c"
        assert req.attrs["time_s"] == pytest.approx(3.0)
        assert bool(req.attrs["delivered"]) is True
    err = capfd.readouterr().err
    assert STOP_MESSAGE in err
    assert IMMEDIATE_MESSAGE not in err


def test_data_append_is_an_implicit_checkpoint_once(tmp_path: Path) -> None:
    path = tmp_path / "implicit.h5"
    station = FakeStation()
    clock = SimClock()
    cleanup_ran = False
    with (
        pytest.raises(StopRequested, match="after appending to 'rate'"),
        make_run(path, station, clock) as run,
    ):
        data = run.create_data(
            "rate", [Field("t", "s"), Field("rate", "deg/s")], signal="rate", axes=["t"]
        )
        try:
            data.append(t=0.0, rate=1.0)
            ctrl_c()
            data.append(t=1.0, rate=2.0)  # written, then StopRequested
            pytest.fail("the append after Ctrl-C must raise")  # pragma: no cover
        finally:
            # cleanup code that appends, logs and waits is not cut short a second time
            data.append(t=2.0, rate=0.0)
            run.log("drive_off", 1.0, units="1")
            run.sleep(5.0)
            cleanup_ran = True
    assert cleanup_ran
    rf = read_run(path)
    np.testing.assert_array_equal(rf.data["rate"]["t"], [0.0, 1.0, 2.0])
    assert rf.status == "aborted"
    assert rf.logs["drive_off"]["value"].tolist() == [1.0]
    assert station.calls == ["safe_state", "safe_state done"]


def test_explicit_checkpoint_raises_until_the_end(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A procedure that swallows the stop still stops at its next checkpoint; a procedure
    that handles it and returns completes, and the file notes the request."""
    path = tmp_path / "again.h5"
    with make_run(path, FakeStation(), SimClock()) as run:
        ctrl_c()
        for _ in range(3):
            with pytest.raises(StopRequested):
                run.checkpoint()
    rf = read_run(path)
    assert rf.status == "completed"
    with h5py.File(path, "r") as f:
        assert _str(f["entry/stop_request"]) == "Ctrl-C"
    assert any("came after the last checkpoint" in r.message for r in caplog.records)


def test_run_sleep_ends_early_on_ctrl_c(tmp_path: Path) -> None:
    class TriggerClock(SimClock):
        """Presses Ctrl-C once simulated time reaches 10 s."""

        fired = False

        def sleep(self, duration_s: float) -> None:
            super().sleep(duration_s)
            if self.now() >= 10.0 and not self.fired:
                self.fired = True
                ctrl_c()

    clock = TriggerClock()
    with (
        pytest.raises(StopRequested, match="while waiting"),
        make_run(tmp_path / "sleep.h5", FakeStation(), clock) as run,
    ):
        run.sleep(3600.0, slice_s=2.0)
    assert 10.0 <= clock.now() <= 12.0


# --------------------------------------------------------------------------- second press


def test_second_ctrl_c_interrupts_immediately(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "now.h5"
    station = FakeStation()
    clock = SimClock()
    reached: list[str] = []
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt) as excinfo, make_run(path, station, clock) as run:
        run.checkpoint()
        ctrl_c()
        reached.append("after first press")
        assert run.stop_requested
        ctrl_c()
        time.sleep(5.0)  # interrupted at once, long before the next checkpoint
        reached.append("after second press")  # pragma: no cover
    assert time.monotonic() - t0 < 4.0
    assert reached == ["after first press"]
    assert not isinstance(excinfo.value, StopRequested)
    assert str(excinfo.value) == IMMEDIATE_MESSAGE
    assert station.calls == ["safe_state", "safe_state done"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    rf = read_run(path)
    assert rf.status == "aborted"
    assert rf.abort_reason == f"KeyboardInterrupt: {IMMEDIATE_MESSAGE}"
    assert rf.all_safe is True
    err = capfd.readouterr().err
    assert STOP_MESSAGE in err and IMMEDIATE_MESSAGE in err


def test_second_ctrl_c_waits_for_a_deferred_section() -> None:
    guard = TwoStageSigint(lambda: None)
    assert guard.install()
    steps: list[str] = []
    try:
        with pytest.raises(KeyboardInterrupt, match="second Ctrl-C"):
            with guard.deferred():
                ctrl_c()
                ctrl_c()
                with guard.deferred():  # nested: raised only when the outermost ends
                    time.sleep(0.01)
                steps.append("section finished")
            steps.append("after the section")  # pragma: no cover
    finally:
        assert guard.uninstall()
    assert steps == ["section finished"]
    assert guard.presses == 2


# --------------------------------------------------------------------------- during the safe state


def test_ctrl_c_during_safe_state_does_not_cut_it(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "cleanup.h5"
    station = FakeStation(on_safe=ctrl_c)
    with make_run(path, station, SimClock()):
        pass
    assert station.calls == ["safe_state", "safe_state done"]
    rf = read_run(path)
    assert rf.status == "completed" and rf.all_safe is True
    assert CLEANUP_MESSAGE in capfd.readouterr().err


def test_two_ctrl_c_during_safe_state_do_not_cut_it(tmp_path: Path) -> None:
    path = tmp_path / "two.h5"

    def press_twice() -> None:
        ctrl_c()
        ctrl_c()

    station = FakeStation(on_safe=press_twice)
    with make_run(path, station, SimClock()):
        pass
    assert station.calls == ["safe_state", "safe_state done"]
    rf = read_run(path)
    assert rf.status == "completed" and rf.all_safe is True


def test_three_ctrl_c_during_safe_state_abandon_it(tmp_path: Path) -> None:
    path = tmp_path / "abandon.h5"

    def press_thrice() -> None:
        ctrl_c()
        ctrl_c()
        ctrl_c()
        time.sleep(5.0)  # pragma: no cover - interrupted

    station = FakeStation(on_safe=press_thrice)
    with (
        pytest.raises(KeyboardInterrupt, match=ABANDON_MESSAGE),
        make_run(path, station, SimClock()),
    ):
        pass
    assert station.calls == ["safe_state"]
    rf = read_run(path)
    assert rf.all_safe is False
    assert "abandoned" in rf.safe_state["station"]
    assert rf.end_time is not None
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


# --------------------------------------------------------------------------- installation


def test_previous_handler_restored_on_every_exit(tmp_path: Path) -> None:
    def mine(signum: int, frame: object) -> None:  # pragma: no cover - never called
        pass

    signal.signal(signal.SIGINT, mine)
    clock = SimClock()
    with make_run(tmp_path / "a.h5", FakeStation(), clock):
        assert signal.getsignal(signal.SIGINT) is not mine
    assert signal.getsignal(signal.SIGINT) is mine
    with pytest.raises(ZeroDivisionError), make_run(tmp_path / "b.h5", FakeStation(), clock):
        _ = 1 / 0
    assert signal.getsignal(signal.SIGINT) is mine
    # a run refused at __enter__ (file exists) restores it too
    run = make_run(tmp_path / "d.h5", FakeStation(), clock)
    (tmp_path / "d.h5").write_bytes(b"x")  # appears after the constructor's check
    with pytest.raises(FileExistsError), run:
        pass  # pragma: no cover
    assert signal.getsignal(signal.SIGINT) is mine


def test_nested_runs_restore_in_order(tmp_path: Path) -> None:
    clock = SimClock()
    with make_run(tmp_path / "outer.h5", FakeStation(), clock) as outer:
        outer_handler = signal.getsignal(signal.SIGINT)
        with make_run(tmp_path / "inner.h5", FakeStation(), clock) as inner:
            ctrl_c()  # goes to the innermost run
            assert inner.stop_requested and not outer.stop_requested
            with pytest.raises(StopRequested):
                inner.checkpoint()
        assert signal.getsignal(signal.SIGINT) is outer_handler
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_handle_sigint_false_leaves_ctrl_c_alone(tmp_path: Path) -> None:
    with (
        pytest.raises(KeyboardInterrupt) as excinfo,
        make_run(tmp_path / "plain.h5", FakeStation(), SimClock(), handle_sigint=False) as run,
    ):
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ctrl_c()
        time.sleep(5.0)  # pragma: no cover - interrupted
    assert not isinstance(excinfo.value, StopRequested)
    assert not run.stop_requested
    assert read_run(tmp_path / "plain.h5").status == "aborted"


def test_ignored_sigint_stays_ignored(tmp_path: Path) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with make_run(tmp_path / "nohup.h5", FakeStation(), SimClock()) as run:
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        ctrl_c()
        run.checkpoint()
        assert not run.stop_requested
    assert read_run(tmp_path / "nohup.h5").status == "completed"
    assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN


def test_not_installed_outside_the_main_thread(tmp_path: Path) -> None:
    seen: list[Any] = []
    errors: list[BaseException] = []

    def worker() -> None:
        try:
            with make_run(tmp_path / "thread.h5", FakeStation(), SimClock()) as run:
                seen.append(signal.getsignal(signal.SIGINT))
                run.request_stop("watchdog")
                run.checkpoint()
        except BaseException as exc:  # handed to the main thread
            errors.append(exc)

    t = threading.Thread(target=worker)
    t.start()
    t.join(30)
    assert seen == [signal.default_int_handler]
    assert len(errors) == 1 and isinstance(errors[0], StopRequested)
    rf = read_run(tmp_path / "thread.h5")
    assert rf.abort_reason == (
        "StopRequested: stopped on request at a checkpoint (checkpoint): watchdog"
    )


def test_request_stop_from_another_thread(tmp_path: Path) -> None:
    path = tmp_path / "request.h5"
    clock = SimClock()
    steps = 0
    with pytest.raises(StopRequested) as excinfo, make_run(path, FakeStation(), clock) as run:
        for k in range(1000):
            run.checkpoint(f"point {k}")
            if k == 5:
                t = threading.Thread(target=run.request_stop, args=("operator pressed stop",))
                t.start()
                t.join()
                run.request_stop("a later reason is ignored")
            steps += 1
    assert steps == 6
    assert excinfo.value.source == "request"
    rf = read_run(path)
    assert rf.status == "aborted"
    assert rf.abort_reason == (
        "StopRequested: stopped on request at a checkpoint (checkpoint 'point 6'): "
        "operator pressed stop"
    )


# --------------------------------------------------------------------------- the CLI


def _launch(tmp_path: Path, out: str) -> subprocess.Popen[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH", "")) if p)
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "labgyro.cli",
            "run",
            "sweep",
            "--sim",
            "--device",
            "cantilever-1",
            "--out",
            out,
        ],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a child of a background job may inherit an ignored SIGINT: give it the default
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_for(path: Path, proc: subprocess.Popen[str]) -> None:
    deadline = time.time() + 60
    while not path.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    assert path.exists(), proc.communicate()[1]


def test_cli_one_ctrl_c_stops_the_sweep_at_a_checkpoint(tmp_path: Path) -> None:
    proc = _launch(tmp_path, "sweep.h5")
    _wait_for(tmp_path / "sweep.h5", proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert STOP_MESSAGE in err
    assert "safe state" in err
    rf = read_run(tmp_path / "sweep.h5")
    assert rf.status == "aborted"
    assert rf.abort_reason.startswith("StopRequested: stopped by user at a checkpoint"), (
        rf.abort_reason
    )
    assert rf.all_safe is True and rf.safe_state
    assert not rf.results  # stopped before the fit


def test_cli_two_ctrl_c_stop_the_sweep_now(tmp_path: Path) -> None:
    proc = _launch(tmp_path, "sweep2.h5")
    _wait_for(tmp_path / "sweep2.h5", proc)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.2)  # two separate signals (a pending one would absorb the second)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    rf = read_run(tmp_path / "sweep2.h5")
    assert rf.status == "aborted"
    if not rf.abort_reason.startswith("StopRequested"):  # the sweep reached no append first
        assert rf.abort_reason == f"KeyboardInterrupt: {IMMEDIATE_MESSAGE}"
        assert IMMEDIATE_MESSAGE in err
    assert rf.all_safe is True
