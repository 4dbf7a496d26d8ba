"""Mode matching by a measured, bench-realizable protocol (issue 16): tune, measure, iterate."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from labgyro.run import read_run, results_json
from procedures import MatchModesConfig, run_match_modes
from procedures._match_modes import softening_hz_per_v2
from procedures.blocks import warnings_list
from sim_backend import simulated_station

DEV = "cantilever-1"


@pytest.fixture(scope="module")
def matched(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any, Path]:
    st = simulated_station([DEV], seed=2)
    path = tmp_path_factory.mktemp("mm") / "mm.h5"
    out = run_match_modes(st, MatchModesConfig(DEV), path)
    return st, out, path


def test_the_sidewall_bias_brings_the_sense_mode_onto_the_drive_mode(matched: Any) -> None:
    st, out, path = matched
    r = results_json(out.results)
    spec = st.device_spec(DEV)
    # the catalog's sense mode sits 9 Hz above the drive mode: the sidewall softens it
    assert r["tuned_electrode"] == "side"
    assert r["initial_split_hz"] == pytest.approx(9.0, abs=1.0)
    assert r["converged"] is True
    assert abs(r["split_linewidths"]) <= 0.01
    # the tuning voltage follows the softening law: split0 = a V² (within 15 %)
    v_law = math.sqrt(r["initial_split_hz"] / softening_hz_per_v2(spec, "side"))
    assert r["tune_vdc_v"] == pytest.approx(v_law, rel=0.15)
    assert r["tune_vdc_v"] < st.die_voltage_limit_v(DEV, "side")
    rf = read_run(path)
    it = rf.data["iterations"]
    assert it["iteration"][0] == 0 and it["tune_vdc"][0] == 0.0
    assert it["split"][-1] == pytest.approx(r["split_hz"])
    assert len(it["split"]) == r["iterations"] + 2  # iteration 0 twice: equal, then balanced probes
    # the simulator's truth: the modes under the recorded bias are matched
    truth = st.bench.dies[DEV].model
    from sim_backend._gyro import ElectrodeDrive

    f_d, f_s = truth.mode_frequencies_hz({"side": ElectrodeDrive(vdc_v=r["tune_vdc_v"])})
    assert abs(f_s - f_d) < 0.1 * r["linewidth_hz"]
    # every output back to 0 V
    v = st.bench.hf2.nodes.values
    assert float(v["sigouts/1/offset"]) == 0.0


def test_a_tuning_voltage_above_the_limit_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    st = simulated_station([DEV], seed=2)
    real = st.die_voltage_limit_v

    def low_side(device_id: str, electrode: str = "bottom") -> float:
        return 2.0 if electrode == "side" else real(device_id, electrode)

    monkeypatch.setattr(st, "die_voltage_limit_v", low_side)
    with pytest.raises(RuntimeError, match="was not applied"):
        run_match_modes(st, MatchModesConfig(DEV, max_iterations=2), tmp_path / "mm.h5")
    assert float(st.bench.hf2.nodes.values["sigouts/1/offset"]) == 0.0


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="probe_vpk"):
        MatchModesConfig(DEV, probe_vpk=0.0)
    with pytest.raises(ValueError, match="tolerance"):
        MatchModesConfig(DEV, tolerance_linewidths=2.0)


def test_a_comb_die_is_not_tuned_and_says_why(tmp_path: Path) -> None:
    """crab-leg-2's higher (drive) mode has a comb electrode: no bias softens it. The split
    is measured, nothing is iterated, and the run completes unconverged with a warning."""
    st = simulated_station(["crab-leg-2"], seed=2)
    out = run_match_modes(st, MatchModesConfig("crab-leg-2", avg_tc=5.0), tmp_path / "c.h5")
    r = results_json(out.results)
    r["warnings"] = warnings_list(r)
    assert r["converged"] is False and r["iterations"] == 0 and r["tune_vdc_v"] == 0.0
    assert r["tuned_electrode"] == "bottom"
    assert r["split_hz"] == pytest.approx(17271.0 - 17283.0, abs=0.2)
    (note,) = r["warnings"]  # a list, as characterize reads it
    assert "comb" in note and "not matched" in note
    assert read_run(out.path).status == "completed"


def test_the_next_tuning_voltage_comes_from_a_line_through_the_measured_splits() -> None:
    """The split of the crab leg moves non-linearly in V² and its locates scatter: a line
    through the last three measured points (weighted by their errors) finds the zero; a
    line whose slope has the wrong sign or is not significant falls back on the catalog's
    slope through the last point."""
    from procedures._match_modes import _next_v2

    # split = 14 Hz/V² · (V² − 0.72) with a curvature, sign −1 (the bottom electrode)
    def split(v2: float) -> float:
        return 14.0 * (v2 - 0.72) + 3.0 * (v2 - 0.72) ** 2

    pts = [(v2, split(v2), 0.003) for v2 in (0.0, 0.61, 0.76)]
    v2 = _next_v2(pts, -1.0, 10.0)
    assert abs(split(v2)) < abs(split(0.76)) / 5  # far better than the last point
    assert v2 == pytest.approx(0.72, abs=0.01)
    # the wrong sign (noise larger than the step): the catalog slope through the last point
    noisy = [(0.70, 0.20, 0.3), (0.71, -0.20, 0.3)]
    assert _next_v2(noisy, -1.0, 10.0) == pytest.approx(0.71 + 0.20 / 10.0)
    # one point: the catalog slope
    assert _next_v2([(0.0, -12.0, 0.001)], -1.0, 12.0) == pytest.approx(1.0)


def test_a_split_is_matched_only_when_its_error_resolves_the_tolerance() -> None:
    from procedures._match_modes import _resolved, _Split

    tol = 0.058
    assert _resolved(_Split(1.0, 1.0, 0.03, 0.003, 0.05), tol)
    assert not _resolved(_Split(1.0, 1.0, 0.03, 0.15, 0.05), tol)  # inside, not resolved
    assert not _resolved(_Split(1.0, 1.0, 0.09, 0.003, 0.05), tol)
    with pytest.raises(ValueError, match="max_motion_gap_fraction"):
        MatchModesConfig(DEV, max_motion_gap_fraction=0.0)
    with pytest.raises(ValueError, match="fine_avg_tc"):
        MatchModesConfig(DEV, avg_tc=40.0, fine_avg_tc=10.0)


def _orbit_split_hz(model: Any, vdc: float, bottom_vpk: float, side_vpk: float) -> float:
    """The simulator's split of the orbit at rest (sense minus drive mode, the springs of
    the orbit's motion included), as tests/sim_backend/test_circular.py defines it."""
    from sim_backend import dominant_amplitudes
    from sim_backend._gyro import ElectrodeDrive

    def drives(fa: float) -> dict[str, Any]:
        return {
            "bottom": ElectrodeDrive(0.0, bottom_vpk, fa),
            "side": ElectrodeDrive(vdc, side_vpk, fa, 0, math.pi / 4),
        }

    fc = float(np.mean(model.mode_frequencies_hz(drives(1.0), 0.0)))
    d = drives(fc / 2)
    u, _ = model.static_state(d)
    x = model.steady_state(d, 0.0).x
    dk = model.amplitude_springs(d, u, dominant_amplitudes(x, model.phasor_frames(d)))
    f_z, f_x = model.mode_frequencies_hz(d, 0.0, amplitude_springs=dk)
    return float(f_x - f_z)


