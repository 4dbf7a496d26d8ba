"""The report leads with the key results and never pools dies: a synthetic two-die thermal
file (plateau rows of both dies interleaved, as the thermal procedure writes them)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.lines import Line2D

from labgyro.core import SimClock
from labgyro.report import RunView, envelope, format_quantity, key_rows, make_plots, make_report
from labgyro.run import Field, Result, Run

DIES = {"cantilever-1": (40195.4, -0.065), "crab-leg-2": (17293.9, -0.115)}


class Station:
    def snapshot(self) -> dict[str, Any]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        return {"hotplate": None}


@pytest.fixture(scope="module")
def thermal(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("thermal") / "thermal.h5"
    run = Run(
        path,
        procedure="thermal",
        station=Station(),
        clock=SimClock(start_epoch=1.7e9),
        sample={"id": "two"},
        settings={"devices": list(DIES)},
        program_version="0.1.0",
    )
    with run:
        fields = [
            Field("temp_c", "degC"),
            Field("device", "", dtype="str"),
            Field("f0_hz", "Hz"),
            Field("f0_err_hz", "Hz"),
            Field("q", "1"),
        ]
        s = run.create_data("plateaus", fields, signal="f0_hz", axes=["temp_c"])
        for t in (22.0, 30.0, 40.0, 50.0):
            for die, (f22, slope) in DIES.items():
                s.append(
                    temp_c=t, device=die, f0_hz=f22 + slope * (t - 22.0), f0_err_hz=0.01, q=300.0
                )
        run.write_results(
            {
                "cantilever-1.tcf_ppm_per_c": Result(-1.617, "ppm/°C"),
                "cantilever-1.tcf_err_ppm_per_c": Result(0.024, "ppm/°C"),
                "crab-leg-2.tcf_ppm_per_c": Result(-6.65, "ppm/°C"),
            }
        )
    return path


def test_thermal_plots_are_per_die_with_their_own_points(thermal: Path) -> None:
    plots, _ = make_plots(RunView.load(thermal))
    by = {p.name: p for p in plots}
    assert {"thermal-plateaus-cantilever-1", "thermal-plateaus-crab-leg-2"} <= set(by)
    assert "thermal-plateaus" not in by  # never one fit through both dies
    for die, (f22, _) in DIES.items():
        ax = by[f"thermal-plateaus-{die}"].figure.get_axes()[0]
        lines = [c.get_children()[0] for c in ax.containers]
        assert all(isinstance(ln, Line2D) for ln in lines)
        ys = np.concatenate([np.asarray(ln.get_ydata()) for ln in lines if isinstance(ln, Line2D)])
        assert ys.size == 4 and np.all(np.abs(ys - f22) < 5.0)  # this die's points only
        # the per-die thermal plot draws every plateau of its die: no generic copy of them
        assert f"data-plateaus-{die}" not in by
        assert f"Every point of /entry/plateaus (die {die}) is drawn here" in (
            by[f"thermal-plateaus-{die}"].caption
        )


def test_key_results_lead_the_page_per_die_with_their_errors(thermal: Path, tmp_path: Path) -> None:
    rows = key_rows(RunView.load(thermal))
    assert [(r.die, r.result.value) for r in rows] == [
        ("cantilever-1", -1.617),
        ("crab-leg-2", -6.65),
    ]
    assert rows[0].result.error == 0.024  # from the separate *_err_* result
    html = make_report(thermal, tmp_path, dpi=30).html.read_text()
    assert html.index("id='key-results'") < html.index("id='status'") < html.index("id='plots'")
    assert html.index("id='plots'") < html.index("id='details'")
    assert "-1.617 ± 0.024 ppm/°C" in html
    assert "<details><summary>All results as stored" in html


def test_envelope_keeps_extremes_in_few_points() -> None:
    x = np.arange(1_000_000, dtype=float)
    y = np.sin(x / 1000.0)
    y[123_456] = 5.0  # a spike must survive the decimation
    xs, ys = envelope(x, y, 2000)
    assert xs.size == 2000 and ys.max() == 5.0 and ys.min() == pytest.approx(-1.0, abs=1e-3)
    assert np.all(np.diff(xs) >= 0)
    assert envelope(x[:10], y[:10])[0].size == 10


def test_each_die_is_compared_with_its_own_catalog_value(thermal: Path) -> None:
    """A multi-die run's key rows carry each die's Table 6.4 TCF (the catalog's least-squares
    line) and its conditions, not one value for the run."""
    from labgyro.catalog import device

    rows = {r.die: r for r in key_rows(RunView.load(thermal))}
    for die in DIES:
        spec = device(die).thermal
        assert spec is not None
        assert rows[die].catalog == format_quantity(spec.tcf_ppm_per_c, "ppm/°C")
        assert "Table 6.4" in rows[die].conditions
    assert rows["cantilever-1"].catalog != rows["crab-leg-2"].catalog
