"""Rate-table analysis of an FM gyroscope: scale factor, nonlinearity, asymmetry, hysteresis.

The input is one value per rate-table step: the commanded rate ``Ω_i`` (°/s) and the mean
tracked frequency of each mode over the step's dwell (Hz), optionally with the standard error
of each mean. The definitions follow analysis.md, "Gyroscope test definitions" (IEEE Std 528 /
1431-2004 usage):

scale factor ``K`` and bias ``B``
    Slope and intercept of the least-squares line ``y = K·Ω + B`` through all steps (up and
    down passes together), weighted by ``1/σ_i²`` when standard errors are given. ``B`` is the
    line's output at zero rate (Hz); ``zero-rate output`` in the IEEE sense (a time average at
    zero rate) is the step mean at ``Ω = 0``.
nonlinearity
    Residuals ``r_i = y_i − (K·Ω_i + B)``, kept as a vector. ``nonlinearity_ppm_fs`` is
    ``max|r_i| / (|K|·Ω_FS)`` × 1e6, with the full-scale output ``|K|·Ω_FS`` and ``Ω_FS`` the
    largest ``|Ω_i|`` (one-sided full scale, not the ``2·K·Ω_FS`` span of a ±Ω_FS table);
    ``nonlinearity_pct_output`` is ``max |r_i| / |K·Ω_i|`` × 100 over the steps with
    ``|Ω_i| > min_rate_for_pct_dps`` (zero rate excluded).
asymmetry
    ``(K₊ − K₋) / K̄`` in ppm, ``K̄ = (K₊ + K₋)/2``, from separate least-squares lines through the
    steps with ``Ω ≥ 0`` and with ``Ω ≤ 0`` (zero-rate steps belong to both fits; their shared
    noise is carried into the uncertainty).
hysteresis
    At each rate present in both passes, ``Δ = mean(y_up) − mean(y_down)``; the result is
    ``max|Δ|`` in Hz and in % of the full-scale output ``|K|·Ω_FS``.

The FM readout (analysis.md, "FM readout"): each mode moves by ``k·Ω/360`` Hz (Ω in °/s, ``k``
the angular gain; 2.78 mHz per °/s and 4.17 Hz at 1500 °/s for ``k = 1``), and the split
``f_sense − f_drive`` of a die with mode mismatch ``Δf0`` is

.. math::

    |Δf(Ω)| = \\sqrt{Δf_0^2 + (k Ω / 180)^2},

quadratic near zero rate and linear only once ``k·Ω/180 ≫ Δf0``. :func:`analyze_rate_table`
analyses the signed split like a mode (a linear scale factor, ideally ``k/180``) and fits
this model to ``|split|`` by non-linear least squares for ``k`` and ``Δf0``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from labgyro.analysis._fitting import (
    FloatArray,
    IntArray,
    PolyFit,
    as_1d,
    as_direction,
    as_sigma,
    json_num,
    json_num_list,
    lack_of_fit,
    pass_differences,
    polyfit,
)

__all__ = [
    "RATE_CHANNELS",
    "LinearityResult",
    "RateTableResult",
    "SplitModelFit",
    "analyze_rate_table",
    "split_model",
]


#: Channel names of a :class:`RateTableResult`, in order.
RATE_CHANNELS: tuple[str, ...] = ("drive", "sense", "split")

_MIN_STEPS = 3


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinearityResult:
    """Straight-line analysis of one output channel (a mode frequency or the split) vs rate.

    Attributes
    ----------
    name : str
        ``"drive"``, ``"sense"`` or ``"split"`` (``f_sense − f_drive``, signed).
    scale_factor_hz_per_dps, scale_factor_err_hz_per_dps : float
        Least-squares slope ``K`` (Hz per °/s) and its 1-sigma error.
    bias_hz, bias_err_hz : float
        Intercept ``B`` of the line: output at zero rate (Hz).
    zero_rate_output_hz : float or None
        Mean output of the zero-rate steps (the IEEE time average at zero rate), if any.
    residuals_hz : tuple of float
        ``r_i = y_i − (K·Ω_i + B)`` per step, in input order.
    residual_rms_hz, chi2, dof, weighted
        RMS residual, ``Σ r²/σ²`` (``Σ r²`` unweighted), degrees of freedom, and whether
        per-step errors were used.
    full_scale_output_hz : float
        ``|K|·Ω_FS``.
    nonlinearity_hz, nonlinearity_ppm_fs, nonlinearity_pct_output : float
        ``max|r_i|`` (Hz), ``max|r_i|/(|K|·Ω_FS)`` in ppm, and ``max |r_i|/|K·Ω_i|`` in % over
        the steps with ``|Ω_i| > min_rate_for_pct_dps`` (None if there are none).
    nonlinearity_pct_output_per_step : tuple of float or None
        ``|r_i|/|K·Ω_i|`` in % per step (None where excluded).
    scale_factor_pos_hz_per_dps, scale_factor_neg_hz_per_dps : float or None
        ``K₊`` and ``K₋`` of separate lines through ``Ω ≥ 0`` and ``Ω ≤ 0``.
    asymmetry_ppm, asymmetry_err_ppm : float or None
        ``(K₊ − K₋)/K̄`` × 1e6 with ``K̄ = (K₊ + K₋)/2``; None unless each side has at least
        two distinct rates (zero counts on both sides) and both signs occur.
    hysteresis_hz, hysteresis_pct_fs : float or None
        ``max|y_up − y_down|`` over rates present in both passes, in Hz and in % of
        ``|K|·Ω_FS``; None without both pass directions.
    hysteresis_rates_dps, hysteresis_diffs_hz : tuple of float
        The common rates and ``mean(y_up) − mean(y_down)`` at each.
    shift_at_max_rate_hz, shift_at_max_rate_err_hz : float
        ``K·Ω_max`` with ``Ω_max = max|Ω_i|``: the line's output change from zero to the
        largest rate magnitude (signed like ``K``).
    lack_of_fit, excess_sigma_hz
        The line does not fit the steps within their errors (χ² improbably large; see
        :class:`~labgyro.analysis.PolyFit`), and the common excess scatter (Hz) added to every
        step's error for the weights and the uncertainties (0 when the errors fit).
    noise_nonlinearity_ppm_fs : float
        The nonlinearity the steps' own errors alone would give: ``σ_rms·sqrt(2 ln N)`` (the
        typical largest of ``N`` Gaussian residuals) in ppm of ``|K|·Ω_FS``; NaN without
        per-step errors. A nonlinearity well above it (with ``lack_of_fit``) is systematic.
    """

    name: str
    scale_factor_hz_per_dps: float
    scale_factor_err_hz_per_dps: float
    bias_hz: float
    bias_err_hz: float
    zero_rate_output_hz: float | None
    residuals_hz: tuple[float, ...]
    residual_rms_hz: float
    chi2: float
    dof: int
    weighted: bool
    full_scale_output_hz: float
    nonlinearity_hz: float
    nonlinearity_ppm_fs: float
    nonlinearity_pct_output: float | None
    nonlinearity_pct_output_per_step: tuple[float | None, ...]
    scale_factor_pos_hz_per_dps: float | None
    scale_factor_neg_hz_per_dps: float | None
    asymmetry_ppm: float | None
    asymmetry_err_ppm: float | None
    hysteresis_hz: float | None
    hysteresis_pct_fs: float | None
    hysteresis_rates_dps: tuple[float, ...]
    hysteresis_diffs_hz: tuple[float, ...]
    shift_at_max_rate_hz: float
    shift_at_max_rate_err_hz: float
    lack_of_fit: bool = False
    excess_sigma_hz: float = 0.0
    noise_nonlinearity_ppm_fs: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every field (NaN becomes ``None``, tuples become lists)."""
        out: dict[str, Any] = {}
        for key, val in self.__dict__.items():
            if isinstance(val, tuple):
                out[key] = [json_num(v) for v in val]
            elif isinstance(val, bool | str | int) or val is None:
                out[key] = val
            else:
                out[key] = json_num(val)
        return out


