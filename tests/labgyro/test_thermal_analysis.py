"""Tests of the temperature analysis (TCF, quadratic term, Q coefficient, hysteresis)."""

from __future__ import annotations

import json
import math
from dataclasses import FrozenInstanceError

import numpy as np
import numpy.typing as npt
import pytest

from labgyro.analysis import ThermalResult, analyze_thermal
from labgyro.catalog import load_catalog

FloatArray = npt.NDArray[np.float64]

#: Thesis 5.4 plateaus: 22, 30, 40, ..., 110 °C.
PLATEAUS = np.array([22.0, 30, 40, 50, 60, 70, 80, 90, 100, 110])


def coverage(values: FloatArray, errors: FloatArray, truth: float) -> float:
    return float(np.mean(np.abs(values - truth) <= errors))


# --------------------------------------------------------------------------------------
# Table 6.4 (catalog)
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("dev_id", "chord", "ls"),
    [("cantilever-1", -1.55, -1.624), ("crab-leg-2", -6.6, -7.141)],
)
def test_table_6_4_coefficients(dev_id: str, chord: float, ls: float) -> None:
    """The thesis's "about −1.55 / −6.6 ppm/°C" are end-point (chord) values; the LS slope
    over the ten plateaus is −1.62 / −7.14 ppm/°C (= the catalog's ``tcf_ppm_per_c``)."""
    th = load_catalog()[dev_id].thermal
    assert th is not None
    res = analyze_thermal(th.temp_c, th.f_hz, th.q)
    assert res.reference_temp_c == th.reference_temp_c == 22.0
    assert res.tcf_chord_ppm_per_c == pytest.approx(chord, abs=0.01)
    assert res.tcf_ppm_per_c == pytest.approx(th.tcf_ppm_per_c, abs=1e-3)
    assert res.tcf_ppm_per_c == pytest.approx(ls, abs=1e-3)
    # the LS error (unweighted, scaled by the scatter) is small against the coefficient
    assert 0.0 < res.tcf_err_ppm_per_c < 0.1 * abs(res.tcf_ppm_per_c)
    assert res.tcf_chord_err_ppm_per_c is None  # no per-plateau errors given
    # Q fell on heating: 14.7 -> 13.9 and 315.6 -> 307.2
    assert res.tcq_pct_per_c is not None and res.tcq_pct_per_c < 0.0
    q_chord = 100.0 * (th.q[-1] - th.q[0]) / (th.q[0] * 88.0)
    assert res.tcq_pct_per_c == pytest.approx(q_chord, rel=0.15)


# --------------------------------------------------------------------------------------
# Synthetic recovery
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("alpha_ppm", [-1.55, -6.6])
def test_linear_tcf_recovered_exactly(alpha_ppm: float) -> None:
    f_ref = 40195.437
    f = f_ref * (1.0 + alpha_ppm * 1e-6 * (PLATEAUS - 22.0))
    res = analyze_thermal(PLATEAUS, f)
    assert res.tcf_ppm_per_c == pytest.approx(alpha_ppm, rel=1e-8)
    assert res.tcf_chord_ppm_per_c == pytest.approx(alpha_ppm, rel=1e-8)
    assert res.f_ref_hz == pytest.approx(f_ref, rel=1e-12)
    assert res.slope_hz_per_c == pytest.approx(alpha_ppm * 1e-6 * f_ref, rel=1e-8)
    assert res.tcf_quad_ppm_per_c == pytest.approx(alpha_ppm, rel=1e-6)
    assert res.quad_coeff_ppb_per_c2 is not None and abs(res.quad_coeff_ppb_per_c2) < 1e-5
    assert max(abs(r) for r in res.linear_residuals_hz) < 1e-9
    np.testing.assert_allclose(res.f_linear_hz(PLATEAUS), f, rtol=1e-13)