@pytest.fixture(scope="module")
def orbit_matched(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any, Path]:
    """The default protocol with the HF2 MF option (every noise source on), short phase
    records (20 s per mode: ~0.7 mHz of error)."""
    st = simulated_station([DEV], seed=3, hf2_options=("PLL", "PID", "MF"))
    path = tmp_path_factory.mktemp("mm") / "orbit.h5"
    out = run_match_modes(st, MatchModesConfig(DEV, phase_record_s=20.0), path)
    return st, out, path


def test_the_phase_matching_leaves_the_orbits_split_within_its_tolerance_and_error(
    orbit_matched: Any,
) -> None:
    """After the fits (their split carries ~6 mHz of noise and a few mHz of the 3ω
    readout's bias), the two modes' 3ω phases at the orbit's frequency take the tuning
    voltage to a split within 2 mHz resolved by its error; the simulator's own split of
    the orbit at the recorded voltage agrees with the measured one within that error."""
    st, out, path = orbit_matched
    r = results_json(out.results)
    assert r["split_criterion"] == "phases" and r["orbit_matched"] is True
    assert warnings_list(r) == []
    assert abs(r["split_hz"]) <= r["orbit_tolerance_hz"] == 0.002
    assert 0.0 < r["split_err_hz"] <= 0.001
    assert r["fit_split_err_hz"] > 3.0 * r["split_err_hz"]  # the fits do not resolve it
    truth = _orbit_split_hz(
        st.bench.dies[DEV].model, r["tune_vdc_v"], r["probe_vpk"], r["side_probe_vpk"]
    )
    assert abs(truth - r["split_hz"]) <= 3.0 * r["split_err_hz"] + 0.0005
    assert abs(truth) < 0.003
    it = read_run(path).data["iterations"]
    phases = it["criterion"] == 1
    assert phases.sum() == r["phase_iterations"] + 1
    assert it["split"][-1] == pytest.approx(r["split_hz"])
    assert it["tune_vdc"][-1] == pytest.approx(r["tune_vdc_v"])
    assert r["tune_vdc_v"] < st.die_voltage_limit_v(DEV, "side")
    # outputs at 0 V, the sidewall's output back on its own oscillator
    v = st.bench.hf2.nodes.values
    assert float(v["sigouts/1/offset"]) == 0.0
    assert int(v[f"demods/{st.hf2.mixer_channel(1)}/oscselect"]) == 1


