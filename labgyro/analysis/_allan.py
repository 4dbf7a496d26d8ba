"""Allan-variance family, confidence intervals and IEEE 952 noise terms of rate series.

Input series ``y`` are rate (or fractional-frequency) samples at ``rate_hz``, each the mean
over its sample interval ``τ0 = 1/rate_hz``. The phase (angle) is their cumulative sum taken
**after subtracting the mean** (analysis.md: without it, 10⁷ samples of 20 kHz data lose
3e-3 relative accuracy at long τ); the Allan family does not depend on the mean. Averaging
times are integer multiples ``τ = m τ0``.

Statistics (NIST SP1065 eqs. 11, 14, 15, 25; identical to allantools' ``oadev``, ``mdev``,
``tdev``, ``totdev`` with ``data_type="freq"``), each one vectorised pass per τ over the
cumulative sum, processed in cache-sized blocks:

* :func:`overlapping_adev` — overlapping Allan deviation, ``m <= (n - 1) / 2``;
* :func:`modified_adev` and :func:`time_dev` (``τ · mod σ / √3``) — ``m <= n / 3``;
* :func:`total_adev` — total deviation (phase reflected at both ends), ``m <= n - 1``.

Uncertainty (Greenhall & Riley, PTTI 2003; NIST SP1065 eq. 45): the estimated variance is
treated as ``σ² χ²_edf / edf`` with the equivalent degrees of freedom ``edf`` of the
statistic for the power-law noise ``S_y ∝ f^α`` identified at each τ (:func:`noise_id`:
lag-1 autocorrelation of Riley & Greenhall where at least 30 averages exist, the B1 ratio
(with R(n) for the phase-noise types) with 8 to 29, the nearest τ's type below that; α is
then made non-increasing in τ). The two-sided interval at confidence ``p`` is
``[σ sqrt(edf / χ²_{(1+p)/2}), σ sqrt(edf / χ²_{(1−p)/2})]`` (equal tails). Monte Carlo
(tests/labgyro/test_allan.py): 95 % intervals cover the true σ(τ) in 95–96 % of cases and
68.3 % intervals in 69–71 %, for white, flicker and random-walk FM and their mixture.

Noise terms (IEEE 952 Annex C; El-Sheimy et al., IEEE TIM 2008), in the units of ``y``
(°/s for a gyro) and seconds::

    σ²(τ) = 3Q²/τ² + N²/τ + (2 ln2/π) B² + K² τ/3 + R² τ²/2

``Q`` quantization (°), ``N`` angle random walk (°/√s), ``B`` bias instability (°/s), ``K``
rate random walk (°/s/√s), ``R`` rate ramp (°/s²). ``N²`` is the **two-sided** PSD of the
white rate noise, i.e. ``N = ASD₁/√2`` for a one-sided (lock-in, Welch) amplitude spectral
density ``ASD₁`` (analysis.md); ``N[°/√h] = 60 N[°/√s]``, ``1 °/s = 3600 °/h``.
:func:`allan` gives both the IEEE 952 graphical read-offs (:class:`ReadOffs`) and a weighted
non-negative least-squares fit of the five variance terms (:class:`NoiseFit`).

Where each step lives (allantools-style, one private module per concern; every name stays
importable from here):

* ``_deviations`` — the series checks, averaging times (:func:`taus_for`) and the Allan
  family (:func:`overlapping_adev`, :func:`modified_adev`, :func:`time_dev`,
  :func:`total_adev`);
* ``_noise_id`` — :func:`noise_id`;
* ``_edf`` — :func:`edf_greenhall`, :func:`edf_oadev`, :func:`edf_sp1065`,
  :func:`edf_totdev` and :func:`confidence_interval`;
* ``_ieee952`` — :func:`fit_noise_terms` and :func:`ieee952_readoffs`;
* this module — :func:`allan` and its :class:`AllanResult`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np
import numpy.typing as npt

from labgyro.analysis._deviations import (
    Deviation,
    FloatArray,
    IntArray,
    as_series,
    factors,
    modified_adev,
    oadev_from_sums,
    overlapping_adev,
    phase_sums,
    taus_for,
    time_dev,
    total_adev,
)
from labgyro.analysis._edf import (
    ONE_SIGMA,
    confidence_interval,
    edf_greenhall,
    edf_oadev,
    edf_sp1065,
    edf_totdev,
)
from labgyro.analysis._ieee952 import (
    IEEE952_BI_FACTOR,
    NoiseFit,
    ReadOffs,
    fit_noise_terms,
    ieee952_readoffs,
)
from labgyro.analysis._noise_id import NoiseId, noise_id, noise_id_from_sums

__all__ = [
    "CONVENTION",
    "IEEE952_BI_FACTOR",
    "ONE_SIGMA",
    "AllanResult",
    "Deviation",
    "NoiseFit",
    "NoiseId",
    "ReadOffs",
    "allan",
    "confidence_interval",
    "edf_greenhall",
    "edf_oadev",
    "edf_sp1065",
    "edf_totdev",
    "fit_noise_terms",
    "ieee952_readoffs",
    "modified_adev",
    "noise_id",
    "overlapping_adev",
    "taus_for",
    "time_dev",
    "total_adev",
]

#: Convention statement carried by every :class:`AllanResult` (and its JSON form).
CONVENTION = (
    "IEEE 952: sigma^2(tau) = 3Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2 "
    "with two-sided PSDs (N^2 = two-sided white-rate PSD = one-sided/2, so N = ASD_1/sqrt(2) "
    "and ARW[deg/sqrt(h)] = 60 N[deg/sqrt(s)] = 42.43 ASD_1[deg/s/sqrt(Hz)]); "
    "B = sigma_min/0.664 (read-off: minimum of the fitted curve; fit: the flicker term); "
    "overlapping Allan deviation; confidence intervals two-sided, equal-tailed chi-square "
    "with Greenhall equivalent degrees of freedom"
)


def _num(x: float) -> float | None:
    """JSON-safe float (NaN/inf → None)."""
    x = float(x)
    return x if math.isfinite(x) else None


# y in °/s → gyro units of each term: Q [°], N [°/√h], B [°/h], K [°/h/√h], R [°/h²]
_GYRO_FACTORS = {
    "quantization_deg": 1.0,
    "arw_deg_per_sqrt_h": 60.0,
    "bias_instability_deg_per_h": 3600.0,
    "rrw_deg_per_h_per_sqrt_h": 3600.0 * 60.0,
    "rate_ramp_deg_per_h2": 3600.0**2,
}


def _gyro_terms(src: NoiseFit | ReadOffs) -> dict[str, float | None]:
    """The five terms and their errors in gyro units (keys of :data:`_GYRO_FACTORS`)."""
    vals = {
        "quantization_deg": (src.q, src.q_err),
        "arw_deg_per_sqrt_h": (src.n, src.n_err),
        "bias_instability_deg_per_h": (src.b, src.b_err),
        "rrw_deg_per_h_per_sqrt_h": (src.k, src.k_err),
        "rate_ramp_deg_per_h2": (src.r, src.r_err),
    }
    d: dict[str, float | None] = {}
    for key, (v, e) in vals.items():
        d[key] = _num(v * _GYRO_FACTORS[key])
        d[f"{key}_err"] = _num(e * _GYRO_FACTORS[key])
    return d


@dataclass(frozen=True)
class AllanResult:
    """Overlapping Allan deviation of a gyro rate series with CIs, noise types and terms.

    Arrays are per averaging time; deviations in °/s (the rate the series was converted to).
    """

    taus: FloatArray
    """Averaging times (s)."""
    dev: FloatArray
    """Overlapping Allan deviation (°/s)."""
    lower: FloatArray
    """Lower bound of the ``confidence`` interval (°/s)."""
    upper: FloatArray
    """Upper bound of the ``confidence`` interval (°/s)."""
    edf: FloatArray
    """Greenhall equivalent degrees of freedom."""
    alpha: IntArray
    """Identified noise exponent ``S ∝ f^α`` (:func:`noise_id`)."""
    alpha_est: FloatArray
    """Unrounded noise-exponent estimate."""
    n_terms: IntArray
    """Number of second differences averaged per τ."""
    fit: NoiseFit
    """Weighted NNLS fit of the IEEE 952 model."""
    readoff: ReadOffs
    """IEEE 952 read-offs."""
    confidence: float
    rate_hz: float
    n_samples: int
    input_units: Literal["dps", "hz"]
    """Units of the series given to :func:`allan` (``"hz"``: converted with the scale factor)."""
    scale_factor_hz_per_dps: float | None
    convention: str = CONVENTION

    def to_dict(
        self,
        units: Literal["dps", "hz"] = "dps",
        scale_factor_hz_per_dps: float | None = None,
    ) -> dict[str, Any]:
        """JSON-ready summary: IEEE 952 read-offs, the fit, and the curve.

        Top-level noise terms are the IEEE 952 read-offs in gyro units
        (``quantization_deg``, ``arw_deg_per_sqrt_h``, ``bias_instability_deg_per_h`` with
        ``bias_instability_tau_s``, ``rrw_deg_per_h_per_sqrt_h``, ``rate_ramp_deg_per_h2``;
        ``*_err`` 1-sigma); ``fit`` holds the least-squares terms under the same names. The
        curve (``tau_s``, ``adev``, ``adev_lower``, ``adev_upper``) is in °/s for
        ``units="dps"`` or in Hz (× the scale factor) for ``units="hz"``. NaN becomes ``None``.

        Parameters
        ----------
        units
            Units of the curve.
        scale_factor_hz_per_dps
            Hz per °/s for ``units="hz"``; default the one the result was computed with.

        Raises
        ------
        ValueError
            ``units="hz"`` without any scale factor, or unknown units.
        """
        if units == "dps":
            curve_scale, curve_units = 1.0, "deg/s"
        elif units == "hz":
            sf = scale_factor_hz_per_dps or self.scale_factor_hz_per_dps
            if sf is None or not (math.isfinite(sf) and sf > 0.0):
                raise ValueError("units='hz' needs a positive scale_factor_hz_per_dps")
            curve_scale, curve_units = float(sf), "Hz"
        else:
            raise ValueError(f"units must be 'dps' or 'hz', got {units!r}")
        ro, ft = self.readoff, self.fit
        out: dict[str, Any] = {}
        out.update(_gyro_terms(ro))
        out["bias_instability_tau_s"] = _num(ro.b_tau_s)
        out["bias_instability_at_edge"] = ro.b_at_edge
        out["adev_min_deg_per_h"] = _num(ro.adev_min * 3600.0)
        out["adev_min_tau_s"] = _num(ro.adev_min_tau_s)
        fit_d: dict[str, Any] = _gyro_terms(ft)
        fit_d["chi2_red"] = _num(ft.chi2_red)
        out["fit"] = fit_d
        out["convention"] = self.convention
        out["confidence"] = self.confidence
        out["rate_hz"] = self.rate_hz
        out["n_samples"] = self.n_samples
        out["input_units"] = self.input_units
        out["scale_factor_hz_per_dps"] = (
            None if self.scale_factor_hz_per_dps is None else float(self.scale_factor_hz_per_dps)
        )
        out["adev_units"] = curve_units
        out["tau_s"] = [float(x) for x in self.taus]
        out["adev"] = [float(x) * curve_scale for x in self.dev]
        out["adev_lower"] = [float(x) * curve_scale for x in self.lower]
        out["adev_upper"] = [float(x) * curve_scale for x in self.upper]
        out["edf"] = [float(x) for x in self.edf]
        out["alpha"] = [int(x) for x in self.alpha]
        return out


def allan(
    y: npt.ArrayLike,
    rate_hz: float,
    *,
    taus: npt.ArrayLike | Literal["octave", "decade", "log"] | None = None,
    units: Literal["dps", "hz"] = "dps",
    scale_factor_hz_per_dps: float | None = None,
    confidence: float = 0.683,
) -> AllanResult:
    """Overlapping Allan deviation of a gyro series with CIs, noise types and IEEE 952 terms.

    Parameters
    ----------
    y
        Rate samples in °/s (``units="dps"``) or frequency samples in Hz (``units="hz"``,
        converted to rate by ``(f − f̄) / scale_factor_hz_per_dps``).
    rate_hz
        Sample rate (Hz).
    taus
        Averaging times (s), or a :func:`taus_for` spacing name; default octaves.
    units
        Units of ``y``.
    scale_factor_hz_per_dps
        Hz per °/s; required for ``units="hz"``.
    confidence
        Two-sided confidence of ``lower``/``upper`` (default 68.3 %; e.g. 0.95).

    Returns
    -------
    AllanResult

    Raises
    ------
    ValueError
        Bad series (too short, non-finite), rate, units, scale factor, τ or confidence.
    """
    if not (0.0 < float(confidence) < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    arr, rate = _rate_series(y, rate_hz, units, scale_factor_hz_per_dps)
    m = factors(
        _tau_request(taus, arr.size, rate), rate, arr.size, (arr.size - 1) // 2, "overlapping ADEV"
    )
    taus_s = m / rate
    s = phase_sums(arr)
    dev, cnt = oadev_from_sums(s, m)
    if not np.any(dev > 0.0):
        raise ValueError("the series is constant: its Allan deviation is zero at every tau")
    alpha, alpha_est, _ = noise_id_from_sums(s, m, dev**2)
    del s
    edf = edf_oadev(alpha, m, arr.size)
    lower, upper = confidence_interval(dev, edf, confidence)
    fit = fit_noise_terms(taus_s, dev, edf)
    return AllanResult(
        taus=taus_s,
        dev=dev,
        lower=lower,
        upper=upper,
        edf=edf,
        alpha=alpha,
        alpha_est=alpha_est,
        n_terms=cnt,
        fit=fit,
        readoff=ieee952_readoffs(taus_s, dev, edf, fit),
        confidence=float(confidence),
        rate_hz=rate,
        n_samples=int(arr.size),
        input_units=units,
        scale_factor_hz_per_dps=None
        if scale_factor_hz_per_dps is None
        else float(scale_factor_hz_per_dps),
    )


def _rate_series(
    y: npt.ArrayLike,
    rate_hz: float,
    units: Literal["dps", "hz"],
    scale_factor_hz_per_dps: float | None,
) -> tuple[FloatArray, float]:
    """The checked series in °/s (Hz samples: ``(f − f̄) / scale factor``) and its rate."""
    arr, rate = as_series(y, rate_hz, min_len=16)
    if units == "hz":
        sf = scale_factor_hz_per_dps
        if sf is None or not (math.isfinite(float(sf)) and float(sf) != 0.0):
            raise ValueError("units='hz' needs a finite non-zero scale_factor_hz_per_dps")
        arr = (arr - np.mean(arr)) / float(sf)
    elif units != "dps":
        raise ValueError(f"units must be 'dps' or 'hz', got {units!r}")
    return arr, rate


def _tau_request(
    taus: npt.ArrayLike | Literal["octave", "decade", "log"] | None, n: int, rate_hz: float
) -> npt.ArrayLike | None:
    """Averaging times asked for: given ones, a :func:`taus_for` spacing name, or None."""
    if not isinstance(taus, str):
        return taus
    if taus not in ("octave", "decade", "log"):
        raise ValueError(f"taus must be averaging times or 'octave'/'decade'/'log', got {taus!r}")
    return taus_for(n, rate_hz, cast(Literal["octave", "decade", "log"], taus))
