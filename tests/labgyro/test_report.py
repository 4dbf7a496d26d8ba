"""Tests of labgyro.report: plots chosen from the file, PNGs written, the HTML page.

Small synthetic run files are written with :class:`labgyro.run.Run` itself; the plotters of
the real procedures are checked on short simulated runs.
"""

from __future__ import annotations

import io
import itertools
import math
import re
import shutil
from collections.abc import Iterator
from html import escape as html_escape
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from labgyro.analysis import allan, resonance_model
from labgyro.core import SimClock
from labgyro.report import (
    DISPLAY_MAX_ROWS,
    MAX_LINE_POINTS,
    PLOTTERS,
    PlotSpec,
    RenderedPlot,
    RunView,
    format_quantity,
    make_plots,
    make_report,
    new_figure,
    render_html,
)
from labgyro.run import Field, Result, Run, RunAborted, read_run, window_slices
from tests.shared import once_per_session

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
F0, Q0 = 40_000.0, 2000.0
DPI = 40  # small PNGs: the tests check content, not looks


class Station:
    def snapshot(self) -> dict[str, Any]:
        return {"hf2li": {"serial": "dev1234", "demods": {"0": {"rate_hz": 1800.0}}}}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None, "tabor": None}


def new_run(path: Path, procedure: str, **settings: Any) -> Run:
    return Run(
        path,
        procedure=procedure,
        station=Station(),
        clock=SimClock(start_epoch=1_700_000_000.0),
        sample={"name": "die-7", "pull_in_v": 45.0},
        settings={"points": 101, "mode": "drive", **settings},
        program_version="0.1.0",
    )


def add_sweep(run: Run, name: str = "sweep", seed: int = 3) -> tuple[float, float]:
    f = np.linspace(F0 - 5 * F0 / Q0, F0 + 5 * F0 / Q0, 101)
    z = resonance_model(f, F0, Q0, 2e-4 * np.exp(0.3j), 5e-3 + 1e-3j, 1e-7, float(f.mean()))
    rng = np.random.default_rng(seed)
    z = z + 5e-7 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    fields = [Field("frequency", "Hz"), Field("x", "V"), Field("y", "V"), Field("r", "V")]
    stream = run.create_data(name, fields, signal="r", axes=["frequency"], title="synthetic sweep")
    stream.append(frequency=f, x=z.real, y=z.imag, r=np.abs(z))
    return F0, Q0


def sweep_file(tmp_path: Path) -> Path:
    path = tmp_path / "sweep.h5"
    with new_run(path, "sweep") as run:
        add_sweep(run)
        run.write_results(
            {
                "f0_hz": Result(40000.0123456, "Hz", 0.00347),
                "q": Result(1999.4, "1", 1.7),
                "cp_f": Result(3.5e-12, "F", 2e-17),
                "locked": Result(True, None),
                "sim_q": Result(2000.0, None),
            }
        )
    return path


def render(spec: PlotSpec) -> bytes:
    buf = io.BytesIO()
    spec.figure.savefig(buf, format="png", dpi=20)
    return buf.getvalue()


def png_ok(path: Path) -> bool:
    data = path.read_bytes()
    return data[:8] == PNG_MAGIC and len(data) > 2000


# --------------------------------------------------------------------------- sweep


def test_sweep_report_plots_and_html(tmp_path: Path) -> None:
    rep = make_report(sweep_file(tmp_path), tmp_path / "out", dpi=DPI)
    assert rep.status == "completed" and rep.procedure == "sweep" and rep.device == "die-7"
    # the resonance plot draws every point of /entry/sweep: no second, generic plot of it
    assert rep.plot_names == ["resonance-sweep"]
    assert rep.notes == []
    assert [p.name for p in rep.plots] == ["sweep-resonance-sweep.png"]
    assert all(png_ok(p) for p in rep.plots)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(
        ["sweep.html", "sweep-resonance-sweep.png"]
    )
    html = rep.html.read_text(encoding="utf-8")
    assert "Every point of /entry/sweep is drawn here" in html
    assert html.count("<img ") == 1
    assert html.count("src='data:image/png;base64,") == 1
    assert rep.title in html and "<title>labgyro report: sweep run on die-7</title>" in html
    # results with their uncertainties, in the units they were stored in
    assert "40000.0123 ± 0.0035 Hz" in html
    assert "1999.4 ± 1.7" in html
    assert "3.500000 ± 0.000020 pF" in html
    assert format_quantity(40000.0123456, "Hz", 0.00347) in html
    assert "data-value='40000.0123456'" in html
    # the simulated truth is apart from the measured results
    assert html.index("Simulated bench") < html.index("result-sim_q")
    # status, settings, snapshot
    assert "status-completed" in html and ">completed</span>" in html
    assert "dev1234" in html and "demods.0.rate_hz" in html and "<code>points</code>" in html
    # self-contained: no executable script (only the plotted series as JSON data), no link,
    # no external URL
    scripts = re.findall(r"<script([^>]*)>", html)
    assert len(scripts) == 1 and all("type='application/json'" in a for a in scripts)
    assert "<link" not in html
    assert not re.search(r"(src|href)\s*=\s*['\"]?(https?:|//|file:)", html)
    assert "default-src 'none'" in html


