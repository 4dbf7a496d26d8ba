"""Temperature analysis of a resonance: TCF, curvature, Q(T) and heating/cooling hysteresis.

The input is one value per temperature plateau (thesis 5.4: 22 °C to 110 °C, 25 min dwell):
the plateau temperature, the resonance frequency and optionally Q, with optional standard
errors. Conventions:

reference temperature
    ``T_ref`` defaults to the lowest temperature of the data: the thesis's first plateau and
    the 22 °C reference of Table 6.4 and of the catalog (``ThermalSpec.reference_temp_c``).
    Pass ``reference_temp_c=25.0`` for a room-temperature reference; any finite value is
    allowed (outside the data the fits extrapolate).
TCF (linear)
    Weighted least-squares line ``f = f_ref + a·(T − T_ref)``; ``TCF = a / f_ref`` in ppm/°C,
    ``f_ref`` being the line's value at ``T_ref``. This is the mean coefficient over the range
    (analysis.md, "Gyroscope test definitions": LS fit over the plateaus) and equals the
    catalog's ``ThermalSpec.tcf_ppm_per_c`` for Table 6.4 (−1.62 and −7.14 ppm/°C).
chord TCF
    ``(f(T_max) − f(T_min)) / (f_ref·(T_max − T_min))`` from the plateau means at the two
    extreme temperatures: the "about −1.55 ppm/°C" and "about −6.6 ppm/°C" of the thesis notes
    for Table 6.4, which are end-point values, not least-squares slopes.
quadratic
    ``f = f_ref·[1 + α·(T − T_ref) + β·(T − T_ref)²]``: ``tcf_quad_ppm_per_c`` is α (the
    tangent at ``T_ref``) and ``quad_coeff_ppb_per_c2`` is β in ppb/°C² (1e-9 per °C²), both
    relative to the quadratic's own value at ``T_ref``.
Q temperature coefficient
    Least-squares line ``Q = Q_ref + b·(T − T_ref)``; ``tcq_pct_per_c = 100·b/Q_ref`` (%/°C,
    Q changes by percents over the range) and ``q_slope_per_c = b`` (1/°C).
hysteresis
    With ``direction`` (+1 heating, −1 cooling) of both signs: at each temperature present
    in both passes (within ``temp_tol_c``), ``Δ = mean(f_heating) − mean(f_cooling)``;
    ``hysteresis_hz = max|Δ|`` and ``hysteresis_ppm = max|Δ|/f_ref`` × 1e6 (also for Q).

Uncertainties are 1 sigma. With given errors the fits are weighted by ``1/σ²`` and, by
default (``absolute_sigma=True``), the errors are taken as they are while the model fits them;
when it does not (``linear_lack_of_fit``: the plateaus scatter about the line far more than
their errors, e.g. a curved f(T)), a common excess scatter ``linear_excess_sigma_hz`` is added
to every plateau's error (:class:`~labgyro.analysis.PolyFit`): the slope is then weighted by
the real scatter (per-plateau errors that vary with the averaging time no longer pull it) and
its error grows by about ``√(χ²/dof)``. Without errors, the covariances are scaled by
``chi2/dof`` of the fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from labgyro.analysis._fitting import (
    FloatArray,
    IntArray,
    as_1d,
    as_direction,
    as_sigma,
    clusters,
    json_num,
    json_num_list,
    pass_differences,
    polyfit,
    ratio_err,
)

__all__ = ["ThermalResult", "analyze_thermal"]


_MIN_POINTS = 3


@dataclass(frozen=True)
class ThermalResult:
    """Temperature coefficients of f0 (and Q) with 1-sigma errors (see the module docstring).

    Attributes
    ----------
    temp_c : tuple of float
        Plateau temperatures (°C), input order.
    direction : tuple of int or None
        +1 heating / −1 cooling per point.
    reference_temp_c : float
        ``T_ref`` (default the lowest temperature).
    f_ref_hz, f_ref_err_hz : float
        Linear fit's frequency at ``T_ref``.
    slope_hz_per_c, slope_err_hz_per_c : float
        ``df/dT`` of the linear fit.
    tcf_ppm_per_c, tcf_err_ppm_per_c : float
        Linear TCF ``(df/dT)/f_ref`` in ppm/°C.
    tcf_chord_ppm_per_c, tcf_chord_err_ppm_per_c : float or None
        End-point TCF between the lowest and highest plateau (None if the whole span lies
        within ``temp_tol_c``; the error only with ``f0_err_hz``).
    linear_residuals_hz, linear_chi2, linear_dof
        Residuals of the linear fit (Hz, input order), ``Σ r²/σ²`` (``Σ r²`` unweighted), dof.
    linear_lack_of_fit, linear_excess_sigma_hz
        The line does not fit the plateaus within their errors, and the excess scatter (Hz)
        added to each plateau's error (module docstring; 0 when they fit).
    tcf_quad_ppm_per_c, tcf_quad_err_ppm_per_c : float or None
        α of the quadratic fit (tangent TCF at ``T_ref``), ppm/°C.
    quad_coeff_ppb_per_c2, quad_coeff_err_ppb_per_c2 : float or None
        β of the quadratic fit, ppb/°C².
    quadratic_residuals_hz, quadratic_chi2, quadratic_dof
        Same for the quadratic (None with fewer than 3 distinct temperatures).
    q_ref, q_ref_err, q_slope_per_c, q_slope_err_per_c : float or None
        Linear fit of Q(T): value at ``T_ref`` and ``dQ/dT`` (1/°C).
    tcq_pct_per_c, tcq_err_pct_per_c : float or None
        ``(dQ/dT)/Q_ref`` in %/°C.
    q_residuals : tuple of float or None
        Residuals of the Q line.
    hysteresis_hz, hysteresis_ppm : float or None
        ``max|f_heating − f_cooling|`` at common temperatures, Hz and ppm of ``f_ref``.
    hysteresis_temps_c, hysteresis_diffs_hz : tuple of float
        The common temperatures and ``mean(f_heating) − mean(f_cooling)`` at each.
    q_hysteresis : float or None
        ``max|Q_heating − Q_cooling|`` at common temperatures.
    weighted, q_weighted : bool
        Whether ``f0_err_hz`` / ``q_err`` weighted the fits.
    """

    temp_c: tuple[float, ...]
    direction: tuple[int, ...] | None
    reference_temp_c: float
    f_ref_hz: float
    f_ref_err_hz: float
    slope_hz_per_c: float
    slope_err_hz_per_c: float
    tcf_ppm_per_c: float
    tcf_err_ppm_per_c: float
    tcf_chord_ppm_per_c: float | None
    tcf_chord_err_ppm_per_c: float | None
    linear_residuals_hz: tuple[float, ...]
    linear_chi2: float
    linear_dof: int
    linear_lack_of_fit: bool
    linear_excess_sigma_hz: float
    tcf_quad_ppm_per_c: float | None
    tcf_quad_err_ppm_per_c: float | None
    quad_coeff_ppb_per_c2: float | None
    quad_coeff_err_ppb_per_c2: float | None
    quadratic_residuals_hz: tuple[float, ...] | None
    quadratic_chi2: float | None
    quadratic_dof: int | None
    q_ref: float | None
    q_ref_err: float | None
    q_slope_per_c: float | None
    q_slope_err_per_c: float | None
    tcq_pct_per_c: float | None
    tcq_err_pct_per_c: float | None
    q_residuals: tuple[float, ...] | None
    hysteresis_hz: float | None
    hysteresis_ppm: float | None
    hysteresis_temps_c: tuple[float, ...]
    hysteresis_diffs_hz: tuple[float, ...]
    q_hysteresis: float | None
    weighted: bool
    q_weighted: bool

    @property
    def tcf_ppm_per_k(self) -> float:
        """Alias of :attr:`tcf_ppm_per_c` (a coefficient per °C is per K)."""
        return self.tcf_ppm_per_c

    def f_linear_hz(self, temp_c: npt.ArrayLike) -> FloatArray:
        """The linear fit ``f_ref + slope·(T − T_ref)`` at ``temp_c`` (Hz)."""
        t = np.asarray(temp_c, dtype=float)
        return np.asarray(
            self.f_ref_hz + self.slope_hz_per_c * (t - self.reference_temp_c), dtype=float
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every field plus ``conventions`` (NaN becomes ``None``).

        Keys include ``tcf_ppm_per_c`` and ``tcf_err_ppm_per_c`` (linear LS fit, relative to
        the fit at ``reference_temp_c``), ``tcf_chord_ppm_per_c`` (end points),
        ``tcf_quad_ppm_per_c`` and ``quad_coeff_ppb_per_c2`` (quadratic, with ``_err``),
        ``tcq_pct_per_c`` (+ ``tcq_err_pct_per_c``), ``hysteresis_hz``, ``hysteresis_ppm``
        and the residual vectors.
        """
        out: dict[str, Any] = {}
        for key, val in self.__dict__.items():
            if isinstance(val, tuple):
                out[key] = list(val) if key == "direction" else json_num_list(val)
            elif isinstance(val, bool | int | str) or val is None:
                out[key] = val
            else:
                out[key] = json_num(val)
        out["n_points"] = len(self.temp_c)
        out["temp_range_c"] = [min(self.temp_c), max(self.temp_c)]
        out["conventions"] = {
            "reference_temp_c": "default the lowest temperature (Table 6.4: 22 degC)",
            "tcf_ppm_per_c": "LS slope / f_lin(T_ref) * 1e6",
            "tcf_chord_ppm_per_c": "(f(Tmax) - f(Tmin)) / (f_ref (Tmax - Tmin)) * 1e6",
            "tcf_quad_ppm_per_c": "alpha of f_ref (1 + alpha u + beta u^2), u = T - T_ref",
            "quad_coeff_ppb_per_c2": "beta * 1e9",
            "tcq_pct_per_c": "LS slope of Q / Q_lin(T_ref) * 100",
            "hysteresis": "max|mean(heating) - mean(cooling)| at equal temperature",
        }
        return out


