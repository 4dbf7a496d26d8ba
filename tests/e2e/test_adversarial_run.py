"""Adversarial run lifecycle: two writers, a reader while writing, SIGTERM in every phase,
bad command-line values, ``sim serve`` over an existing file, no writable numba cache."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from labgyro.cli._common import ensure_numba_cache
from labgyro.core import SimClock
from labgyro.run import Run, RunFileBusyError, Terminated, open_live, read_run

REPO_ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}

HOLDER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from labgyro.core import SimClock
    from labgyro.run import Field, Run

    class Station:
        def snapshot(self):
            return {}
        def safe_state(self):
            return {"hf2li": None}

    with Run(sys.argv[1], procedure="hold", station=Station(), clock=SimClock(), sample={},
             settings={}, program_version="t", flush_interval_s=0.0) as run:
        d = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
        d.append(x=np.arange(100.0), t=np.arange(100.0))
        print("open", flush=True)
        time.sleep(float(sys.argv[2]))
    """
)


class Station:
    def __init__(self, on_safe: Any = None) -> None:
        self.calls: list[str] = []
        self._on_safe = on_safe

    def snapshot(self) -> dict[str, Any]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        self.calls.append("safe_state")
        if self._on_safe is not None:
            self._on_safe()
        self.calls.append("hf2 outputs zeroed")
        return {"hf2li": None}


def _run(path: Path, station: Station, **kw: Any) -> Run:
    return Run(
        path, procedure="t", station=station, clock=SimClock(), sample={}, settings={},
        program_version="t", flush_interval_s=0.0, **kw,
    )  # fmt: skip


def _cli(*argv: str) -> tuple[int, str]:
    """``labgyro ARGV`` in this process: exit code and stderr."""
    import contextlib
    import io

    from labgyro.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(list(argv))
    return rc, err.getvalue()


@pytest.fixture(scope="module")
def holder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, int]]:
    """A second process writing a run file (for 30 s)."""
    path = tmp_path_factory.mktemp("held") / "held.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(path), "30"],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "open"
    try:
        yield path, proc.pid
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_second_writer_refused_naming_the_holder(holder: tuple[Path, int]) -> None:
    path, pid = holder
    size = path.stat().st_size
    with (
        pytest.raises(RunFileBusyError, match=f"process {pid}"),
        _run(path, Station(), overwrite=True),
    ):
        pass  # pragma: no cover
    assert path.stat().st_size == size  # not truncated


def test_cli_overwrite_of_an_open_file_refused_exit_3(holder: tuple[Path, int]) -> None:
    path, pid = holder
    rc, err = _cli(
        "run", "sweep", "--sim", "--device", "cantilever-1", "--out", str(path),
        "--overwrite", "--quiet",
    )  # fmt: skip
    assert rc == 3, err
    assert f"process {pid}" in err


def test_a_reader_opens_the_file_while_it_is_written(holder: tuple[Path, int]) -> None:
    path, _ = holder
    with open_live(path) as f:  # how a live viewer reads: h5py.File(path, "r", locking=False)
        assert f["entry/status"][()].decode() == "running"
        np.testing.assert_array_equal(f["entry/d/x"][()], np.arange(100.0))


# --------------------------------------------------------------------------- SIGTERM


def _sigterm() -> None:
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.01)  # delivered here


def test_sigterm_is_not_swallowed_by_except_exception(tmp_path: Path) -> None:
    station = Station()
    swallowed = []
    with pytest.raises(Terminated), _run(tmp_path / "t.h5", station):
        try:
            _sigterm()
        except Exception as exc:  # what a careless procedure or driver does
            swallowed.append(exc)  # pragma: no cover
    assert swallowed == []
    rf = read_run(tmp_path / "t.h5")
    assert rf.status == "aborted" and rf.all_safe is True
    assert station.calls == ["safe_state", "hf2 outputs zeroed"]


def test_second_sigterm_during_safe_state_does_not_cut_it(tmp_path: Path) -> None:
    station = Station(on_safe=_sigterm)
    with pytest.raises(Terminated), _run(tmp_path / "t2.h5", station):
        _sigterm()
    assert station.calls == ["safe_state", "hf2 outputs zeroed"]
    rf = read_run(tmp_path / "t2.h5")
    assert rf.status == "aborted" and rf.all_safe is True


