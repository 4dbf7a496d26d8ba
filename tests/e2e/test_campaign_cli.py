"""``labgyro campaign`` on a real Dask cluster: a killed worker, and the same table locally.

A ``dask scheduler`` and two ``dask worker`` processes (no nanny: killing the process kills
the worker) are started on 127.0.0.1 on ports chosen at run time. A four-die campaign of the
cheapest step (a centred resonance sweep) runs through ``--scheduler``; once a die has
finished, the worker running another die is killed with SIGKILL. Dask reruns that die on the
surviving worker, every die completes, and the table equals the one of the same campaign on
a LocalCluster (the module's ``reference``, run once). ``--resume`` then skips every die. The
batch analysis and summary of the run files go through the same scheduler.

A campaign that did not complete is made for real: ``labgyro campaign`` is started as a
process on one local worker with die 0's run file path blocked (a folder where the file
goes: its step fails, the die is recorded failed and the campaign goes on), and the whole
process group is SIGKILLed while another die is being measured, after one die completed.
``--resume`` (blocker removed) leaves the completed dies' files untouched, reruns the
failed and the killed dies and ends with the reference's table.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.shared import once_per_session

REPO = Path(__file__).resolve().parents[2]
DASK = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
pytestmark = pytest.mark.skipif(DASK is None, reason="dask distributed is not installed")

DIES = 4
# the cheapest step: a 21-point sweep centred at the catalog die's biased resonance (no
# coarse search), one refinement for the drawn dies' small offsets
SETTINGS = "sweep: {points: 21, center_hz: 40174.0, span_linewidths: 14, max_refinements: 1}\n"
TOLERANCES = (
    "tolerances: {beam_width_m: 0.02e-6, thickness_m: 0.005e-6, gap_m: 0.02e-6, "
    "youngs_modulus_rel: 0.0002, q_rel: 0.03}\n"
)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("NUMBA_CACHE_DIR", "/tmp/numba-labgyro-tests")
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _labgyro(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``labgyro ARGS`` in this process (no interpreter start: the test's CPU budget)."""
    from labgyro.cli import main

    capsys.readouterr()
    rc = main(list(args))
    out, err = capsys.readouterr()
    return rc, out, err