def test_default_out_dir_is_beside_the_run_file(tmp_path: Path) -> None:
    rep = make_report(sweep_file(tmp_path), dpi=DPI)
    assert rep.html == tmp_path / "sweep_report" / "sweep.html"
    assert all(p.parent == tmp_path / "sweep_report" for p in rep.plots)
    again = make_report(rep.run_file, dpi=DPI)  # reports are regenerated in place
    assert again.plots == rep.plots


def test_resonance_plot_is_a_refit_of_the_stored_sweep(tmp_path: Path) -> None:
    view = RunView.load(sweep_file(tmp_path))
    plots, _notes = make_plots(view)
    res = next(p for p in plots if p.kind == "resonance")
    axes = res.figure.get_axes()
    assert len(axes) == 3  # |Z|, phase, residuals
    texts = " ".join(t.get_text() for t in axes[0].texts)
    m = re.search(r"f0 = (\d+\.\d+) ± (\d\.\d+) Hz", texts)
    assert m is not None
    assert float(m.group(1)) == pytest.approx(F0, abs=5 * float(m.group(2)))
    assert "Stored results: f0 = 40000.0123 ± 0.0035 Hz" in res.caption


# --------------------------------------------------------------------------- status


@pytest.mark.parametrize(
    ("exc", "status", "message"),
    [
        (RuntimeError("lock-in <b>on fire</b>"), "failed", "RuntimeError: lock-in <b>on fire</b>"),
        (RunAborted("operator stop"), "aborted", "RunAborted: operator stop"),
    ],
)
def test_failed_and_aborted_runs_show_status_and_message(
    tmp_path: Path, exc: Exception, status: str, message: str
) -> None:
    path = tmp_path / f"{status}.h5"
    with pytest.raises(type(exc)), new_run(path, "sweep") as run:
        add_sweep(run)
        raise exc
    rep = make_report(path, tmp_path / "out", dpi=DPI)
    assert rep.status == status and rep.message == message
    html = rep.html.read_text(encoding="utf-8")
    assert f"status-{status}" in html and f">{status}</span>" in html
    assert html_escape(message) in html and "<b>" not in html  # text, never markup
    assert "No results were written" in html
    assert rep.plot_names == ["resonance-sweep"]


def test_run_that_never_closed_is_reported_interrupted(tmp_path: Path) -> None:
    path = tmp_path / "live.h5"
    killed = tmp_path / "killed.h5"
    run = new_run(path, "sweep")
    run.__enter__()
    try:
        stream = run.create_data(
            "sweep", [Field("frequency", "Hz"), Field("r", "V")], signal="r", axes=["frequency"]
        )
        stream.append(frequency=np.arange(50.0), r=np.sin(np.arange(50.0) / 5.0))
        run.flush(force=True)
        # the file as a killed process leaves it: flushed, never closed
        shutil.copyfile(path, killed)
    finally:
        run.__exit__(None, None, None)
    rep = make_report(killed, tmp_path / "out", dpi=DPI)
    assert rep.status == "interrupted"
    assert "never closed" in rep.message
    html = rep.html.read_text(encoding="utf-8")
    assert "status-interrupted" in html and ">interrupted</span>" in html
    assert "No safe-state record" in html
    assert "(not recorded)" in html  # no end time
    # the partial data are still plotted (no x/y: no resonance fit, the generic plot only)
    assert rep.plot_names == ["data-sweep"] and png_ok(rep.plots[0])