def test_the_phase_split_follows_the_voltage_with_the_softening_slope(orbit_matched: Any) -> None:
    """The phase splits of the iterations lie on the split model's line in V² (the fits'
    measured softening, cantilever-1's ~0.72 Hz/V²) within their errors: the criterion's
    sign and size are the split's, not a scaled or offset copy of it."""
    _, out, path = orbit_matched
    r = results_json(out.results)
    it = read_run(path).data["iterations"]
    phases = it["criterion"] == 1
    v2, split, err = it["tune_vdc"][phases] ** 2, it["split"][phases], it["split_err"][phases]
    if len(set(v2.tolist())) < 2:
        pytest.skip("matched on the first phase measurement: no slope to compare")
    slope = r["softening_hz_per_v2"]
    # predicted from the last point along the fits' slope
    pred = split[-1] - slope * (v2 - v2[-1])
    assert np.all(np.abs(split - pred) <= 3.0 * np.hypot(err, err[-1]) + 0.0005)


def test_without_the_mf_option_the_fits_split_is_kept_and_says_why(matched: Any) -> None:
    _, out, _ = matched
    r = results_json(out.results)
    r["warnings"] = warnings_list(r)
    assert r["split_criterion"] == "fits" and r["orbit_matched"] is False
    assert r["fit_split_hz"] == r["split_hz"] and r["phase_iterations"] == 0
    (note,) = r["warnings"]
    assert "MF option" in note and "fits" in note


def test_bad_phase_matching_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="orbit_tolerance_hz"):
        MatchModesConfig(DEV, orbit_tolerance_hz=-0.001)
    with pytest.raises(ValueError, match="phase_record_s"):
        MatchModesConfig(DEV, phase_record_s=0.0)
