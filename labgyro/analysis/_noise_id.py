"""Identification of the dominant power-law noise ``S_y ∝ f^α`` at each averaging time.

Two estimators, chosen by the number ``n // m`` of non-overlapping averages at ``τ = m τ0``:

* at least 30: the lag-1 autocorrelation method of Riley & Greenhall (2004), with the
  exponent ``p = −2(δ + d)`` calibrated for interval-mean data (flicker FM −1.45,
  random-walk FM −2.4);
* 8 to 29: the B1 ratio (Barnes; Howe et al.), with ``R(n) = mod σ² / σ²``
  (IEEE 1139 / Stable32) to separate white from flicker PM;
* fewer: the type of the nearest τ.

The estimates are then made non-increasing in τ (pool-adjacent-violators, weighted by the
number of averages), since in a sum of power laws the dominant one can only get redder with
τ.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from labgyro.analysis._deviations import (
    FloatArray,
    IntArray,
    as_series,
    factors,
    mdev_from_sums,
    oadev_from_sums,
    phase_sums,
)

__all__ = ["NoiseId", "noise_id", "noise_id_from_sums"]

_ACF_MIN_POINTS = 30  # Riley & Greenhall: lag-1 ACF identification needs >= 30 averages
_B1_MIN_POINTS = 8


class NoiseId(NamedTuple):
    """Power-law noise type ``S_y ∝ f^α`` identified at each averaging time."""

    taus: FloatArray
    """Averaging times (s)."""
    alpha: IntArray
    """Integer α in ``[-2, 2]`` (2 white PM, 1 flicker PM, 0 white FM, −1 flicker FM,
    −2 random-walk FM); α below −2 (drift-like) is reported as −2."""
    alpha_est: FloatArray
    """Unrounded estimate per τ, before the monotone fit (lag-1 ACF: calibrated
    ``p = −2(δ + d)``; B1: ``−μ − 1`` from the exponent matching the ratio; NaN if none)."""
    method: tuple[str, ...]
    """Per τ: ``"acf"``, ``"b1"`` or ``"b1+rn"``; ``"nearest"`` when too few averages."""


def _lag1_acf(z: FloatArray) -> float:
    """Lag-1 autocorrelation ``r1`` of ``z`` (0 for a constant series)."""
    zc = z - np.mean(z)
    den = float(np.dot(zc, zc))
    if den == 0.0:
        return 0.0
    return float(np.dot(zc[:-1], zc[1:])) / den


def _detrend_linear(z: FloatArray) -> FloatArray:
    """``z`` minus its least-squares line (a new array)."""
    k = z.size
    t = np.arange(k, dtype=np.float64)
    t -= 0.5 * (k - 1)
    zc = z - np.mean(z)
    tt = k * (k * k - 1.0) / 12.0
    if tt > 0.0:
        t *= float(np.dot(t, zc)) / tt
        zc -= t
    return np.asarray(zc)


def _block_means(s: FloatArray, m: int) -> FloatArray:
    """Means of the ``n // m`` consecutive, non-overlapping ``m``-sample blocks (from ``S``)."""
    k = (s.size - 1) // m
    return np.asarray((s[m : k * m + 1 : m] - s[0 : (k - 1) * m + 1 : m]) / m)


# Raw Riley–Greenhall exponent p = −2(δ + d) of the pure FM noises when the frequency data are
# interval means (first differences of point-sampled phase), computed from the phase
# structure function: flicker FM, first difference: ρ1 = 9 ln3 / (8 ln2) − 2 = −0.2169, so
# p = −1.446 (not −1); random-walk FM, first difference of interval means: ρ1 = 1/4, p = −2.4.
# White FM (p = 0) and white PM (ρ1 = −1/2 of z, p = +2) are exact. Piecewise-linear through
# these anchors (slope 1 outside) maps p to the α scale before rounding.
_RHO1_FFM = 9.0 * math.log(3.0) / (8.0 * math.log(2.0)) - 2.0
_P_FFM = -2.0 * (_RHO1_FFM / (1.0 + _RHO1_FFM) + 1.0)
_P_RWFM = -2.0 * (0.25 / 1.25 + 1.0)
_ACF_ANCHORS_P = (_P_RWFM, _P_FFM, 0.0, 2.0)
_ACF_ANCHORS_ALPHA = (-2.0, -1.0, 0.0, 2.0)


def _calibrate_acf(p: float) -> float:
    """Map the raw lag-1 ACF exponent ``p`` of interval-mean data to the α scale."""
    if not math.isfinite(p):
        return p
    if p <= _ACF_ANCHORS_P[0]:
        return _ACF_ANCHORS_ALPHA[0] + (p - _ACF_ANCHORS_P[0])
    if p >= _ACF_ANCHORS_P[-1]:
        return _ACF_ANCHORS_ALPHA[-1] + (p - _ACF_ANCHORS_P[-1])
    return float(np.interp(p, _ACF_ANCHORS_P, _ACF_ANCHORS_ALPHA))


