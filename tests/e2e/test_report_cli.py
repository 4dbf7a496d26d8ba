"""``labgyro report`` on a simulated sweep, as a user runs it, and the page in a real browser.

The browser check drives headless Chromium over the DevTools protocol on a pipe
(``--remote-debugging-pipe``: requests on fd 3, replies on fd 4, NUL-separated JSON): it loads
the report from ``file://``, waits for the load event, reads the title and every image's
``naturalWidth`` from the DOM, and collects console messages, exceptions and log entries (a
blocked resource, a broken image) as errors. Skipped only when no Chromium is installed
(CI: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from sim_backend import simulated_station
from tests.e2e.devtools import NO_CHROMIUM, DevTools, chromium, console_errors
from tests.e2e.inprocess import labgyro_in_process


def labgyro_main(*args: str) -> int:
    """``labgyro report ARGS`` in this process (the same ``main``, minus the start-up time)."""
    from labgyro.cli import main

    return main(["report", *args])


@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated sweep run file, written by the sweep procedure on the simulated bench."""
    from procedures import SweepConfig, run_sweep

    path = tmp_path_factory.mktemp("run") / "sweep-cantilever-1.h5"
    run_sweep(
        simulated_station(["cantilever-1"], seed=3),
        SweepConfig("cantilever-1", points=101, q_guess=300.0),
        path,
    )
    return path


@pytest.fixture(scope="module")
def report(sweep_run: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("report")
    proc = labgyro_in_process("report", str(sweep_run), "--out", str(out), "--json", cwd=out)
    assert proc.returncode == 0, proc.stderr
    rep: dict[str, Any] = json.loads(proc.stdout)
    return rep


def test_report_cli_writes_the_files(report: dict[str, Any], sweep_run: Path) -> None:
    html = Path(report["html"])
    assert html.exists() and html.name == "sweep-cantilever-1.html"
    assert report["status"] == "completed" and report["procedure"] == "sweep"
    # the fine sweep is drawn in full by its resonance plot, so it has no generic one
    assert report["plot_names"] == ["resonance-sweep", "data-coarse_sweep"]
    assert report["notes"] == []
    for png in map(Path, report["plots"]):
        assert png.parent == html.parent and png.read_bytes()[:4] == b"\x89PNG"
    assert Path(report["file"]) == sweep_run
    text = html.read_text(encoding="utf-8")
    assert report["title"] in text and "f0_hz" in text and "± " in text


def test_report_cli_default_out_and_text_output(
    sweep_run: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = tmp_path / sweep_run.name
    shutil.copyfile(sweep_run, run)
    monkeypatch.chdir(tmp_path)
    assert labgyro_main(run.name, "--dpi", "40") == 0
    assert (tmp_path / "sweep-cantilever-1_report" / "sweep-cantilever-1.html").exists()
    out = capsys.readouterr().out
    assert "status     completed" in out and "2 PNG files" in out


def test_report_cli_refuses_what_is_not_a_run_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "notes.h5").write_text("not HDF5")
    monkeypatch.chdir(tmp_path)
    for name in ("missing.h5", "notes.h5"):
        assert labgyro_main(name) == 3
        err = capsys.readouterr().err
        assert "refused" in err and name in err
    assert labgyro_main("notes.h5", "--dpi", "0") == 3
    assert not any(p.is_dir() for p in tmp_path.iterdir())  # nothing written


# --------------------------------------------------------------------------- browser


_PROBE = """JSON.stringify({
  title: document.title,
  h1: (document.getElementById('report-title') || {}).textContent || '',
  status: (document.getElementById('status-badge') || {}).textContent || '',
  images: Array.from(document.images).map(i => ({complete: i.complete, w: i.naturalWidth,
                                                  h: i.naturalHeight})),
  text: document.body.innerText.length
})"""


def test_report_renders_in_headless_chromium(report: dict[str, Any], tmp_path: Path) -> None:
    exe = chromium()
    if exe is None:
        pytest.skip(NO_CHROMIUM)
    url = Path(report["html"]).resolve().as_uri()
    cdp = DevTools(exe, tmp_path / "profile")
    stderr = ""
    try:
        target = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = cdp.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        for domain in ("Page", "Runtime", "Log"):
            cdp.call(f"{domain}.enable", session=session)
        cdp.call("Page.navigate", {"url": url}, session=session)
        cdp.wait_event("Page.loadEventFired")
        got = cdp.call(
            "Runtime.evaluate", {"expression": _PROBE, "returnByValue": True}, session=session
        )
        page = json.loads(got["result"]["value"])
        cdp.call("Runtime.evaluate", {"expression": "1"}, session=session)  # drain events
    finally:
        stderr = cdp.close()
    assert page["title"] == report["title"] and page["h1"] == report["title"]
    assert page["status"] == "completed"
    assert len(page["images"]) == len(report["plots"]) == 2
    for img in page["images"]:
        assert img["complete"] and img["w"] > 0 and img["h"] > 0, img
    errors = console_errors(cdp.events)
    assert errors == [], errors
    assert "Uncaught" not in stderr
    assert not [ln for ln in stderr.splitlines() if "CONSOLE" in ln and "ERROR" in ln.upper()]