@dataclass(frozen=True)
class SplitModelFit:
    """Fit of ``|f_sense − f_drive| = sqrt(Δf0² + (k·Ω/180)²)`` (analysis.md, FM readout).

    Attributes
    ----------
    angular_gain, angular_gain_err : float
        ``k`` (dimensionless; 1 for identical mode shapes) and its 1-sigma error.
    mismatch_hz, mismatch_err_hz : float
        ``|Δf0|``, the split at zero rate (Hz), and its 1-sigma error. Both parameters enter
        squared, so their signs are not determined; they are reported ≥ 0.
    correlation : float
        Correlation coefficient of ``k`` and ``Δf0``.
    residuals_hz : tuple of float
        ``|split_i| − model(Ω_i)`` per step.
    chi2, dof, weighted
        ``Σ r²/σ²`` (``Σ r²`` unweighted), ``n − 2``, and whether split errors were used.
    split_at_max_rate_hz : float
        Model split at ``Ω_max = max|Ω_i|``.
    shift_at_max_rate_hz : float
        ``model(Ω_max) − Δf0``: the change of the split from rest to ``Ω_max`` (the thesis's
        "shift", 8.33 Hz for ``k = 1`` at 1500 °/s without mismatch).

    Notes
    -----
    Errors come from the Jacobian at the solution, ``cov = s0·(JᵀJ)⁻¹`` of the error-normalised
    residuals, with ``s0 = 1`` for given errors (``absolute_sigma``) unless the model does not fit
    them (``lack_of_fit``: χ² improbably large, upper tail < 0.1 %), when ``s0 = chi2/dof`` (errors
    × ``√(χ²/dof)``), and ``chi2/dof`` otherwise. They are NaN when the problem is singular (e.g.
    noise-free data with ``Δf0 = 0``, where the mismatch has no gradient), and unreliable when
    ``Δf0`` is comparable with the noise: rectifying ``|split|`` then biases the mismatch upwards.
    """

    angular_gain: float
    angular_gain_err: float
    mismatch_hz: float
    mismatch_err_hz: float
    correlation: float
    residuals_hz: tuple[float, ...]
    chi2: float
    dof: int
    weighted: bool
    max_rate_dps: float
    split_at_max_rate_hz: float
    shift_at_max_rate_hz: float
    lack_of_fit: bool = False
    errors_scaled_by: float = 1.0

    def model(self, rate_dps: npt.ArrayLike) -> FloatArray:
        """``sqrt(Δf0² + (k·Ω/180)²)`` at ``rate_dps`` (Hz)."""
        return split_model(rate_dps, self.angular_gain, self.mismatch_hz)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict of every field (NaN becomes ``None``)."""
        return {
            "angular_gain": json_num(self.angular_gain),
            "angular_gain_err": json_num(self.angular_gain_err),
            "mismatch_hz": json_num(self.mismatch_hz),
            "mismatch_err_hz": json_num(self.mismatch_err_hz),
            "correlation": json_num(self.correlation),
            "residuals_hz": json_num_list(self.residuals_hz),
            "chi2": json_num(self.chi2),
            "dof": self.dof,
            "weighted": self.weighted,
            "max_rate_dps": json_num(self.max_rate_dps),
            "split_at_max_rate_hz": json_num(self.split_at_max_rate_hz),
            "shift_at_max_rate_hz": json_num(self.shift_at_max_rate_hz),
            "chi2_reduced": json_num(self.chi2 / self.dof) if self.dof > 0 else None,
            "lack_of_fit": self.lack_of_fit,
            "errors_scaled_by": json_num(self.errors_scaled_by),
        }


@dataclass(frozen=True)
class RateTableResult:
    """Rate-table characterisation of the drive mode, optionally the sense mode and the split.

    Attributes
    ----------
    rate_dps : tuple of float
        Commanded rate of each step (°/s).
    direction : tuple of int or None
        +1 (up pass) / −1 (down pass) per step.
    max_rate_dps : float
        ``Ω_max = max|Ω_i|``.
    full_scale_dps : float
        ``Ω_FS`` of the full-scale output ``|K|·Ω_FS`` (default ``Ω_max``).
    drive, sense, split : LinearityResult
        Per-channel results (``sense`` and ``split`` are None without ``f_sense_hz``).
    split_model : SplitModelFit or None
        The mismatch-model fit of ``|split|`` (None without ``f_sense_hz``).
    """

    rate_dps: tuple[float, ...]
    direction: tuple[int, ...] | None
    max_rate_dps: float
    full_scale_dps: float
    drive: LinearityResult
    sense: LinearityResult | None
    split: LinearityResult | None
    split_model: SplitModelFit | None

    @property
    def channels(self) -> dict[str, LinearityResult]:
        """The available channels by name, in :data:`RATE_CHANNELS` order."""
        out = {"drive": self.drive}
        if self.sense is not None:
            out["sense"] = self.sense
        if self.split is not None:
            out["split"] = self.split
        return out

    @property
    def angular_gain(self) -> float | None:
        """``k`` of the split model, if fitted."""
        return None if self.split_model is None else self.split_model.angular_gain

    @property
    def mismatch_hz(self) -> float | None:
        """``|Δf0|`` of the split model, if fitted."""
        return None if self.split_model is None else self.split_model.mismatch_hz

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary.

        Per-channel quantities are keyed by the quantity, each a mapping
        ``{"drive": …, "sense": …, "split": …}`` of the available channels:
        ``scale_factor_hz_per_dps`` (+ ``_err``), ``bias_hz`` (+ ``_err``),
        ``zero_rate_output_hz``, ``nonlinearity_hz``, ``nonlinearity_ppm_fs`` (of
        ``|K|·Ω_FS``), ``nonlinearity_pct_output`` (max of ``|r_i|/|K·Ω_i|``, %),
        ``asymmetry_ppm`` (+ ``_err``; ``(K₊−K₋)/K̄``), ``hysteresis_hz``,
        ``hysteresis_pct_fs`` (max up−down difference, % of ``|K|·Ω_FS``),
        ``shift_at_max_rate_hz`` (``K·Ω_max``), ``residual_rms_hz``, ``residuals_hz``. The
        split model gives ``angular_gain`` (+ ``_err``) and ``mismatch_hz`` (+ ``_err``) at the
        top level (None without the sense mode) and in full under ``split_model``. NaN
        becomes ``None``.
        """
        ch = {name: r.to_dict() for name, r in self.channels.items()}
        keys = (
            "scale_factor_hz_per_dps",
            "scale_factor_err_hz_per_dps",
            "bias_hz",
            "bias_err_hz",
            "zero_rate_output_hz",
            "nonlinearity_hz",
            "nonlinearity_ppm_fs",
            "nonlinearity_pct_output",
            "asymmetry_ppm",
            "asymmetry_err_ppm",
            "hysteresis_hz",
            "hysteresis_pct_fs",
            "shift_at_max_rate_hz",
            "shift_at_max_rate_err_hz",
            "residual_rms_hz",
            "residuals_hz",
        )
        out: dict[str, Any] = {
            "n_steps": len(self.rate_dps),
            "max_rate_dps": json_num(self.max_rate_dps),
            "full_scale_dps": json_num(self.full_scale_dps),
            "channels": list(ch),
            "conventions": {
                "full_scale_output": "|K| * full_scale_dps (one-sided)",
                "nonlinearity_ppm_fs": "max|r_i| / (|K| * full_scale_dps) * 1e6",
                "nonlinearity_pct_output": "max over |rate|>min of |r_i| / |K * rate_i| * 100",
                "asymmetry_ppm": "(K+ - K-) / ((K+ + K-)/2) * 1e6, rate>=0 and rate<=0 fits",
                "hysteresis_pct_fs": "max|mean(up) - mean(down)| at equal rate / (|K| FS) * 100",
                "shift_at_max_rate_hz": "K * max|rate| (fitted line)",
                "split": "f_sense - f_drive; model |split| = sqrt(df0^2 + (k*rate/180)^2)",
            },
        }
        for key in keys:
            out[key] = {name: d[key] for name, d in ch.items()}
        sm = self.split_model
        out["angular_gain"] = None if sm is None else json_num(sm.angular_gain)
        out["angular_gain_err"] = None if sm is None else json_num(sm.angular_gain_err)
        out["mismatch_hz"] = None if sm is None else json_num(sm.mismatch_hz)
        out["mismatch_err_hz"] = None if sm is None else json_num(sm.mismatch_err_hz)
        out["split_model"] = None if sm is None else sm.to_dict()
        out["rate_dps"] = [float(x) for x in self.rate_dps]
        out["direction"] = None if self.direction is None else list(self.direction)
        return out


