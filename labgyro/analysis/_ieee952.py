"""The IEEE 952 noise terms of an Allan-deviation curve: fit and graphical read-offs.

IEEE Std 952 Annex C (and El-Sheimy, Hou & Niu, IEEE TIM 2008), in the units of the series
``y`` (°/s for a gyro) and seconds::

    σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π) B² + K² τ/3 + R² τ²/2

``Q`` quantization (°, slope −1), ``N`` angle random walk (°/√s, slope −1/2), ``B`` bias
instability (°/s, flat at ``σ_min = 0.664 B``, ``0.664 = sqrt(2 ln2 / π)``), ``K`` rate
random walk (°/s/√s, slope +1/2), ``R`` rate ramp (°/s², slope +1) (analysis.md, "Allan
deviation and noise terms"). ``N²`` is the **two-sided** PSD of the white rate noise, i.e.
``N = ASD₁/√2`` for a one-sided amplitude spectral density ``ASD₁``.

:func:`fit_noise_terms` fits the five variance coefficients by weighted non-negative least
squares (weights from the chi-square variance ``2σ⁴/edf`` of each point);
:func:`ieee952_readoffs` reads each term on the line of its slope where it dominates
(``Q`` at τ = √3, ``N`` at τ = 1 s, ``K`` at τ = 3 s, ``R = √2 σ(1 s)``) and ``B`` at the
minimum of the fitted curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from labgyro.analysis._deviations import FloatArray

__all__ = ["IEEE952_BI_FACTOR", "NoiseFit", "ReadOffs", "fit_noise_terms", "ieee952_readoffs"]

#: ``σ_min = 0.664 B`` on a flicker floor (IEEE 952): ``sqrt(2 ln2 / π)``.
IEEE952_BI_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

_TWO_LN2_OVER_PI = 2.0 * math.log(2.0) / math.pi

# term order everywhere: Q, N, B, K, R
_TERM_SLOPES = (-1.0, -0.5, 0.0, 0.5, 1.0)  # log-log slope of σ(τ)


def _basis(taus: FloatArray) -> FloatArray:
    """Columns of ``σ²(τ)`` per unit ``Q², N², B², K², R²``."""
    t = np.asarray(taus, dtype=np.float64)
    return np.column_stack(
        [3.0 / t**2, 1.0 / t, np.full(t.shape, _TWO_LN2_OVER_PI), t / 3.0, t**2 / 2.0]
    )


@dataclass(frozen=True)
class NoiseFit:
    """Weighted non-negative least-squares fit of the IEEE 952 variance model.

    Values in the units of the analysed series ``y`` (say °/s) and seconds: ``q`` (y·s, °),
    ``n`` (y·√s, °/√s), ``b`` (y, °/s), ``k`` (y/√s, °/s/√s), ``r`` (y/s, °/s²); ``*_err`` are
    1-sigma. A term fitted to 0 has as error the square root of its 1-sigma variance bound.
    """

    q: float
    q_err: float
    n: float
    n_err: float
    b: float
    b_err: float
    k: float
    k_err: float
    r: float
    r_err: float
    coef: FloatArray
    """Variance coefficients ``[Q², N², B², K², R²]``."""
    coef_cov: FloatArray
    """Their covariance (5×5; free terms only, scaled by the Birge ratio when > 1)."""
    chi2_red: float
    """Reduced chi-square of the weighted fit (ignores the correlation between τ points)."""
    n_points: int

    def model(self, taus: npt.ArrayLike) -> FloatArray:
        """Fitted Allan deviation at ``taus`` (s)."""
        t = np.atleast_1d(np.asarray(taus, dtype=np.float64))
        return np.asarray(np.sqrt(np.maximum(_basis(t) @ self.coef, 0.0)))

    def shares(self, taus: npt.ArrayLike) -> FloatArray:
        """Share of each term (columns Q, N, B, K, R) in the fitted variance at ``taus``."""
        t = np.atleast_1d(np.asarray(taus, dtype=np.float64))
        parts = _basis(t) * self.coef[None, :]
        tot = parts.sum(axis=1, keepdims=True)
        return np.asarray(np.divide(parts, tot, out=np.zeros_like(parts), where=tot > 0))


def fit_noise_terms(
    taus: npt.ArrayLike, dev: npt.ArrayLike, edf: npt.ArrayLike, *, iterations: int = 8
) -> NoiseFit:
    """Fit ``σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π)B² + K²τ/3 + R²τ²/2`` with ``Q², …, R² >= 0``.

    The variance estimates are weighted by ``edf / (2 σ⁴_model)`` (their chi-square variance
    ``2σ⁴/edf``), iterated from ``σ̂⁴`` (iteratively reweighted NNLS). The covariance is that
    of the weighted linear fit on the free (positive) terms, scaled up by the reduced
    chi-square when it exceeds 1; the correlation between overlapping estimates at different τ
    is ignored, so the errors are optimistic when τ points are dense (Monte Carlo, white + RW
    FM, octave τ: the pulls ``(K̂ − K)/σ_K`` have a standard deviation of 1.4, those of N 1.1;
    K is biased by −3 % when it dominates only the last decade of τ).

    Parameters
    ----------
    taus, dev, edf
        Averaging times (s), deviations and their EDFs (same length, >= 1 point).
    iterations
        Maximum reweighting passes.

    Returns
    -------
    NoiseFit
    """
    t, sig, nu = _usable_points(taus, dev, edf)
    a = _basis(t)
    v = sig**2
    coef, model = _reweighted_nnls(a, v, nu, iterations)
    cov, var, chi2_red = _covariance(a, v, nu, coef, model)
    vals = _terms_and_errors(coef, var)
    return NoiseFit(
        q=vals[0],
        q_err=vals[1],
        n=vals[2],
        n_err=vals[3],
        b=vals[4],
        b_err=vals[5],
        k=vals[6],
        k_err=vals[7],
        r=vals[8],
        r_err=vals[9],
        coef=coef,
        coef_cov=cov,
        chi2_red=chi2_red,
        n_points=int(t.size),
    )


def _usable_points(
    taus: npt.ArrayLike, dev: npt.ArrayLike, edf: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The points with ``τ > 0``, a finite ``σ > 0`` and ``edf > 0``; checks the shapes."""
    t = np.asarray(taus, dtype=np.float64)
    sig = np.asarray(dev, dtype=np.float64)
    nu = np.asarray(edf, dtype=np.float64)
    if not (t.shape == sig.shape == nu.shape and t.ndim == 1 and t.size >= 1):
        raise ValueError("taus, dev and edf must be 1-D arrays of equal, non-zero length")
    ok = (sig > 0.0) & np.isfinite(sig) & (nu > 0.0) & (t > 0.0)
    t, sig, nu = t[ok], sig[ok], nu[ok]
    if t.size == 0:
        raise ValueError("no usable point (dev > 0 and edf > 0) to fit")
    return t, sig, nu


