"""``labgyro campaign`` on a real Dask cluster: a killed worker, and the same table locally.

A ``dask scheduler`` and two ``dask worker`` processes (no nanny: killing the process kills
the worker) are started on 127.0.0.1 on ports chosen at run time. A four-die campaign of the
cheapest step (a centred resonance sweep) runs through ``--scheduler``; once a die has
finished, the worker running another die is killed with SIGKILL. Dask reruns that die on the
surviving worker, every die completes, and the table equals the one of the same campaign on
a LocalCluster. ``--resume`` then skips every die. The batch analysis of the run files goes
through the same scheduler.
"""

from __future__ import annotations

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

import pandas as pd
import pytest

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

        with Client(addr, timeout="60s") as c:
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


def _kill_a_busy_worker(addr: str, workers: list[subprocess.Popen[bytes]], out: Path) -> int:
    """Once a die has finished, SIGKILL the worker running another die; its pid."""
    from distributed import Client

    deadline = time.monotonic() + 400
    with Client(addr, timeout="30s") as c:
        pids = c.run(os.getpid)  # worker address -> pid
        while time.monotonic() < deadline:
            if any(out.glob("dies/*/die.json")):
                busy = [w for w, keys in c.processing().items() if keys]
                if busy:
                    pid = int(pids[busy[0]])
                    assert pid in [p.pid for p in workers]
                    os.kill(pid, signal.SIGKILL)
                    return pid
            time.sleep(0.2)
    raise AssertionError("no die finished, or no worker busy, in time")


@pytest.mark.slow
def test_a_killed_worker_loses_nothing_and_the_table_matches_a_local_cluster(
    cluster: tuple[str, list[subprocess.Popen[bytes]]],
    inputs: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    addr, workers = cluster
    remote = tmp_path / "remote"
    killed: list[int] = []
    killer = threading.Thread(
        target=lambda: killed.append(_kill_a_busy_worker(addr, workers, remote)), daemon=True
    )
    killer.start()  # the campaign runs in this (the main) thread: its signal handlers
    rc, stdout, stderr = _labgyro(capsys, *_args(inputs, remote), "--scheduler", addr)
    killer.join(timeout=60)
    assert rc == 0, stderr
    assert killed, "no worker was killed while the campaign ran"
    assert next(p for p in workers if p.pid == killed[0]).wait(timeout=10) == -signal.SIGKILL
    result = json.loads(stdout)
    assert result["counts"] == {
        "dies": DIES,
        "completed": DIES,
        "failed": 0,
        "skipped_as_completed": 0,
    }
    assert [d["id"] for d in result["dies"]] == [f"cantilever-1-w{i:04d}" for i in range(DIES)]
    for d in result["dies"]:
        assert d["status"] == "completed"
        assert abs(d["results"]["sweep"]["f0_hz"] - d["parameters"]["f_drive_hz"]) < 50.0
        assert set(d["parameters"]) >= {"beam_width_m", "thickness_m", "gap_m", "pull_in_v"}
    assert "4/4 dies done, 0 failed" in stderr

    local = tmp_path / "local"
    # one worker here, two (one killed) there: the table must not depend on it
    limits = "limits: {sweep.q: {min: 1000}, sweep.f0_hz: {min: 40000.0}}\n"
    (inputs / "yield.yaml").write_text(limits)
    args = [*_args(inputs, local), "--workers", "1", "--yield-spec", str(inputs / "yield.yaml")]
    rc, out, err = _labgyro(capsys, *args)
    assert rc == 0, err
    assert json.loads(out)["figures"]["yield"]["passed"] == DIES
    assert "Dask dashboard http" in err and "ETA" in err
    pd.testing.assert_frame_equal(
        pd.read_parquet(remote / "campaign.parquet"), pd.read_parquet(local / "campaign.parquet")
    )
    html = (local / "campaign.html").read_text()
    assert "Sensitivities" in html and 'href="dies/cantilever-1-w0000/01-sweep.h5"' in html

    rc, out, err = _labgyro(capsys, "campaign", "--resume", str(local), "--json")
    assert rc == 0, err
    assert json.loads(out)["counts"]["skipped_as_completed"] == DIES

    rc, out, err = _labgyro(capsys, "analyze", str(remote / "dies"), "--scheduler", addr, "--json")
    assert rc == 0, err
    files = json.loads(out)["files"]
    assert len(files) == DIES and all(f["procedure"] == "sweep" for f in files)
    assert all("f0_hz" in f for f in files)

    pattern = str(local / "dies" / "cantilever-1-w000[0]" / "*.h5")  # a glob: batch mode
    rc, out, err = _labgyro(capsys, "report", pattern, "--json")
    assert rc == 0, err
    (entry,) = json.loads(out)["files"]
    assert Path(entry["html"]).is_file() and entry["status"] == "completed"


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