def test_sigterm_during_safe_state_of_a_completed_run_exits_after(tmp_path: Path) -> None:
    station = Station(on_safe=_sigterm)
    with pytest.raises(Terminated), _run(tmp_path / "t3.h5", station):
        pass
    assert station.calls == ["safe_state", "hf2 outputs zeroed"]
    assert read_run(tmp_path / "t3.h5").all_safe is True
    assert signal.getsignal(signal.SIGTERM) is not None


# --------------------------------------------------------------------------- command line


@pytest.mark.parametrize(
    ("option", "value"), [("--center-hz", "nan"), ("--current-gain", "0"), ("--vdc", "inf")]
)
def test_bad_value_refused_leaves_no_run_file(tmp_path: Path, option: str, value: str) -> None:
    out = tmp_path / "bad.h5"
    rc, err = _cli(
        "run", "sweep", "--sim", "--device", "cantilever-1", "--out", str(out), "--quiet",
        option, value,
    )  # fmt: skip
    assert rc == 3, err
    assert option in err
    assert not out.exists()


def test_sim_serve_keeps_an_existing_station_file(tmp_path: Path) -> None:
    station = tmp_path / "mine.yaml"
    station.write_text("# my bench\n", encoding="utf-8")
    rc, err = _cli("sim", "serve", "--duration-s", "0", "--station-out", str(station))
    assert rc == 3, err
    assert station.read_text(encoding="utf-8") == "# my bench\n"


def test_numba_cache_falls_back_to_a_temp_dir(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delitem(sys.modules, "numba", raising=False)
    monkeypatch.setattr(os, "access", lambda *a, **k: False)  # a read-only install
    ensure_numba_cache()
    cache = Path(os.environ["NUMBA_CACHE_DIR"])
    assert cache.is_dir() and str(os.getuid()) in cache.name


KILLED = textwrap.dedent(
    """
    import sys
    import numpy as np
    from labgyro.core import SimClock
    from labgyro.run import Field, Run

    class Station:
        def snapshot(self):
            return {}
        def safe_state(self):
            return {"hf2li": None}

    with Run(sys.argv[1], procedure="kill", station=Station(), clock=SimClock(), sample={},
             settings={}, program_version="t", flush_interval_s=0.0) as run:
        d = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
        for k in range(100_000):
            t = np.arange(k * 500, (k + 1) * 500, dtype=float)
            d.append(x=np.cos(t), t=t)
            print(k, flush=True)
    """
)


def test_sigkill_leaves_every_flushed_sample_bit_for_bit(tmp_path: Path) -> None:
    path = tmp_path / "killed.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED, str(path)], stdout=subprocess.PIPE, text=True, env=ENV
    )
    assert proc.stdout is not None
    done = -1
    while done < 5:
        done = int(proc.stdout.readline())
    proc.kill()  # SIGKILL: no cleanup at all
    proc.wait(timeout=30)
    rf = read_run(path)
    assert rf.status == "running" and rf.interrupted
    t = np.asarray(rf.data["d"]["t"])
    assert len(t) >= (done + 1) * 500  # every append reported flushed is there
    np.testing.assert_array_equal(t, np.arange(len(t), dtype=float))
    np.testing.assert_array_equal(np.asarray(rf.data["d"]["x"]), np.cos(t))
    # the stale lock of the dead writer does not block the next one
    with _run(path, Station(), overwrite=True):
        pass
    assert read_run(path).status == "completed"


def test_text_output_with_an_error_that_is_none(capsys: pytest.CaptureFixture[str]) -> None:
    """A rate-table result whose error is not computable (None) printed as a table."""
    from labgyro.cli._common import emit

    emit({"scale_factor_hz": 1.5, "scale_factor_err_hz": None, "q": 2.0, "q_err": 0.1}, False)
    out = capsys.readouterr().out
    assert "scale_factor_err_hz" in out and "None" in out and "2 ± 0.1" in out