# --------------------------------------------------------------------------- generic


def test_unknown_groups_are_plotted_generically(tmp_path: Path) -> None:
    path = tmp_path / "mystery.h5"
    with new_run(path, "mystery-procedure") as run:
        fields = [Field("time", "s"), Field("voltage", "V"), Field("voltage_errors", "V")]
        w = run.create_data("widget", fields, signal="voltage", axes=["time"])
        t = np.linspace(0.0, 1.0, 40)
        w.append(time=t, voltage=1e-3 * np.cos(6 * t), voltage_errors=np.full(t.size, 1e-5))
        m = run.create_data(
            "model_fit",
            [Field("bias", "V"), Field("level", "Hz"), Field("level_model", "Hz")],
            signal="level",
            axes=["bias"],
        )
        b = np.linspace(0, 10, 12)
        m.append(bias=b, level=100 - b**2 + 0.01 * np.sin(b), level_model=100 - b**2)
        run.create_data("empty", [Field("a", "1"), Field("b", "1")], signal="b", axes=["a"])
        run.create_data("words", [Field("i", "1"), Field("w", "", "str")], signal="w", axes=["i"])
        run.log("plate_temp", [21.0, 22.5, 24.0], units="degC", time_s=[0.0, 1.0, 2.0])
    rep = make_report(path, tmp_path / "out", dpi=DPI)
    assert rep.plot_names == ["data-model_fit", "data-widget", "log-plate_temp"]
    assert all(png_ok(p) for p in rep.plots)
    assert any("/entry/empty" in n and "no data" in n for n in rep.notes)
    assert any("/entry/words" in n for n in rep.notes)
    view = RunView.load(path)
    plots, _ = make_plots(view)
    widget = next(p for p in plots if p.name == "data-widget")
    assert "error bars: voltage_errors" in widget.caption
    assert widget.figure.get_axes()[0].get_ylabel() == "voltage (mV)"  # SI prefix
    fitted = next(p for p in plots if p.name == "data-model_fit")
    assert len(fitted.figure.get_axes()) == 2 and "model: level_model" in fitted.caption
    html = rep.html.read_text(encoding="utf-8")
    assert html.count("<img ") == 3 and "Notes" in html


def test_repeated_sweeps_are_drawn_as_segments(tmp_path: Path) -> None:
    path = tmp_path / "repeats.h5"
    with new_run(path, "mystery") as run:
        s = run.create_data("scan", [Field("t", "s"), Field("v", "V")], signal="v", axes=["t"])
        for _ in range(3):
            s.append(t=np.linspace(0, 1, 30), v=np.linspace(1, 0, 30))
    plots, _ = make_plots(RunView.load(path))
    assert "3 segments" in plots[0].caption
    assert len(plots[0].figure.get_axes()[0].get_lines()) == 3


# --------------------------------------------------------------------------- content plotters


@pytest.fixture(scope="module")
def content_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("content") / "content.h5"
    rng = np.random.default_rng(5)
    rate = rng.normal(0.0, 0.05 * math.sqrt(100.0), 4_000)  # white rate noise, 100 Hz
    res = allan(rate, 100.0, taus="octave")
    d = res.to_dict()
    with new_run(path, "new-protocol") as run:
        a = run.create_data(
            "allan",
            [Field(n, u) for n, u in (("tau_s", "s"), ("adev", "deg/s"))]
            + [Field("adev_lower", "deg/s"), Field("adev_upper", "deg/s")],
            signal="adev",
            axes=["tau_s"],
            title="Allan deviation of the rate",
        )
        a.append(
            tau_s=d["tau_s"], adev=d["adev"], adev_lower=d["adev_lower"], adev_upper=d["adev_upper"]
        )
        results = {
            "arw_deg_per_sqrt_h": Result(
                d["arw_deg_per_sqrt_h"], "deg/sqrt(h)", d["arw_deg_per_sqrt_h_err"]
            ),
            "confidence": Result(d["confidence"], "1"),
        }
        if d["bias_instability_deg_per_h"] is not None:
            results["bias_instability_deg_per_h"] = Result(d["bias_instability_deg_per_h"], "deg/h")
        run.write_results(results)
        r = run.create_data(
            "rate_table",
            [
                Field("rate_dps", "deg/s"),
                Field("f_drive_hz", "Hz"),
                Field("f_drive_hz_err", "Hz"),
                Field("f_sense_hz", "Hz"),
            ],
            signal="f_drive_hz",
            axes=["rate_dps"],
        )
        omega = np.linspace(-300.0, 300.0, 13)
        r.append(
            rate_dps=omega,
            f_drive_hz=40000.0 + 2.78e-3 * omega + 1e-9 * omega**3,
            f_drive_hz_err=np.full(omega.size, 1e-3),
            f_sense_hz=40009.0 - 2.78e-3 * omega + rng.normal(0.0, 1e-3, omega.size),
        )
        th = run.create_data(
            "thermal",
            [Field("temp_c", "degC"), Field("f0_hz", "Hz"), Field("q", "1")],
            signal="f0_hz",
            axes=["temp_c"],
        )
        temp = np.concatenate([np.linspace(22, 110, 9), np.linspace(100, 22, 8)])
        f0 = 40000.0 * (1 - 30e-6 * (temp - 22)) + rng.normal(0.0, 0.05, temp.size)
        th.append(temp_c=temp, f0_hz=f0, q=2000 - 5 * (temp - 22) + rng.normal(0, 3, temp.size))
    return path