# --------------------------------------------------------------------------------------
# Analysis
# --------------------------------------------------------------------------------------


def split_model(rate_dps: npt.ArrayLike, angular_gain: float, mismatch_hz: float) -> FloatArray:
    """Mode split ``sqrt(Δf0² + (k·Ω/180)²)`` in Hz for rates in °/s (analysis.md)."""
    u = np.asarray(rate_dps, dtype=float) / 180.0
    return np.asarray(np.hypot(mismatch_hz, angular_gain * u), dtype=float)


def _analyze_channel(
    name: str,
    rate: FloatArray,
    y: FloatArray,
    sigma: FloatArray | None,
    direction: IntArray | None,
    *,
    full_scale_dps: float,
    max_rate_dps: float,
    absolute_sigma: bool,
    rate_tol_dps: float,
    min_rate_for_pct_dps: float,
) -> LinearityResult:
    """Line, nonlinearity, asymmetry and hysteresis of one channel (module docstring).

    Parameters
    ----------
    name : str
        Channel name (``"drive"``, ``"sense"`` or ``"split"``).
    rate : numpy.ndarray
        Commanded rate per step (°/s).
    y : numpy.ndarray
        Channel output per step (Hz).
    sigma : numpy.ndarray or None
        Standard errors of ``y`` (Hz), or None for an unweighted fit.
    direction : numpy.ndarray or None
        +1 / −1 pass direction per step, or None (no hysteresis).
    full_scale_dps, max_rate_dps : float
        ``Ω_FS`` of the nonlinearity and ``Ω_max`` of the shift at the largest rate.
    absolute_sigma : bool
        Take ``sigma`` as it is (else scale the covariance by ``chi2/dof``).
    rate_tol_dps : float
        Rates within this are the same rate (hysteresis).
    min_rate_for_pct_dps : float
        Steps at or below this |rate| are left out of the % of output.

    Returns
    -------
    LinearityResult
    """
    fit = polyfit(rate, y, 1, sigma, absolute_sigma)
    bias, k = float(fit.coef[0]), float(fit.coef[1])
    r = fit.residuals
    fs_out = abs(k) * full_scale_dps
    nl_hz = float(np.max(np.abs(r)))
    pct_steps = _pct_of_output(rate, r, k, min_rate_for_pct_dps)
    use = np.isfinite(pct_steps)
    zero = rate == 0.0
    asym = _asymmetry(rate, y, sigma, fit, absolute_sigma)
    hyst = _rate_hysteresis(rate, y, direction, rate_tol_dps, fs_out)
    return LinearityResult(
        name=name,
        scale_factor_hz_per_dps=k,
        scale_factor_err_hz_per_dps=fit.err(1),
        bias_hz=bias,
        bias_err_hz=fit.err(0),
        zero_rate_output_hz=float(np.mean(y[zero])) if zero.any() else None,
        residuals_hz=tuple(float(v) for v in r),
        residual_rms_hz=float(np.sqrt(np.mean(r**2))),
        chi2=fit.chi2,
        dof=fit.dof,
        weighted=sigma is not None,
        full_scale_output_hz=fs_out,
        nonlinearity_hz=nl_hz,
        nonlinearity_ppm_fs=nl_hz / fs_out * 1e6 if fs_out > 0.0 else math.nan,
        nonlinearity_pct_output=float(np.max(pct_steps[use])) if use.any() else None,
        nonlinearity_pct_output_per_step=tuple(
            float(v) if math.isfinite(v) else None for v in pct_steps
        ),
        scale_factor_pos_hz_per_dps=asym.k_pos,
        scale_factor_neg_hz_per_dps=asym.k_neg,
        asymmetry_ppm=asym.ppm,
        asymmetry_err_ppm=asym.err_ppm,
        hysteresis_hz=hyst.hz,
        hysteresis_pct_fs=hyst.pct_fs,
        hysteresis_rates_dps=hyst.rates_dps,
        hysteresis_diffs_hz=hyst.diffs_hz,
        shift_at_max_rate_hz=k * max_rate_dps,
        shift_at_max_rate_err_hz=fit.err(1) * max_rate_dps,
        lack_of_fit=fit.lack_of_fit,
        excess_sigma_hz=max(fit.excess_sigma, 0.0),
        noise_nonlinearity_ppm_fs=_noise_nonlinearity_ppm_fs(sigma, fs_out),
    )


