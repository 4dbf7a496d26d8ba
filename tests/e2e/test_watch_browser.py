"""``labgyro run ... --watch``: the live page follows a running zero-rate and a running thermal
in headless Chromium.

Each run is a real ``labgyro run PROCEDURE --sim ... --watch --watch-port 0`` process; the
test reads the page's address from its stderr, opens it at once (before the run has made
its file) and samples the page every 0.25 s while the run writes: the number of redraws,
the status badge and the samples of each followed series. It checks that the page redrew
about once a second, that its series grew while the status was ``running`` (the page
follows the file, it does not show a snapshot), that the plots were drawn, that it ended
on the final status and stopped polling, and that the console stayed clean. Skipped, with
the reason, when no Chromium is installed.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from tests.e2e.devtools import DevTools

#: Most mean wall seconds between two redraws of the page (it polls every 1 s; the
#: allowance is for a loaded 2-core machine, where a read of the growing file takes time).
MAX_MEAN_REDRAW_S = 1.5

_SAMPLE = """JSON.stringify({
  updates: Number(document.getElementById('updates').textContent),
  status: document.getElementById('status').textContent,
  message: document.getElementById('message').textContent,
  series: Object.fromEntries(Array.from(document.querySelectorAll('#plots figure'))
    .map(f => [f.id, {n: Number(f.dataset.n),
                      points: Number(f.querySelector('polyline').dataset.points)}])),
})"""


def _follow(browser: DevTools, tmp_path: Path, *run_args: str) -> dict[str, Any]:
    """Start ``labgyro run RUN_ARGS --watch`` and sample its live page until it ends."""
    import json

    err_path = tmp_path / "stderr.txt"
    with err_path.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "labgyro.cli", "run", *run_args, "--sim", "--quiet",
             "--json", "--out", str(tmp_path / "run.h5"), "--watch", "--watch-port", "0"],
            stdout=subprocess.PIPE, stderr=err, text=True,
        )  # fmt: skip
        try:
            url = None
            deadline = time.monotonic() + 120
            while url is None and time.monotonic() < deadline and proc.poll() is None:
                found = re.search(r"live page (http://127\.0\.0\.1:\d+/)", err_path.read_text())
                url = found.group(1) if found else None
                time.sleep(0.05)
            assert url is not None, err_path.read_text()
            page = browser.page(1280, 800)
            page.goto(url)
            samples: list[tuple[float, dict[str, Any]]] = []
            while proc.poll() is None and time.monotonic() < deadline + 240:
                samples.append((time.monotonic(), json.loads(page.js(_SAMPLE))))
                time.sleep(0.25)
            time.sleep(1.5)  # the page's last poll after the run (served LINGER_S more)
            samples.append((time.monotonic(), json.loads(page.js(_SAMPLE))))
            out, _ = proc.communicate(timeout=60)
            time.sleep(2.0)  # the server is gone: a page still polling would log errors
            later = json.loads(page.js(_SAMPLE))
            errors = page.errors()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=30)
    assert proc.returncode == 0, err_path.read_text()
    return {"samples": samples, "later": later, "errors": errors, "result": json.loads(out)}


def _redraw_interval_s(samples: list[tuple[float, dict[str, Any]]]) -> float:
    """Mean wall seconds between redraws over the run (first to last counted redraw)."""
    changes = [
        (t, s["updates"])
        for (t, s), (_, prev) in zip(samples[1:], samples, strict=False)
        if s["updates"] != prev["updates"]
    ]
    assert len(changes) >= 3, samples
    (t0, u0), (t1, u1) = changes[0], changes[-1]
    return (t1 - t0) / (u1 - u0)


def _grew_while_running(samples: list[tuple[float, dict[str, Any]]], figure: str) -> list[int]:
    """The distinct sample counts of ``figure`` seen while the status was ``running``."""
    counts = [
        s["series"][figure]["n"]
        for _, s in samples
        if s["status"] == "running" and figure in s["series"]
    ]
    return sorted(set(counts))


def test_the_live_page_follows_a_running_zero_rate(browser: DevTools, tmp_path: Path) -> None:
    # 2400 lab s: the recording runs at ~250x, so a shorter one is written between two of the
    # page's polls (600 s was: one count seen while running)
    got = _follow(
        browser, tmp_path, "zero-rate", "--device", "cantilever-1", "--duration-s", "2400"
    )
    samples = got["samples"]
    assert _redraw_interval_s(samples) <= MAX_MEAN_REDRAW_S
    grew = _grew_while_running(samples, "plot-zero_rate-frequency")
    assert len(grew) >= 2 and grew == sorted(grew), grew  # grew twice at least while written
    final = samples[-1][1]
    assert final["status"] == "completed" and "final" in final["message"]
    assert final["series"]["plot-zero_rate-frequency"]["points"] > 100  # drawn (envelope)
    assert "plot-allan-adev" in final["series"]  # the Allan deviation, once written
    assert got["later"]["updates"] == final["updates"]  # it stopped polling at the end
    assert got["errors"] == []
    assert got["result"]["status"] == "completed"


def test_the_live_page_follows_a_running_thermal(browser: DevTools, tmp_path: Path) -> None:
    got = _follow(
        browser, tmp_path, "thermal", "--device", "cantilever-1", "--device", "crab-leg-2",
        "--temps", "22", "40", "60", "--dwell-min", "1", "--points", "31",
    )  # fmt: skip
    samples = got["samples"]
    assert _redraw_interval_s(samples) <= MAX_MEAN_REDRAW_S
    grew = _grew_while_running(samples, "plot-log-plate_temp")
    # the plate temperature, followed as it is logged: seen growing at two samples at least
    # while the run wrote (a loaded machine sees fewer redraws of a run this short: [9, 87];
    # three plateaus since the faster sweeps of issue 19: two were seen growing once, loaded)
    assert len(grew) >= 2, grew
    final = samples[-1][1]
    assert final["status"] == "completed"
    for die in ("cantilever-1", "crab-leg-2"):  # one series per die, never pooled
        assert final["series"][f"plot-plateaus-f0_hz-{die}"]["n"] == 3
    assert got["later"]["updates"] == final["updates"]
    assert got["errors"] == []