def test_allan_rate_and_thermal_plots_are_recognised_by_content(
    content_file: Path,
) -> None:
    plots, notes = make_plots(RunView.load(content_file))
    # each content plot draws every point of its group: no generic copy of it
    assert [p.name for p in plots] == ["allan-allan", "rate-rate_table", "thermal-thermal"]
    for p in plots:
        assert p.covers == (f"data-{p.name.split('-', 1)[1]}",)
    assert notes == []
    by = {p.name: p for p in plots}
    for name in ("allan-allan", "rate-rate_table", "thermal-thermal"):
        assert render(by[name])[:8] == PNG_MAGIC
    ax = by["allan-allan"].figure.get_axes()[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    leg = ax.get_legend()
    assert leg is not None
    labels = [t.get_text() for t in leg.get_texts()]
    assert "N (ARW)" in labels and any(lab.startswith("confidence interval") for lab in labels)
    rate_box = " ".join(t.get_text() for t in by["rate-rate_table"].figure.get_axes()[0].texts)
    slope = re.search(r"f_drive_hz: ([\d.]+) ± ([\d.]+) Hz/\((?:deg|°)/s\)", rate_box)
    assert slope is not None and float(slope.group(1)) == pytest.approx(2.78e-3 + 3e-5, rel=0.05)
    th_box = " ".join(t.get_text() for t in by["thermal-thermal"].figure.get_axes()[0].texts)
    tcf = re.search(r"TCF \(this line, at mean T\) = (-?[\d.]+)", th_box)
    assert tcf is not None and float(tcf.group(1)) == pytest.approx(-30.0, rel=0.02)
    assert len(by["thermal-thermal"].figure.get_axes()) == 3  # f0, residuals, Q
    th_leg = by["thermal-thermal"].figure.get_axes()[0].get_legend()
    assert th_leg is not None
    legend = [t.get_text() for t in th_leg.get_texts()]
    assert "heating" in legend and "cooling" in legend


# --------------------------------------------------------------------------- registry


@pytest.fixture
def clean_registry() -> Iterator[None]:
    saved = {k: list(v) for k, v in PLOTTERS.items()}
    yield
    PLOTTERS.clear()
    PLOTTERS.update(saved)


def test_registry_is_keyed_on_the_procedure_and_survives_a_broken_plotter(
    tmp_path: Path, clean_registry: None
) -> None:
    from labgyro.report import register_plotter

    calls: list[str] = []

    @register_plotter("custom-proc")
    def custom(view: RunView) -> list[PlotSpec]:
        calls.append(view.run.procedure)
        fig, (ax,) = new_figure()
        ax.plot([0, 1], [1, 0])
        return [PlotSpec("custom", "Custom plot", fig, "made by a registered plotter", "custom")]

    @register_plotter("custom-proc")
    def broken(view: RunView) -> list[PlotSpec]:
        raise KeyError("no such group")

    path = tmp_path / "custom.h5"
    with new_run(path, "custom-proc") as run:
        add_sweep(run, "scan")
    rep = make_report(path, tmp_path / "out", dpi=DPI)
    assert calls == ["custom-proc"]
    assert rep.plot_names == ["custom", "data-scan"]
    assert any("broken" in n and "KeyError" in n for n in rep.notes)
    assert "Custom plot" in rep.html.read_text(encoding="utf-8")
    other = tmp_path / "other.h5"
    with new_run(other, "another-proc") as run:
        add_sweep(run, "scan")
    assert make_report(other, tmp_path / "out", dpi=DPI).plot_names == ["data-scan"]
    assert calls == ["custom-proc"]


def test_format_quantity() -> None:
    assert format_quantity(40174.09153, "Hz", 0.006675) == "40174.092 ± 0.007 Hz"
    assert format_quantity(1850.68, "1", 1.138) == "1850.7 ± 1.1"
    assert format_quantity(3.5000344e-12, "F", 1.996e-17) == "3.500034 ± 0.000020 pF"
    assert format_quantity(12345.6, "Hz", 123.4) == "12350 ± 120 Hz"
    assert format_quantity(40174.09571095611, None) == "40174.09571"
    assert format_quantity(2.9e-4, "V") == "290 µV"
    assert format_quantity(True, None) == "yes"
    assert format_quantity(201, "1") == "201"
    assert format_quantity("drive", None) == "drive"
    assert format_quantity(2.5e-5, "deg/s", 3e-7) == "(2.500 ± 0.030)e-5 °/s"
    assert format_quantity(-1.19999999999988, "Hz", 2.3e-13) == "-1.2 ± 2.3e-13 Hz"


# --------------------------------------------------------------------------- real procedures


@pytest.fixture(scope="module")
def simulated_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Short runs of the real procedures, one after the other on one simulated bench.

    A low Q guess makes the coarse searches short (half a guessed linewidth per point).
    Built once per test session, whichever xdist worker asks first (read-only files).
    """
    from procedures import (
        RingdownConfig,
        SofteningConfig,
        ThreeOmegaConfig,
        TrackConfig,
        run_ringdown,
        run_softening,
        run_three_omega,
        run_track,
    )
    from sim_backend import simulated_station

    dev = "cantilever-1"
    todo: dict[str, tuple[Any, Any]] = {
        "three-omega": (
            run_three_omega,
            ThreeOmegaConfig(device=dev, modes=("drive",), points=21, q_guess=300),
        ),
        "softening": (run_softening, SofteningConfig(device=dev, steps=3, points=31, q_guess=300)),
        "ringdown": (run_ringdown, RingdownConfig(device=dev, repeats=2, points=31, q_guess=300)),
        "track": (run_track, TrackConfig(device=dev, duration_s=0.2)),
    }

    def build(out: Path) -> None:
        bench = simulated_station([dev], seed=1)
        for name, (fn, cfg) in todo.items():
            fn(bench, cfg, out / f"{name}.h5")

    out = once_per_session(tmp_path_factory, "report-simulated-runs", build)[0]
    return {name: out / f"{name}.h5" for name in todo}


@pytest.mark.parametrize(
    ("procedure", "expected"),
    [
        ("three-omega", ["three-omega-drive"]),
        ("softening", ["softening"]),
        ("ringdown", ["resonance-sweep", "ringdown"]),
        ("track", ["resonance-sweep", "track"]),
    ],
)
def test_procedure_plots_of_simulated_runs(
    simulated_runs: dict[str, Path], procedure: str, expected: list[str]
) -> None:
    view = RunView.load(simulated_runs[procedure])
    assert view.status == "completed"
    plots, notes = make_plots(view)
    assert notes == []
    covered = {c for p in plots for c in p.covers}
    assert covered  # each of these procedures' plots draws one of its groups in full
    generic = [f"data-{g}" for g in view.run.data if f"data-{g}" not in covered]
    assert [p.name for p in plots] == [*expected, *generic]
    for spec in plots[: len(expected)]:
        assert spec.kind != "generic" and render(spec)[:8] == PNG_MAGIC
    html = render_html(view, [RenderedPlot(p.name, p.title, p.caption, b"") for p in plots])
    for name, res in view.run.results.items():
        assert f"id='result-{name}'" in html
        assert format_quantity(res.value, res.units, res.error) in html


def test_ringdown_log_axis_follows_the_reports_log_axis_rules(
    simulated_runs: dict[str, Path],
) -> None:
    """The ring-down's log |Z| axis: minor ticks at 2 and 5 only, its data spanning more
    than three decades (as every log axis of the report; 40 minor ticks were a third of
    the plot's drawing), tick labels plain text (no mathtext: no ``$``)."""
    view = RunView.load(simulated_runs["ringdown"])
    (spec,) = [p for p in make_plots(view)[0] if p.name == "ringdown"]
    render(spec)
    ax = spec.figure.axes[0]
    assert ax.get_yscale() == "log"
    x, y = view.numeric("ringdown", "x"), view.numeric("ringdown", "y")
    assert x is not None and y is not None
    r = np.hypot(x, y)
    r = r[np.isfinite(r) & (r > 0)]
    assert math.log10(float(r.max()) / float(r.min())) > 3.0  # ~3.6 decades: thinned
    minor = ax.yaxis.get_minorticklocs()
    mantissas = {round(float(m / 10.0 ** math.floor(math.log10(m))), 6) for m in minor}
    assert minor.size > 0 and mantissas <= {2.0, 5.0}, mantissas
    labels = [t.get_text() for t in ax.get_yticklabels(which="both") if t.get_text()]
    assert labels and not any("$" in t for t in labels)


# --------------------------------------------------------------------------- long records


def test_window_slices_spread_consecutive_rows_over_the_record() -> None:
    assert window_slices(1000, 5000) == [slice(0, 1000)]  # short: every row
    cut = window_slices(19_440_000, 1 << 17)  # a 3 h zero-rate record at 1.8 kHz
    assert len(cut) == 128 and all(sl.stop - sl.start == 1024 for sl in cut)
    assert cut[0].start == 0 and cut[-1].stop == 19_440_000
    assert all(a.stop <= b.start for a, b in itertools.pairwise(cut))
    with pytest.raises(ValueError):
        window_slices(10, 0)


def test_a_long_record_is_read_in_windows_and_drawn_decimated(tmp_path: Path) -> None:
    """A record longer than the report reads (DISPLAY_MAX_ROWS) is read as windows of
    consecutive samples, drawn as their min/max envelope, and its caption says both; the
    analysis's reader (no max_rows) still gets every sample."""
    n = 3 * DISPLAY_MAX_ROWS + 12_345
    path = tmp_path / "long.h5"
    t = np.arange(n) / 1800.0
    f = F0 + 1e-3 * np.sin(t / 7.0)
    cut = window_slices(n, DISPLAY_MAX_ROWS)
    f[cut[len(cut) // 2].start + 3] = F0 + 1.0  # a spike in a window: the envelope keeps it
    with new_run(path, "mystery-record") as run:
        rec = run.create_data(
            "record",
            [Field("time", "s"), Field("frequency", "Hz"), Field("locked", "1", dtype="i1")],
            signal="frequency",
            axes=["time"],
        )
        rec.append(time=t, frequency=f, locked=np.ones(n, dtype=np.int8))
    assert read_run(path).data["record"]["frequency"].size == n  # analyses: every sample
    view = RunView.load(path)
    got = view.run.windowed["record"]
    assert got["rows"] == n and got["read"] <= DISPLAY_MAX_ROWS < n
    expect = np.concatenate([f[sl] for sl in cut])
    cols = view.run.data["record"]
    assert np.array_equal(cols["frequency"], expect)  # the same rows of every column
    assert np.array_equal(cols["time"], np.concatenate([t[sl] for sl in cut]))
    assert cols["locked"].size == expect.size
    plots, notes = make_plots(view)
    (spec,) = [p for p in plots if p.name == "data-record"]
    assert notes == []
    assert f"{n} points" in spec.caption and "decimated for display" in spec.caption
    assert f"{got['read']} of its {n} samples read" in spec.caption
    assert f"min/max envelope in at most {MAX_LINE_POINTS} points" in spec.caption
    (line,) = spec.figure.get_axes()[0].get_lines()
    drawn = np.asarray(line.get_ydata())
    assert drawn.size <= MAX_LINE_POINTS
    assert np.nanmax(drawn) == expect.max() == F0 + 1.0 and np.nanmin(drawn) == expect.min()
