"""Tests of the rate-table analysis (scale factor, nonlinearity, asymmetry, hysteresis, split)."""

from __future__ import annotations

import json
import math
from dataclasses import FrozenInstanceError

import numpy as np
import numpy.typing as npt
import pytest

from labgyro.analysis import (
    LinearityResult,
    RateTableResult,
    analyze_rate_table,
    split_model,
)

FloatArray = npt.NDArray[np.float64]

F_DRIVE = 40189.0  # cantilever 1 (thesis-notes.md)
F_SENSE = 40198.0
MODE_SF = 1.0 / 360.0  # Hz per °/s per mode for k = 1 (analysis.md, FM readout)


def up_down(rates: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Up pass over ``rates`` then the same rates back down; direction +1/−1."""
    rate = np.concatenate([rates, rates[::-1]])
    direction = np.concatenate([np.ones(rates.size), -np.ones(rates.size)])
    return rate, direction


def coverage(values: FloatArray, errors: FloatArray, truth: float) -> float:
    return float(np.mean(np.abs(values - truth) <= errors))


# --------------------------------------------------------------------------------------
# Scale factor, bias, thesis numbers
# --------------------------------------------------------------------------------------


def test_ideal_matched_fm_gives_thesis_numbers() -> None:
    """k = 1, no mismatch: 2.78 mHz/(°/s) per mode, 4.17 Hz per mode and 8.33 Hz split."""
    rate = np.linspace(-1500.0, 1500.0, 21)
    f0 = 40193.5
    res = analyze_rate_table(rate, f0 - MODE_SF * rate, f0 + MODE_SF * rate)
    assert res.max_rate_dps == 1500.0
    assert res.full_scale_dps == 1500.0
    assert res.drive.scale_factor_hz_per_dps == pytest.approx(-MODE_SF, rel=1e-9)
    assert res.sense is not None and res.split is not None
    assert res.sense.scale_factor_hz_per_dps == pytest.approx(2.778e-3, rel=1e-3)
    assert res.split.scale_factor_hz_per_dps == pytest.approx(1.0 / 180.0, rel=1e-9)
    assert res.sense.shift_at_max_rate_hz == pytest.approx(4.1667, abs=1e-4)
    assert res.drive.shift_at_max_rate_hz == pytest.approx(-4.1667, abs=1e-4)
    assert res.sense.bias_hz == pytest.approx(f0, abs=1e-9)
    assert res.sense.nonlinearity_ppm_fs < 1e-6
    assert res.split_model is not None
    assert res.angular_gain == pytest.approx(1.0, rel=1e-9)
    assert res.mismatch_hz is not None and res.mismatch_hz < 1e-3
    assert res.split_model.shift_at_max_rate_hz == pytest.approx(8.3333, abs=1e-4)


def test_drive_only_has_no_sense_split_or_model() -> None:
    rate = np.linspace(0.0, 1500.0, 11)
    res = analyze_rate_table(rate, F_DRIVE + MODE_SF * rate)
    assert res.sense is None and res.split is None and res.split_model is None
    assert list(res.channels) == ["drive"]
    d = res.to_dict()
    assert d["angular_gain"] is None and d["mismatch_hz"] is None
    assert list(d["scale_factor_hz_per_dps"]) == ["drive"]
    # one-sided table: no asymmetry, no hysteresis without direction
    assert res.drive.asymmetry_ppm is None and res.drive.hysteresis_pct_fs is None


def test_recovers_scale_factor_and_bias_with_noise() -> None:
    rng = np.random.default_rng(1)
    rate = np.linspace(-1500.0, 1500.0, 31)
    sigma = np.full(rate.size, 2e-3)
    sf, bias = 2.9e-3, 40189.123
    y = bias + sf * rate + sigma * rng.standard_normal(rate.size)
    res = analyze_rate_table(rate, y, f_drive_err_hz=sigma).drive
    assert res.weighted
    # analytic LS errors of a symmetric design: σ/sqrt(Σx²) and σ/sqrt(n)
    assert res.scale_factor_err_hz_per_dps == pytest.approx(2e-3 / math.sqrt(np.sum(rate**2)))
    assert res.bias_err_hz == pytest.approx(2e-3 / math.sqrt(rate.size))
    assert abs(res.scale_factor_hz_per_dps - sf) < 4 * res.scale_factor_err_hz_per_dps
    assert abs(res.bias_hz - bias) < 4 * res.bias_err_hz
    assert res.dof == rate.size - 2
    assert res.zero_rate_output_hz == pytest.approx(y[rate == 0.0][0])


@pytest.mark.parametrize("weighted", [True, False])
def test_scale_factor_uncertainty_coverage(weighted: bool) -> None:
    """1-sigma intervals of K and B cover the truth ~68 % of the time (200 trials)."""
    rng = np.random.default_rng(2024)
    rate = np.linspace(-1500.0, 1500.0, 21)
    sigma = 1e-3 * (1.0 + np.abs(rate) / 1500.0)  # heteroscedastic
    sf, bias = MODE_SF, F_DRIVE
    ks, kes, bs, bes = [], [], [], []
    for _ in range(200):
        y = bias + sf * rate + sigma * rng.standard_normal(rate.size)
        r = analyze_rate_table(rate, y, f_drive_err_hz=sigma if weighted else None).drive
        ks.append(r.scale_factor_hz_per_dps)
        kes.append(r.scale_factor_err_hz_per_dps)
        bs.append(r.bias_hz)
        bes.append(r.bias_err_hz)
    for vals, errs, truth in ((ks, kes, sf), (bs, bes, bias)):
        cov = coverage(np.array(vals), np.array(errs), truth)
        assert 0.60 <= cov <= 0.76, cov


# --------------------------------------------------------------------------------------
# Nonlinearity
# --------------------------------------------------------------------------------------


def test_cubic_term_gives_known_max_residual() -> None:
    """y = B + K·Ω + c·Ω³ on a symmetric grid: the LS slope is K + c·ΣΩ⁴/ΣΩ² and the
    residual is c·(Ω³ − (ΣΩ⁴/ΣΩ²)·Ω), largest at full scale."""
    rate = np.linspace(-1500.0, 1500.0, 13)
    k, b = MODE_SF, F_SENSE
    c = 2e-12  # Hz/(°/s)³: 6.75 mHz at 1500 °/s
    y = b + k * rate + c * rate**3
    res = analyze_rate_table(rate, y).drive
    m = np.sum(rate**4) / np.sum(rate**2)
    k_fit = k + c * m
    r_expected = c * (rate**3 - m * rate)
    assert res.scale_factor_hz_per_dps == pytest.approx(k_fit, rel=1e-9)
    assert res.bias_hz == pytest.approx(b, abs=1e-9)
    np.testing.assert_allclose(res.residuals_hz, r_expected, atol=1e-9)
    max_r = float(np.max(np.abs(r_expected)))
    assert max_r == pytest.approx(abs(r_expected[-1]))  # at full scale
    assert res.nonlinearity_hz == pytest.approx(max_r, rel=1e-6)
    assert res.full_scale_output_hz == pytest.approx(k_fit * 1500.0)
    assert res.nonlinearity_ppm_fs == pytest.approx(max_r / (k_fit * 1500.0) * 1e6, rel=1e-6)
    nz = rate != 0.0
    pct = np.abs(r_expected[nz]) / np.abs(k_fit * rate[nz]) * 100.0
    assert res.nonlinearity_pct_output == pytest.approx(float(np.max(pct)), rel=1e-5)
    assert res.nonlinearity_pct_output_per_step[int(np.flatnonzero(~nz)[0])] is None
    # the thesis's criterion: < 0.05 % nonlinearity, this one is ~0.3 % of FS
    assert res.nonlinearity_ppm_fs == pytest.approx(
        c * 1500.0**3 * (1 - m / 1500.0**2) / (k_fit * 1500.0) * 1e6, rel=1e-6
    )


def test_noise_nonlinearity_is_the_largest_residual_of_noise_alone() -> None:
    """A straight line plus Gaussian step noise of known sigma: the reported noise floor is
    sigma·sqrt(2 ln N) of full scale, the measured nonlinearity of such lines scatters about
    it (no lack of fit); a systematic cubic of 8x that floor is flagged and sits above it."""
    rng = np.random.default_rng(7)
    rate, direction = up_down(np.linspace(-1500.0, 1500.0, 13))
    sigma = np.full(rate.size, 1e-3)
    floor = 1e-3 * math.sqrt(2 * math.log(rate.size)) / (MODE_SF * 1500.0) * 1e6
    nls = []
    for _ in range(200):
        y = F_SENSE + MODE_SF * rate + rng.normal(0.0, 1e-3, rate.size)
        res = analyze_rate_table(rate, y, f_drive_err_hz=sigma, direction=direction).drive
        assert res.noise_nonlinearity_ppm_fs == pytest.approx(floor, rel=0.01)
        nls.append(res.nonlinearity_ppm_fs)
    assert np.median(nls) == pytest.approx(floor, rel=0.2)
    c = 8 * 1e-3 * math.sqrt(2 * math.log(rate.size)) / 1500.0**3 * 2.5
    y = F_SENSE + MODE_SF * rate + c * rate**3 + rng.normal(0.0, 1e-3, rate.size)
    bent = analyze_rate_table(rate, y, f_drive_err_hz=sigma, direction=direction).drive
    assert bent.lack_of_fit and bent.nonlinearity_ppm_fs > 3 * bent.noise_nonlinearity_ppm_fs
    # without per-step errors there is no floor to give
    assert math.isnan(analyze_rate_table(rate, y).drive.noise_nonlinearity_ppm_fs)


def test_pct_output_min_rate_excludes_small_rates() -> None:
    rate = np.linspace(-1500.0, 1500.0, 13)
    y = F_DRIVE + MODE_SF * rate + 2e-12 * rate**3
    full = analyze_rate_table(rate, y).drive
    cut = analyze_rate_table(rate, y, min_rate_for_pct_dps=600.0).drive
    assert cut.nonlinearity_pct_output is not None and full.nonlinearity_pct_output is not None
    keep = [i for i, v in enumerate(rate) if abs(v) > 600.0]
    expected = max(full.nonlinearity_pct_output_per_step[i] or 0.0 for i in keep)
    assert cut.nonlinearity_pct_output == pytest.approx(expected)
    assert cut.nonlinearity_ppm_fs == pytest.approx(full.nonlinearity_ppm_fs)


def test_full_scale_override() -> None:
    rate = np.linspace(-1000.0, 1000.0, 11)
    y = F_DRIVE + MODE_SF * rate + 1e-11 * rate**3
    a = analyze_rate_table(rate, y).drive
    b = analyze_rate_table(rate, y, full_scale_dps=2000.0).drive
    assert b.nonlinearity_ppm_fs == pytest.approx(a.nonlinearity_ppm_fs / 2.0)
    assert b.shift_at_max_rate_hz == pytest.approx(a.shift_at_max_rate_hz)  # max |rate| still


# --------------------------------------------------------------------------------------
# Asymmetry and hysteresis
# --------------------------------------------------------------------------------------


def test_asymmetry_from_different_slopes() -> None:
    rate = np.linspace(-1500.0, 1500.0, 21)
    k_pos, k_neg = MODE_SF * (1 + 500e-6), MODE_SF * (1 - 500e-6)
    y = F_SENSE + np.where(rate >= 0.0, k_pos * rate, k_neg * rate)
    res = analyze_rate_table(rate, y).drive
    assert res.scale_factor_pos_hz_per_dps == pytest.approx(k_pos, rel=1e-9)
    assert res.scale_factor_neg_hz_per_dps == pytest.approx(k_neg, rel=1e-9)
    assert res.asymmetry_ppm == pytest.approx(1000.0, rel=1e-5)
    # a symmetric line has none
    sym = analyze_rate_table(rate, F_SENSE + MODE_SF * rate).drive
    assert sym.asymmetry_ppm is not None and abs(sym.asymmetry_ppm) < 1e-3


def test_asymmetry_uncertainty_coverage() -> None:
    """Shared zero-rate steps correlate K+ and K−; the propagated error still covers."""
    rng = np.random.default_rng(7)
    rate = np.linspace(-1500.0, 1500.0, 11)
    sigma = np.full(rate.size, 5e-3)
    y0 = F_DRIVE + MODE_SF * rate
    vals, errs = [], []
    for _ in range(300):
        r = analyze_rate_table(
            rate, y0 + sigma * rng.standard_normal(rate.size), f_drive_err_hz=sigma
        ).drive
        assert r.asymmetry_ppm is not None and r.asymmetry_err_ppm is not None
        vals.append(r.asymmetry_ppm)
        errs.append(r.asymmetry_err_ppm)
    assert 0.61 <= coverage(np.array(vals), np.array(errs), 0.0) <= 0.75
    assert float(np.std(vals)) == pytest.approx(float(np.mean(errs)), rel=0.15)


def test_hysteresis_between_passes() -> None:
    rates = np.linspace(0.0, 1500.0, 11)
    rate, direction = up_down(rates)
    h = 0.02  # Hz: up pass 10 mHz above, down pass 10 mHz below
    offset = np.where(direction > 0, h / 2, -h / 2) * np.sin(np.pi * rate / 1500.0)
    y = F_DRIVE + MODE_SF * rate + offset
    res = analyze_rate_table(rate, y, direction=direction).drive
    assert res.hysteresis_hz == pytest.approx(h, rel=1e-6)
    assert res.hysteresis_pct_fs == pytest.approx(
        h / (abs(res.scale_factor_hz_per_dps) * 1500.0) * 100.0, rel=1e-9
    )
    assert res.hysteresis_rates_dps == pytest.approx(tuple(rates))
    assert res.hysteresis_diffs_hz[5] == pytest.approx(h, rel=1e-6)
    # one pass only: no hysteresis
    only_up = analyze_rate_table(rates, F_DRIVE + MODE_SF * rates, direction=np.ones(11)).drive
    assert only_up.hysteresis_hz is None and only_up.hysteresis_rates_dps == ()


def test_hysteresis_uses_rate_tolerance() -> None:
    rates = np.linspace(0.0, 1500.0, 6)
    rate, direction = up_down(rates)
    rate = rate + np.where(direction < 0, 5e-3, 0.0)  # down-pass set points 5 m°/s off
    y = F_DRIVE + MODE_SF * rate + np.where(direction > 0, 0.005, 0.0)
    assert analyze_rate_table(rate, y, direction=direction).drive.hysteresis_hz is None
    res = analyze_rate_table(rate, y, direction=direction, rate_tol_dps=0.01).drive
    # the down pass sits 5 m°/s higher on the line: Δ = 5 mHz − K·5e-3
    assert res.hysteresis_hz == pytest.approx(0.005 - MODE_SF * 5e-3, rel=1e-6)


# --------------------------------------------------------------------------------------
# Split model
# --------------------------------------------------------------------------------------


def modes(
    rate: FloatArray, k: float, df0: float, f_mean: float = 40193.5
) -> tuple[FloatArray, FloatArray]:
    """Drive/sense branches of a mismatched pair: f̄ ∓ split/2 (sign of df0: sense − drive)."""
    s = math.copysign(1.0, df0) * split_model(rate, k, abs(df0))
    return f_mean - s / 2, f_mean + s / 2


def test_split_model_noise_free_cantilever_mismatch() -> None:
    """9 Hz mismatch: 9.0 Hz at rest, 12.3 Hz at 1500 °/s (thesis-notes.md)."""
    rate = np.linspace(0.0, 1500.0, 11)
    fd, fs = modes(rate, 1.0, 9.0)
    res = analyze_rate_table(rate, fd, fs)
    sm = res.split_model
    assert sm is not None
    assert sm.angular_gain == pytest.approx(1.0, rel=1e-9)
    assert sm.mismatch_hz == pytest.approx(9.0, rel=1e-9)
    assert sm.split_at_max_rate_hz == pytest.approx(12.27, abs=0.01)
    assert sm.shift_at_max_rate_hz == pytest.approx(12.2656 - 9.0, abs=1e-3)
    np.testing.assert_allclose(sm.model(rate), fs - fd, atol=1e-9)
    # the straight line through a mismatched split is badly nonlinear
    assert res.split is not None and res.split.nonlinearity_ppm_fs > 1e4


def test_split_model_with_drive_above_sense() -> None:
    """Crab leg 2: drive above sense (negative split); the model fits |split|."""
    rate = np.linspace(-1500.0, 1500.0, 21)
    fd, fs = modes(rate, 0.8, -12.0, 17277.0)
    assert np.all(fs < fd)
    sm = analyze_rate_table(rate, fd, fs).split_model
    assert sm is not None
    assert sm.angular_gain == pytest.approx(0.8, rel=1e-8)
    assert sm.mismatch_hz == pytest.approx(12.0, rel=1e-8)


@pytest.mark.parametrize("weighted", [True, False])
def test_split_model_uncertainty_coverage(weighted: bool) -> None:
    """k and Δf0 with Jacobian 1-sigma errors: ~68 % coverage over 200 noisy tables."""
    rng = np.random.default_rng(11 if weighted else 12)
    rate, direction = up_down(np.linspace(0.0, 1500.0, 11))
    k, df0 = 1.0, 3.0
    fd0, fs0 = modes(rate, k, df0)
    sigma = np.full(rate.size, 0.05)
    out = np.empty((200, 4))
    for i in range(200):
        fd = fd0 + sigma * rng.standard_normal(rate.size)
        fs = fs0 + sigma * rng.standard_normal(rate.size)
        err = sigma if weighted else None
        sm = analyze_rate_table(
            rate, fd, fs, f_drive_err_hz=err, f_sense_err_hz=err, direction=direction
        ).split_model
        assert sm is not None
        out[i] = (sm.angular_gain, sm.angular_gain_err, sm.mismatch_hz, sm.mismatch_err_hz)
    for j, truth in ((0, k), (2, df0)):
        vals, errs_ = out[:, j], out[:, j + 1]
        assert abs(float(np.mean(vals)) - truth) < 3 * float(np.mean(errs_)) / math.sqrt(200)
        cov = coverage(vals, errs_, truth)
        assert 0.60 <= cov <= 0.76, (j, cov)
        assert float(np.std(vals)) == pytest.approx(float(np.mean(errs_)), rel=0.2)


def test_split_error_needs_both_modes() -> None:
    rate = np.linspace(0.0, 1500.0, 11)
    fd, fs = modes(rate, 1.0, 9.0)
    sig = np.full(rate.size, 1e-3)
    res = analyze_rate_table(rate, fd, fs, f_drive_err_hz=sig)
    assert res.drive.weighted
    assert res.sense is not None and not res.sense.weighted
    assert res.split is not None and not res.split.weighted
    assert res.split_model is not None and not res.split_model.weighted
    both = analyze_rate_table(rate, fd, fs, f_drive_err_hz=sig, f_sense_err_hz=sig)
    assert both.split is not None and both.split.weighted


# --------------------------------------------------------------------------------------
# Degenerate inputs
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rate_dps": [0.0, 100.0], "f_drive_hz": [1.0, 2.0]}, ">= 3 steps"),
        ({"rate_dps": [5.0] * 4, "f_drive_hz": [1.0, 2.0, 3.0, 4.0]}, "zero rate span"),
        ({"rate_dps": [0.0, 1.0, 0.0, 1.0], "f_drive_hz": [1.0, 2.0, 1.0, 2.0]}, "distinct"),
        ({"rate_dps": [0.0, 1.0, 2.0], "f_drive_hz": [1.0, math.nan, 3.0]}, "f_drive_hz.*NaN"),
        ({"rate_dps": [0.0, math.inf, 2.0], "f_drive_hz": [1.0, 2.0, 3.0]}, "rate_dps.*non-finite"),
        ({"rate_dps": [0.0, 1.0, 2.0], "f_drive_hz": [1.0, 2.0]}, "expected 3"),
        (
            {"rate_dps": [0, 1, 2], "f_drive_hz": [1, 2, 3], "f_sense_hz": [1, math.nan, 3]},
            "f_sense_hz",
        ),
        ({"rate_dps": [0, 1, 2], "f_drive_hz": [1, 2, 3], "f_drive_err_hz": [1, 0, 1]}, "> 0"),
        ({"rate_dps": [0, 1, 2], "f_drive_hz": [1, 2, 3], "direction": [1, 0, -1]}, "direction"),
        ({"rate_dps": [0, 1, 2], "f_drive_hz": [1, 2, 3], "f_sense_err_hz": [1, 1, 1]}, "without"),
        ({"rate_dps": [0, 1, 2], "f_drive_hz": [1, 2, 3], "full_scale_dps": 0.0}, "full_scale"),
    ],
)
def test_degenerate_inputs_raise(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        analyze_rate_table(**kwargs)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------
# Result objects
# --------------------------------------------------------------------------------------


def test_to_dict_is_json_ready_and_frozen() -> None:
    rng = np.random.default_rng(3)
    rate, direction = up_down(np.linspace(-1500.0, 1500.0, 11))
    fd, fs = modes(rate, 1.0, 9.0)
    fd = fd + 1e-3 * rng.standard_normal(rate.size)
    res = analyze_rate_table(rate, fd, fs, direction=direction)
    assert isinstance(res, RateTableResult) and isinstance(res.drive, LinearityResult)
    d = res.to_dict()
    json.dumps(d, allow_nan=False)
    for key in (
        "scale_factor_hz_per_dps",
        "nonlinearity_ppm_fs",
        "nonlinearity_pct_output",
        "asymmetry_ppm",
        "hysteresis_pct_fs",
        "shift_at_max_rate_hz",
        "residuals_hz",
    ):
        assert set(d[key]) == {"drive", "sense", "split"}, key
    assert d["max_rate_dps"] == 1500.0
    assert d["angular_gain"] == pytest.approx(1.0, rel=1e-3)
    assert d["mismatch_hz"] == pytest.approx(9.0, rel=1e-3)
    assert d["split_model"]["dof"] == rate.size - 2
    assert len(d["residuals_hz"]["drive"]) == rate.size
    assert d["direction"] == [int(v) for v in direction]
    json.dumps(res.drive.to_dict(), allow_nan=False)
    with pytest.raises(FrozenInstanceError):
        res.drive.bias_hz = 0.0  # type: ignore[misc]


def test_matched_noise_free_split_is_json_ready() -> None:
    """Δf0 = 0 without noise: the mismatch has no gradient (its error may be NaN -> None)."""
    rate = np.linspace(-1500.0, 1500.0, 11)
    d = analyze_rate_table(rate, F_DRIVE - MODE_SF * rate, F_DRIVE + MODE_SF * rate).to_dict()
    json.dumps(d, allow_nan=False)
    assert d["mismatch_hz"] < 1e-3
    assert d["angular_gain"] == pytest.approx(1.0, rel=1e-9)
