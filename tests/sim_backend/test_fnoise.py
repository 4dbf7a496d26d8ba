"""Streaming fractional-frequency noise (sim_backend._fnoise): Allan, PSD, streaming, targets.

Every test is seeded. Allan deviations are computed twice — with allantools' ``oadev`` and with
the small reference below — and the two must agree before either is compared with the model.
"""

from __future__ import annotations

import math
import time
import tracemalloc

import allantools  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
import pytest
from scipy.signal import welch

from sim_backend._fnoise import (
    IEEE952_BI_FACTOR,
    FrequencyNoise,
    FrequencyNoiseSpec,
    gyro_noise_spec,
    spec_for_allan,
)

FloatArray = npt.NDArray[np.float64]

SF_HZ_PER_DPS = 2.78e-3  # thesis: scale factor per mode
THESIS_FEATURES = {
    # name: (bias instability °/h = Allan minimum, tau of the minimum s, f0 Hz)
    "cantilever": (30.0, 100.0, 40.19e3),
    "crab-leg": (69.0, 27.0, 17.28e3),
}


def oadev_ref(y: FloatArray, dt: float, m: npt.ArrayLike) -> FloatArray:
    """Overlapping Allan deviation of fractional-frequency data (NIST SP1065 eq. 11)."""
    x = np.concatenate(([0.0], np.cumsum(y - y.mean()))) * dt
    out = []
    for mi in np.atleast_1d(np.asarray(m, dtype=int)):
        d = x[2 * mi :] - 2.0 * x[mi:-mi] + x[: -2 * mi]
        out.append(math.sqrt(np.mean(d * d) / (2.0 * (mi * dt) ** 2)))
    return np.asarray(out)