def _noise_nonlinearity_ppm_fs(sigma: FloatArray | None, fs_out_hz: float) -> float:
    """``σ_rms·sqrt(2 ln N)/(|K|·Ω_FS)`` in ppm: the largest of N residuals of noise alone."""
    if sigma is None or sigma.size < 2 or not fs_out_hz > 0.0:
        return math.nan
    s_rms = float(np.sqrt(np.mean(np.asarray(sigma, dtype=float) ** 2)))
    return s_rms * math.sqrt(2.0 * math.log(sigma.size)) / fs_out_hz * 1e6


def _pct_of_output(
    rate: FloatArray, r: FloatArray, k: float, min_rate_for_pct_dps: float
) -> FloatArray:
    """``|r_i| / |K·Ω_i|`` in % per step; NaN at ``|Ω_i| <= min_rate_for_pct_dps``."""
    out_abs = np.abs(k * rate)
    use = (np.abs(rate) > min_rate_for_pct_dps) & (out_abs > 0.0)
    pct_steps = np.full(rate.size, math.nan)
    pct_steps[use] = np.abs(r[use]) / out_abs[use] * 100.0
    return pct_steps


class _Asymmetry(NamedTuple):
    """``K₊``, ``K₋`` and ``(K₊ − K₋)/K̄`` in ppm with its 1-sigma error (None: not defined)."""

    k_pos: float | None = None
    k_neg: float | None = None
    ppm: float | None = None
    err_ppm: float | None = None


