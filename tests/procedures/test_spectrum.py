"""The spectrum procedure end to end on the simulated bench (issue 9, item 4).

The harmonics shown by the simulated N9010A, read through pyvisa-py, must have the powers
the die model predicts for the drive the procedure chose (within 2 % in amplitude), agree
with the HF2's own demodulation of the same lines, and appear only at odd multiples of the
half-frequency drive.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from labgyro import InterlockError
from labgyro.catalog import device
from labgyro.core import StationConfigError
from labgyro.run import read_run, results_json
from labgyro.station import Station
from procedures import SpectrumConfig, analyze_spectrum, run_spectrum
from sim_backend import read_truth, simulated_station
from sim_backend._gyro import ElectrodeDrive

DEVICE = "cantilever-1"
AMPLITUDE_TOL_DB = 20 * math.log10(1.02)  # 2 % in amplitude


def _predicted_dbm(st: Station, mode: str, results: dict[str, Any], k: int) -> float:
    """Line power from the die model at the procedure's drive (independent of the analyzer)."""
    die = st.bench.dies[DEVICE]
    electrode = "bottom" if mode == "drive" else "side"
    f_a = results["f_drive_hz"]
    drives = {electrode: ElectrodeDrive(0.0, results["drive_vpp"] / 2, f_a)}
    c = die.model.steady_state(drives).current_coefficient(k * f_a)
    gain = results["transimpedance_v_per_a"]
    return 10 * math.log10(2 * abs(gain * c) ** 2 / 50.0 / 1e-3)


