"""Least-squares and input helpers shared by the rate-table and thermal analyses.

Both analyses take one value per step (a rate-table step, a temperature plateau) with optional
standard errors and a pass direction, fit low-order polynomials by weighted least squares,
and compare the up and down passes (heating and cooling) at the points they share.

* :func:`as_1d`, :func:`as_sigma`, :func:`as_direction` — checked per-step inputs;
* :func:`polyfit` / :class:`PolyFit` — weighted polynomial least squares with its
  covariance (``cov = E · diag(σ0²/w) · Eᵀ`` for the estimator ``coef = E y``, ``w = 1/σ²``);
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
    ``estimator · diag(sigma0_sq / w) · estimatorᵀ`` with ``w = 1/σ²`` (or 1, unweighted).
    """

    coef: FloatArray
    cov: FloatArray
    residuals: FloatArray
    chi2: float
    dof: int
    sigma0_sq: float
    weights: FloatArray
    estimator: FloatArray

    def err(self, j: int) -> float:
        """1-sigma error of coefficient ``j`` (NaN if its variance is negative or NaN)."""
        v = float(self.cov[j, j])
        return math.sqrt(v) if v >= 0.0 else math.nan


def polyfit(
    x: FloatArray, y: FloatArray, deg: int, sigma: FloatArray | None, absolute_sigma: bool
) -> PolyFit:
    """Weighted LS polynomial (SVD on a scaled Vandermonde, output offset removed).

    With ``sigma`` and ``absolute_sigma`` the covariance uses the given errors as they are;
    otherwise it is scaled by ``chi2/dof`` (NaN when ``dof = 0``).
    """
    n = x.size
    w = np.ones(n) if sigma is None else 1.0 / sigma**2
    sw = np.sqrt(w)
    xs = float(np.max(np.abs(x))) or 1.0
    a = np.vander(x / xs, deg + 1, increasing=True)
    y0 = float(np.sum(w * y) / np.sum(w))
    m = np.linalg.pinv(a * sw[:, None]) * sw[None, :]
    c = m @ (y - y0)
    c[0] += y0
    resid = np.asarray(y - a @ c, dtype=float)
    chi2 = float(np.sum(w * resid**2))
    dof = n - (deg + 1)
    if sigma is not None and absolute_sigma:
        s0 = 1.0
    elif dof > 0:
        s0 = chi2 / dof
    else:
        s0 = math.nan
    scale = xs ** -np.arange(deg + 1, dtype=float)
    m = m * scale[:, None]
    coef = np.asarray(c * scale, dtype=float)
    cov = np.asarray(s0 * (m / w[None, :]) @ m.T, dtype=float)
    return PolyFit(coef, cov, resid, chi2, dof, s0, w, np.asarray(m, dtype=float))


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