def _asymmetry(
    rate: FloatArray,
    y: FloatArray,
    sigma: FloatArray | None,
    fit: PolyFit,
    absolute_sigma: bool,
) -> _Asymmetry:
    """Separate lines through ``Ω >= 0`` and ``Ω <= 0`` (zero-rate steps in both).

    Needs both signs of rate and at least two distinct rates on each side. The error carries
    the noise of the shared zero-rate steps (the covariance of ``K₊`` and ``K₋``).
    """
    pos = rate >= 0.0
    neg = rate <= 0.0
    if not (
        np.any(rate > 0.0)
        and np.any(rate < 0.0)
        and np.unique(rate[pos]).size >= 2
        and np.unique(rate[neg]).size >= 2
    ):
        return _Asymmetry()
    fp = polyfit(rate[pos], y[pos], 1, None if sigma is None else sigma[pos], absolute_sigma)
    fn = polyfit(rate[neg], y[neg], 1, None if sigma is None else sigma[neg], absolute_sigma)
    k_pos, k_neg = float(fp.coef[1]), float(fn.coef[1])
    if sigma is not None and absolute_sigma:
        s0 = 1.0
    else:
        dof = fp.dof + fn.dof
        s0 = (fp.chi2 + fn.chi2) / dof if dof > 0 else math.nan
    var_y = s0 / fit.weights
    a_p = fp.estimator[1]
    a_n = fn.estimator[1]
    var_p = float(np.sum(a_p**2 * var_y[pos]))
    var_n = float(np.sum(a_n**2 * var_y[neg]))
    idx_pos = np.flatnonzero(pos)
    idx_neg = np.flatnonzero(neg)
    shared = np.flatnonzero(rate == 0.0)
    cov_pn = float(
        np.sum(
            a_p[np.searchsorted(idx_pos, shared)]
            * a_n[np.searchsorted(idx_neg, shared)]
            * var_y[shared]
        )
    )
    k_bar = 0.5 * (k_pos + k_neg)
    if k_bar == 0.0:
        return _Asymmetry(k_pos, k_neg)
    # d/dK+ = K-/K̄², d/dK- = -K+/K̄²
    g_p = k_neg / k_bar**2
    g_n = -k_pos / k_bar**2
    v = g_p**2 * var_p + g_n**2 * var_n + 2.0 * g_p * g_n * cov_pn
    asym_err = math.sqrt(v) * 1e6 if v >= 0.0 else math.nan
    return _Asymmetry(k_pos, k_neg, (k_pos - k_neg) / k_bar * 1e6, asym_err)