def _in_process(*args: str) -> tuple[int, str, str]:
    """``labgyro ARGS`` in this process, outside a test (module fixtures)."""
    from labgyro.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(args))
    return rc, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def cluster() -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A scheduler and two single-threaded workers; yields the address and the workers."""
    assert DASK is not None
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    common = {"env": _env(), "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    sched = subprocess.Popen(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        start_new_session=True,
        **common,  # type: ignore[call-overload]
    )
    workers = [
        subprocess.Popen(
            [
                DASK,
                "worker",
                addr,
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--name",
                f"w{i}",
                "--host",
                "127.0.0.1",
            ],
            start_new_session=True,
            **common,  # type: ignore[call-overload]
        )
        for i in range(2)
    ]
    try:
        from distributed import Client

        with Client(addr, timeout="60s", set_as_default=False) as c:
            c.wait_for_workers(2, timeout=120)
        yield addr, workers
    finally:
        for p in workers:  # test processes: no state to save
            if p.poll() is None:
                p.kill()
        sched.terminate()
        for p in [*workers, sched]:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("campaign")
    (d / "settings.yaml").write_text(SETTINGS)
    (d / "tol.yaml").write_text(TOLERANCES)
    return d


@pytest.fixture(scope="module")
def reference(inputs: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """The campaign uninterrupted on a LocalCluster of one worker: its folder, output, stderr
    (run once per test session, whichever xdist worker asks first; read-only)."""
    yield_spec = "limits: {sweep.q: {min: 1000}, sweep.f0_hz: {min: 40000.0}}\n"
    (inputs / "yield.yaml").write_text(yield_spec)

    def build(root: Path) -> dict[str, object]:
        own = root / "inputs"  # the same settings, tolerances and yield spec as `inputs`
        own.mkdir()
        for name in ("settings.yaml", "tol.yaml", "yield.yaml"):
            (own / name).write_text((inputs / name).read_text())
        args = [*_args(own, root / "local"), "--workers", "1", "--yield-spec",
                str(own / "yield.yaml")]  # fmt: skip
        rc, out, err = _in_process(*args)
        assert rc == 0, err
        return {"result": json.loads(out), "stderr": err}

    root, got = once_per_session(tmp_path_factory, "campaign-reference", build)
    return {"dir": root / "local", **got}


def _args(inputs: Path, out: Path) -> list[str]:
    return [
        "campaign",
        "--sim",
        "--design",
        "cantilever-1",
        "--dies",
        str(DIES),
        "--steps",
        "sweep",
        "--settings",
        str(inputs / "settings.yaml"),
        "--tolerances",
        str(inputs / "tol.yaml"),
        "--seed",
        "5",
        "--out",
        str(out),
        "--json",
    ]


def _kill_a_busy_worker(
    addr: str, workers: list[subprocess.Popen[bytes]], out: Path
) -> dict[str, object]:
    """Once a die has finished, SIGKILL the worker running another die.

    Returns its pid, the dies it was processing and those without a ``die.json`` then.
    """
    from distributed import Client

    deadline = time.monotonic() + 400
    with Client(addr, timeout="30s", set_as_default=False) as c:
        pids = c.run(os.getpid)  # worker address -> pid
        while time.monotonic() < deadline:
            finished = {p.parent.name for p in out.glob("dies/*/die.json")}
            if finished:
                busy = [(w, keys) for w, keys in c.processing().items() if keys]
                if busy:
                    worker, keys = busy[0]
                    pid = int(pids[worker])
                    assert pid in [p.pid for p in workers]
                    os.kill(pid, signal.SIGKILL)
                    dies = sorted(f"cantilever-1-w{str(k).split('-')[1]}" for k in keys)
                    unfinished = [d for d in dies if not (out / "dies" / d / "die.json").exists()]
                    return {"pid": pid, "dies": dies, "unfinished": unfinished}
            time.sleep(0.05)
    raise AssertionError("no die finished, or no worker busy, in time")


def _check_the_bench_measured_the_drawn_dies(dies: list[dict[str, object]]) -> None:
    """The measured f0 follows the drawn f0 die by die: the offset (the sweep's bias
    softening, which varies a little with the drawn gap and stiffness) stays within a
    tenth of the drawn spread, so the bench ran each drawn die, not the catalog's."""
    drawn = np.array([d["parameters"]["f_drive_hz"] for d in dies])  # type: ignore[index]
    measured = np.array([d["results"]["sweep"]["f0_hz"] for d in dies])  # type: ignore[index]
    offset = measured - drawn
    assert np.ptp(drawn) > 20.0  # the spread drawn (Hz), which the check must resolve
    assert np.ptp(offset) < 0.1 * np.ptp(drawn), (drawn, measured)
    assert -30.0 < offset.mean() < 0.0  # the electrostatic softening lowers f0