def analyze_thermal(
    temp_c: npt.ArrayLike,
    f0_hz: npt.ArrayLike,
    q: npt.ArrayLike | None = None,
    *,
    f0_err_hz: npt.ArrayLike | None = None,
    q_err: npt.ArrayLike | None = None,
    direction: npt.ArrayLike | None = None,
    reference_temp_c: float | None = None,
    absolute_sigma: bool = True,
    temp_tol_c: float = 0.5,
) -> ThermalResult:
    """Temperature coefficients of frequency and Q from plateau data.

    Parameters
    ----------
    temp_c
        Plateau temperatures (°C), any order, heating and cooling passes together.
    f0_hz
        Resonance frequency per plateau (Hz).
    q
        Quality factor per plateau (optional).
    f0_err_hz, q_err
        1-sigma errors of ``f0_hz`` and ``q``; they weight the fits.
    direction
        +1 (heating pass) / −1 (cooling pass) per point; enables the hysteresis.
    reference_temp_c
        ``T_ref`` of the coefficients (default: the lowest temperature, the thesis's 22 °C).
    absolute_sigma
        With errors given, use them as they are (default); otherwise scale by ``chi2/dof``.
    temp_tol_c
        Plateaus within this of each other count as the same temperature (hysteresis and
        the chord's end plateaus).

    Returns
    -------
    ThermalResult
        See the module docstring for the conventions.

    Raises
    ------
    ValueError
        Fewer than 3 points, mismatched lengths, non-finite values, errors ≤ 0, ``f0 ≤ 0``
        or ``Q ≤ 0``, zero temperature span, ``q_err`` without ``q``, bad direction.
    """
    data = _plateaus(temp_c, f0_hz, q, f0_err_hz, q_err, direction, temp_tol_c)
    t, f, qq, sig_f, sig_q, dirn = data
    t_ref = float(np.min(t)) if reference_temp_c is None else float(reference_temp_c)
    if not math.isfinite(t_ref):
        raise ValueError(f"reference_temp_c must be finite, got {reference_temp_c!r}")
    u = t - t_ref
    lin = polyfit(u, f, 1, sig_f, absolute_sigma)
    c0, c1 = float(lin.coef[0]), float(lin.coef[1])
    chord = _chord_tcf(t, f, sig_f, c0, temp_tol_c)
    quad = _quadratic_tcf(t, u, f, sig_f, absolute_sigma)
    qt = _q_coefficients(u, qq, sig_q, absolute_sigma)
    hyst = _hysteresis(data, c0, temp_tol_c)
    return ThermalResult(
        temp_c=tuple(float(v) for v in t),
        direction=None if dirn is None else tuple(int(v) for v in dirn),
        reference_temp_c=t_ref,
        f_ref_hz=c0,
        f_ref_err_hz=lin.err(0),
        slope_hz_per_c=c1,
        slope_err_hz_per_c=lin.err(1),
        tcf_ppm_per_c=c1 / c0 * 1e6,
        tcf_err_ppm_per_c=1e6 * ratio_err(c1, c0, lin.cov[1, 1], lin.cov[0, 0], lin.cov[0, 1]),
        tcf_chord_ppm_per_c=chord[0],
        tcf_chord_err_ppm_per_c=chord[1],
        linear_residuals_hz=tuple(float(v) for v in lin.residuals),
        linear_chi2=lin.chi2,
        linear_dof=lin.dof,
        linear_lack_of_fit=lin.lack_of_fit,
        linear_excess_sigma_hz=max(lin.excess_sigma, 0.0),
        tcf_quad_ppm_per_c=quad.tcf_ppm_per_c,
        tcf_quad_err_ppm_per_c=quad.tcf_err_ppm_per_c,
        quad_coeff_ppb_per_c2=quad.beta_ppb_per_c2,
        quad_coeff_err_ppb_per_c2=quad.beta_err_ppb_per_c2,
        quadratic_residuals_hz=quad.residuals_hz,
        quadratic_chi2=quad.chi2,
        quadratic_dof=quad.dof,
        q_ref=qt.q_ref,
        q_ref_err=qt.q_ref_err,
        q_slope_per_c=qt.slope_per_c,
        q_slope_err_per_c=qt.slope_err_per_c,
        tcq_pct_per_c=qt.tcq_pct_per_c,
        tcq_err_pct_per_c=qt.tcq_err_pct_per_c,
        q_residuals=qt.residuals,
        hysteresis_hz=hyst.hz,
        hysteresis_ppm=hyst.ppm,
        hysteresis_temps_c=hyst.temps_c,
        hysteresis_diffs_hz=hyst.diffs_hz,
        q_hysteresis=hyst.q,
        weighted=sig_f is not None,
        q_weighted=sig_q is not None,
    )


