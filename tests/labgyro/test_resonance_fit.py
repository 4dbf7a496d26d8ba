"""Tests of the complex Lorentzian + linear background resonance fit."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import numpy as np
import numpy.typing as npt
import pytest

from labgyro.analysis import (
    ResonanceFit,
    feedthrough_capacitance_f,
    fit_resonance,
    phase_crossing_seed,
    resonance_crb,
    resonance_model,
)
from labgyro.analysis._resonance import PARAMETER_NAMES, _scaled_jacobian, _Scaling

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

F0 = 40189.3
Q = 1850.0
LW = F0 / Q  # linewidth, ~21.7 Hz
A = 5e-3 * np.exp(0.4j)


def sweep(f0: float, q: float, n: int, half_span_lw: float, pos: float = 0.5) -> FloatArray:
    """``n`` points over ``2 * half_span_lw`` linewidths with ``f0`` at fraction ``pos``."""
    lw = f0 / q
    span = 2.0 * half_span_lw * lw
    return np.asarray(f0 + span * (np.linspace(0.0, 1.0, n) - pos), dtype=np.float64)


def noise(rng: np.random.Generator, n: int, sigma: float) -> ComplexArray:
    return np.asarray(sigma * (rng.standard_normal(n) + 1j * rng.standard_normal(n)))


def magnitude_peak(f: FloatArray, z: ComplexArray) -> float:
    """Naive estimator: peak of |z| refined by a parabola through the 3 top points."""
    m = np.abs(z)
    i = int(np.clip(np.argmax(m), 1, m.size - 2))
    y0, y1, y2 = m[i - 1], m[i], m[i + 1]
    delta = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    return float(f[i] + delta * (f[i + 1] - f[i]))


# --------------------------------------------------------------------------------------
# 1. Noise-free recovery
# --------------------------------------------------------------------------------------


def test_noise_free_recovery_with_large_background() -> None:
    f = sweep(F0, Q, 301, 6.0)
    f_ref = float(np.mean(f))
    b0 = 1.5 * abs(A) * np.exp(2.5j)  # 1.5x the peak, different phase
    b1 = 0.3 * abs(A) / (6.0 * LW) * np.exp(-1.1j)
    z = resonance_model(f, F0, Q, A, b0, b1, f_ref)

    fit = fit_resonance(f, z)

    assert abs(fit.f0_hz - F0) < 1e-6
    assert abs(fit.q / Q - 1.0) < 1e-6
    assert abs(fit.amplitude - A) < 1e-9 * abs(A)
    assert abs(fit.background - b0) < 1e-9 * abs(A)
    assert abs(fit.background_slope_per_hz - b1) < 1e-9 * abs(b1)
    assert fit.f_ref_hz == pytest.approx(f_ref)
    assert fit.n_points == 301
    assert fit.residual_rms < 1e-12 * abs(A)


def test_model_helpers_and_result_object() -> None:
    f = sweep(F0, Q, 201, 5.0)
    f_ref = float(np.mean(f))
    b0, b1 = 0.2 * abs(A) * 1j, 1e-7 + 2e-7j
    z = resonance_model(f, F0, Q, A, b0, b1, f_ref)
    # a is the motional response at f0
    z_f0 = resonance_model(np.array([F0]), F0, Q, A, 0, 0, f_ref)[0]
    assert abs(z_f0 - A) < 1e-15
    # half-power at f0 +- linewidth / 2
    half = resonance_model(np.array([F0 - LW / 2, F0 + LW / 2]), F0, Q, 1.0, 0, 0, 0.0)
    np.testing.assert_allclose(np.abs(half) ** 2, 0.5, rtol=1e-3)

    fit = fit_resonance(f, z)
    assert isinstance(fit, ResonanceFit)
    assert fit.linewidth_hz == pytest.approx(LW, rel=1e-9)
    np.testing.assert_allclose(fit.model(f), z, rtol=0, atol=1e-12)
    assert abs(fit.background_at(F0 + 10.0) - (b0 + b1 * (F0 + 10.0 - f_ref))) < 1e-12
    assert np.max(np.abs(fit.residuals(f, z))) < 1e-12
    assert fit.covariance.shape == (8, 8)
    np.testing.assert_allclose(fit.covariance, fit.covariance.T)
    assert not fit.covariance.flags.writeable
    with pytest.raises(FrozenInstanceError):
        fit.f0_hz = 1.0  # type: ignore[misc]


def test_decreasing_sweep_gives_same_fit() -> None:
    rng = np.random.default_rng(11)
    f = sweep(F0, Q, 201, 5.0)
    z = resonance_model(f, F0, Q, A, 0.3 * abs(A), 0, float(np.mean(f)))
    z = z + noise(rng, f.size, abs(A) / 200)
    up = fit_resonance(f, z)
    down = fit_resonance(f[::-1], z[::-1])
    assert down.f0_hz == pytest.approx(up.f0_hz, abs=1e-9)
    assert down.q == pytest.approx(up.q, rel=1e-9)


def test_jacobian_matches_finite_differences() -> None:
    f = sweep(F0, Q, 101, 5.0)
    f_ref = float(np.mean(f))
    hs = 0.5 * float(f[-1] - f[0])
    u = (f - f_ref) / hs
    sc = _Scaling(f0_s=F0 + 1.0, q_s=Q * 1.1, gw=LW, s=abs(A), hs=hs)
    b0, b1 = 1e-3 - 2e-3j, (3e-6 + 1e-6j) / hs
    x = sc.to_scaled(F0, Q, complex(A), b0, b1)

    def stacked(xv: FloatArray) -> FloatArray:
        f0, q, a, c0, c1 = sc.to_physical(xv)
        m = resonance_model(f, f0, q, a, c0, c1, f_ref) / sc.s
        return np.concatenate([m.real, m.imag])

    jac = _scaled_jacobian(f, u, F0, Q, complex(A), sc)
    h = 1e-6
    for k in range(8):
        dx = np.zeros(8)
        dx[k] = h
        fd = (stacked(x + dx) - stacked(x - dx)) / (2 * h)
        np.testing.assert_allclose(jac[:, k], fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd)))


# --------------------------------------------------------------------------------------
# 2. Monte Carlo against the Cramér–Rao bound
# --------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    ("f0", "q", "seed"),
    [(F0, Q, 20240601), (20_000.0, 20_000.0, 20240602)],
    ids=["40kHz-Q1850", "20kHz-Q20000"],
)
def test_monte_carlo_reaches_cramer_rao_bound(f0: float, q: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_trials, n_points, snr = 300, 201, 300.0
    f = sweep(f0, q, n_points, 5.0)
    lw = f0 / q
    a = 2e-3 * np.exp(-0.7j)
    sigma = abs(a) / snr  # noise std per quadrature
    b0 = 0.1 * abs(a) * np.exp(1.9j)  # 10 % complex background
    b1 = 0.02 * abs(a) / (5 * lw) * np.exp(0.5j)
    clean = resonance_model(f, f0, q, a, b0, b1, float(np.mean(f)))

    f0_fit = np.empty(n_trials)
    q_fit = np.empty(n_trials)
    f0_err = np.empty(n_trials)
    q_err = np.empty(n_trials)
    for i in range(n_trials):
        fit = fit_resonance(f, clean + noise(rng, n_points, sigma))
        f0_fit[i], q_fit[i] = fit.f0_hz, fit.q
        f0_err[i], q_err[i] = fit.f0_err_hz, fit.q_err

    crb = resonance_crb(f, f0, q, a, b0, b1, sigma)
    std_f0 = float(np.std(f0_fit, ddof=1))
    std_q = float(np.std(q_fit, ddof=1))
    ratio_f0 = std_f0 / crb["f0_hz"]
    ratio_q = std_q / crb["q"]
    print(
        f"\nMC f0={f0:g} Hz Q={q:g}: std/CRB f0 = {ratio_f0:.3f}, Q = {ratio_q:.3f}; "
        f"<f0_err>/std = {np.mean(f0_err) / std_f0:.3f}, <q_err>/std = "
        f"{np.mean(q_err) / std_q:.3f}; bias f0 = {(np.mean(f0_fit) - f0) / std_f0:+.3f} sigma"
    )
    # the relative standard error of a sample std over 300 trials is ~4 %, so 30 % is > 7 SE
    assert 0.7 < ratio_f0 < 1.3
    assert 0.7 < ratio_q < 1.3
    # unbiased: the mean is within 4 standard errors of the truth (4/sqrt(300) = 0.23 sigma)
    se_f0 = std_f0 / math.sqrt(n_trials)
    se_q = std_q / math.sqrt(n_trials)
    assert abs(np.mean(f0_fit) - f0) < 4 * se_f0
    assert abs(np.mean(q_fit) - q) < 4 * se_q
    # reported uncertainties are honest
    assert 0.7 < np.mean(f0_err) / std_f0 < 1.3
    assert 0.7 < np.mean(q_err) / std_q < 1.3


def test_crb_keys_and_scaling() -> None:
    f = sweep(F0, Q, 201, 5.0)
    crb1 = resonance_crb(f, F0, Q, A, 0.1 * A, 1e-7, 1e-5)
    crb2 = resonance_crb(f, F0, Q, A, 0.1 * A, 1e-7, 2e-5)
    assert set(crb1) == set(PARAMETER_NAMES)
    for k in crb1:
        assert crb2[k] == pytest.approx(2 * crb1[k], rel=1e-9)
    # f0 bound: of order linewidth / (SNR sqrt(points per linewidth)) - just sanity
    assert 0 < crb1["f0_hz"] < LW * 1e-5 / abs(A)
    with pytest.raises(ValueError, match="sigma"):
        resonance_crb(f, F0, Q, A, 0, 0, -1.0)


def test_sigma_argument_sets_covariance_scale() -> None:
    rng = np.random.default_rng(5)
    f = sweep(F0, Q, 201, 5.0)
    z = resonance_model(f, F0, Q, A, 0.1 * A, 0, float(np.mean(f)))
    sigma = abs(A) / 300
    z = z + noise(rng, f.size, sigma)
    est = fit_resonance(f, z)
    known = fit_resonance(f, z, sigma=sigma)
    assert known.f0_hz == est.f0_hz
    assert known.residual_rms == pytest.approx(sigma, rel=0.15)
    scale = sigma**2 / (est.residual_rms**2 * 2 * f.size / (2 * f.size - 8))
    np.testing.assert_allclose(known.covariance, est.covariance * scale, rtol=1e-9)
    crb = resonance_crb(
        f,
        known.f0_hz,
        known.q,
        known.amplitude,
        known.background,
        known.background_slope_per_hz,
        sigma,
    )
    assert known.f0_err_hz == pytest.approx(crb["f0_hz"], rel=1e-6)


# --------------------------------------------------------------------------------------
# 3. Robust seeding: asymmetric sweep, background larger than the peak
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("bg_phase", np.linspace(0, 2 * np.pi, 8, endpoint=False))
def test_asymmetric_sweep_with_3x_background_converges(bg_phase: float) -> None:
    rng = np.random.default_rng(int(bg_phase * 1000))
    f = sweep(F0, Q, 251, 6.0, pos=0.25)  # f0 at 25 % of the span
    f_ref = float(np.mean(f))
    b0 = 3.0 * abs(A) * np.exp(1j * bg_phase)
    b1 = 0.5 * abs(A) / (6 * LW) * np.exp(1j * (bg_phase + 1.0))
    clean = resonance_model(f, F0, Q, A, b0, b1, f_ref)

    fit = fit_resonance(f, clean)
    assert abs(fit.f0_hz - F0) < 1e-6
    assert abs(fit.q / Q - 1) < 1e-6

    f0_seed, q_seed = phase_crossing_seed(f, clean)
    assert abs(f0_seed - F0) < 0.5 * LW
    assert 0.5 < q_seed / Q < 2.0

    noisy = fit_resonance(f, clean + noise(rng, f.size, abs(A) / 100))
    assert abs(noisy.f0_hz - F0) < 5 * noisy.f0_err_hz
    assert abs(noisy.q - Q) < 5 * noisy.q_err


def test_randomised_difficult_sweeps_converge() -> None:
    rng = np.random.default_rng(7)
    for _ in range(40):
        f0 = rng.uniform(1e4, 1e5)
        q = 10 ** rng.uniform(2.5, 4.5)
        lw = f0 / q
        half = rng.uniform(2.0, 30.0)
        f = sweep(f0, q, int(rng.integers(60, 600)), half, pos=rng.uniform(0.15, 0.85))
        a = 1e-3 * np.exp(2j * np.pi * rng.random())
        b0 = 1e-3 * rng.uniform(0, 5) * np.exp(2j * np.pi * rng.random())
        b1 = 1e-3 * rng.uniform(0, 2) / (2 * half * lw) * np.exp(2j * np.pi * rng.random())
        z = resonance_model(f, f0, q, a, b0, b1, float(np.mean(f)))
        fit = fit_resonance(f, z + noise(rng, f.size, 1e-3 / rng.uniform(30, 3000)))
        assert abs(fit.f0_hz - f0) < 6 * fit.f0_err_hz
        assert abs(fit.q - q) < 6 * fit.q_err


# --------------------------------------------------------------------------------------
# 4. Against the naive magnitude-peak estimator
# --------------------------------------------------------------------------------------


def test_complex_fit_bias_far_below_magnitude_peak_bias() -> None:
    rng = np.random.default_rng(99)
    f = sweep(F0, Q, 401, 5.0)
    f_ref = float(np.mean(f))
    # background 2x the peak, in quadrature with the motional response: Fano-like |z|
    b0 = 2.0 * A * 1j
    b1 = 0.2 * abs(A) / (5 * LW) * np.exp(0.3j)
    clean = resonance_model(f, F0, Q, A, b0, b1, f_ref)
    sigma = abs(A) / 300

    naive = []
    fitted = []
    for _ in range(20):
        z = clean + noise(rng, f.size, sigma)
        naive.append(magnitude_peak(f, z))
        fitted.append(fit_resonance(f, z).f0_hz)
    naive_bias = abs(np.mean(naive) - F0)
    fit_bias = abs(np.mean(fitted) - F0)
    assert naive_bias > 0.1 * LW  # the magnitude peak is pulled by the background
    assert fit_bias < 0.01 * naive_bias
    assert fit_bias < 4 * np.std(fitted, ddof=1) / math.sqrt(len(fitted)) + 1e-9


# --------------------------------------------------------------------------------------
# 5. Bad input
# --------------------------------------------------------------------------------------


def _good() -> tuple[FloatArray, ComplexArray]:
    f = sweep(F0, Q, 101, 5.0)
    return f, resonance_model(f, F0, Q, A, 0.1 * A, 0, float(np.mean(f)))


def test_too_few_points() -> None:
    f, z = _good()
    with pytest.raises(ValueError, match="at least 10 points"):
        fit_resonance(f[:9], z[:9])


def test_unequal_lengths() -> None:
    f, z = _good()
    with pytest.raises(ValueError, match="equal lengths"):
        fit_resonance(f, z[:-1])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_values(bad: float) -> None:
    f, z = _good()
    f2 = f.copy()
    f2[7] = bad
    with pytest.raises(ValueError, match=r"freq_hz has 1 non-finite value\(s\), first at index 7"):
        fit_resonance(f2, z)
    z2 = z.copy()
    z2[3] = complex(0, bad)
    with pytest.raises(ValueError, match=r"z has 1 non-finite value\(s\), first at index 3"):
        fit_resonance(f, z2)


def test_non_monotonic_frequencies() -> None:
    f, z = _good()
    f2 = f.copy()
    f2[[40, 41]] = f2[[41, 40]]
    with pytest.raises(ValueError, match="strictly monotonic"):
        fit_resonance(f2, z)
    f3 = f.copy()
    f3[50] = f3[49]
    with pytest.raises(ValueError, match="strictly monotonic"):
        fit_resonance(f3, z)


def test_shape_and_sigma_errors() -> None:
    f, z = _good()
    with pytest.raises(ValueError, match="1-D"):
        fit_resonance(f.reshape(-1, 1), z.reshape(-1, 1))
    with pytest.raises(ValueError, match="sigma"):
        fit_resonance(f, z, sigma=0.0)
    with pytest.raises(ValueError, match="positive"):
        fit_resonance(f - 1e6, z)


def test_no_resonance_in_span() -> None:
    rng = np.random.default_rng(13)
    f = np.linspace(40000.0, 40200.0, 201)
    flat = 1e-3 * (0.5 + 0.2j) + 1e-9 * (f - 40100.0)
    with pytest.raises(ValueError, match="no resonance in span"):
        fit_resonance(f, flat)
    for _ in range(5):
        with pytest.raises(ValueError, match="no resonance in span"):
            fit_resonance(f, flat + noise(rng, f.size, 1e-6))
    # resonance 15 linewidths beyond the sweep: only its tail is seen
    outside = resonance_model(f, 40500.0, 2000.0, 1e-3, 1e-4, 0, 40100.0)
    with pytest.raises(ValueError, match="no resonance in span"):
        fit_resonance(f, outside + noise(rng, f.size, 1e-6))
    with pytest.raises(ValueError, match="no resonance in span"):
        fit_resonance(f, np.zeros(f.size, dtype=complex))


# --------------------------------------------------------------------------------------
# 6. Feedthrough capacitance
# --------------------------------------------------------------------------------------


def test_feedthrough_capacitance_known_value() -> None:
    c, drive, gain, freq = 1.2e-12, 0.5, 1e6, 40_000.0
    b = 1j * 2 * math.pi * freq * c * drive * gain * np.exp(0.2j)  # any phase
    assert feedthrough_capacitance_f(b, freq, drive, gain) == pytest.approx(c, rel=1e-12)
    with pytest.raises(ValueError, match="drive_vrms"):
        feedthrough_capacitance_f(b, freq, 0.0, gain)


def test_feedthrough_capacitance_from_fitted_background() -> None:
    # a capacitive feedthrough current j 2 pi f C V is exactly linear in f
    c, drive, gain = 0.8e-12, 0.2, 1e6
    f = sweep(F0, Q, 201, 5.0)
    f_ref = float(np.mean(f))
    k = 1j * 2 * math.pi * c * drive * gain
    z = resonance_model(f, F0, Q, A, k * f_ref, k, f_ref)
    fit = fit_resonance(f, z)
    c_fit = feedthrough_capacitance_f(fit.background_at(F0), F0, drive, gain)
    assert c_fit == pytest.approx(c, rel=1e-9)


# --------------------------------------------------------------------------------------
# Speed
# --------------------------------------------------------------------------------------


def test_500_point_fit_is_repeatable() -> None:
    """The same 500-point sweep fits to the same numbers every time (its speed is a
    benchmark figure: benchmarks/analysis.py, not a test's limit)."""
    rng = np.random.default_rng(21)
    f = sweep(F0, Q, 500, 5.0)
    z = resonance_model(f, F0, Q, A, 1.5 * abs(A) * np.exp(2j), 1e-7, float(np.mean(f)))
    z = z + noise(rng, f.size, abs(A) / 300)
    fits = [fit_resonance(f, z) for _ in range(3)]
    assert len({(r.f0_hz, r.q) for r in fits}) == 1
    assert abs(fits[0].f0_hz - F0) < 5 * fits[0].f0_err_hz