@pytest.mark.slow
def test_a_killed_worker_loses_nothing_and_the_table_matches_a_local_cluster(
    cluster: tuple[str, list[subprocess.Popen[bytes]]],
    inputs: Path,
    reference: dict[str, object],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    addr, workers = cluster
    remote = tmp_path / "remote"
    killed: list[dict[str, object]] = []
    killer = threading.Thread(
        target=lambda: killed.append(_kill_a_busy_worker(addr, workers, remote)), daemon=True
    )
    killer.start()  # the campaign runs in this (the main) thread: its signal handlers
    rc, stdout, stderr = _labgyro(capsys, *_args(inputs, remote), "--scheduler", addr)
    killer.join(timeout=60)
    assert rc == 0, stderr
    assert killed, "no worker was killed while the campaign ran"
    victim = killed[0]
    assert next(p for p in workers if p.pid == victim["pid"]).wait(timeout=10) == -signal.SIGKILL
    # it was killed mid-die: a die it was running had no die.json then; it has one now
    assert victim["unfinished"], victim
    result = json.loads(stdout)
    assert result["counts"] == {
        "dies": DIES,
        "completed": DIES,
        "failed": 0,
        "skipped_as_completed": 0,
    }
    assert [d["id"] for d in result["dies"]] == [f"cantilever-1-w{i:04d}" for i in range(DIES)]
    for die in victim["unfinished"]:  # type: ignore[attr-defined]
        assert json.loads((remote / "dies" / die / "die.json").read_text())["status"] == (
            "completed"
        )
    for d in result["dies"]:
        assert d["status"] == "completed"
        assert set(d["parameters"]) >= {"beam_width_m", "thickness_m", "gap_m", "pull_in_v"}
    _check_the_bench_measured_the_drawn_dies(result["dies"])
    assert "4/4 dies done, 0 failed" in stderr
    # started with --no-dashboard: its HTTP server answers 404 on /status, so no link
    assert f"campaign: no Dask dashboard answers on {addr}" in stderr

    # one worker there, two (one killed) here: the table must not depend on it
    local = reference["dir"]
    assert isinstance(local, Path)
    assert reference["result"]["figures"]["yield"]["passed"] == DIES  # type: ignore[index]
    err = str(reference["stderr"])
    assert "ETA" in err and "4/4 dies done" in err
    assert "campaign: Dask dashboard http://127.0.0.1:" in err  # it answered 200 on /status
    pd.testing.assert_frame_equal(
        pd.read_parquet(remote / "campaign.parquet"), pd.read_parquet(local / "campaign.parquet")
    )
    html = (local / "campaign.html").read_text()
    assert "Sensitivities" in html and 'href="dies/cantilever-1-w0000/01-sweep.h5"' in html

    rc, out, err = _labgyro(capsys, "campaign", "--resume", str(local), "--json")
    assert rc == 0, err
    assert json.loads(out)["counts"]["skipped_as_completed"] == DIES
    assert f"{DIES}/{DIES} dies already completed, 0 to run" in err

    rc, out, err = _labgyro(capsys, "analyze", str(remote / "dies"), "--scheduler", addr, "--json")
    assert rc == 0, err
    files = json.loads(out)["files"]
    assert len(files) == DIES and all(f["procedure"] == "sweep" for f in files)
    assert all("f0_hz" in f for f in files)

    _check_summary_on_the_cluster(addr, remote, capsys)

    pattern = str(local / "dies" / "cantilever-1-w000[0]" / "*.h5")  # a glob: batch mode
    rc, out, err = _labgyro(capsys, "report", pattern, "--json")
    assert rc == 0, err
    (entry,) = json.loads(out)["files"]
    assert Path(entry["html"]).is_file() and entry["status"] == "completed"


def _check_summary_on_the_cluster(
    addr: str, folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``labgyro summary DIR --scheduler``: one task per run file on the cluster (the
    scheduler's task stream shows them), the same cross-die table as read in process."""
    from distributed import Client, get_task_stream

    rc, out, err = _labgyro(capsys, "summary", str(folder / "dies"), "--json")
    assert rc == 0, err
    here = json.loads(out)
    with (
        Client(addr, timeout="30s", set_as_default=False) as c,
        get_task_stream(client=c) as stream,
    ):
        rc, out, err = _labgyro(capsys, "summary", str(folder / "dies"), "--scheduler", addr)
        rc_json, out_json, _ = _labgyro(
            capsys, "summary", str(folder / "dies"), "--scheduler", addr, "--json"
        )
    assert rc == rc_json == 0, err
    on_dask = json.loads(out_json)
    assert on_dask["dies"] == here["dies"] and on_dask["runs"] == here["runs"]
    assert on_dask["counts"] == {"files": DIES, "runs": DIES, "skipped": 0}
    tasks = [t for t in stream.data if str(t["key"]).startswith("_call")]
    assert len(tasks) == 2 * DIES, stream.data  # two summaries, one task per file each
    assert f"{DIES} runs" in out and "cantilever-1" in out


def _snapshot(folder: Path) -> dict[str, tuple[int, str]]:
    """Every file under ``folder``: its modification time (ns) and SHA-256."""
    return {
        str(f.relative_to(folder)): (
            f.stat().st_mtime_ns,
            hashlib.sha256(f.read_bytes()).hexdigest(),
        )
        for f in sorted(folder.rglob("*"))
        if f.is_file()
    }


def _interrupt(inputs: Path, out: Path, blocked: Path) -> tuple[dict[str, str], str]:
    """Run the campaign as a process on one worker; SIGKILL its process group while a die is
    being measured, once die 0 has failed (its run file path is the folder ``blocked``), its
    progress line is out and another die has completed. Returns the state of every die then
    and the process's stderr."""
    log = out.parent / "interrupted.stderr"
    args = [*_args(inputs, out), "--workers", "1", "--overwrite"]
    with log.open("wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "labgyro.cli", *args],
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline and proc.poll() is None:
                states = _die_states(out)
                failed = states.get(blocked.parent.name) == "failed"
                shown = "1 failed" in log.read_text()  # the progress line of the failed die
                if failed and shown and {"completed", "measuring"} <= set(states.values()):
                    os.killpg(proc.pid, signal.SIGKILL)
                    break
                time.sleep(0.01)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
            _wait_group_gone(proc.pid)
    return _die_states(out), log.read_text()


def _die_states(out: Path) -> dict[str, str]:
    """Per die folder: its ``die.json`` status, ``measuring`` (a run file, no record yet)."""
    states = {}
    for d in sorted(out.glob("dies/*")):
        rec = d / "die.json"
        if rec.is_file():
            try:
                states[d.name] = json.loads(rec.read_text())["status"]
            except ValueError:  # pragma: no cover - die.json is replaced atomically
                states[d.name] = "unreadable"
        elif any(f.is_file() for f in d.glob("*.h5")):
            states[d.name] = "measuring"
    return states


def _wait_group_gone(pgid: int) -> None:
    """Until no process of the group (the CLI and its LocalCluster worker) is left."""
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.killpg(pgid, signal.SIGKILL)
    raise AssertionError(f"process group {pgid} still alive 30 s after SIGKILL")


@pytest.mark.slow
def test_resume_skips_the_completed_dies_and_ends_with_the_uninterrupted_table(
    inputs: Path,
    reference: dict[str, object],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "interrupted"
    blocked = out / "dies" / "cantilever-1-w0000" / "01-sweep.h5"
    blocked.mkdir(parents=True)  # die 0's run file cannot be written: the die fails
    states, log = _interrupt(inputs, out, blocked)
    completed = sorted(d for d, s in states.items() if s == "completed")
    assert states["cantilever-1-w0000"] == "failed", (states, log)
    assert completed and "measuring" in states.values(), (states, log)
    assert len(completed) < DIES - 1 and not (out / "campaign.html").exists()
    record = json.loads((out / "dies" / "cantilever-1-w0000" / "die.json").read_text())
    assert "01-sweep.h5" in record["reason"], record
    assert "1 failed" in log and "ETA" in log and "Dask dashboard http://" in log
    before = {d: _snapshot(out / "dies" / d) for d in completed}

    blocked.rmdir()  # the cause of the failure removed
    rc, stdout, err = _labgyro(capsys, "campaign", "--resume", str(out), "--workers", "1", "--json")
    assert rc == 0, err
    result = json.loads(stdout)
    assert result["counts"] == {
        "dies": DIES,
        "completed": DIES,
        "failed": 0,
        "skipped_as_completed": len(completed),
    }
    assert f"{len(completed)}/{DIES} dies already completed" in err
    assert f"{DIES}/{DIES} dies done, 0 failed" in err
    for d in completed:  # skipped: not one byte, not one time stamp changed
        assert _snapshot(out / "dies" / d) == before[d]
    rerun = [d for d in _die_states(out) if d not in completed]
    assert rerun and all(s == "completed" for s in _die_states(out).values())
    local = reference["dir"]
    assert isinstance(local, Path)
    pd.testing.assert_frame_equal(
        pd.read_parquet(out / "campaign.parquet"), pd.read_parquet(local / "campaign.parquet")
    )
    assert (out / "campaign.html").is_file()


def test_a_bad_campaign_is_refused_before_anything_runs(
    inputs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never"
    bad = inputs / "bad_tol.yaml"
    bad.write_text("tolerances: {beam_width_m: -1}\n")
    for option, value in (
        ("--tolerances", str(bad)),
        ("--steps", "no-such-step"),
        ("--dies", "0"),
        ("--design", "no-such-die"),
    ):
        args = _args(inputs, out)
        args[args.index(option) + 1] = value
        rc, _, err = _labgyro(capsys, *args)
        assert rc == 3, (option, err)
        assert "refused" in err
        assert not out.exists()
