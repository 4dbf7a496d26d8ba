"""Nothing lost, byte for byte (issue 21): a killed run, a resumed run and a run stopped by a
full disk each leave a file whose earlier content is, bit for bit, what it was at the fault.

Each test reads every dataset's values and every attribute of the run file *at the fault
point* (the writer stopped with SIGSTOP, or stopped by itself at its first failed write),
then again after the fault (killed, finished on its disk reserve, resumed) and compares them
with :func:`tests.h5_content.assert_kept`: datasets may only have grown, their earlier rows
the same bytes. The runs are short zero-rate recordings on the simulated bench (a few lab
seconds at 450 Hz).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.run import read_run
from tests.e2e.inprocess import labgyro_in_process
from tests.h5_content import assert_kept, content

REPO_ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
ZERO_RATE = ["run", "zero-rate", "--sim", "--device", "cantilever-1", "--rate-hz", "450"]

#: Runs ``labgyro`` (arguments after the first four) with a fault point where the process
#: stops itself (SIGSTOP) after saying so on stdout, so that the parent reads the file there:
#: ``kill ROWS -``: once ``zero_rate`` has ROWS rows, flushed (the parent then SIGKILLs it);
#: ``tmpfs - -`` / ``inject N DIR``: at the run's first failed write (with ``inject``, the
#: disk of DIR reports 100 KiB free after N free-space checks: where no tmpfs can be mounted).
BOOT = """
import os, signal, sys
from labgyro.run import _run
mode, arg, where = sys.argv[1:4]
def _stop(text):
    print(text, flush=True)
    os.kill(os.getpid(), signal.SIGSTOP)
_first = _run.Run._on_write_error
def _stop_at_fault(self, err):
    out = _first(self, err)
    if not getattr(self, "_fault_seen", False):
        self._fault_seen = True
        _stop(f"FAULT {out.errno}")
    return out
_run.Run._on_write_error = _stop_at_fault
if mode == "kill":
    _append = _run.DataStream.append
    def _append_then_stop(self, **columns):
        _append(self, **columns)
        if self.name == "zero_rate" and len(self) >= int(arg):
            self._run.flush(force=True)
            _stop(f"ROWS {len(self)}")
    _run.DataStream.append = _append_then_stop
if mode == "inject":
    _real, _calls = os.statvfs, [0]
    class _Full:
        f_bavail, f_frsize = 100, 1024
    def _statvfs(path):
        if str(path).startswith(where):
            _calls[0] += 1
            if _calls[0] > int(arg):
                return _Full()
        return _real(path)
    os.statvfs = _statvfs