def _weighted(
    a: FloatArray, nu: FloatArray, model: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Weights ``sqrt(edf/2) / σ²_model``, the weighted basis and its column norms (>0)."""
    w = np.sqrt(nu / 2.0) / model
    aw = a * w[:, None]
    col = np.linalg.norm(aw, axis=0)
    col[col == 0.0] = 1.0
    return w, aw, col


def _reweighted_nnls(
    a: FloatArray, v: FloatArray, nu: FloatArray, iterations: int
) -> tuple[FloatArray, FloatArray]:
    """Iteratively reweighted NNLS of ``a @ coef ≈ v``, weights from the model variance.

    Returns
    -------
    coef : numpy.ndarray
        The five variance coefficients (>= 0).
    model : numpy.ndarray
        The model variance at each point (floored at ``1e-12 max(v)``).
    """
    from scipy.optimize import nnls  # on first use (scipy: ~0.4 s of a report's start-up)

    model = v.copy()
    coef = np.zeros(5)
    for _ in range(max(1, int(iterations))):
        w, aw, col = _weighted(a, nu, model)
        cs, _ = nnls(aw / col, v * w)
        new = cs / col
        new_model = a @ new
        floor = 1e-12 * float(np.max(v))
        new_model = np.maximum(new_model, floor)
        done = np.allclose(new, coef, rtol=1e-9, atol=0.0)
        coef, model = new, new_model
        if done:
            break
    return coef, model


def _covariance(
    a: FloatArray, v: FloatArray, nu: FloatArray, coef: FloatArray, model: FloatArray
) -> tuple[FloatArray, FloatArray, float]:
    """Covariance of the free terms, the variance of every term, and the reduced χ².

    The covariance is that of the weighted linear fit on the free (positive) terms, scaled
    by the reduced chi-square when it exceeds 1; a term fitted to 0 gets the variance of the
    fit with every term free.
    """
    w, aw, col = _weighted(a, nu, model)
    h = aw / col
    resid = v * w - aw @ coef
    free = coef > 0.0
    dof = v.size - int(free.sum())
    chi2_red = float(resid @ resid) / dof if dof > 0 else math.nan
    scale = max(1.0, chi2_red) if math.isfinite(chi2_red) else 1.0
    cov = np.zeros((5, 5))
    if free.any():
        hf = h[:, free]
        cov_f = np.linalg.pinv(hf.T @ hf) * scale
        cov[np.ix_(free, free)] = cov_f / np.outer(col[free], col[free])
    full = np.linalg.pinv(h.T @ h) * scale / np.outer(col, col)
    var = np.where(free, np.diag(cov), np.diag(full))
    return cov, var, chi2_red


def _terms_and_errors(coef: FloatArray, var: FloatArray) -> list[float]:
    """``[Q, Q_err, N, N_err, …, R, R_err]`` from the variance coefficients and variances.

    A positive coefficient ``c`` gives ``sqrt(c)`` with the propagated error
    ``sd / (2 sqrt(c))``; a zero one gives 0 with error ``sqrt(sd)`` (its 1-sigma bound).
    """
    vals: list[float] = []
    for c, vc in zip(coef, var, strict=True):
        sd = math.sqrt(max(float(vc), 0.0))
        if c > 0.0:
            x = math.sqrt(float(c))
            vals += [x, sd / (2.0 * x)]
        else:
            vals += [0.0, math.sqrt(sd)]
    return vals


@dataclass(frozen=True)
class ReadOffs:
    """IEEE 952 graphical read-offs (units of ``y`` and seconds, as in :class:`NoiseFit`).

    Each power-law term is read on the line of its slope (−1, −1/2, +1/2, +1) laid through the
    curve where that term makes >= 80 % of the fitted variance (else the single τ where it is
    largest, if >= 50 %; else NaN): ``Q`` at τ = √3, ``N`` at τ = 1 s, ``K`` at τ = 3 s, and
    ``R = √2 σ(1 s)``. ``B = σ_min / 0.664`` with ``σ_min`` the minimum of the curve, taken
    on the fitted curve (the measured curve smoothed by the five-term model, evaluated over
    the measured τ range): the minimum of the raw points would pick the lowest noise dip of a
    flat floor (−30 % typical at long τ). ``b_at_edge``: that minimum is at an end of the τ
    range, so ``B`` is only an upper bound. The raw minimum is ``adev_min`` at
    ``adev_min_tau_s``. Errors are 1-sigma, from the EDF of the best (for ``B``: the nearest)
    measured point.
    """

    q: float
    q_err: float
    n: float
    n_err: float
    b: float
    b_err: float
    b_tau_s: float
    b_at_edge: bool
    adev_min: float
    adev_min_tau_s: float
    k: float
    k_err: float
    r: float
    r_err: float


def ieee952_readoffs(
    taus: npt.ArrayLike, dev: npt.ArrayLike, edf: npt.ArrayLike, fit: NoiseFit
) -> ReadOffs:
    """IEEE 952 read-offs of an Allan-deviation curve (see :class:`ReadOffs`).

    Parameters
    ----------
    taus, dev, edf
        The curve and its EDFs.
    fit
        The :func:`fit_noise_terms` result, used only to find where each term dominates.

    Returns
    -------
    ReadOffs
    """
    t = np.asarray(taus, dtype=np.float64)
    sig = np.asarray(dev, dtype=np.float64)
    nu = np.asarray(edf, dtype=np.float64)
    lines = _line_readoffs(t, sig, nu, fit.shares(t))
    i_min = int(np.argmin(sig))
    grid = np.geomspace(float(t.min()), float(t.max()), 2001) if t.size > 1 else t.copy()
    model = fit.model(grid)
    g_min = int(np.argmin(model))
    tau_b = float(grid[g_min])
    b = float(model[g_min]) / IEEE952_BI_FACTOR
    near = int(np.argmin(np.abs(np.log(t / tau_b))))
    return ReadOffs(
        q=lines[0][0],
        q_err=lines[0][1],
        n=lines[1][0],
        n_err=lines[1][1],
        b=b,
        b_err=b / math.sqrt(2.0 * float(nu[near])),
        b_tau_s=tau_b,
        b_at_edge=bool(g_min in (0, grid.size - 1)),
        adev_min=float(sig[i_min]),
        adev_min_tau_s=float(t[i_min]),
        k=lines[3][0],
        k_err=lines[3][1],
        r=lines[4][0],
        r_err=lines[4][1],
    )


def _line_readoffs(
    t: FloatArray, sig: FloatArray, nu: FloatArray, share: FloatArray
) -> dict[int, tuple[float, float]]:
    """Q, N, K and R (term index 0, 1, 3, 4) read on the line of their slope, with errors.

    The line ``log σ = log c + slope log τ`` is laid (EDF-weighted) through the points where
    the term makes >= 80 % of the fitted variance (else the single point where it is largest,
    if >= 50 %; else NaN) and read at the term's τ (Q at √3 s, N at 1 s, K at 3 s, R at 1 s
    times √2; IEEE 952 Annex C).
    """
    # τ at which each line is read, and the factor turning σ there into the term
    where = {0: (math.sqrt(3.0), 1.0), 1: (1.0, 1.0), 3: (3.0, 1.0), 4: (1.0, math.sqrt(2.0))}
    out: dict[int, tuple[float, float]] = {}
    for j, (tau_read, factor) in where.items():
        sel = share[:, j] >= 0.8
        if not sel.any():
            best = int(np.argmax(share[:, j]))
            if share[best, j] < 0.5:
                out[j] = (math.nan, math.nan)
                continue
            sel = np.zeros(t.size, dtype=bool)
            sel[best] = True
        slope = _TERM_SLOPES[j]
        w = nu[sel]
        ell = float(np.sum(w * (np.log(sig[sel]) - slope * np.log(t[sel]))) / np.sum(w))
        val = factor * math.exp(ell) * tau_read**slope
        out[j] = (val, val / math.sqrt(2.0 * float(np.max(w))))
    return out
