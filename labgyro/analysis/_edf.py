"""Equivalent degrees of freedom and chi-square confidence intervals of Allan variances.

The estimated variance is treated as ``σ² χ²_edf / edf`` (NIST SP1065 eq. 45). The EDF
follows Greenhall & Riley, "Uncertainty of stability variances based on finite
differences" (PTTI 2003): the generalised autocovariance ``sw`` of the power-law noise
(eq. 7), filtered (eq. 8) and differenced (eq. 9), enters the basic sum (eq. 10) whose ratio
to ``sz²(0) M`` is ``1/edf`` (eq. 13); at large ``r = M/S`` the fits of their Tables 1
(modified variances), 2 (unmodified) and 3 (flicker PM) replace the sum. NIST SP1065's
Table 5 approximations (:func:`edf_sp1065`) and Table 7 for the total variance
(:func:`edf_totdev`) are here too.

The two-sided interval at confidence ``p`` (:func:`confidence_interval`) is
``[σ sqrt(edf / χ²_{(1+p)/2}), σ sqrt(edf / χ²_{(1−p)/2})]`` (equal tails). allantools'
``dev/sqrt(n)`` is far too optimistic at long τ (analysis.md).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from labgyro.analysis._deviations import FloatArray

__all__ = [
    "ONE_SIGMA",
    "confidence_interval",
    "edf_greenhall",
    "edf_oadev",
    "edf_sp1065",
    "edf_totdev",
]

#: Probability inside ±1 standard deviation of a normal law, ``erf(1/√2)``.
ONE_SIGMA = math.erf(1.0 / math.sqrt(2.0))

_J_MAX = 100.0  # Greenhall's limit on the number of terms of the exact sum


def _sw(t: FloatArray, alpha: int) -> FloatArray:
    """Greenhall's generalised autocovariance ``sw(t)`` of eq. 7 (up to a sign per α)."""
    a = np.abs(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        log_a = np.where(a > 0.0, np.log(np.where(a > 0.0, a, 1.0)), 0.0)
    if alpha == 2:
        return -a
    if alpha == 1:
        return np.asarray(a**2 * log_a)
    if alpha == 0:
        return np.asarray(a**3)
    if alpha == -1:
        return np.asarray(-(a**4) * log_a)
    if alpha == -2:
        return np.asarray(-(a**5))
    if alpha == -3:
        return np.asarray(a**6 * log_a)
    if alpha == -4:
        return np.asarray(a**7)
    raise ValueError(f"alpha must be an integer in [-4, 2], got {alpha!r}")


def _sx(t: FloatArray, f: float, alpha: int) -> FloatArray:
    """Eq. 8: ``sw`` filtered by the phase-averaging filter of factor ``F`` (``∞``: none)."""
    if math.isinf(f):
        return _sw(t, alpha + 2)
    return np.asarray(
        f**2 * (2.0 * _sw(t, alpha) - _sw(t - 1.0 / f, alpha) - _sw(t + 1.0 / f, alpha))
    )


def _sz(t: FloatArray, f: float, alpha: int, d: int) -> FloatArray:
    """Eq. 9: the ``2d``-th central difference (step 1) of ``sx``."""
    out = np.zeros_like(t)
    for k in range(-d, d + 1):
        out += (-1.0) ** k * math.comb(2 * d, d + k) * _sx(t + k, f, alpha)
    return out


def _basic_sum(j_terms: float, big_m: float, s: float, f: float, alpha: int, d: int) -> float:
    """Eq. 10: ``sz²(0) + 2 Σ_{j=1}^{J−1} (1 − j/M) sz²(j/S) + (1 − J/M) sz²(J/S)``."""
    jj = int(j_terms)
    sz0 = float(_sz(np.zeros(1), f, alpha, d)[0])
    total = sz0**2
    total += (1.0 - jj / big_m) * float(_sz(np.array([jj / s]), f, alpha, d)[0]) ** 2
    if jj > 1:
        j = np.arange(1, jj, dtype=np.float64)
        total += float(np.sum(2.0 * (1.0 - j / big_m) * _sz(j / s, f, alpha, d) ** 2))
    return total


_TABLE1 = {  # modified variances, large r: (a0, a1) by (alpha, d)
    (2, 1): (2 / 3, 1 / 3), (2, 2): (7 / 9, 1 / 2), (2, 3): (22 / 25, 2 / 3),
    (1, 1): (0.840, 0.345), (1, 2): (0.997, 0.616), (1, 3): (1.141, 0.843),
    (0, 1): (1.079, 0.368), (0, 2): (1.033, 0.607), (0, 3): (1.184, 0.848),
    (-1, 2): (1.048, 0.534), (-1, 3): (1.180, 0.816),
    (-2, 2): (1.302, 0.535), (-2, 3): (1.175, 0.777),
    (-3, 3): (1.194, 0.703), (-4, 3): (1.489, 0.702),
}  # fmt: skip
_TABLE2 = {  # unmodified variances, large r
    (2, 1): (3 / 2, 1 / 2), (2, 2): (35 / 18, 1.0), (2, 3): (231 / 100, 3 / 2),
    (1, 1): (78.6, 25.2), (1, 2): (790.0, 410.0), (1, 3): (9950.0, 6520.0),
    (0, 1): (2 / 3, 1 / 6), (0, 2): (2 / 3, 1 / 3), (0, 3): (7 / 9, 1 / 2),
    (-1, 2): (0.852, 0.375), (-1, 3): (0.997, 0.617),
    (-2, 2): (1.079, 0.368), (-2, 3): (1.033, 0.607),
    (-3, 3): (1.053, 0.553), (-4, 3): (1.302, 0.535),
}  # fmt: skip
_TABLE3 = {1: (6.0, 4.0), 2: (15.23, 12.0), 3: (47.8, 40.0)}  # alpha = 1, unmodified


def edf_greenhall(
    alpha: int,
    d: int,
    m: int,
    n_phase: int,
    *,
    overlapping: bool = True,
    modified: bool = False,
    sampled_phase: bool = False,
) -> float:
    """Equivalent degrees of freedom of a finite-difference variance (Greenhall & Riley 2003).

    Parameters
    ----------
    alpha
        Noise exponent ``S_y ∝ f^α``, integer in ``[-4, 2]`` with ``α + 2d > 1``.
    d
        Order of the phase difference: 1 first-difference, 2 Allan, 3 Hadamard variance.
    m
        Averaging factor (``τ = m τ0``).
    n_phase
        Number of phase points (``n + 1`` for ``n`` rate samples).
    overlapping
        Fully overlapped estimator (stride ``τ0``) rather than stride ``τ``.
    modified
        Modified variance (``mod σ²``: filter factor 1) rather than the plain one.
    sampled_phase
        For the unmodified variances and FM noise (α <= 0), model the phase as point samples
        (filter factor ``F = ∞``) at every ``m``, not only where Greenhall switches to it
        (``m (d + 1) > 100``). Exact for rate samples that are interval means (phase = their
        cumulative sum), e.g. white FM at ``m = 1``: ``2 (N − 2) / 3`` (the paper's
        ``F = m`` gives 17 % more). ``False`` follows the paper (and allantools) exactly.

    Returns
    -------
    float
        The EDF, such that ``edf · σ̂²/σ² ~ χ²_edf`` approximately.

    Raises
    ------
    ValueError
        Unsupported ``alpha``/``d`` or too few data for ``m``.
    """
    alpha = int(alpha)
    d = int(d)
    m = int(m)
    if d not in (1, 2, 3):
        raise ValueError(f"d must be 1, 2 or 3, got {d}")
    if not (-4 <= alpha <= 2) or alpha + 2 * d <= 1:
        raise ValueError(f"alpha = {alpha} is not allowed with d = {d} (need alpha + 2d > 1)")
    f = 1.0 if modified else float(m)
    s = float(m) if overlapping else 1.0
    length = m / f + m * d  # span of the filter on the phase samples
    big_m = 1.0 + math.floor(s * (n_phase - length) / m)
    if big_m < 1.0:
        raise ValueError(f"m = {m} needs more than {n_phase} phase points")
    span = _Span(j_terms=min(big_m, (d + 1) * s), big_m=big_m, s=s, r=big_m / s)
    if modified:
        return 1.0 / _inv_modified(alpha, d, span)
    if alpha <= 0:
        return 1.0 / _inv_fm(alpha, d, m, span, sampled_phase=sampled_phase)
    if alpha == 1:
        return 1.0 / _inv_flicker_pm(d, m, span)
    return 1.0 / _inv_white_pm(d, m, span)


class _Span(NamedTuple):
    """Sizes of Greenhall's sum: ``J`` terms, ``M`` differences, stride ``S``, ``r = M/S``."""

    j_terms: float
    big_m: float
    s: float
    r: float


def _inv_exact(j_terms: float, big_m: float, s: float, f: float, alpha: int, d: int) -> float:
    """``1/edf`` by the basic sum (eq. 10) over ``sz²(0) M`` (eq. 13)."""
    return _basic_sum(j_terms, big_m, s, f, alpha, d) / (
        float(_sz(np.zeros(1), f, alpha, d)[0]) ** 2 * big_m
    )


def _inv_modified(alpha: int, d: int, span: _Span) -> float:
    """``1/edf``, case 1: modified variances (filter factor ``F = 1``; Table 1 at large r)."""
    if span.j_terms <= _J_MAX:
        return _inv_exact(span.j_terms, span.big_m, span.s, 1.0, alpha, d)
    if span.r > d + 1:
        a0, a1 = _TABLE1[(alpha, d)]
        return (a0 - a1 / span.r) / span.r
    return _inv_exact(_J_MAX, _J_MAX, _J_MAX / span.r, 1.0, alpha, d)


def _inv_fm(alpha: int, d: int, m: int, span: _Span, *, sampled_phase: bool) -> float:
    """``1/edf``, case 2: unmodified variances, FM noise α <= 0 (Table 2 at large r)."""
    if span.j_terms <= _J_MAX:
        fp = float(m) if (m * (d + 1) <= _J_MAX and not sampled_phase) else math.inf
        return _inv_exact(span.j_terms, span.big_m, span.s, fp, alpha, d)
    if span.r > d + 1:
        a0, a1 = _TABLE2[(alpha, d)]
        return (a0 - a1 / span.r) / span.r
    return _inv_exact(_J_MAX, _J_MAX, _J_MAX / span.r, math.inf, alpha, d)


def _inv_flicker_pm(d: int, m: int, span: _Span) -> float:
    """``1/edf``, case 3: unmodified variances, flicker PM α = 1 (Tables 2 and 3)."""
    if span.j_terms <= _J_MAX:
        return _inv_exact(span.j_terms, span.big_m, span.s, float(m), 1, d)
    b0, b1 = _TABLE3[d]
    if span.r > d + 1:
        a0, a1 = _TABLE2[(1, d)]
        return (a0 - a1 / span.r) / ((b0 + b1 * math.log(m)) ** 2 * span.r)
    mp = _J_MAX / span.r
    return _basic_sum(_J_MAX, _J_MAX, mp, mp, 1, d) / ((b0 + b1 * math.log(m)) ** 2 * _J_MAX)


def _inv_white_pm(d: int, m: int, span: _Span) -> float:
    """``1/edf``, case 4: unmodified variances, white PM α = 2 (closed form at large r)."""
    if math.ceil(span.r) <= d:  # few terms: the exact sum (eq. 13) is well conditioned
        return _inv_exact(span.j_terms, span.big_m, span.s, float(m), 2, d)
    a0 = math.comb(4 * d, 2 * d) / math.comb(2 * d, d) ** 2
    a1 = d / 2.0
    return (a0 - a1 / span.r) / span.big_m


def edf_oadev(alpha: npt.ArrayLike, m: npt.ArrayLike, n_samples: int) -> FloatArray:
    """Greenhall EDF of the overlapping Allan variance for ``n_samples`` rate samples.

    The phase is modelled as point samples (``sampled_phase=True`` of :func:`edf_greenhall`),
    as it is for rate samples that are interval means.

    Parameters
    ----------
    alpha
        Integer noise exponent(s) in ``[-2, 2]``.
    m
        Averaging factor(s), broadcast against ``alpha``.
    n_samples
        Number of rate samples (the phase has one point more).

    Returns
    -------
    numpy.ndarray
    """
    a, mm = np.broadcast_arrays(np.asarray(alpha), np.asarray(m))
    out = np.array(
        [
            edf_greenhall(
                int(ai), 2, int(mi), int(n_samples) + 1, overlapping=True, sampled_phase=True
            )
            for ai, mi in zip(a.ravel(), mm.ravel(), strict=True)
        ],
        dtype=np.float64,
    )
    return out.reshape(a.shape)


def edf_sp1065(alpha: int, m: int, n_phase: int) -> float:
    """Approximate EDF of the overlapping Allan variance (NIST SP1065 Table 5, Howe et al.).

    Parameters
    ----------
    alpha
        Noise exponent in ``{2, 1, 0, −1, −2}``.
    m
        Averaging factor.
    n_phase
        Number of phase points ``N``.

    Returns
    -------
    float
    """
    n = float(n_phase)
    mf = float(m)
    if alpha == 2:
        return (n + 1.0) * (n - 2.0 * mf) / (2.0 * (n - mf))
    if alpha == 1:
        return math.exp(
            math.sqrt(
                math.log((n - 1.0) / (2.0 * mf)) * math.log((2.0 * mf + 1.0) * (n - 1.0) / 4.0)
            )
        )
    if alpha == 0:
        return (3.0 * (n - 1.0) / (2.0 * mf) - 2.0 * (n - 2.0) / n) * (
            4.0 * mf**2 / (4.0 * mf**2 + 5.0)
        )
    if alpha == -1:
        if m == 1:
            return 2.0 * (n - 2.0) / (2.3 * n - 4.9)
        return 5.0 * n**2 / (4.0 * mf * (n + 3.0 * mf))
    if alpha == -2:
        return (
            (n - 2.0)
            / (mf * (n - 3.0) ** 2)
            * ((n - 1.0) ** 2 - 3.0 * mf * (n - 1.0) + 4.0 * mf**2)
        )
    raise ValueError(f"alpha must be in {{2, 1, 0, -1, -2}}, got {alpha!r}")


def edf_totdev(alpha: int, m: int, n_samples: int) -> float:
    """EDF of the total variance, ``b (T/τ) − c`` (NIST SP1065 Table 7; ``T/τ = n/m``).

    White, flicker and random-walk FM (α = 0, −1, −2) use the table; the phase-noise types
    fall back to the overlapping-ADEV EDF (a lower bound: totvar is at least as stable).
    """
    table = {0: (1.50, 0.0), -1: (1.17, 0.22), -2: (0.93, 0.36)}
    if alpha in table:
        b, c = table[alpha]
        return max(b * n_samples / m - c, 1.0)
    return edf_greenhall(alpha, 2, m, n_samples + 1, overlapping=True)


def confidence_interval(
    dev: npt.ArrayLike, edf: npt.ArrayLike, confidence: float = 0.683
) -> tuple[FloatArray, FloatArray]:
    """Two-sided chi-square interval of a deviation (NIST SP1065 eq. 45, equal tails).

    ``[σ sqrt(edf/χ²_{(1+p)/2}(edf)), σ sqrt(edf/χ²_{(1−p)/2}(edf))]``.

    Parameters
    ----------
    dev
        Estimated deviations.
    edf
        Equivalent degrees of freedom (> 0).
    confidence
        Probability ``p`` in ``(0, 1)`` that the interval covers the true deviation.

    Returns
    -------
    lower, upper : numpy.ndarray
    """
    from scipy import special  # on first use (scipy: ~0.4 s of a report's start-up)

    p = float(confidence)
    if not (0.0 < p < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    sig = np.asarray(dev, dtype=np.float64)
    nu = np.asarray(edf, dtype=np.float64)
    if np.any(~(nu > 0.0)):
        raise ValueError("edf must be > 0")
    # chi2 quantiles: chdtri(nu, y) is the x with P(chi2_nu > x) = y, i.e. ppf(1 - y); from
    # scipy.special, not scipy.stats (whose import costs ~1 s of every command's start-up)
    lo_q = special.chdtri(nu, 0.5 * (1.0 - p))
    hi_q = special.chdtri(nu, 0.5 * (1.0 + p))
    return np.asarray(sig * np.sqrt(nu / lo_q)), np.asarray(sig * np.sqrt(nu / hi_q))