def oadev_both(y: FloatArray, dt: float, m: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(tau, oadev) from allantools, checked against :func:`oadev_ref`."""
    taus = m * dt
    t_at, ad_at, _, _ = allantools.oadev(y - y.mean(), rate=1.0 / dt, data_type="freq", taus=taus)
    np.testing.assert_allclose(t_at, taus, rtol=1e-12)
    np.testing.assert_allclose(ad_at, oadev_ref(y, dt, m), rtol=1e-8)
    return np.asarray(t_at), np.asarray(ad_at)


def octaves(lo: int, hi: int) -> FloatArray:
    """Averaging factors m = 2^lo .. 2^hi."""
    return np.asarray(2.0 ** np.arange(lo, hi + 1))


# --------------------------------------------------------------------------- (1) Allan, pure types
@pytest.mark.parametrize(
    ("spec", "dt", "m"),
    [
        (FrequencyNoiseSpec(white_fm_h0=2.5e-20), 1e-3, octaves(0, 10)),
        (FrequencyNoiseSpec(random_walk_fm_h_2=4e-22), 1e-3, octaves(0, 10)),
        # flicker: tau from 4/f_max to 1 s, inside the default band [1e-5, 1e3] Hz
        (FrequencyNoiseSpec(flicker_fm_h_1=1e-21), 1e-3, octaves(2, 10)),
    ],
    ids=["white", "random-walk", "flicker"],
)
def test_allan_deviation_of_each_noise_type(
    spec: FrequencyNoiseSpec, dt: float, m: FloatArray
) -> None:
    y = FrequencyNoise(spec, np.random.default_rng(11)).sample(1_000_000, dt)
    tau, ad = oadev_both(y, dt, m)
    ratio_ideal = ad / spec.adev(tau)
    ratio_model = ad / spec.adev_model(tau)
    assert np.all(np.abs(ratio_ideal - 1.0) < 0.10), ratio_ideal
    # the interval means are exact: also close to the implemented model at every m >= 1
    assert np.all(np.abs(ratio_model - 1.0) < 0.06), ratio_model


def test_drift_allan_deviation_is_exact() -> None:
    spec = FrequencyNoiseSpec(drift_per_s=3e-12)
    gen = FrequencyNoise(spec, np.random.default_rng(0))
    y = np.concatenate([gen.sample(700, 1e-2), gen.sample(9300, 1e-2)])
    t = (np.arange(y.size) + 0.5) * 1e-2
    np.testing.assert_allclose(y, 3e-12 * t, rtol=1e-12)
    tau, ad = oadev_both(y, 1e-2, octaves(0, 10))
    np.testing.assert_allclose(ad, spec.adev(tau), rtol=1e-6)
    np.testing.assert_allclose(ad, 3e-12 * tau / math.sqrt(2.0), rtol=1e-6)


def test_flicker_model_matches_ideal_floor_in_band() -> None:
    spec = FrequencyNoiseSpec(flicker_fm_h_1=1.0)
    f = np.geomspace(spec.flicker_f_min_hz, spec.flicker_f_max_hz, 2001)
    ripple_db = 10.0 * np.log10(spec.psd(f) * f / spec.flicker_fm_h_1)
    assert np.max(np.abs(ripple_db)) < 1.0  # the brief's ±1 dB
    assert np.max(np.abs(ripple_db)) < 0.25  # what the NNLS weights achieve
    corners, _ = spec.flicker_components()
    decades = math.log10(spec.flicker_f_max_hz / spec.flicker_f_min_hz)
    assert corners.size == pytest.approx(2 * decades + 1, abs=1)
    tau = np.geomspace(10.0 / spec.flicker_f_max_hz, 0.1 / spec.flicker_f_min_hz, 50)
    np.testing.assert_allclose(spec.adev_model(tau), spec.adev(tau), rtol=0.03)
    np.testing.assert_allclose(spec.adev(tau), math.sqrt(2.0 * math.log(2.0)), rtol=1e-12)


# --------------------------------------------------------------------------------- (2) PSD
def test_psd_white_fm_equals_h0() -> None:
    h0, dt = 3e-20, 1e-3
    y = FrequencyNoise(FrequencyNoiseSpec(white_fm_h0=h0), np.random.default_rng(5)).sample(
        2**20, dt
    )
    _, pxx = welch(y, fs=1.0 / dt, nperseg=4096)  # one-sided density
    band = pxx[1:-1] / h0
    assert np.mean(band) == pytest.approx(1.0, rel=0.02)
    half = band.size // 2
    assert np.mean(band[:half]) == pytest.approx(1.0, rel=0.03)
    assert np.mean(band[half:]) == pytest.approx(1.0, rel=0.03)


def test_psd_random_walk_fm_is_h_2_over_f2() -> None:
    h_2, dt = 5e-22, 1e-3
    y = FrequencyNoise(FrequencyNoiseSpec(random_walk_fm_h_2=h_2), np.random.default_rng(6)).sample(
        2**20, dt
    )
    f, pxx = welch(y, fs=1.0 / dt, nperseg=2**14, detrend="linear")
    mid = (f >= 1.0) & (f <= 25.0)
    ratio = pxx[mid] * f[mid] ** 2 / h_2
    assert np.mean(ratio) == pytest.approx(1.0, rel=0.05)
    # no slope left in the mid band: low and high halves agree
    half = ratio.size // 2
    assert np.mean(ratio[:half]) == pytest.approx(1.0, rel=0.10)
    assert np.mean(ratio[half:]) == pytest.approx(1.0, rel=0.10)


def test_rw_diffusion_constant() -> None:
    spec = FrequencyNoiseSpec(random_walk_fm_h_2=1.0)
    assert spec.rw_diffusion_per_s == pytest.approx(2.0 * math.pi**2)


# ---------------------------------------------------------------------------- (3) streaming
FULL_SPEC = FrequencyNoiseSpec(
    white_fm_h0=1e-20, flicker_fm_h_1=1e-22, random_walk_fm_h_2=1e-24, drift_per_s=1e-15
)


def test_chunking_is_bitwise_invariant() -> None:
    one = FrequencyNoise(FULL_SPEC, np.random.default_rng(42)).sample(100_000, 1e-3)
    gen = FrequencyNoise(FULL_SPEC, np.random.default_rng(42))
    ten = np.concatenate([gen.sample(10_000, 1e-3) for _ in range(10)])
    gen = FrequencyNoise(FULL_SPEC, np.random.default_rng(42))
    odd = np.concatenate([gen.sample(k, 1e-3) for k in (1, 0, 37, 1000, 12_345, 86_617)])
    assert np.array_equal(one, ten)
    assert np.array_equal(one, odd)
    # and hence the same statistics
    m = octaves(0, 8)
    np.testing.assert_array_equal(oadev_ref(one, 1e-3, m), oadev_ref(ten, 1e-3, m))
    # a different seed path gives different numbers but the same statistics
    other = FrequencyNoise(FULL_SPEC, np.random.default_rng(43)).sample(100_000, 1e-3)
    assert not np.array_equal(one, other)
    np.testing.assert_allclose(
        oadev_ref(other, 1e-3, octaves(0, 6)), oadev_ref(one, 1e-3, octaves(0, 6)), rtol=0.1
    )


def test_dt_change_keeps_random_walk_continuous() -> None:
    # adjacent interval means of lengths h1, h2: Var[A2 - A1] = q (h1 + h2) / 3 exactly
    spec = FrequencyNoiseSpec(random_walk_fm_h_2=1.0)
    q = spec.rw_diffusion_per_s
    gen = FrequencyNoise(spec, np.random.default_rng(8))
    h1, h2 = 1e-3, 7e-3
    pairs = np.array([[gen.sample(1, h1)[0], gen.sample(1, h2)[0]] for _ in range(20_000)])
    var = np.var(pairs[:, 1] - pairs[:, 0])
    assert var == pytest.approx(q * (h1 + h2) / 3.0, rel=0.05)
    assert gen.time_s == pytest.approx(20_000 * (h1 + h2), rel=1e-12)


# --------------------------------------------------------------------------------- (4) skip
def test_skip_gives_random_walk_variance_growth() -> None:
    # means over h separated by T (skip): Var[A2 - A1] = q (T + 2h/3)
    spec = FrequencyNoiseSpec(random_walk_fm_h_2=1e-22)
    q = spec.rw_diffusion_per_s
    h = 1e-3
    for gap_s in (0.5, 50.0):
        gen = FrequencyNoise(spec, np.random.default_rng(9))
        d = np.empty(20_000)
        for i in range(d.size):
            a = gen.sample(1, h)[0]
            gen.skip(gap_s)
            d[i] = gen.sample(1, h)[0] - a
        assert np.var(d) == pytest.approx(q * (gap_s + 2.0 * h / 3.0), rel=0.05)
        assert gen.time_s == pytest.approx(d.size * (gap_s + 2 * h), rel=1e-12)


def test_skip_is_exact_for_the_flicker_components() -> None:
    # OU sum: Cov[A1, A2] = Σ v_j exp(-λ_j D) (2 sinh(u_j/2) / u_j)², D = T + h, u = λ h
    spec = FrequencyNoiseSpec(flicker_fm_h_1=1.0, flicker_f_min_hz=0.3, flicker_f_max_hz=3.0)
    corners, var = spec.flicker_components()
    lam = 2.0 * math.pi * corners
    h, gap = 1e-3, 0.15
    u = lam * h
    cov = np.sum(var * np.exp(-lam * (gap + h)) * (2.0 * np.sinh(u / 2.0) / u) ** 2)
    var_a = np.sum(var * 2.0 * (u - 1.0 + np.exp(-u)) / u**2)
    gen = FrequencyNoise(spec, np.random.default_rng(10))
    pairs = np.empty((20_000, 2))
    for i in range(pairs.shape[0]):
        pairs[i, 0] = gen.sample(1, h)[0]
        gen.skip(gap)
        pairs[i, 1] = gen.sample(1, h)[0]
        gen.skip(3.0)  # decorrelate the pairs
    c = np.cov(pairs.T)
    assert c[0, 0] == pytest.approx(var_a, rel=0.05)
    assert c[1, 1] == pytest.approx(var_a, rel=0.05)
    assert c[0, 1] / var_a == pytest.approx(cov / var_a, abs=0.03)


# ------------------------------------------------------------------- (5) targets (thesis)
@pytest.mark.parametrize("name", sorted(THESIS_FEATURES))
def test_gyro_noise_spec_reproduces_thesis_features(name: str) -> None:
    bi_dph, tau_bi, f0 = THESIS_FEATURES[name]
    spec = gyro_noise_spec(
        bias_instability_deg_per_h=bi_dph,
        tau_bi_s=tau_bi,
        f0_hz=f0,
        scale_factor_hz_per_dps=SF_HZ_PER_DPS,
    )
    to_dph = f0 / SF_HZ_PER_DPS * 3600.0  # y -> °/h
    tau = np.geomspace(0.01, 1e4, 4001)
    for curve in (spec.adev(tau), spec.adev_model(tau)):
        i = int(np.argmin(curve))
        assert tau_bi / 1.5 < tau[i] < tau_bi * 1.5
        assert curve[i] * to_dph == pytest.approx(bi_dph, rel=0.10)
    # a simulated record (1e6 s at 1 s, so that the estimate at tau_bi is good to ~1 %)
    y = FrequencyNoise(spec, np.random.default_rng(12)).sample(1_000_000, 1.0)
    m = np.round(np.geomspace(tau_bi / 4, tau_bi * 4, 17))
    t, ad = oadev_both(y, 1.0, m)
    coef = np.polyfit(np.log(t), np.log(ad), 2)  # parabola through the bottom of the curve
    assert coef[0] > 0.0
    t_min = math.exp(-coef[1] / (2.0 * coef[0]))
    assert tau_bi / 1.5 < t_min < tau_bi * 1.5
    assert math.exp(np.polyval(coef, math.log(t_min))) * to_dph == pytest.approx(bi_dph, rel=0.1)
    i_bi = int(np.argmin(np.abs(t - tau_bi)))
    assert ad[i_bi] * to_dph == pytest.approx(bi_dph, rel=0.1)


def test_spec_for_allan_conventions_and_shape() -> None:
    s_min = spec_for_allan(bias_instability_y=1e-9, tau_bi_s=10.0)
    s_ieee = spec_for_allan(bias_instability_y=1e-9, tau_bi_s=10.0, convention="ieee952")
    assert s_min.adev(10.0) == pytest.approx(1e-9, rel=1e-12)
    assert s_ieee.adev(10.0) == pytest.approx(IEEE952_BI_FACTOR * 1e-9, rel=1e-12)
    assert pytest.approx(0.664, abs=5e-4) == IEEE952_BI_FACTOR
    # flicker share of the Allan variance at the minimum
    for phi in (0.0, 0.3, 0.9):
        s = spec_for_allan(bias_instability_y=1e-9, tau_bi_s=10.0, flicker_fraction=phi)
        assert 2.0 * math.log(2.0) * s.flicker_fm_h_1 == pytest.approx(phi * 1e-18, rel=1e-12)
        tau = np.geomspace(0.1, 1000.0, 2001)
        assert tau[np.argmin(s.adev(tau))] == pytest.approx(10.0, rel=0.01)
    with pytest.raises(ValueError):
        spec_for_allan(bias_instability_y=1e-9, tau_bi_s=10.0, flicker_fraction=1.0)
    with pytest.raises(ValueError):
        FrequencyNoiseSpec(white_fm_h0=-1.0)


# ----------------------------------------------------------------------------- (6) memory
def test_memory_does_not_grow_over_1e7_samples() -> None:
    gen = FrequencyNoise(FULL_SPEC, np.random.default_rng(13))
    state_shapes = gen.state[0].shape
    tracemalloc.start()
    try:
        t0 = time.perf_counter()
        gen.sample(100_000, 1e-3)
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        last = 0.0
        for _ in range(99):
            last = float(gen.sample(100_000, 1e-3)[-1])
        current, peak = tracemalloc.get_traced_memory()
        elapsed = time.perf_counter() - t0
    finally:
        tracemalloc.stop()
    assert math.isfinite(last)
    assert gen.state[0].shape == state_shapes
    assert current - base < 64 * 1024  # nothing accumulates across chunks
    assert peak - base < 40e6  # per-chunk working set: ~ (n_components + 2) x chunk x 8 B x 2
    assert gen.time_s == pytest.approx(1e4, rel=1e-12)
    print(f"\n1e7 samples, {gen.n_components} OU components: {1e7 / elapsed:.3g} samples/s")


def test_the_compiled_interval_means_are_the_former_array_form_bit_for_bit() -> None:
    """The chunk's sum (one compiled pass, ``_interval_means``) equals the NumPy form it
    replaced — each OU component through ``lfilter([0, 1], [1, -a])``, scaled and added
    one after the other, then the random walk and the residual — bit for bit, state too."""
    from sim_backend._fnoise import _interval_means
    from sim_backend._recursion import first_order_filter

    rng = np.random.default_rng(5)
    n, m = 777, 6
    z = rng.standard_normal((n, m + 2))
    std, decay = rng.uniform(0.1, 2.0, m), rng.uniform(0.5, 0.999, m)
    c, d = rng.uniform(0.1, 1.0, m), rng.uniform(0.1, 1.0, m)
    ou0, rw0, rw_std, resid_std = rng.standard_normal(m), 0.3, 0.02, 0.7
    ou = ou0.copy()
    out, rw = _interval_means(z, std, decay, c, d, ou, rw_std, rw0, True, resid_std, True)
    zt = np.ascontiguousarray(z.T)
    ref = np.zeros(n)
    for j in range(m):
        e = zt[j] * std[j]
        x, zf = first_order_filter(0.0, 1.0, -decay[j], e, ou0[j])
        ref += x * c[j]
        ref += e * d[j]
        assert ou[j] == zf
    walk = np.cumsum(np.concatenate([[rw0], zt[m] * rw_std]))
    ref += walk[:-1]
    ref += 0.5 * (zt[m] * rw_std)
    ref += zt[m + 1] * resid_std
    assert np.array_equal(out, ref)
    assert rw == walk[-1]