def _acf_noise_id(z: FloatArray, dmax: int = 2) -> tuple[float, int]:
    """Riley & Greenhall (2004) lag-1 ACF identification of averaged frequency data ``z``.

    Returns the calibrated exponent (see :data:`_ACF_ANCHORS_P`) and its rounded value.
    """
    z = _detrend_linear(z)
    d = 0
    while True:
        r1 = _lag1_acf(z)
        delta = r1 / (1.0 + r1) if r1 > -1.0 else -math.inf
        if delta < 0.25 or d >= dmax:
            a = _calibrate_acf(-2.0 * (delta + d))
            return a, int(np.floor(a + 0.5)) if math.isfinite(a) else (2 if a > 0 else -2)
        z = np.diff(z)
        d += 1


def _b1_theory(n: int, mu: float) -> float:
    """Expected B1 ratio (standard / Allan variance of ``n`` averages) for ``σ² ∝ τ^μ``."""
    if abs(mu) < 1e-12:
        return n * math.log(n) / (2.0 * (n - 1) * math.log(2.0))
    return n * (1.0 - n**mu) / (2.0 * (n - 1) * (1.0 - 2.0**mu))


def _rn_theory_flicker_pm(m: int) -> float:
    """R(n) = mod σ² / σ² for flicker PM with ``f_h = 1/(2τ0)`` (IEEE 1139 / Stable32)."""
    avar = (1.038 + 3.0 * math.log(2.0 * math.pi * 0.5 * m)) / (4.0 * math.pi**2)
    mvar = 3.0 * math.log(256.0 / 27.0) / (8.0 * math.pi**2)
    return mvar / avar


def _b1_noise_id(s: FloatArray, m: int, avar: float) -> tuple[float, int, str]:
    """B1-ratio identification (Barnes; Howe et al.) from the ``m``-sample block means.

    The standard variance of the averages over the Allan variance ``avar`` is matched to its
    expectation :func:`_b1_theory` for ``σ² ∝ τ^μ``; the two phase-noise types (μ = −2) are
    separated by ``R(n) = mod σ² / σ²`` against the flicker-PM value.

    Returns
    -------
    alpha_est : float
        Unrounded exponent (``−μ − 1`` from the μ that matches the ratio).
    alpha : int
        Rounded exponent, >= −2.
    method : str
        ``"b1"`` or ``"b1+rn"``.
    """
    from scipy.optimize import brentq  # on first use (scipy: ~0.4 s of a report's start-up)

    z = _block_means(s, m)
    k = z.size
    if avar <= 0.0:
        return 0.0, 0, "b1"
    b1 = float(np.var(z, ddof=1)) / avar
    mus = (-2, -1, 0, 1, 2)
    best = int(np.argmin([abs(math.log(max(b1, 1e-300) / _b1_theory(k, mu))) for mu in mus]))
    mu = mus[best]
    if mu >= -1:
        alpha = -mu - 1
        if _b1_theory(k, -1.0) < b1 < _b1_theory(k, 2.0):
            est = -float(brentq(lambda u: _b1_theory(k, u) - b1, -1.0, 2.0)) - 1.0
        else:
            est = float(alpha)
        return est, max(alpha, -2), "b1"
    # white or flicker PM (same μ = −2): resolve with R(n) = mod σ² / σ²
    mvar = float(mdev_from_sums(s, np.array([m], dtype=np.int64))[0][0]) ** 2
    boundary = math.sqrt((1.0 / m) * _rn_theory_flicker_pm(m))
    alpha = 1 if mvar / avar > boundary else 2
    return float(alpha), alpha, "b1+rn"


def _isotonic_decreasing(x: FloatArray, w: FloatArray) -> FloatArray:
    """Weighted least-squares non-increasing fit of ``x`` (pool-adjacent-violators)."""
    vals: list[float] = []
    wts: list[float] = []
    cnt: list[int] = []
    for xi, wi in zip(x.tolist(), w.tolist(), strict=True):
        vals.append(xi)
        wts.append(wi)
        cnt.append(1)
        while len(vals) > 1 and vals[-2] < vals[-1]:
            wsum = wts[-2] + wts[-1]
            merged = (vals[-2] * wts[-2] + vals[-1] * wts[-1]) / wsum
            c = cnt[-2] + cnt[-1]
            del vals[-1], wts[-1], cnt[-1]
            vals[-1], wts[-1], cnt[-1] = merged, wsum, c
    return np.repeat(np.asarray(vals), cnt)