class _Plateaus(NamedTuple):
    """Checked plateau data: temperature, f0, Q, their errors and the pass direction."""

    temp_c: FloatArray
    f0_hz: FloatArray
    q: FloatArray | None
    f0_err_hz: FloatArray | None
    q_err: FloatArray | None
    direction: IntArray | None


def _plateaus(
    temp_c: npt.ArrayLike,
    f0_hz: npt.ArrayLike,
    q: npt.ArrayLike | None,
    f0_err_hz: npt.ArrayLike | None,
    q_err: npt.ArrayLike | None,
    direction: npt.ArrayLike | None,
    temp_tol_c: float,
) -> _Plateaus:
    """Check the inputs of :func:`analyze_thermal` (its Raises section lists the checks)."""
    t = as_1d("temp_c", temp_c)
    n = t.size
    if n < _MIN_POINTS:
        raise ValueError(f"a thermal analysis needs >= {_MIN_POINTS} points, got {n}")
    f = as_1d("f0_hz", f0_hz, n)
    if np.any(f <= 0.0):
        raise ValueError("f0_hz must be > 0")
    qq = None if q is None else as_1d("q", q, n)
    if qq is not None and np.any(qq <= 0.0):
        raise ValueError("q must be > 0")
    if qq is None and q_err is not None:
        raise ValueError("q_err was given without q")
    sig_f = as_sigma("f0_err_hz", f0_err_hz, n)
    sig_q = as_sigma("q_err", q_err, n)
    dirn = as_direction(direction, n)
    if float(np.ptp(t)) == 0.0:
        raise ValueError(f"zero temperature span: every point is at {t[0]:g} °C")
    if not (math.isfinite(temp_tol_c) and temp_tol_c >= 0.0):
        raise ValueError(f"temp_tol_c must be finite and >= 0, got {temp_tol_c!r}")
    return _Plateaus(t, f, qq, sig_f, sig_q, dirn)


