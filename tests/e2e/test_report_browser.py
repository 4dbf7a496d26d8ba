"""Every procedure's report in headless Chromium: the key results on the first screen and the
plotted series, per die and per mode, read from the page itself.

One short simulated run of every registered procedure (a fixture built once per session, in
this process: the same ``main`` as the command), ``labgyro report DIR`` once, then each page
is loaded at a 1280 x 800 viewport over the DevTools protocol (:mod:`tests.e2e.devtools`): its first
screen is saved as a PNG under the test's tmp dir, the key-results block's bounding box must
lie within the viewport, every image must have loaded, the console must be clean, and the
series each plot draws (embedded in the page as JSON beside its PNG) are compared with the
run file's data: f(T) and Q(T) of each die in its own plot, each 3ω mode in its own plot,
the softening sweeps named by their bias, the Allan deviation in °/h. Skipped, with the
reason, when no Chromium is installed.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from labgyro.cli import main
from labgyro.run import error_partner, read_run
from procedures import registered_procedures
from tests.e2e.devtools import DevTools, Page
from tests.shared import once_per_session

DIE = "cantilever-1"
PAIR = ("cantilever-1", "crab-leg-2")
VIEWPORT = (1280, 800)

#: The options of each procedure's short run (seconds of CPU each).
RUNS: dict[str, tuple[str, ...]] = {
    "sweep": ("--device", DIE, "--points", "61", "--q-guess", "300"),
    "three-omega": ("--device", DIE, "--modes", "drive", "sense", "--points", "41",
                    "--q-guess", "300"),
    "softening": ("--device", DIE, "--steps", "3", "--points", "41", "--q-guess", "300"),
    "ringdown": ("--device", DIE, "--q-guess", "300", "--points", "41"),
    "track": ("--device", DIE, "--duration-s", "0.5"),
    "rate-table": ("--device", DIE, "--rates", "0,1500,0,-1500,0", "--dwell-s", "1"),
    "thermal": ("--device", PAIR[0], "--device", PAIR[1], "--temps", "22", "60", "100",
                "--dwell-min", "0", "--points", "41", "--no-cool-down"),
    "zero-rate": ("--device", DIE, "--duration-s", "30"),
    "spectrum": ("--device", DIE),
    # 10 s phase records instead of 60 (the orbit-phase matching's steps and report alike):
    # 3.0 -> 1.8 s of CPU
    "match-modes": ("--device", DIE, "--phase-record-s", "10"),
}  # fmt: skip

#: Unit prefix of an axis label -> factor from the file's SI units.
_PREFIX = {"": 1.0, "m": 1e3, "µ": 1e6, "n": 1e9, "p": 1e12}

_PAGE = """JSON.stringify((() => {
  const key = document.getElementById('key-results');
  const box = key ? key.getBoundingClientRect() : null;
  return {
    key: box && {top: box.top, bottom: box.bottom, left: box.left, right: box.right},
    key_rows: key ? key.querySelectorAll('table.key tbody tr').length : 0,
    key_text: key ? key.innerText : '',
    images: Array.from(document.images).map(i => ({ok: i.complete && i.naturalWidth > 0})),
    plots: Object.fromEntries(Array.from(document.querySelectorAll('script.plot-data'))
      .map(s => [s.dataset.plot, JSON.parse(s.textContent)])),
    width: window.innerWidth, height: window.innerHeight,
  };
})())"""


def test_every_registered_procedure_has_a_short_run_here() -> None:
    assert set(RUNS) == {s.name for s in registered_procedures()}


@pytest.fixture(scope="module")
def printed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """procedure -> the JSON object its short simulated run printed (``--json``: the
    outcome's results); the run files are in the ``runs`` folder beside. Built once per
    test session, whichever xdist worker asks first (:func:`tests.shared.once_per_session`)."""

    def build(root: Path) -> dict[str, dict[str, Any]]:
        runs = root / "runs"
        runs.mkdir()
        out: dict[str, dict[str, Any]] = {}
        for name, opts in RUNS.items():
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                rc = main(["run", name, "--sim", *opts, "--out", str(runs / f"{name}.h5"),
                           "--quiet", "--json"])  # fmt: skip
            assert rc == 0, name
            out[name] = json.loads(buf.getvalue())
        return out

    return once_per_session(tmp_path_factory, "report-browser-runs", build)[1]


@pytest.fixture(scope="module")
def reports(
    tmp_path_factory: pytest.TempPathFactory, printed: dict[str, dict[str, Any]]
) -> dict[str, Path]:
    """procedure -> its report page (``labgyro report DIR`` once over the runs, once per
    test session)."""
    runs = Path(next(iter(printed.values()))["file"]).parent

    def build(root: Path) -> None:
        assert main(["report", str(runs), "--out", str(root), "--dpi", "60"]) == 0

    root = once_per_session(tmp_path_factory, "report-browser-pages", build)[0]
    return {name: root / f"{name}_report" / f"{name}.html" for name in RUNS}


def _flat(obj: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A printed object's scalars by path: nested keys joined by ``.`` and by ``_`` (the
    run file's ``drive_f0_hz`` for the printed ``drive: {f0_hz}``), ``devices.`` dropped."""
    out: dict[str, Any] = {}
    for k, v in obj.items():
        if k == "sim_truth":
            continue
        if isinstance(v, dict):
            for sep in (".", "_"):
                head = "" if (not prefix and k == "devices") else f"{prefix}{k}{sep}"
                out.update(_flat(v, head))
        else:
            out[prefix + k] = v
    return out


def _error_key(name: str, shown: dict[str, Any]) -> str | None:
    """Where a printed object holds the error of ``name``: ``f0_err_hz``, ``q_err``,
    ``<name>_err`` or the stored partner (``tcf_err_ppm_per_c``)."""
    stem = name.removesuffix("_hz").removesuffix("_f")
    for key in (f"{stem}_err{name[len(stem) :]}", f"{name}_err"):
        if key in shown:
            return key
    return error_partner(name, shown)


@pytest.mark.parametrize("procedure", list(RUNS))
def test_printed_and_stored_results_agree(
    procedure: str, printed: dict[str, dict[str, Any]]
) -> None:
    """What a run prints (its outcome's results) and what ``read_run`` reads back are the
    same numbers: every stored result that is printed has the printed value, and its error
    the printed error."""
    shown = _flat(printed[procedure])
    stored = read_run(Path(printed[procedure]["file"])).results
    compared = errors = 0
    for name, r in stored.items():
        if name not in shown or type(r.value) not in (int, float) or shown[name] is None:
            continue
        assert shown[name] == pytest.approx(r.value, rel=1e-12, abs=1e-300), name
        compared += 1
        err_key = _error_key(name, shown)
        if r.error is not None and err_key is not None and shown[err_key] is not None:
            assert shown[err_key] == pytest.approx(r.error, rel=1e-12), name
            errors += 1
    assert compared >= 1
    if any(r.error is not None for r in stored.values()):
        assert errors >= 1, procedure


@pytest.fixture(scope="module")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where the first-screen screenshots go."""
    return tmp_path_factory.mktemp("screenshots")


def _load(browser: DevTools, html: Path, shot: Path) -> tuple[dict[str, Any], Page]:
    page = browser.page(*VIEWPORT)
    page.goto(html.resolve().as_uri())
    got: dict[str, Any] = json.loads(page.js(_PAGE))
    page.screenshot(shot)
    return got, page


def _series(got: dict[str, Any], plot: str, panel: int = 0) -> dict[str, dict[str, Any]]:
    """label -> y of the series of one panel (label ``""``: unlabelled lines left out)."""
    return {s["label"]: s for s in got["plots"][plot][panel]["series"] if s["label"]}


def _scale(label: str, units: str) -> float:
    """The factor of the unit prefix in an axis label ``... (mHz)`` for SI ``units``."""
    shown = label.rsplit("(", 1)[-1].rstrip(")")
    assert shown.endswith(units), (label, units)
    return _PREFIX[shown[: -len(units)]]


@pytest.mark.parametrize("procedure", list(RUNS))
def test_report_first_screen_and_plotted_series(
    procedure: str,
    printed: dict[str, dict[str, Any]],
    reports: dict[str, Path],
    browser: DevTools,
    shots: Path,
) -> None:
    html = reports[procedure]
    got, page = _load(browser, html, shots / f"{procedure}.png")
    assert (got["width"], got["height"]) == VIEWPORT
    assert (shots / f"{procedure}.png").read_bytes()[:4] == b"\x89PNG"
    # the answer first: the whole key-results block on the first screen
    assert got["key"] is not None and got["key_rows"] >= 1, got["key_text"]
    assert got["key"]["top"] >= 0 and got["key"]["bottom"] <= VIEWPORT[1], got["key"]
    assert got["key"]["right"] <= VIEWPORT[0]
    assert got["images"] and all(i["ok"] for i in got["images"])
    assert got["plots"], "every plot embeds the series it draws"
    for panels in got["plots"].values():
        for p in panels:
            for s in p["series"]:
                assert len(s["x"]) == len(s["y"]) and len(s["y"]) > 0
    CHECKS.get(procedure, lambda *a: None)(got, Path(printed[procedure]["file"]))
    assert page.errors() == []


# --------------------------------------------------------------------------- per procedure


def _thermal(got: dict[str, Any], run_file: Path) -> None:
    """f(T), its fit and Q(T): one plot per die, each die's own plateaus only."""
    rf = read_run(run_file)
    plat = rf.data["plateaus"]
    device = np.asarray([str(d) for d in plat["device"]])
    for die in PAIR:
        mine = device == die
        name = f"thermal-plateaus-{die}"
        f_panel, q_panel = got["plots"][name][0], got["plots"][name][2]
        data = next(s for s in f_panel["series"] if s["kind"] == "errorbar")
        assert data["x"] == pytest.approx(plat["temp_c"][mine].tolist(), abs=1e-6)
        scale = _scale(f_panel["y_label"], "Hz")
        assert np.asarray(data["y"]) / scale == pytest.approx(plat["f0_hz"][mine], rel=1e-9)
        assert "linear fit" in _series(got, name)
        q = next(s for s in q_panel["series"] if s["kind"] == "errorbar")
        assert q["y"] == pytest.approx(plat["q"][mine].tolist(), rel=1e-9)
    assert set(device) == set(PAIR)  # both dies were in the file, never in one plot


def _three_omega(got: dict[str, Any], run_file: Path) -> None:
    """One 3ω plot per mode, each around its own mode's resonance."""
    res = read_run(run_file).results
    for mode in ("drive", "sense"):
        panels = got["plots"][f"three-omega-{mode}"]
        f0 = float(res[f"{mode}_f0_hz"].value)
        assert f"{f0:.4f}" in panels[-1]["x_label"], (mode, panels[-1]["x_label"])
        labels = list(_series(got, f"three-omega-{mode}"))
        assert any("low drive" in s for s in labels) and any("high drive" in s for s in labels)


def _softening(got: dict[str, Any], run_file: Path) -> None:
    """The step sweeps are named by their DC bias, as measured."""
    vdc = read_run(run_file).data["softening"]["vdc"]
    labels = list(_series(got, "data-sweeps"))
    assert labels == [f"V_dc = {v:.3g} V" for v in vdc]


def _zero_rate(got: dict[str, Any], run_file: Path) -> None:
    """The Allan deviation drawn in °/h, the units of the results (stored in deg/s)."""
    rf = read_run(run_file)
    panel = got["plots"]["allan-allan"][0]
    assert "°/h" in panel["y_label"] and panel["x_scale"] == "log" == panel["y_scale"]
    adev = _series(got, "allan-allan")["Allan deviation"]
    assert rf.units["allan"]["adev"] == "deg/s"
    assert adev["y"] == pytest.approx((rf.data["allan"]["adev"] * 3600.0).tolist(), rel=1e-9)
    assert adev["x"] == pytest.approx(rf.data["allan"]["tau"].tolist(), rel=1e-9)


def _sweep(got: dict[str, Any], run_file: Path) -> None:
    """The resonance plot draws the measured |X + jY| of the stored sweep and its fit."""
    sweep = read_run(run_file).data["sweep"]
    panel = got["plots"]["resonance-sweep"][0]
    measured = _series(got, "resonance-sweep")["measured |X + jY|"]
    scale = _scale(panel["y_label"], "V")
    assert np.asarray(measured["y"]) / scale == pytest.approx(
        np.hypot(sweep["x"], sweep["y"]), rel=1e-9
    )
    assert "fit: Lorentzian + bkg" in _series(got, "resonance-sweep")


def _rate_table(got: dict[str, Any], run_file: Path) -> None:
    """Frequency vs rate: one point per step at its commanded rate."""
    steps = read_run(run_file).data["steps"]
    data = next(s for s in got["plots"]["rate-steps"][0]["series"] if s["kind"] == "errorbar")
    assert data["x"] == pytest.approx(steps["rate"].tolist())


CHECKS = {
    "thermal": _thermal,
    "three-omega": _three_omega,
    "softening": _softening,
    "zero-rate": _zero_rate,
    "sweep": _sweep,
    "rate-table": _rate_table,
}