class _RateHysteresis(NamedTuple):
    """Up − down at the rates of both passes: ``max|Δ|`` in Hz and % FS, and each Δ."""

    hz: float | None = None
    pct_fs: float | None = None
    rates_dps: tuple[float, ...] = ()
    diffs_hz: tuple[float, ...] = ()


def _rate_hysteresis(
    rate: FloatArray,
    y: FloatArray,
    direction: IntArray | None,
    rate_tol_dps: float,
    fs_out: float,
) -> _RateHysteresis:
    """Hysteresis of one channel; empty without both pass directions."""
    if direction is None:
        return _RateHysteresis()
    xs, ds = pass_differences(rate, y, direction, rate_tol_dps)
    if not ds.size:
        return _RateHysteresis()
    hyst_hz = float(np.max(np.abs(ds)))
    return _RateHysteresis(
        hz=hyst_hz,
        pct_fs=hyst_hz / fs_out * 100.0 if fs_out > 0.0 else math.nan,
        rates_dps=tuple(float(v) for v in xs),
        diffs_hz=tuple(float(v) for v in ds),
    )


def _fit_split_model(
    rate: FloatArray,
    split_abs: FloatArray,
    sigma: FloatArray | None,
    absolute_sigma: bool,
    max_rate_dps: float,
) -> SplitModelFit:
    from scipy.optimize import least_squares  # on first use (scipy: ~0.4 s of a report's start-up)

    u = rate / 180.0
    s = split_abs
    sig = np.ones_like(s) if sigma is None else sigma
    # Seed: split² = Δf0² + k²·u² is linear in (Δf0², k²).
    design = np.column_stack([np.ones_like(u), u**2]) / sig[:, None] ** 2
    (a0, b0), *_ = np.linalg.lstsq(design, s**2 / sig**2, rcond=None)
    s_max = float(np.max(s))
    df0_seed = math.sqrt(a0) if a0 > 0.0 else 0.0
    df0_seed = max(df0_seed, 1e-3 * s_max, 1e-12)
    k_seed = math.sqrt(b0) if b0 > 0.0 else 0.0
    if k_seed == 0.0:
        k_seed = max(s_max / float(np.max(np.abs(u))), 1e-12)

    def resid(p: FloatArray) -> FloatArray:
        return np.asarray((np.hypot(p[0], p[1] * u) - s) / sig, dtype=float)

    def jac(p: FloatArray) -> FloatArray:
        m = np.maximum(np.hypot(p[0], p[1] * u), 1e-300)
        return np.column_stack([p[0] / m, p[1] * u**2 / m]) / sig[:, None]

    sol = least_squares(
        resid, np.array([df0_seed, k_seed]), jac=jac, method="lm", x_scale="jac", xtol=1e-14
    )
    if not sol.success:  # pragma: no cover - lm on a 2-parameter smooth model
        raise ValueError(f"split model fit did not converge: {sol.message}")
    df0, k = abs(float(sol.x[0])), abs(float(sol.x[1]))
    chi2 = float(np.sum(sol.fun**2))
    dof = s.size - 2
    if sigma is not None and absolute_sigma:
        s0 = chi2 / dof if lack_of_fit(chi2, dof) else 1.0
    elif dof > 0:
        s0 = chi2 / dof
    else:
        s0 = math.nan
    jj = np.asarray(jac(np.array([df0, k])))
    try:
        cov = np.linalg.inv(jj.T @ jj) * s0
    except np.linalg.LinAlgError:
        cov = np.full((2, 2), math.nan)
    df0_err = math.sqrt(cov[0, 0]) if cov[0, 0] >= 0.0 else math.nan
    k_err = math.sqrt(cov[1, 1]) if cov[1, 1] >= 0.0 else math.nan
    den = df0_err * k_err
    corr = float(cov[0, 1] / den) if den > 0.0 and math.isfinite(den) else math.nan
    model = split_model(rate, k, df0)
    at_max = float(split_model(np.array([max_rate_dps]), k, df0)[0])
    return SplitModelFit(
        angular_gain=k,
        angular_gain_err=k_err,
        mismatch_hz=df0,
        mismatch_err_hz=df0_err,
        correlation=corr,
        residuals_hz=tuple(float(v) for v in s - model),
        chi2=chi2,
        dof=dof,
        weighted=sigma is not None,
        max_rate_dps=max_rate_dps,
        split_at_max_rate_hz=at_max,
        shift_at_max_rate_hz=at_max - df0,
        lack_of_fit=sigma is not None and lack_of_fit(chi2, dof),
        errors_scaled_by=math.sqrt(s0) if math.isfinite(s0) else math.nan,
    )


