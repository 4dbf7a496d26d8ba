"""Least-squares and input helpers shared by the rate-table and thermal analyses.

Both analyses take one value per step (a rate-table step, a temperature plateau) with optional
standard errors and a pass direction, fit low-order polynomials by weighted least squares,
and compare the up and down passes (heating and cooling) at the points they share.

* :func:`as_1d`, :func:`as_sigma`, :func:`as_direction` — checked per-step inputs;
* :func:`polyfit` / :class:`PolyFit` — weighted polynomial least squares with its
  covariance (``cov = E · diag(σ0²/w) · Eᵀ`` for the estimator ``coef = E y``, ``w = 1/σ²``),
  honest about a lack of fit (excess variance, :func:`lack_of_fit`);
* :func:`clusters`, :func:`pass_differences` — points grouped within a tolerance, and
  ``mean(y_up) − mean(y_down)`` at each group present in both passes (hysteresis);
* :func:`ratio_err` — first-order error of a ratio ``num/den`` with correlated terms;
* :func:`json_num`, :func:`json_num_list` — JSON-ready floats (NaN/inf → None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "FloatArray",
    "IntArray",
    "PolyFit",
    "as_1d",
    "as_direction",
    "as_sigma",
    "clusters",
    "json_num",
    "json_num_list",
    "lack_of_fit",
    "pass_differences",
    "polyfit",
    "ratio_err",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]


def json_num(x: float | None) -> float | None:
    """JSON-ready float: NaN/inf and ``None`` become ``None``."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def json_num_list(xs: tuple[float, ...] | None) -> list[float | None] | None:
    return None if xs is None else [json_num(x) for x in xs]


def as_1d(name: str, values: npt.ArrayLike, n: int | None = None) -> FloatArray:
    """One-dimensional finite float array of length ``n``, or a ValueError naming ``name``."""
    a = np.asarray(values, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional (one value per step), shape {a.shape}")
    if n is not None and a.size != n:
        raise ValueError(f"{name} has {a.size} values, expected {n} (one per step)")
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.isfinite(a))
        raise ValueError(
            f"{name} contains {bad.size} non-finite value(s) (NaN/inf) at index "
            f"{bad[:5].tolist()}; drop or repair those steps first"
        )
    return a


def as_sigma(name: str, values: npt.ArrayLike | None, n: int) -> FloatArray | None:
    """Per-point standard errors (finite, > 0) or ``None``."""
    if values is None:
        return None
    a = as_1d(name, values, n)
    if np.any(a <= 0.0):
        raise ValueError(f"{name} must be > 0 for every step (standard errors of the means)")
    return a


def as_direction(values: npt.ArrayLike | None, n: int) -> IntArray | None:
    """Pass direction per step: +1 (up / heating) or −1 (down / cooling), or ``None``."""
    if values is None:
        return None
    a = as_1d("direction", values, n)
    if not np.all((a == 1.0) | (a == -1.0)):
        raise ValueError("direction must be +1 (up pass) or -1 (down pass) for every step")
    return a.astype(np.int_)


@dataclass(frozen=True)
class PolyFit:
    """Weighted polynomial least squares ``y = Σ c_j x^j`` (increasing powers).

    ``estimator`` is the linear map ``coef = estimator @ y``; the covariance is
    ``estimator · diag(sigma0_sq / w) · estimatorᵀ`` with ``w = 1/σ_eff²`` (or 1, unweighted).

    With given errors that the model does not fit (:func:`lack_of_fit`: ``χ²`` of the given errors
    improbably large, the points scatter more than their errors say), a common excess variance
    ``excess_sigma²`` is added to every point's ``σ²`` until ``χ²/dof = 1`` (Paule–Mandel): the
    weights then reflect the real scatter (equal weights when the excess dominates, so a few points
    with small but unrepresentative errors no longer pull the fit) and the uncertainties grow by
    about ``√(χ²/dof)``. ``chi2``/``dof`` are those of the given errors (the lack of fit).
    """

    coef: FloatArray
    cov: FloatArray
    residuals: FloatArray
    chi2: float
    dof: int
    sigma0_sq: float
    weights: FloatArray
    estimator: FloatArray
    excess_sigma: float = 0.0

    def err(self, j: int) -> float:
        """1-sigma error of coefficient ``j`` (NaN if its variance is negative or NaN)."""
        v = float(self.cov[j, j])
        return math.sqrt(v) if v >= 0.0 else math.nan

    @property
    def chi2_reduced(self) -> float:
        """``χ²/dof`` (NaN when ``dof = 0``)."""
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def lack_of_fit(self) -> bool:
        """The residuals are not compatible with the errors: P(χ² ≥ observed) < 0.1 %
        (weighted fits only: an unweighted fit has no errors to compare with)."""
        return self.excess_sigma >= 0.0 and lack_of_fit(self.chi2, self.dof)


def lack_of_fit(chi2: float, dof: int, p_value: float = 1e-3) -> bool:
    """``χ²`` on ``dof`` degrees of freedom is improbably large (upper tail < ``p_value``)."""
    from scipy.special import chdtrc  # on first use (scipy: ~0.4 s of a report's start-up)

    if dof <= 0 or not math.isfinite(chi2):
        return False
    return bool(chdtrc(dof, chi2) < p_value)  # the chi2 survival function (scipy.special)


