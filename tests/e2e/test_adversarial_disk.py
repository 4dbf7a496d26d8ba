"""A full disk: the run stops cleanly (RunWriteError, exit 4 from the CLI), the station is made
safe, the file opens with every sample appended before the failure, and the process exits
normally (no segfault).

The disk is a real 1 MiB tmpfs where the machine allows it (root and ``mount``); otherwise
these tests are skipped and the full-disk path is exercised by a fault injection
(``os.statvfs`` reporting a nearly full disk) in :func:`test_low_space_is_refused_by_injection`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from labgyro.core import SimClock
from labgyro.run import Field, Run, RunWriteError, read_run

REPO_ROOT = Path(__file__).resolve().parents[2]

WRITER = textwrap.dedent(
    """
    import os
    import sys
    import numpy as np
    from labgyro.core import SimClock
    from labgyro.run import Field, Run, RunWriteError

    class Station:
        def snapshot(self):
            return {"hf2li": {"amplitude_v": 0.0}}
        def safe_state(self):
            print("safe_state", flush=True)
            return {"hf2li": None}

    def hog(directory):  # another process fills the disk
        fd = os.open(os.path.join(directory, "hog"), os.O_WRONLY | os.O_CREAT)
        try:
            while True:
                os.write(fd, bytes(4096))
        except OSError:
            os.close(fd)

    rows = 0
    try:
        with Run(sys.argv[1], procedure="fill", station=Station(), clock=SimClock(),
                 sample={}, settings={}, program_version="t", flush_interval_s=0.0) as run:
            data = run.create_data("d", [Field("time", "s"), Field("x", "V")],
                                   signal="x", axes=["time"])
            for k in range(10_000):
                if k == 3 and sys.argv[2] == "hog":
                    hog(os.path.dirname(sys.argv[1]))
                t = np.arange(rows, rows + 2000, dtype=float)
                data.append(time=t, x=np.sin(t))
                rows += 2000
    except RunWriteError as exc:
        print("write error", exc.errno, flush=True)
        print("rows", rows, flush=True)
        from labgyro.cli import _skip_hdf5_teardown_after_write_failure
        _skip_hdf5_teardown_after_write_failure(exc)  # what `labgyro` does: exit 4
    """
)


@pytest.fixture(scope="module")
def tiny_disk(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A 1 MiB tmpfs, or a skip where mounting is not allowed."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path_factory.mktemp("tiny")
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {proc.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _fill(path: Path, mode: str = "fill") -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.run(
        [sys.executable, "-c", WRITER, str(path), mode],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )


def _check_filled(path: Path, proc: subprocess.CompletedProcess[str]) -> None:
    assert proc.returncode == 4, proc.stderr[-2000:]  # no segfault (139), no traceback
    assert "write error 28" in proc.stdout
    assert "safe_state" in proc.stdout
    rows = int(proc.stdout.split("rows")[-1].split()[0])
    rf = read_run(path)
    assert rf.status == "failed"
    assert "RunWriteError" in rf.abort_reason and "disk" in rf.abort_reason
    assert rf.all_safe is True
    t = np.asarray(rf.data["d"]["time"])
    x = np.asarray(rf.data["d"]["x"])
    # every sample appended before the failure is there, bit for bit
    assert len(t) == rows > 0
    np.testing.assert_array_equal(t, np.arange(rows, dtype=float))
    np.testing.assert_array_equal(x, np.sin(np.arange(rows, dtype=float)))
    assert not Path(str(path) + ".lock").exists()


def test_full_disk_stops_the_run_before_hdf5_fails(tiny_disk: Path) -> None:
    path = tiny_disk / "pre.h5"
    proc = _fill(path)
    _check_filled(path, proc)
    path.unlink()


def test_disk_filled_by_another_process(tiny_disk: Path) -> None:
    """The disk fills between two appends: the next free-space check stops the run, the
    reserve finishes the file, the process exits 4 (not 139)."""
    path = tiny_disk / "hog.h5"
    proc = _fill(path, "hog")
    _check_filled(path, proc)
    path.unlink()
    (tiny_disk / "hog").unlink()


class _Station:
    def __init__(self) -> None:
        self.safe = 0

    def snapshot(self) -> dict[str, object]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        self.safe += 1
        return {"hf2li": None}


def test_low_space_is_refused_by_injection(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Fault injection (any machine): the disk reports 100 KiB left after 3 appends."""
    real = os.statvfs
    calls = {"n": 0}

    class Full:
        f_bavail = 100
        f_frsize = 1024

    def fake(path: object) -> object:
        calls["n"] += 1
        return real(path) if calls["n"] <= 3 else Full()  # type: ignore[arg-type]

    station = _Station()
    path = tmp_path / "inj.h5"
    run = Run(
        path, procedure="fill", station=station, clock=SimClock(), sample={},
        settings={}, program_version="t", flush_interval_s=0.0,
    )  # fmt: skip
    with pytest.raises(RunWriteError, match="KiB left"), run:
        data = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
        monkeypatch.setattr(os, "statvfs", fake)
        for k in range(10):
            data.append(x=np.full(20_000, float(k)), t=np.zeros(20_000))
    monkeypatch.undo()
    rf = read_run(path)
    assert rf.status == "failed" and station.safe == 1
    assert len(rf.data["d"]["x"]) == 3 * 20_000