def test_reference_temperature_25c() -> None:
    """At T_ref = 25 °C the same slope is divided by f(25 °C)."""
    alpha = -6.6e-6
    f = 17293.882 * (1.0 + alpha * (PLATEAUS - 22.0))
    res = analyze_thermal(PLATEAUS, f, reference_temp_c=25.0)
    assert res.reference_temp_c == 25.0
    assert res.f_ref_hz == pytest.approx(17293.882 * (1 + alpha * 3.0), rel=1e-12)
    assert res.tcf_ppm_per_c == pytest.approx(1e6 * alpha / (1 + alpha * 3.0), rel=1e-8)


def test_quadratic_term_recovered() -> None:
    alpha, beta = -1.55e-6, -30e-9
    f_ref = 40195.437
    u = PLATEAUS - 22.0
    f = f_ref * (1.0 + alpha * u + beta * u**2)
    res = analyze_thermal(PLATEAUS, f)
    assert res.tcf_quad_ppm_per_c == pytest.approx(-1.55, rel=1e-7)
    assert res.quad_coeff_ppb_per_c2 == pytest.approx(-30.0, rel=1e-7)
    assert res.quadratic_residuals_hz is not None
    assert max(abs(r) for r in res.quadratic_residuals_hz) < 1e-9
    # the linear fit sees the mean slope: α + β·(LS slope of u² against u)
    slope_u2 = float(np.polyfit(u, u**2, 1)[0])
    lin_ppm = 1e6 * (alpha + beta * slope_u2) * f_ref / res.f_ref_hz
    assert res.tcf_ppm_per_c == pytest.approx(lin_ppm, rel=1e-7)
    assert max(abs(r) for r in res.linear_residuals_hz) > 0.1  # curvature left in the line


def test_q_temperature_coefficient() -> None:
    q_ref, gamma = 315.6, -0.03e-2  # -0.03 %/°C
    q = q_ref * (1.0 + gamma * (PLATEAUS - 22.0))
    res = analyze_thermal(PLATEAUS, 17293.882 + 0 * PLATEAUS, q)
    assert res.q_ref == pytest.approx(q_ref, rel=1e-12)
    assert res.tcq_pct_per_c == pytest.approx(-0.03, rel=1e-8)
    assert res.q_slope_per_c == pytest.approx(q_ref * gamma, rel=1e-8)
    assert res.q_residuals is not None and max(abs(r) for r in res.q_residuals) < 1e-9
    assert res.tcf_ppm_per_c == pytest.approx(0.0, abs=1e-9)


def test_heating_cooling_hysteresis() -> None:
    t = np.concatenate([PLATEAUS, PLATEAUS[::-1]])
    direction = np.concatenate([np.ones(10), -np.ones(10)])
    f_lin = 40195.437 * (1 - 1.55e-6 * (t - 22.0))
    lag = np.where(direction < 0, 0.12, 0.0) * np.sin(np.pi * (t - 22.0) / 88.0)
    q = 14.7 - 0.01 * (t - 22.0) + np.where(direction < 0, 0.05, 0.0)
    res = analyze_thermal(t, f_lin + lag, q, direction=direction)
    # cooling reads higher: f_heating − f_cooling = −0.12·sin(...)
    assert res.hysteresis_hz == pytest.approx(0.12 * math.sin(np.pi * 48.0 / 88.0), rel=1e-9)
    assert res.hysteresis_hz is not None
    assert res.hysteresis_ppm == pytest.approx(res.hysteresis_hz / res.f_ref_hz * 1e6)
    assert res.hysteresis_temps_c == pytest.approx(tuple(PLATEAUS))
    assert all(d <= 0.0 for d in res.hysteresis_diffs_hz)
    assert res.q_hysteresis == pytest.approx(0.05, rel=1e-9)
    # measured plateaus scatter by a few tenths of a degree: still paired
    jitter = np.where(direction < 0, 0.3, 0.0)
    res2 = analyze_thermal(t + jitter, f_lin + lag, direction=direction)
    assert res2.hysteresis_hz == pytest.approx(res.hysteresis_hz, rel=1e-9)
    # heating only: no hysteresis
    res3 = analyze_thermal(PLATEAUS, f_lin[:10], direction=np.ones(10))
    assert res3.hysteresis_hz is None and res3.hysteresis_temps_c == ()