def _wls(
    x: FloatArray, y: FloatArray, deg: int, w: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, float, FloatArray]:
    """(coef, estimator, residuals, xs, vander) of the weighted LS polynomial."""
    sw = np.sqrt(w)
    xs = float(np.max(np.abs(x))) or 1.0
    a = np.vander(x / xs, deg + 1, increasing=True)
    y0 = float(np.sum(w * y) / np.sum(w))
    m = np.linalg.pinv(a * sw[:, None]) * sw[None, :]
    c = m @ (y - y0)
    c[0] += y0
    resid = np.asarray(y - a @ c, dtype=float)
    scale = xs ** -np.arange(deg + 1, dtype=float)
    return np.asarray(c * scale, dtype=float), np.asarray(m * scale[:, None]), resid, xs, a


def _excess_variance(x: FloatArray, y: FloatArray, deg: int, sigma: FloatArray) -> float:
    """τ² ≥ 0 with ``χ²(σ² + τ²) = dof`` (0 when the given errors already fit)."""
    from scipy.optimize import brentq  # on first use (scipy: ~0.4 s of a report's start-up)

    dof = x.size - (deg + 1)

    def excess_chi2(tau2: float) -> float:
        w = 1.0 / (sigma**2 + tau2)
        return float(np.sum(w * _wls(x, y, deg, w)[2] ** 2)) - dof

    if dof <= 0 or not lack_of_fit(excess_chi2(0.0) + dof, dof):
        return 0.0
    hi = float(np.var(y)) + float(np.max(sigma)) ** 2
    while excess_chi2(hi) > 0.0:
        hi *= 4.0
    return float(brentq(excess_chi2, 0.0, hi, xtol=1e-30, rtol=1e-10))


def polyfit(
    x: FloatArray, y: FloatArray, deg: int, sigma: FloatArray | None, absolute_sigma: bool
) -> PolyFit:
    """Weighted LS polynomial (SVD on a scaled Vandermonde, output offset removed).

    With ``sigma`` and ``absolute_sigma`` the covariance uses the given errors — widened by
    the excess variance of :class:`PolyFit` when the model does not fit them; otherwise it is
    scaled by ``chi2/dof`` (NaN when ``dof = 0``).
    """
    n = x.size
    dof = n - (deg + 1)
    w0 = np.ones(n) if sigma is None else 1.0 / sigma**2
    tau2 = 0.0
    if sigma is not None and absolute_sigma:
        tau2 = _excess_variance(x, y, deg, sigma)
    w = w0 if tau2 == 0.0 else 1.0 / (sigma**2 + tau2)  # type: ignore[operator]
    coef, m, resid, _xs, _a = _wls(x, y, deg, w)
    chi2 = float(np.sum(w0 * resid**2)) if tau2 == 0.0 else _given_chi2(x, y, deg, w0)
    if sigma is not None and absolute_sigma:
        s0 = 1.0
    elif dof > 0:
        s0 = float(np.sum(w * resid**2)) / dof
    else:
        s0 = math.nan
    cov = np.asarray(s0 * (m / w[None, :]) @ m.T, dtype=float)
    excess = math.sqrt(tau2) if sigma is not None else -1.0
    return PolyFit(coef, cov, resid, chi2, dof, s0, w, np.asarray(m, dtype=float), excess)


def _given_chi2(x: FloatArray, y: FloatArray, deg: int, w0: FloatArray) -> float:
    """χ² of the fit weighted by the given errors alone (the lack of fit they show)."""
    return float(np.sum(w0 * _wls(x, y, deg, w0)[2] ** 2))


def clusters(x: FloatArray, tol: float) -> IntArray:
    """Labels grouping sorted ``x`` into clusters no wider than ``tol`` (greedy)."""
    order = np.argsort(x, kind="stable")
    labels = np.empty(x.size, dtype=np.int_)
    lab = 0
    start = float(x[order[0]])
    for i in order:
        if float(x[i]) - start > tol:
            lab += 1
            start = float(x[i])
        labels[i] = lab
    return labels


def pass_differences(
    x: FloatArray, y: FloatArray, direction: IntArray, tol: float
) -> tuple[FloatArray, FloatArray]:
    """``mean(y_up) − mean(y_down)`` at each ``x`` (within ``tol``) present in both passes."""
    labels = clusters(x, tol)
    xs: list[float] = []
    ds: list[float] = []
    for lab in range(int(labels.max()) + 1):
        sel = labels == lab
        up = sel & (direction > 0)
        dn = sel & (direction < 0)
        if up.any() and dn.any():
            xs.append(float(np.mean(x[sel])))
            ds.append(float(np.mean(y[up]) - np.mean(y[dn])))
    return np.asarray(xs, dtype=float), np.asarray(ds, dtype=float)


def ratio_err(num: float, den: float, var_num: float, var_den: float, cov_nd: float) -> float:
    """1-sigma error of ``num/den`` by first-order propagation."""
    g_n = 1.0 / den
    g_d = -num / den**2
    v = g_n**2 * var_num + g_d**2 * var_den + 2.0 * g_n * g_d * cov_nd
    return math.sqrt(v) if v >= 0.0 else math.nan