@pytest.fixture(scope="module", params=["drive", "sense"])
def outcome(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Any:
    mode = request.param
    st = simulated_station([DEVICE], seed=5, spectrum=True)
    path = tmp_path_factory.mktemp(mode) / "spectrum.h5"
    try:
        yield mode, st, run_spectrum(st, SpectrumConfig(DEVICE, mode=mode), path)
    finally:
        assert st.spectrum is not None
        st.spectrum.close()
        st.bench.close()


def test_harmonics_have_the_predicted_amplitudes(outcome: Any) -> None:
    mode, st, out = outcome
    r = results_json(out.results)
    for k in (1, 3, 5):
        assert r[f"{k}w_detected"], k
        want = _predicted_dbm(st, mode, r, k)
        assert abs(r[f"{k}w_power_dbm"] - want) < AMPLITUDE_TOL_DB, (k, r[f"{k}w_power_dbm"], want)
        # the highest point lies on the line's flat top: within 0.2 RBW (the 5ω line stands
        # ~23 dB above the floor; the RMS detector's scatter puts its highest point beyond
        # 0.1 RBW in ~4 % of sweeps, beyond 0.2 RBW in < 1e-5)
        assert abs(r[f"{k}w_freq_hz"] - k * r["f_drive_hz"]) < 0.2 * r["rbw_hz"]
    # 2ω carries the force and the motion but no current; 4ω neither
    for k in (2, 4):
        assert not r[f"{k}w_detected"], k
        assert f"{k}w_power_dbm" not in r
        assert r[f"{k}w_peak_dbm"] - r[f"{k}w_floor_dbm"] < 10.0
    # the 3ω/1ω and 5ω/3ω ratios follow the motion: |i5/i3| ~ D, a few percent of the gap
    d = r["motion_gap_fraction"]
    assert 0.02 < d < 0.045
    ratio_53 = r["5w_current_pk_a"] / r["3w_current_pk_a"]
    assert 0.2 * d < ratio_53 < 2.0 * d
    assert r["1w_dbc"] == 0.0 and r["3w_dbc"] < -30.0 and r["5w_dbc"] < r["3w_dbc"]


def test_analyzer_agrees_with_the_hf2_readout(outcome: Any) -> None:
    _, _, out = outcome
    r = results_json(out.results)
    for k in (1, 3, 5):
        assert abs(r[f"{k}w_minus_hf2_db"]) < 0.5, (k, r[f"{k}w_minus_hf2_db"])
    for k in (1, 3):  # 5ω is ~20 dB above the floors: both readouts carry its noise
        rel = r[f"{k}w_current_pk_a"] / r[f"hf2_{k}w_current_pk_a"] - 1
        assert abs(rel) < 0.02, k


def test_drive_is_safe_and_at_half_the_resonance(outcome: Any) -> None:
    mode, _, out = outcome
    r = results_json(out.results)
    spec = device(DEVICE)
    assert r["drive_vpp"] < spec.test_drive_vpp
    # the natural frequency under the working drive: recorded with the last line zoom
    at_drive = read_truth(out.path, DEVICE, "line_5w")
    assert at_drive is not None
    truth = at_drive["f_drive_hz" if mode == "drive" else "f_sense_hz"]
    assert abs(r["f0_hz"] - truth) < 0.5
    assert r["f0_hz"] == pytest.approx(2 * r["f_drive_hz"])
    assert r["transimpedance_v_per_a"] == 1e6 and r["rbw_hz"] == 10.0


def test_run_file_holds_the_traces_and_reanalyses_alike(outcome: Any) -> None:
    _, st, out = outcome
    rf = read_run(out.path)
    assert rf.status == "completed" and rf.all_safe
    assert rf.signals["spectrum"] == "power" and rf.axes["spectrum"] == ["frequency"]
    assert rf.units["spectrum"] == {"frequency": "Hz", "power": "dBm"}
    ov = rf.data["spectrum"]
    assert ov["frequency"].size == 4001
    assert ov["frequency"][0] == pytest.approx(0.5 * results_json(out.results)["f_drive_hz"])
    for k in (1, 2, 3, 4, 5):
        d = rf.data[f"line_{k}w"]
        assert d["frequency"].size == 1001
        np.testing.assert_allclose(d["power"], out.lines[k].power_dbm, rtol=1e-6)
    again = analyze_spectrum(rf)
    for key in ("3w_power_dbm", "5w_power_dbm", "1w_floor_dbm", "2w_detected", "3w_dbc"):
        assert again[key] == pytest.approx(results_json(out.results)[key]), key
    assert rf.results["3w_power_dbm"].units == "dBm"
    # after the run: outputs off, analyzer back in continuous sweep
    assert st.bench.exa.state()["continuous"]
    assert st.hf2.output_settings(0).on is False


def test_refusals_touch_nothing(tmp_path: Path) -> None:
    st = simulated_station([DEVICE], seed=0)  # no analyzer
    with pytest.raises(StationConfigError, match="spectrum_analyzer"):
        run_spectrum(st, SpectrumConfig(DEVICE), tmp_path / "a.h5")
    assert not (tmp_path / "a.h5").exists()
    st2 = simulated_station([DEVICE], seed=0, spectrum=True)
    try:
        with pytest.raises(InterlockError):
            run_spectrum(st2, SpectrumConfig(DEVICE, drive_vpp=200.0), tmp_path / "b.h5")
        with pytest.raises(ValueError, match="resolution bandwidth"):
            run_spectrum(st2, SpectrumConfig(DEVICE, rbw_hz=0.1), tmp_path / "c.h5")
        assert not (tmp_path / "b.h5").exists() and not (tmp_path / "c.h5").exists()
        assert st2.bench.exa.log == [] or all(
            not line.startswith(":SENS") for _, line in st2.bench.exa.log
        )
    finally:
        assert st2.spectrum is not None
        st2.spectrum.close()
        st2.bench.close()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "both"},
        {"harmonics": (0, 3)},
        {"harmonics": (3, 3)},
        {"span_rbw": 8.0},
        {"target_gap_fraction": 0.5},
        {"f0_hz": -1.0},
        {"drive_vpp": math.nan},
    ],
)
def test_config_validation(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        SpectrumConfig(DEVICE, **kwargs)


def test_cli_json_with_a_given_resonance(tmp_path: Path) -> None:
    from labgyro.cli import add_procedure_parser

    parser = argparse.ArgumentParser()
    rsub = parser.add_subparsers().add_parser("run").add_subparsers()
    add_procedure_parser(rsub, "spectrum")
    f0 = device(DEVICE).mode("drive").f0_hz
    args = parser.parse_args(
        [
            *("run", "spectrum", "--sim", "--device", DEVICE, "--f0-hz", str(f0), "--json"),
            *("--quiet", "--out", str(tmp_path / "s.h5"), "--harmonics", "1", "3", "5"),
        ]
    )
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert args.func(args) == 0
    out = json.loads(buf.getvalue())
    assert out["procedure"] == "spectrum" and out["status"] == "completed"
    assert out["f0_hz"] == pytest.approx(f0)
    for k in (1, 3, 5):
        assert abs(out[f"{k}w_power_dbm"] - out["sim_truth"][f"{k}w_power_dbm"]) < (
            AMPLITUDE_TOL_DB
        )
    assert "2w_detected" not in out