def analyze_rate_table(
    rate_dps: npt.ArrayLike,
    f_drive_hz: npt.ArrayLike,
    f_sense_hz: npt.ArrayLike | None = None,
    *,
    f_drive_err_hz: npt.ArrayLike | None = None,
    f_sense_err_hz: npt.ArrayLike | None = None,
    direction: npt.ArrayLike | None = None,
    full_scale_dps: float | None = None,
    absolute_sigma: bool = True,
    rate_tol_dps: float | None = None,
    min_rate_for_pct_dps: float = 0.0,
) -> RateTableResult:
    """Scale factor, bias, nonlinearity, asymmetry, hysteresis and split model of a rate table.

    Parameters
    ----------
    rate_dps
        Commanded rate per step (°/s), up and down passes in any order.
    f_drive_hz, f_sense_hz
        Mean tracked frequency of each mode per step (Hz). The split is
        ``f_sense − f_drive``.
    f_drive_err_hz, f_sense_err_hz
        Standard errors of the step means (Hz); they weight the fits (``1/σ²``). The split's
        error is ``hypot(σ_drive, σ_sense)`` (independent modes) and is used only when both
        are given.
    direction
        +1 for up-pass steps, −1 for down-pass steps; enables the hysteresis.
    full_scale_dps
        ``Ω_FS`` of the full-scale output ``|K|·Ω_FS`` (default ``max|Ω_i|``).
    absolute_sigma
        With given errors, use them as they are for the uncertainties (default). If False,
        or without errors, the covariances are scaled by ``chi2/dof``.
    rate_tol_dps
        Rates closer than this are "the same rate" for the hysteresis
        (default ``1e-6·max|Ω_i|``: set points).
    min_rate_for_pct_dps
        ``nonlinearity_pct_output`` uses only steps with ``|Ω_i|`` above this (°/s); the
        zero-rate steps are always excluded. Near zero rate the ratio mostly measures noise.

    Returns
    -------
    RateTableResult
        See the module docstring and :class:`LinearityResult` for the definitions
        (analysis.md, "Gyroscope test definitions" and "FM readout").

    Raises
    ------
    ValueError
        Fewer than 3 steps, mismatched lengths, non-finite values, errors ≤ 0, a direction
        other than ±1, zero rate span, fewer than 3 distinct rates, or errors without the
        mode they belong to.
    """
    rate = as_1d("rate_dps", rate_dps)
    n = rate.size
    if n < _MIN_STEPS:
        raise ValueError(f"a rate-table analysis needs >= {_MIN_STEPS} steps, got {n}")
    f_d = as_1d("f_drive_hz", f_drive_hz, n)
    f_s = None if f_sense_hz is None else as_1d("f_sense_hz", f_sense_hz, n)
    if f_s is None and f_sense_err_hz is not None:
        raise ValueError("f_sense_err_hz was given without f_sense_hz")
    sig_d = as_sigma("f_drive_err_hz", f_drive_err_hz, n)
    sig_s = as_sigma("f_sense_err_hz", f_sense_err_hz, n)
    dirn = as_direction(direction, n)
    span = float(np.ptp(rate))
    if span == 0.0:
        raise ValueError(f"zero rate span: every step is at {rate[0]:g} °/s")
    n_rates = np.unique(rate).size
    if n_rates < 3:
        raise ValueError(
            f"a straight line and its nonlinearity need >= 3 distinct rates, got {n_rates}"
        )
    max_rate = float(np.max(np.abs(rate)))
    fs = max_rate if full_scale_dps is None else float(full_scale_dps)
    if not (math.isfinite(fs) and fs > 0.0):
        raise ValueError(f"full_scale_dps must be finite and > 0, got {full_scale_dps!r}")
    tol = 1e-6 * max_rate if rate_tol_dps is None else float(rate_tol_dps)
    if not (math.isfinite(tol) and tol >= 0.0):
        raise ValueError(f"rate_tol_dps must be finite and >= 0, got {rate_tol_dps!r}")

    opts: Mapping[str, Any] = {
        "full_scale_dps": fs,
        "max_rate_dps": max_rate,
        "absolute_sigma": absolute_sigma,
        "rate_tol_dps": tol,
        "min_rate_for_pct_dps": float(min_rate_for_pct_dps),
    }
    drive = _analyze_channel("drive", rate, f_d, sig_d, dirn, **opts)
    sense = split = None
    model = None
    if f_s is not None:
        sense = _analyze_channel("sense", rate, f_s, sig_s, dirn, **opts)
        sig_split = None if sig_d is None or sig_s is None else np.hypot(sig_d, sig_s)
        diff = f_s - f_d
        split = _analyze_channel("split", rate, diff, sig_split, dirn, **opts)
        model = _fit_split_model(rate, np.abs(diff), sig_split, absolute_sigma, max_rate)
    return RateTableResult(
        rate_dps=tuple(float(v) for v in rate),
        direction=None if dirn is None else tuple(int(v) for v in dirn),
        max_rate_dps=max_rate,
        full_scale_dps=fs,
        drive=drive,
        sense=sense,
        split=split,
        split_model=model,
    )
