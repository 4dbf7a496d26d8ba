"""The report draws a run's fits from the model parameters the run stored, without SciPy.

Sweep, ring-down, track and three-omega store every parameter of their fitted models
(``model_<group>_*``, ``<mode>_model_3w[_low]_*``, ``model_ringdown<k>_*``). A report of such a
file imports no SciPy; a file of the older layout (without them) is refitted, and both give
the same plots and numbers.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.report import RunView, make_plots
from tests.shared import once_per_session

PROCEDURES = ("sweep", "ringdown", "track", "three-omega")


@pytest.fixture(scope="module")
def fitted_runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Short runs of the four procedures that fit, on one simulated bench (built once)."""
    from procedures import (
        RingdownConfig,
        SweepConfig,
        ThreeOmegaConfig,
        TrackConfig,
        run_ringdown,
        run_sweep,
        run_three_omega,
        run_track,
    )
    from sim_backend import simulated_station

    dev = "cantilever-1"
    todo: dict[str, tuple[Any, Any]] = {
        "sweep": (run_sweep, SweepConfig(device=dev, points=41, q_guess=300)),
        "ringdown": (run_ringdown, RingdownConfig(device=dev, repeats=2, points=31, q_guess=300)),
        "track": (run_track, TrackConfig(device=dev, duration_s=0.2)),
        "three-omega": (
            run_three_omega,
            ThreeOmegaConfig(device=dev, modes=("drive",), points=21, q_guess=300),
        ),
    }

    def build(out: Path) -> None:
        bench = simulated_station([dev], seed=1)
        for name, (fn, cfg) in todo.items():
            fn(bench, cfg, out / f"{name}.h5")

    out = once_per_session(tmp_path_factory, "report-stored-fits", build)[0]
    return {name: out / f"{name}.h5" for name in todo}


def _is_fit_key(name: str) -> bool:
    return re.match(r"^((drive|sense)_)?model_", name) is not None


def old_layout(path: Path, out: Path) -> Path:
    """A copy of ``path`` without the stored fit models (the layout before they were)."""
    shutil.copy(path, out)
    with h5py.File(out, "r+") as f:
        results = f["/entry/results"]
        gone = [k for k in results if _is_fit_key(k)]
        assert gone  # the run stored its fits
        for k in gone:
            del results[k]
    return out


def _drawn(path: Path) -> dict[str, list[list[np.ndarray] | list[str]]]:
    """Every line's y data and every text of every plot of the report of ``path``."""
    plots, notes = make_plots(RunView.load(path))
    assert notes == []
    out: dict[str, list[list[np.ndarray] | list[str]]] = {}
    for p in plots:
        axes = p.figure.get_axes()
        out[p.name] = [
            [np.asarray(line.get_ydata(), dtype=float) for ax in axes for line in ax.get_lines()],
            [t.get_text() for ax in axes for t in ax.texts] + [p.caption],
        ]
    return out


@pytest.mark.parametrize("procedure", PROCEDURES)
def test_stored_fits_draw_the_same_plots_as_the_refit_of_an_old_file(
    fitted_runs: dict[str, Path], procedure: str, tmp_path: Path
) -> None:
    new = _drawn(fitted_runs[procedure])
    old = _drawn(old_layout(fitted_runs[procedure], tmp_path / "old.h5"))
    assert new.keys() == old.keys()
    fits = [n for n in new if n.startswith(("resonance", "ringdown", "three-omega"))]
    assert fits  # the plots that draw a fit are there
    for name in new:
        (lines_new, texts_new), (lines_old, texts_old) = new[name], old[name]
        assert texts_new == texts_old, name  # the boxes' f0 ± err, Q ± err, residual rms
        assert len(lines_new) == len(lines_old), name
        for a, b in zip(lines_new, lines_old, strict=True):
            assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * float(np.nanmax(np.abs(b))))


def test_stored_fit_results_carry_units_and_nest_under_model_in_json(
    fitted_runs: dict[str, Path],
) -> None:
    view = RunView.load(fitted_runs["ringdown"])
    res = view.run.results
    assert res["model_sweep_background_slope_im_v_per_hz"].units == "V/Hz"
    assert res["model_sweep_f0_hz"].units == "Hz" and res["model_sweep_f0_hz"].error is not None
    assert res["model_ringdown2_tau_s"].units == "s" and res["model_ringdown2_t0_s"].units == "s"
    assert not any(k.startswith("model_ringdown3_") for k in res)  # two repeats: two fits
    from procedures import get_procedure

    plain = get_procedure("ringdown").plain_results(view.run, "cantilever-1")
    assert "model_sweep_q" not in plain and plain["model"]["sweep_q"] == res["model_sweep_q"].value
    assert plain["fit_start_s"] == res["fit_start_s"].value  # the run's own keys stay put


_PROBE = """
import json, sys
from labgyro.cli import main
rc = main(["report", sys.argv[1], "--out", sys.argv[2]])
print(json.dumps({"rc": rc, "scipy": sorted(m for m in sys.modules if m.startswith("scipy"))}))
"""


def _report_modules(path: Path, out: Path) -> dict[str, Any]:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, str(path), str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(proc.stdout.strip().splitlines()[-1]))


def test_reports_of_new_files_import_no_scipy_and_old_files_still_refit(
    fitted_runs: dict[str, Path], tmp_path: Path
) -> None:
    for procedure in PROCEDURES:
        got = _report_modules(fitted_runs[procedure], tmp_path / procedure)
        assert got == {"rc": 0, "scipy": []}, procedure
    old = old_layout(fitted_runs["ringdown"], tmp_path / "old.h5")
    got = _report_modules(old, tmp_path / "old")
    assert got["rc"] == 0 and "scipy.optimize" in got["scipy"]  # refitted, as before