# --------------------------------------------------------------------------------------
# Uncertainties
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("weighted", [True, False])
def test_tcf_uncertainty_coverage(weighted: bool) -> None:
    """1-sigma TCF, quadratic and TCQ errors cover the truth ~68 % of 300 trials."""
    rng = np.random.default_rng(5 if weighted else 6)
    alpha, beta, f_ref = -6.6e-6, -20e-9, 17293.882
    q_ref, gamma = 315.6, -3e-4
    u = PLATEAUS - 22.0
    f0 = f_ref * (1 + alpha * u + beta * u**2)
    q0 = q_ref * (1 + gamma * u)
    sig_f = np.full(10, 0.15)
    sig_q = np.full(10, 0.4)
    n_trials = 300
    out = np.empty((n_trials, 6))
    lin = np.empty((n_trials, 2))
    lack = np.empty(n_trials, dtype=bool)
    for i in range(n_trials):
        res = analyze_thermal(
            PLATEAUS,
            f0 + sig_f * rng.standard_normal(10),
            q0 + sig_q * rng.standard_normal(10),
            f0_err_hz=sig_f if weighted else None,
            q_err=sig_q if weighted else None,
        )
        assert res.tcf_quad_ppm_per_c is not None and res.tcf_quad_err_ppm_per_c is not None
        assert res.quad_coeff_ppb_per_c2 is not None and res.quad_coeff_err_ppb_per_c2 is not None
        assert res.tcq_pct_per_c is not None and res.tcq_err_pct_per_c is not None
        out[i] = (
            res.tcf_quad_ppm_per_c,
            res.tcf_quad_err_ppm_per_c,
            res.quad_coeff_ppb_per_c2,
            res.quad_coeff_err_ppb_per_c2,
            res.tcq_pct_per_c,
            res.tcq_err_pct_per_c,
        )
        lin[i] = (res.tcf_ppm_per_c, res.tcf_err_ppm_per_c)
        lack[i] = res.linear_lack_of_fit
    for j, truth in ((0, alpha * 1e6), (2, beta * 1e9), (4, gamma * 100)):
        cov = coverage(out[:, j], out[:, j + 1], truth)
        assert 0.60 <= cov <= 0.76, (j, cov)
    # the linear TCF: the curvature (a line through it misses by ~0.4 Hz against 0.15 Hz of
    # noise) is mostly a lack of fit, flagged; where it is, the error is no longer the noise
    # scatter alone but includes the model's misfit (widened by about sqrt(chi2/dof))
    if weighted:
        assert lack.mean() > 0.5
        assert float(np.mean(lin[lack, 1])) > 1.3 * float(np.std(lin[:, 0]))
        assert float(np.mean(lin[~lack, 1])) == pytest.approx(float(np.std(lin[:, 0])), rel=0.3)


def test_linear_tcf_coverage_and_chord_error() -> None:
    rng = np.random.default_rng(9)
    alpha, f_ref = -1.55e-6, 40195.437
    f0 = f_ref * (1 + alpha * (PLATEAUS - 22.0))
    sig = np.full(10, 0.05)
    vals, errs, chords, chord_errs = [], [], [], []
    for _ in range(300):
        r = analyze_thermal(PLATEAUS, f0 + sig * rng.standard_normal(10), f0_err_hz=sig)
        vals.append(r.tcf_ppm_per_c)
        errs.append(r.tcf_err_ppm_per_c)
        chords.append(r.tcf_chord_ppm_per_c)
        assert r.tcf_chord_err_ppm_per_c is not None
        chord_errs.append(r.tcf_chord_err_ppm_per_c)
    assert 0.60 <= coverage(np.array(vals), np.array(errs), -1.55) <= 0.76
    assert 0.60 <= coverage(np.array(chords), np.array(chord_errs), -1.55) <= 0.76
    # the LS slope uses all ten plateaus: smaller error than the two-point chord
    assert np.mean(errs) < np.mean(chord_errs)