from labgyro.cli import main
sys.exit(main(sys.argv[4:]))
"""


#: ``labgyro ARGS`` through ``labgyro.cli.main`` in this process (the resumes); the runs
#: that are stopped and SIGKILLed run as processes of their own.
_labgyro = labgyro_in_process


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], int]:
    """A zero-rate recording SIGKILLed mid-run once 900 samples (2 s) are flushed, its
    content read at that point (the writer stopped), and the rows of it found again bit for
    bit just after the kill (nothing ignored: compared here, before any test resumes it)."""
    tmp = tmp_path_factory.mktemp("killed")
    path = tmp / "zr.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", BOOT, "kill", "900", "-", *ZERO_RATE, "--duration-s", "6",
         "--out", str(path), "--quiet"],
        cwd=tmp, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("ROWS"), (line, proc.stderr.read() if proc.stderr else "")
    before = content(path)
    proc.kill()  # SIGKILL while stopped: no cleanup at all
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    kept = assert_kept(before, path, ignore=())
    rf = read_run(path)
    assert rf.status == "running" and len(rf.data["zero_rate"]["time"]) >= 900
    return path, before, kept


def test_killed_run_keeps_every_byte_it_had(killed: tuple[Path, dict[str, Any], int]) -> None:
    """After SIGKILL the file is, bit for bit, what it was at the kill (nothing ignored, not
    even the status: it still read ``running``)."""
    assert killed[2] >= 900 * 6


def test_resumed_zero_rate_appends_and_keeps_every_byte(
    killed: tuple[Path, dict[str, Any], int],
) -> None:
    """``labgyro run zero-rate --resume FILE.h5`` continues the killed recording in place:
    every earlier byte kept (the outcome aside), start_time the same, the new samples after
    the old on one time axis, the duration made up, the backup gone once completed."""
    path, before, _ = killed
    first = read_run(path)
    done = _labgyro(*ZERO_RATE[:3], "--resume", str(path), "--json", cwd=path.parent)
    assert done.returncode == 0, done.stderr[-3000:]
    res = json.loads(done.stdout)
    assert res["status"] == "completed" and res["file"] == str(path)
    assert res["resumed_from_s"] > 0 and res["segments"] >= 2
    assert any("resumed:" in w for w in res["warnings"])
    assert assert_kept(before, path) >= 900 * 6
    rf = read_run(path)
    assert rf.status == "completed" and rf.start_time == first.start_time
    t = rf.data["zero_rate"]["time"]
    n_old = len(first.data["zero_rate"]["time"])
    np.testing.assert_array_equal(t[:n_old], first.data["zero_rate"]["time"])
    assert np.all(np.diff(t) > 0) and t[n_old] >= t[n_old - 1] + 1.0
    assert res["n_samples"] == len(t)
    blocks = len(rf.data["blocks"]["time"])
    block_s = round(0.01 * 450) / 450  # 10 ms blocks, whole samples
    assert blocks * block_s >= 6.0 - 1e-9  # the 6 s of good data, both sessions' blocks
    (rec,) = rf.resumes
    assert rec["previous_status"] == "running" and rec["status"] == "completed"
    assert rf.settings["resumed_sweep_rows"] == len(first.data["sweep"]["frequency"])
    assert not Path(str(path) + ".orig").exists()
    again = _labgyro(*ZERO_RATE[:3], "--resume", str(path), cwd=path.parent)
    assert again.returncode == 3 and "nothing to resume" in again.stderr


def test_zero_rate_resume_refusals_touch_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A foreign file, a damaged one, a missing one and a --device that differs: exit 3
    (``labgyro.cli.main`` in this process: refused before any station), bytes unchanged,
    no backup."""
    from labgyro.cli import main
    from labgyro.core import SimClock
    from labgyro.run import Run

    class Station:
        def snapshot(self) -> dict[str, Any]:
            return {}

        def safe_state(self) -> dict[str, str | None]:
            return {}

    ours = tmp_path / "zr.h5"
    with pytest.raises(RuntimeError), Run(
        ours, procedure="zero-rate", station=Station(), clock=SimClock(), sample={},
        settings={"device": "cantilever-1"}, program_version="t", handle_sigint=False,
    ):  # fmt: skip
        raise RuntimeError("lost the link")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF\r\n\x1a\n" + bytes(300))
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_group("entry").create_dataset("procedure", data="sweep")
    for target, extra, text in (
        (junk, (), "cannot read it"),
        (other, (), "--resume"),
        (tmp_path / "none.h5", (), "no such run file"),
        (ours, ("--device", "crab-leg-2"), "device differs"),
    ):
        data = target.read_bytes() if target.exists() else None
        rc = main([*ZERO_RATE[:3], "--resume", str(target), *extra])
        err = capsys.readouterr().err
        assert rc == 3 and text in err, err
        assert (target.read_bytes() if target.exists() else None) == data
        assert not Path(str(target) + ".orig").exists()


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[tuple[Path, str]]:
    """A 1.5 MiB tmpfs (``("tmpfs")``), or where mounting is not allowed a plain directory
    whose disk the writer's ``os.statvfs`` reports full after 40 checks (``"inject"``)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        proc = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=1536k", "tmpfs", str(mnt)],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        if proc.returncode == 0:
            try:
                yield mnt, "tmpfs"
            finally:
                subprocess.run(["umount", "-l", str(mnt)], check=False)
            return
    yield mnt, "inject"


def test_full_disk_keeps_every_byte_written_before(small_disk: tuple[Path, str]) -> None:
    """A zero-rate run on a nearly full disk stops at its first failed write (exit 4, safe
    state, status failed); what the file held at that point is there bit for bit after the
    run has finished it on its reserve."""
    mnt, how = small_disk
    path = mnt / "zr.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", BOOT, how, "40", str(mnt), *ZERO_RATE, "--rate-hz",
         "1800", "--duration-s", "120", "--out", str(path), "--quiet"],
        cwd=mnt.parent, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("FAULT 28"), (line, proc.stderr.read() if proc.stderr else "")
    before = content(path)  # the writer stopped itself at the fault
    proc.send_signal(signal.SIGCONT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 4, err[-3000:]  # not 139: no segfault, no traceback
    assert "disk" in err
    assert assert_kept(before, path) > 0
    rf = read_run(path)
    assert rf.status == "failed" and "RunWriteError" in rf.abort_reason
    assert rf.all_safe is True
    assert not Path(str(path) + ".lock").exists()


def test_characterize_resume_keeps_completed_steps_and_resumes_the_killed_one(
    tmp_path: Path,
) -> None:
    """``labgyro characterize --resume DIR``: a campaign SIGKILLed in its zero-rate step goes
    on; the completed ring-down's file is untouched (same bytes), the zero-rate file resumed
    in place (every earlier byte kept), the index completed."""
    out = tmp_path / "ch"
    args = ["characterize", "--sim", "--device", "cantilever-1", "--steps", "ringdown",
            "zero-rate", "--zero-rate-s", "4", "--out", str(out), "--quiet"]  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-c", BOOT, "kill", "900", "-", *args],
        cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("ROWS"), (line, proc.stderr.read() if proc.stderr else "")
    ringdown, zero = out / "01-ringdown-cantilever-1.h5", out / "02-zero-rate-cantilever-1.h5"
    zero_before = content(zero)
    proc.kill()
    proc.wait(timeout=30)
    ringdown_bytes = ringdown.read_bytes()
    index = json.loads((out / "index.json").read_text())
    assert [s["status"] for s in index["steps"]] == ["completed"]  # zero-rate never recorded

    refused = _labgyro("characterize", "--sim", "--resume", str(out), "--device", "crab-leg-2",
                       cwd=tmp_path)  # fmt: skip
    assert refused.returncode == 3 and "its dies are" in refused.stderr
    done = _labgyro("characterize", "--sim", "--resume", str(out), "--json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    res = json.loads(done.stdout)
    assert res["status"] == "completed" and [s["status"] for s in res["steps"]] == [
        "completed", "completed"]  # fmt: skip
    assert res["steps"][0].get("kept") is True and res["steps"][1].get("resumed") is True
    assert ringdown.read_bytes() == ringdown_bytes  # a completed step is not touched
    assert assert_kept(zero_before, zero) >= 900
    rf = read_run(zero)
    assert rf.status == "completed" and len(rf.resumes) == 1
    assert len(json.loads((out / "index.json").read_text())["steps"]) == 2


#: A resumed session (``Run(append=True)``) that stops itself once open, for the parent to
#: kill it there (``kill``) or to try a second resume meanwhile (``hold``).
RESUMER = """
import os, signal, sys
from labgyro.core import SimClock
from labgyro.run import Field, Run
class Station:
    def snapshot(self):
        return {}
    def safe_state(self):
        return {"hf2li": None}