def noise_id_from_sums(
    s: FloatArray, m_all: IntArray, avar: FloatArray, monotone: bool = True
) -> tuple[IntArray, FloatArray, tuple[str, ...]]:
    """:func:`noise_id` from the phase sums ``s`` and the Allan variances ``avar``.

    Parameters
    ----------
    s : numpy.ndarray
        Phase sums of :func:`~labgyro.analysis._deviations.phase_sums`.
    m_all : numpy.ndarray
        Averaging factors.
    avar : numpy.ndarray
        Overlapping Allan variance at each factor.
    monotone : bool, optional
        Enforce a non-increasing α(τ) (see :func:`noise_id`).

    Returns
    -------
    alpha : numpy.ndarray
        Integer exponents in ``[-2, 2]``.
    alpha_est : numpy.ndarray
        Unrounded estimates (NaN where none).
    method : tuple of str
        ``"acf"``, ``"b1"``, ``"b1+rn"`` or ``"nearest"`` per factor.
    """
    n = s.size - 1
    est = np.full(m_all.size, np.nan)
    raw = np.zeros(m_all.size, dtype=np.int64)
    weight = np.zeros(m_all.size)
    method: list[str] = []
    for j, m in enumerate(m_all.tolist()):
        k = n // m
        if k >= _ACF_MIN_POINTS:
            est[j], raw[j] = _acf_noise_id(_block_means(s, m))
            method.append("acf")
        elif k >= _B1_MIN_POINTS and m <= n // 3:
            est[j], raw[j], how = _b1_noise_id(s, m, float(avar[j]))
            method.append(how)
        else:
            method.append("nearest")
            continue
        weight[j] = k
    known = np.flatnonzero(weight > 0)
    alpha = np.clip(raw, -2, 2)
    if known.size == 0:
        return np.zeros(m_all.size, dtype=np.int64), est, tuple(method)
    if monotone:
        # the dominant power law can only get redder with τ (σ² ∝ τ^μ, μ = −α − 1 grows):
        # a non-increasing fit of the estimates weighted by the number of averages
        iso = _isotonic_decreasing(np.clip(est[known], -2.0, 2.0), weight[known])
        alpha[known] = np.clip(np.floor(iso + 0.5), -2, 2).astype(np.int64)
    for j in np.flatnonzero(weight == 0).tolist():
        src = int(known[np.argmin(np.abs(known - j))])
        alpha[j] = alpha[src]
    return alpha, est, tuple(method)


def noise_id(
    y: npt.ArrayLike,
    rate_hz: float,
    taus: npt.ArrayLike | None = None,
    *,
    adev: npt.ArrayLike | None = None,
    monotone: bool = True,
) -> NoiseId:
    """Identify the dominant power-law noise ``S_y ∝ f^α`` at each averaging time.

    Where the series holds at least 30 non-overlapping ``m``-sample averages, the lag-1
    autocorrelation method (Riley & Greenhall, 2004): the averages are linearly detrended and
    differenced ``d`` times (``d <= 2``) until ``δ = r1/(1 + r1) < 0.25``; then
    ``p = −2(δ + d)``, mapped to α through the values of ``p`` that the pure noises give for
    interval-mean data (flicker FM −1.45, random-walk FM −2.4; white FM 0, white PM +2
    exact), so that flicker FM is not confused with random-walk FM. With 8 to 29 averages,
    the B1 ratio (Barnes; Howe et al.): the standard variance of the averages over the Allan
    variance is compared with its expected value for ``σ² ∝ τ^μ`` (``μ = −α − 1`` for FM
    noise); the two phase-noise types (``μ = −2``) are separated by R(n) = mod σ²/σ². Fewer
    averages take the type of the nearest τ.

    With ``monotone`` (default) the estimates are then replaced by their non-increasing
    least-squares fit in τ, weighted by the number of averages, before rounding: in a sum of
    power laws the dominant one can only get redder with τ, and this keeps a noisy estimate
    from few averages (typically a white-FM tail read as flicker PM) from contradicting the
    well-determined short-τ types.

    Parameters
    ----------
    y, rate_hz
        As in :func:`overlapping_adev`.
    taus
        Averaging times (s); default :func:`taus_for`.
    adev
        Overlapping Allan deviation at these ``taus`` if already computed (saves a pass).
    monotone
        Enforce a non-increasing α(τ) as described above.

    Returns
    -------
    NoiseId
    """
    arr, rate = as_series(y, rate_hz)
    m_all = factors(taus, rate, arr.size, (arr.size - 1) // 2, "noise identification")
    s = phase_sums(arr)
    if adev is None:
        avar = oadev_from_sums(s, m_all)[0] ** 2
    else:
        avar = np.asarray(adev, dtype=np.float64) ** 2
        if avar.shape != m_all.shape:
            raise ValueError("adev must have one value per (rounded, unique) tau")
    alpha, est, method = noise_id_from_sums(s, m_all, avar, monotone)
    return NoiseId(m_all / rate, alpha, est, method)