def _chord_tcf(
    t: FloatArray, f: FloatArray, sig_f: FloatArray | None, c0: float, temp_tol_c: float
) -> tuple[float | None, float | None]:
    """Chord TCF between the extreme plateaus (ppm/°C) and its error (None without errors).

    Both are None when the whole span is within ``temp_tol_c`` (no two end plateaus).
    """
    labels = clusters(t, temp_tol_c)
    lo, hi = labels == labels.min(), labels == labels.max()
    t_lo, t_hi = float(np.mean(t[lo])), float(np.mean(t[hi]))
    if labels.max() == 0:
        return None, None
    f_lo, f_hi = float(np.mean(f[lo])), float(np.mean(f[hi]))
    chord = (f_hi - f_lo) / (c0 * (t_hi - t_lo)) * 1e6
    if sig_f is None:
        return chord, None
    var = float(np.sum(sig_f[lo] ** 2)) / lo.sum() ** 2 + float(np.sum(sig_f[hi] ** 2)) / (
        hi.sum() ** 2
    )
    return chord, math.sqrt(var) / (c0 * (t_hi - t_lo)) * 1e6


class _Quadratic(NamedTuple):
    """``f = f_ref (1 + α u + β u²)``: α in ppm/°C, β in ppb/°C², the fit's residuals."""

    tcf_ppm_per_c: float | None = None
    tcf_err_ppm_per_c: float | None = None
    beta_ppb_per_c2: float | None = None
    beta_err_ppb_per_c2: float | None = None
    residuals_hz: tuple[float, ...] | None = None
    chi2: float | None = None
    dof: int | None = None


