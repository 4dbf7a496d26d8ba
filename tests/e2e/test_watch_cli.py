"""``labgyro watch``: the live page follows a run file while samples are added to it.

The run file is written with :class:`labgyro.run.Run` (a track record); between two reads
more samples are appended, as a running procedure does, and the state the page polls
grows. The page itself is loaded in headless Chromium (skipped, with the reason, when no
Chromium is installed): its script must have drawn the series of the closed file once, said
that it is final and left the console clean (pages following real running procedures:
``test_watch_browser.py``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.cli import main
from labgyro.cli._watch import serve_live
from labgyro.core import SimClock
from labgyro.run import Field, Result, Run

CHROMIUM = next(
    (p for n in ("chromium", "chromium-browser", "google-chrome") if (p := shutil.which(n))),
    None,
)


class Station:
    def snapshot(self) -> dict[str, Any]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


def _append(path: Path, t: np.ndarray, f: np.ndarray) -> None:
    with h5py.File(path, "r+") as h:
        for name, values in (("time", t), ("frequency", f)):
            ds = h["entry/track"][name]
            n = ds.shape[0]
            ds.resize((n + values.size,))
            ds[n:] = values


def _track_run(path: Path) -> Run:
    """A track run (not entered) at ``path`` on a stub station and the simulated clock."""
    return Run(
        path,
        procedure="track",
        station=Station(),
        clock=SimClock(start_epoch=1.7e9),
        sample={"id": "cantilever-1"},
        settings={"device": "cantilever-1"},
        program_version="0.1.0",
    )


@pytest.fixture(scope="module")
def track_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("watch") / "track.h5"
    run = _track_run(path)
    with run:
        s = run.create_data(
            "track",
            [Field("time", "s"), Field("frequency", "Hz")],
            signal="frequency",
            axes=["time"],
        )
        s.append(time=np.arange(1000) * 1e-3, frequency=40189.0 + 1e-3 * np.sin(np.arange(1000)))
        run.write_results({"f_drive_hz": Result(40189.0, "Hz", 1e-3)})
    return path


@pytest.fixture(scope="module")
def server(track_file: Path) -> Iterator[str]:
    srv = serve_live(track_file, 0)
    yield f"http://127.0.0.1:{srv.server_address[1]}/"
    srv.shutdown()
    srv.server_close()


def _state(url: str) -> dict[str, Any]:
    with urllib.request.urlopen(url + "state.json", timeout=30) as r:
        return json.loads(r.read())


def test_the_state_follows_samples_added_to_the_file(server: str, track_file: Path) -> None:
    first = _state(server)
    track = next(s for s in first["series"] if s["id"] == "track-frequency")
    assert track["n"] == 1000 and track["units"] == "Hz" and len(track["x"]) == 600
    assert first["summary"]["procedure"] == "track"
    _append(track_file, 1.0 + np.arange(500) * 1e-3, np.full(500, 40189.5))
    second = next(s for s in _state(server)["series"] if s["id"] == "track-frequency")
    assert second["n"] == 1500 and max(second["y"]) == 40189.5
    assert server.startswith("http://127.0.0.1:")


def test_watch_refuses_a_missing_file_with_exit_3(tmp_path: Path) -> None:
    assert main(["watch", str(tmp_path / "missing.h5"), "--port", "0"]) == 3


@pytest.mark.skipif(CHROMIUM is None, reason="no Chromium installed (apt-get install chromium)")
def test_the_page_updates_and_draws_in_chromium(server: str) -> None:
    assert CHROMIUM is not None
    proc = subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=4000",
            "--dump-dom",
            server,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    dom = proc.stdout
    assert 'id="title">labgyro watch: track on cantilever-1<' in dom
    updates = int(dom.split('id="updates">', 1)[1].split("<", 1)[0])
    # a closed run file does not change: read once, then the page stops polling (a running
    # one is followed once a second: tests/e2e/test_watch_browser.py)
    assert updates == 1 and "(final: the run has closed its file)" in dom
    assert 'data-points="600"' in dom  # the tracked frequency, drawn as its envelope
    console = [ln for ln in proc.stderr.splitlines() if "CONSOLE" in ln]
    assert not [ln for ln in console if "Uncaught" in ln or "Refused" in ln or "rror" in ln]


def test_watch_serves_a_late_page_poll_after_the_run_until_it_read_the_end(
    tmp_path: Path,
) -> None:
    # a page polling once a second whose next poll comes after LINGER_S (a loaded machine):
    # a fixed linger shut the server under it (ERR_EMPTY_RESPONSE, the live-page test once);
    # now the server answers it with the final state and then stops
    import argparse
    import threading
    import time

    from labgyro.cli._watch import LINGER_S, PAGE_OPEN_S, watching

    assert LINGER_S + 0.6 < PAGE_OPEN_S
    path = tmp_path / "run.h5"
    cm = watching(argparse.Namespace(watch=True, watch_port=0), path)
    url = cm.__enter__()
    assert url is not None
    run = _track_run(path)
    run.__enter__()
    track = run.create_data(
        "track", [Field("time", "s"), Field("frequency", "Hz")], signal="frequency", axes=["time"]
    )
    track.append(time=np.arange(10.0), frequency=np.full(10, 40189.0))
    run.flush()
    assert _state(url)["summary"]["stored_status"] == "running"
    run.__exit__(None, None, None)
    ended = threading.Thread(target=cm.__exit__, args=(None, None, None))
    ended.start()
    time.sleep(LINGER_S + 0.6)
    assert _state(url)["summary"]["stored_status"] == "completed"
    ended.join(timeout=30)
    assert not ended.is_alive()
    with pytest.raises(OSError):  # gone once the page has read the end
        _state(url)