# --------------------------------------------------------------------------------------
# Degenerate inputs and result objects
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"temp_c": [22.0, 30.0], "f0_hz": [1.0, 2.0]}, ">= 3 points"),
        ({"temp_c": [50.0] * 3, "f0_hz": [1.0, 2.0, 3.0]}, "zero temperature span"),
        ({"temp_c": [22.0, 30.0, 40.0], "f0_hz": [1.0, math.nan, 3.0]}, "f0_hz.*NaN"),
        ({"temp_c": [22.0, math.nan, 40.0], "f0_hz": [1.0, 2.0, 3.0]}, "temp_c.*NaN"),
        ({"temp_c": [22.0, 30.0, 40.0], "f0_hz": [1.0, 2.0]}, "expected 3"),
        ({"temp_c": [22, 30, 40], "f0_hz": [1, 2, 3], "q": [1, math.nan, 3]}, "q contains"),
        ({"temp_c": [22, 30, 40], "f0_hz": [1, 2, 3], "f0_err_hz": [1, -1, 1]}, "> 0"),
        ({"temp_c": [22, 30, 40], "f0_hz": [1, 2, 3], "q_err": [1, 1, 1]}, "without q"),
        ({"temp_c": [22, 30, 40], "f0_hz": [1, 0, 3]}, "f0_hz must be > 0"),
        ({"temp_c": [22, 30, 40], "f0_hz": [1, 2, 3], "direction": [1, 2, 1]}, "direction"),
        ({"temp_c": [22, 30, 40], "f0_hz": [1, 2, 3], "reference_temp_c": math.nan}, "finite"),
    ],
)
def test_degenerate_inputs_raise(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        analyze_thermal(**kwargs)  # type: ignore[arg-type]


def test_span_within_tolerance_has_no_chord() -> None:
    res = analyze_thermal([22.0, 22.2, 22.4], [40195.4, 40195.3, 40195.2])
    assert res.tcf_chord_ppm_per_c is None and res.tcf_chord_err_ppm_per_c is None
    assert res.tcf_ppm_per_c == pytest.approx(-0.5 / 40195.3 * 1e6, rel=1e-4)
    assert analyze_thermal([22.0, 22.2, 22.4], [1.0, 2.0, 3.0], temp_tol_c=0.1).tcf_chord_ppm_per_c


def test_two_temperatures_give_no_quadratic() -> None:
    res = analyze_thermal([22.0, 22.0, 110.0], [40195.4, 40195.5, 40190.0])
    assert res.tcf_quad_ppm_per_c is None and res.quad_coeff_ppb_per_c2 is None
    assert res.quadratic_residuals_hz is None
    assert res.to_dict()["quad_coeff_ppb_per_c2"] is None


def test_to_dict_is_json_ready_and_frozen() -> None:
    th = load_catalog()["cantilever-1"].thermal
    assert th is not None
    t = np.concatenate([th.temp_c, th.temp_c[::-1]])
    f = np.concatenate([th.f_hz, th.f_hz[::-1]])
    q = np.concatenate([th.q, th.q[::-1]])
    direction = np.concatenate([np.ones(10), -np.ones(10)])
    res = analyze_thermal(t, f, q, direction=direction)
    assert isinstance(res, ThermalResult)
    d = res.to_dict()
    json.dumps(d, allow_nan=False)
    for key in (
        "tcf_ppm_per_c",
        "tcf_err_ppm_per_c",
        "tcf_chord_ppm_per_c",
        "tcf_quad_ppm_per_c",
        "quad_coeff_ppb_per_c2",
        "tcq_pct_per_c",
        "tcq_err_pct_per_c",
        "hysteresis_hz",
        "linear_residuals_hz",
    ):
        assert key in d, key
    assert d["reference_temp_c"] == 22.0
    assert d["temp_range_c"] == [22.0, 110.0]
    assert d["n_points"] == 20
    assert d["hysteresis_hz"] == pytest.approx(0.0, abs=1e-12)
    assert d["direction"] == [int(v) for v in direction]
    assert len(d["linear_residuals_hz"]) == 20
    with pytest.raises(FrozenInstanceError):
        res.tcf_ppm_per_c = 0.0  # type: ignore[misc]