with Run(sys.argv[1], procedure="toy", station=Station(), clock=SimClock(), sample={},
         settings={}, program_version="t", append=True, handle_sigint=False) as run:
    d = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
    d.append(x=[9.0], t=[run.elapsed_s()])
    run.flush(force=True)
    print("OPEN", flush=True)
    os.kill(os.getpid(), signal.SIGSTOP)
"""


def _toy_run(path: Path) -> None:
    from labgyro.core import SimClock
    from labgyro.run import Field, Run

    class Station:
        def snapshot(self) -> dict[str, Any]:
            return {}

        def safe_state(self) -> dict[str, str | None]:
            return {}

    with pytest.raises(RuntimeError), Run(
        path, procedure="toy", station=Station(), clock=SimClock(), sample={}, settings={},
        program_version="t", handle_sigint=False,
    ) as run:  # fmt: skip
        d = run.create_data("d", [Field("x", "V"), Field("t", "s")], signal="x", axes="t")
        d.append(x=np.arange(5.0), t=np.arange(5.0))
        raise RuntimeError("power cut")


def test_a_killed_resume_loses_nothing_and_a_second_one_meanwhile_is_refused(
    tmp_path: Path,
) -> None:
    """The issue's cases: a --resume killed just after it opened the file (then resumed
    again), and two --resume of one file at once. Now the first appends in place (every
    earlier byte kept even when killed), the second is refused while the first holds the
    file (its bytes unchanged), and the backup of the original is never replaced."""
    from labgyro.core import StationConfigError
    from labgyro.run import Resume, RunFileBusyError

    path = tmp_path / "toy.h5"
    _toy_run(path)
    original = content(path)
    previous = Resume.open(path, "toy", unfinished=True)
    backup = previous.backup()
    proc = subprocess.Popen(
        [sys.executable, "-c", RESUMER, str(path)], env=ENV, stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline() == "OPEN\n"
    held = path.read_bytes()
    with pytest.raises(StationConfigError, match=r"--resume: .*being written by process"):
        Resume.open(path, "toy", unfinished=True)
    with pytest.raises(RunFileBusyError):
        _toy_run_append(path)
    assert path.read_bytes() == held  # refused before anything was written
    proc.kill()
    proc.wait(timeout=30)
    assert assert_kept(original, path) >= 5  # the killed resume kept every earlier byte
    again = Resume.open(path, "toy", unfinished=True)  # and the file resumes again
    assert again.backup() == backup and assert_kept(original, backup, ignore=()) >= 5
    rf = read_run(path)
    assert rf.status == "running" and rf.data["d"]["x"].tolist() == [0, 1, 2, 3, 4, 9]


def _toy_run_append(path: Path) -> None:
    from labgyro.core import SimClock
    from labgyro.run import Run

    class Station:
        def snapshot(self) -> dict[str, Any]:
            return {}

        def safe_state(self) -> dict[str, str | None]:
            return {}

    with Run(path, procedure="toy", station=Station(), clock=SimClock(), sample={},
             settings={}, program_version="t", append=True, handle_sigint=False):  # fmt: skip
        pass