def _quadratic_tcf(
    t: FloatArray, u: FloatArray, f: FloatArray, sig_f: FloatArray | None, absolute_sigma: bool
) -> _Quadratic:
    """Quadratic f(T) about ``T_ref`` (``u = T − T_ref``); all None below 3 temperatures."""
    if np.unique(t).size < 3:
        return _Quadratic()
    quad = polyfit(u, f, 2, sig_f, absolute_sigma)
    q0, q1, q2 = (float(v) for v in quad.coef)
    cv = quad.cov
    return _Quadratic(
        tcf_ppm_per_c=q1 / q0 * 1e6,
        tcf_err_ppm_per_c=1e6 * ratio_err(q1, q0, cv[1, 1], cv[0, 0], cv[0, 1]),
        beta_ppb_per_c2=q2 / q0 * 1e9,
        beta_err_ppb_per_c2=1e9 * ratio_err(q2, q0, cv[2, 2], cv[0, 0], cv[0, 2]),
        residuals_hz=tuple(float(v) for v in quad.residuals),
        chi2=quad.chi2,
        dof=quad.dof,
    )


class _QLine(NamedTuple):
    """``Q = Q_ref + b (T − T_ref)``: ``Q_ref``, ``b`` (1/°C), ``100 b / Q_ref`` (%/°C)."""

    q_ref: float | None = None
    q_ref_err: float | None = None
    slope_per_c: float | None = None
    slope_err_per_c: float | None = None
    tcq_pct_per_c: float | None = None
    tcq_err_pct_per_c: float | None = None
    residuals: tuple[float, ...] | None = None


def _q_coefficients(
    u: FloatArray, qq: FloatArray | None, sig_q: FloatArray | None, absolute_sigma: bool
) -> _QLine:
    """The least-squares line of Q(T); all None without Q."""
    if qq is None:
        return _QLine()
    qf = polyfit(u, qq, 1, sig_q, absolute_sigma)
    d0, d1 = float(qf.coef[0]), float(qf.coef[1])
    return _QLine(
        q_ref=d0,
        q_ref_err=qf.err(0),
        slope_per_c=d1,
        slope_err_per_c=qf.err(1),
        tcq_pct_per_c=100.0 * d1 / d0,
        tcq_err_pct_per_c=100.0 * ratio_err(d1, d0, qf.cov[1, 1], qf.cov[0, 0], qf.cov[0, 1]),
        residuals=tuple(float(v) for v in qf.residuals),
    )


class _Hysteresis(NamedTuple):
    """Heating − cooling at the shared temperatures: ``max|Δf|`` (Hz, ppm) and ``max|ΔQ|``."""

    hz: float | None = None
    ppm: float | None = None
    temps_c: tuple[float, ...] = ()
    diffs_hz: tuple[float, ...] = ()
    q: float | None = None


def _hysteresis(data: _Plateaus, c0: float, temp_tol_c: float) -> _Hysteresis:
    """Heating/cooling hysteresis of f0 (and Q); empty without both pass directions."""
    t, f, qq, _, _, dirn = data
    if dirn is None:
        return _Hysteresis()
    xs, ds = pass_differences(t, f, dirn, temp_tol_c)
    if not ds.size:
        return _Hysteresis()
    hyst_hz = float(np.max(np.abs(ds)))
    q_hyst = None
    if qq is not None:
        _, dq = pass_differences(t, qq, dirn, temp_tol_c)
        q_hyst = float(np.max(np.abs(dq)))
    return _Hysteresis(
        hz=hyst_hz,
        ppm=hyst_hz / c0 * 1e6,
        temps_c=tuple(float(v) for v in xs),
        diffs_hz=tuple(float(v) for v in ds),
        q=q_hyst,
    )
