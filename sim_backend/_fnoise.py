"""Streaming fractional-frequency noise of a simulated resonator (see docs/physics.md).

The resonance frequency of a die wanders: ``f(t) = f0 (1 + y(t))`` where the fractional
frequency ``y`` is the sum of

* white FM, one-sided PSD ``S_y(f) = h0``,
* flicker FM, ``S_y(f) = h_-1 / f`` for ``f_min <= f <= f_max`` (a sum of Ornstein–Uhlenbeck
  processes with log-spaced corners, two per decade, within ±0.2 dB of ``1/f`` in band),
* random-walk FM, ``S_y(f) = h_-2 / f²`` (a Wiener process of diffusion ``q = 2π² h_-2``),
* an optional linear drift ``y = D t``.

:class:`FrequencyNoise` samples it in consecutive chunks on uniform grids. Sample ``k`` of a
chunk is the **mean of y(t) over its grid interval** ``[t_k, t_k + dt)`` (the only meaning
white FM can have; for the slow parts it differs from the point value by ``O(dt)``). The
Wiener and OU parts, their interval means included, are drawn from their exact joint Gaussian
laws for any ``dt``, so

* chunks of any length, changes of ``dt`` between chunks and :meth:`FrequencyNoise.skip` are
  exact (no discretisation error), and the Allan deviation of the output at ``tau = m dt``
  equals :meth:`FrequencyNoiseSpec.adev_model` for every ``m >= 1``;
* the random stream is consumed sample by sample, so for a given ``numpy.random.Generator``
  state and a fixed ``dt`` the output is bitwise independent of how it is cut into chunks;
* the state is ``O(number of OU components)``: memory does not grow with run length.

Allan-deviation conventions (IEEE 952 / NIST SP1065; one-sided PSDs): white FM
``σ² = h0 / (2τ)``; flicker FM ``σ² = 2 ln2 · h_-1``; random-walk FM ``σ² = (2π²/3) h_-2 τ``;
drift ``σ = D τ / √2``.

Bias-instability convention of :func:`spec_for_allan` / :func:`gyro_noise_spec`: by default
(``convention="sigma_min"``) the bias instability **is the minimum of the Allan deviation**
(what the thesis reads off its curves, e.g. 30 °/h at 100 s). With ``convention="ieee952"``
it is IEEE 952's ``B = σ_min / 0.664`` (``0.664 = sqrt(2 ln2 / π)``), i.e. the curve minimum
is ``0.664 B``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from numba import njit
from scipy.optimize import nnls

__all__ = [
    "IEEE952_BI_FACTOR",
    "FrequencyNoise",
    "FrequencyNoiseSpec",
    "gyro_noise_spec",
    "spec_for_allan",
]

#: ``σ_min = 0.664 · B`` for a pure flicker floor (IEEE 952): ``sqrt(2 ln2 / π)``.
IEEE952_BI_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

#: Corner frequencies of the flicker approximation per decade of its band.
FLICKER_CORNERS_PER_DECADE = 2

_TWO_LN2 = 2.0 * math.log(2.0)
_SERIES_U_MAX = 0.1  # below this, the small-u series replace the cancelling closed forms
_SERIES_N = np.arange(3, 16)
_SERIES_FACT = np.array([math.factorial(int(k)) for k in _SERIES_N], dtype=float)
_SERIES_SIGN = (-1.0) ** _SERIES_N

FloatArray = npt.NDArray[np.float64]


def _series(u: FloatArray, coef: FloatArray) -> FloatArray:
    """``Σ_{n=3..15} coef_n u^n`` for small ``u`` (Horner would not be clearer here)."""
    return np.asarray(np.sum(coef[None, :] * u[:, None] ** _SERIES_N[None, :], axis=1))


# g_int(u) = u - 2 (1 - e^-u) + (1 - e^-2u) / 2  (λ³/s² × variance of the OU integral)
_G_INT_COEF = _SERIES_SIGN * (2.0 - 2.0 ** (_SERIES_N - 1)) / _SERIES_FACT
# g_avar(u) = 2u - 3 + 4 e^-u - e^-2u  (u²/v × Allan variance of an OU process)
_G_AVAR_COEF = _SERIES_SIGN * (4.0 - 2.0**_SERIES_N) / _SERIES_FACT


def _g_int(u: FloatArray) -> FloatArray:
    out = u + 2.0 * np.expm1(-u) - 0.5 * np.expm1(-2.0 * u)
    small = u < _SERIES_U_MAX
    if np.any(small):
        out[small] = _series(u[small], _G_INT_COEF)
    return out


def _g_avar(u: FloatArray) -> FloatArray:
    out = 2.0 * u + 4.0 * np.expm1(-u) - np.expm1(-2.0 * u)
    small = u < _SERIES_U_MAX
    if np.any(small):
        out[small] = _series(u[small], _G_AVAR_COEF)
    return out


@functools.lru_cache(maxsize=64)
def _flicker_basis(f_min_hz: float, f_max_hz: float) -> tuple[FloatArray, FloatArray]:
    """Corners and variances (per unit ``h_-1``) of the OU sum approximating ``1/f``.

    Corners are log-spaced, :data:`FLICKER_CORNERS_PER_DECADE` per decade, from ``f_min`` to
    ``f_max``; the variances are a non-negative least-squares fit of the summed one-sided
    Lorentzians ``(2 v_j / π) f_j / (f_j² + f²)`` to ``1/f`` (relative error, 50 points per
    decade across the band). Without the fit the weights would all be ``ln r`` (``r`` the
    corner ratio); the fit only corrects the band edges. In-band ripple ≈ ±0.2 dB.
    """
    decades = math.log10(f_max_hz / f_min_hz)
    n_corners = max(2, math.ceil(FLICKER_CORNERS_PER_DECADE * decades) + 1)
    corners = np.geomspace(f_min_hz, f_max_hz, n_corners)
    f = np.geomspace(f_min_hz, f_max_hz, max(int(50 * decades), 10) + 1)
    basis = (
        (2.0 / math.pi) * corners[None, :] * f[:, None] / (corners[None, :] ** 2 + f[:, None] ** 2)
    )
    var, _ = nnls(basis, np.ones(f.size))
    keep = var > 0.0
    corners, var = corners[keep], var[keep]
    corners.setflags(write=False)
    var.setflags(write=False)
    return corners, var


@dataclass(frozen=True)
class FrequencyNoiseSpec:
    """Levels of the fractional-frequency noise ``y = δf / f0`` (one-sided PSDs).

    Parameters
    ----------
    white_fm_h0
        White FM, ``S_y(f) = h0`` (1/Hz).
    flicker_fm_h_1
        Flicker FM, ``S_y(f) = h_-1 / f`` (dimensionless), inside the band below.
    random_walk_fm_h_2
        Random-walk FM, ``S_y(f) = h_-2 / f²`` (Hz).
    drift_per_s
        Linear drift ``dy/dt`` (1/s), ``y_drift = D t`` from the generator's creation.
    flicker_f_min_hz, flicker_f_max_hz
        Band of the flicker approximation; ``S_y`` rolls off as ``1/f²`` above it and is white
        below it. The Allan floor ``2 ln2 h_-1`` holds for ``1/f_max <~ τ <~ 0.1 / f_min``.
    """

    white_fm_h0: float = 0.0
    flicker_fm_h_1: float = 0.0
    random_walk_fm_h_2: float = 0.0
    drift_per_s: float = 0.0
    flicker_f_min_hz: float = 1e-5
    flicker_f_max_hz: float = 1e3

    def __post_init__(self) -> None:
        for name in ("white_fm_h0", "flicker_fm_h_1", "random_walk_fm_h_2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not math.isfinite(self.drift_per_s):
            raise ValueError(f"drift_per_s must be finite, got {self.drift_per_s!r}")
        if not (0.0 < self.flicker_f_min_hz < self.flicker_f_max_hz < math.inf):
            raise ValueError(
                "need 0 < flicker_f_min_hz < flicker_f_max_hz < inf, got "
                f"{self.flicker_f_min_hz!r}, {self.flicker_f_max_hz!r}"
            )

    @property
    def rw_diffusion_per_s(self) -> float:
        """Diffusion ``q = 2π² h_-2`` of the Wiener process: ``Var[y(t+T) - y(t)] = q T``."""
        return 2.0 * math.pi**2 * self.random_walk_fm_h_2

    def flicker_components(self) -> tuple[FloatArray, FloatArray]:
        """Corner frequencies (Hz) and variances of the OU processes making the flicker FM.

        Returns
        -------
        corners_hz, variances
            Each OU ``x_j`` has autocovariance ``v_j exp(-2π f_j |s|)``; both arrays are
            empty when ``flicker_fm_h_1 == 0``.
        """
        if self.flicker_fm_h_1 == 0.0:
            return np.zeros(0), np.zeros(0)
        corners, var = _flicker_basis(float(self.flicker_f_min_hz), float(self.flicker_f_max_hz))
        return corners.copy(), var * self.flicker_fm_h_1

    def psd(self, f_hz: npt.ArrayLike) -> FloatArray:
        """One-sided PSD of ``y`` as implemented (OU sum for the flicker part), 1/Hz."""
        f = np.asarray(f_hz, dtype=float)
        corners, var = self.flicker_components()
        flick = np.zeros_like(f)
        for fc, v in zip(corners, var, strict=True):
            flick = flick + (2.0 / math.pi) * v * fc / (fc**2 + f**2)
        with np.errstate(divide="ignore"):
            return np.asarray(self.white_fm_h0 + flick + self.random_walk_fm_h_2 / f**2)

    def adev(self, tau_s: npt.ArrayLike) -> FloatArray:
        """Theoretical Allan deviation of ``y`` (ideal power laws, IEEE 952 / NIST SP1065).

        ``σ²(τ) = h0/(2τ) + 2 ln2 h_-1 + (2π²/3) h_-2 τ + D² τ²/2`` (the flicker term ignores
        the band limits; see :meth:`adev_model` for the implemented process).
        """
        tau = np.asarray(tau_s, dtype=float)
        avar = (
            self.white_fm_h0 / (2.0 * tau)
            + _TWO_LN2 * self.flicker_fm_h_1
            + (2.0 * math.pi**2 / 3.0) * self.random_walk_fm_h_2 * tau
            + 0.5 * (self.drift_per_s * tau) ** 2
        )
        return np.asarray(np.sqrt(avar))

    def adev_model(self, tau_s: npt.ArrayLike) -> FloatArray:
        """Exact Allan deviation of the process :class:`FrequencyNoise` generates.

        Same as :meth:`adev` except that the flicker term is the sum of the OU components'
        Allan variances ``(v/u²)(2u − 3 + 4e^−u − e^−2u)``, ``u = 2π f_j τ``.
        """
        tau = np.atleast_1d(np.asarray(tau_s, dtype=float))
        ideal = self.adev(tau)
        avar = ideal**2 - _TWO_LN2 * self.flicker_fm_h_1
        corners, var = self.flicker_components()
        for fc, v in zip(corners, var, strict=True):
            u = 2.0 * math.pi * fc * tau
            avar = avar + v * _g_avar(u) / u**2
        out = np.sqrt(np.maximum(avar, 0.0))
        return out.reshape(np.shape(tau_s)) if np.ndim(tau_s) == 0 else out


@njit(cache=True, fastmath=False)
def _interval_means(
    z: np.ndarray,
    innov_std: np.ndarray,
    decay: np.ndarray,
    mean_coef: np.ndarray,
    innov_coef: np.ndarray,
    ou: np.ndarray,
    rw_std: float,
    rw: float,
    has_rw: bool,
    resid_std: float,
    has_resid: bool,
) -> tuple[np.ndarray, float]:
    """The interval means of one chunk from its normals ``z`` (n, columns): each OU
    component's exact recursion ``x_k = a x_{k-1} + e_{k-1}`` (``e = z·innov_std``; its
    state ``ou`` updated in place) adds ``c x_k + d e_k``, then the random walk's value at
    the interval's start and half its increment, then the residual white part.

    The operations of the former NumPy form in the same order per sample (the recursion
    as ``lfilter([0, 1], [1, -a])``, components added one after the other), so the output
    is the same bit for bit; one pass instead of ~7 array passes per component (a 2048-
    sample chunk of the default die's ~10 components: ~1 ms → ~0.4 ms, mostly the draw).
    """
    n = z.shape[0]
    out = np.zeros(n)
    for j in range(ou.size):
        s, a1, c, d = innov_std[j], -decay[j], mean_coef[j], innov_coef[j]
        state = ou[j]
        for k in range(n):
            e = z[k, j] * s
            x = 0.0 * e + state
            state = 1.0 * e - a1 * x
            out[k] += x * c
            out[k] += e * d
        ou[j] = state
    col = ou.size
    if has_rw:
        for k in range(n):
            inc = z[k, col] * rw_std
            out[k] += rw
            rw = rw + inc
            out[k] += inc * 0.5
        col += 1
    if has_resid:
        for k in range(n):
            out[k] += z[k, col] * resid_std
    return out, rw


@dataclass
class _Grid:
    """Per-``dt`` coefficients of the exact interval-mean update (cached between chunks)."""

    dt_s: float
    decay: FloatArray  # a_j = exp(-λ_j dt)
    innov_std: FloatArray  # sqrt(v_j (1 - a_j²))
    mean_coef: FloatArray  # c_j = (1 - a_j) / u_j: mean over the interval ← start value
    innov_coef: FloatArray  # d_j = (1 - a_j) / (u_j (1 + a_j)): mean ← innovation
    rw_std: float  # sqrt(q dt)
    resid_std: float  # white FM + the parts of the interval means independent of the ends


class FrequencyNoise:
    """Streaming generator of the fractional frequency ``y(t)`` of :class:`FrequencyNoiseSpec`.

    Parameters
    ----------
    spec
        Noise levels.
    rng
        Source of randomness; consumed sample by sample (``spec``-dependent number of normals
        per sample), so equal generator states give bitwise equal output for equal ``dt``
        whatever the chunking.

    Notes
    -----
    The OU components start from their stationary law (the flicker part is stationary from
    ``t = 0``); the random walk and the drift start at 0. The state is ``n_components + 1``
    numbers plus the time bookkeeping and the coefficients of the current grid.
    """

    def __init__(self, spec: FrequencyNoiseSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self._corners, self._var = spec.flicker_components()
        self._lam = 2.0 * math.pi * self._corners
        self._ou: FloatArray = rng.standard_normal(self._corners.size) * np.sqrt(self._var)
        self._rw = 0.0
        self._t_origin_s = 0.0
        self._n_since_origin = 0
        self._grid: _Grid | None = None

    # ------------------------------------------------------------------ state
    @property
    def time_s(self) -> float:
        """Time since creation (start of the next sample's interval), s."""
        if self._grid is None:
            return self._t_origin_s
        return self._t_origin_s + self._n_since_origin * self._grid.dt_s

    @property
    def state(self) -> tuple[FloatArray, float]:
        """Copy of the dynamic state: OU values and the random-walk value at :attr:`time_s`."""
        return self._ou.copy(), self._rw

    @property
    def n_components(self) -> int:
        """Number of OU processes in the flicker approximation."""
        return int(self._corners.size)

    def _rebase_time(self) -> None:
        self._t_origin_s = self.time_s
        self._n_since_origin = 0

    def _grid_for(self, dt_s: float) -> _Grid:
        if self._grid is not None and self._grid.dt_s == dt_s:
            return self._grid
        self._rebase_time()
        spec = self.spec
        u = self._lam * dt_s
        a = np.exp(-u)
        one_m_a = -np.expm1(-u)
        c = one_m_a / u
        d = one_m_a / (u * (1.0 + a))
        innov_var = self._var * (-np.expm1(-2.0 * u))
        # Var[mean] − d² Var[innovation] = (v/u²) (2 g_int(u) − (1−a)³/(1+a))
        ou_resid = self._var / u**2 * (2.0 * _g_int(u) - one_m_a**3 / (1.0 + a))
        q = spec.rw_diffusion_per_s
        resid_var = (
            spec.white_fm_h0 / (2.0 * dt_s)
            + q * dt_s / 12.0
            + float(np.sum(np.maximum(ou_resid, 0.0)))
        )
        self._grid = _Grid(
            dt_s=dt_s,
            decay=a,
            innov_std=np.sqrt(innov_var),
            mean_coef=c,
            innov_coef=d,
            rw_std=math.sqrt(q * dt_s),
            resid_std=math.sqrt(resid_var),
        )
        return self._grid

    # ----------------------------------------------------------------- output
    def sample(self, n: int, dt_s: float) -> FloatArray:
        """The next ``n`` values of ``y``, each the mean over one interval of length ``dt_s``.

        Parameters
        ----------
        n
            Number of samples (``>= 0``).
        dt_s
            Grid step (s, ``> 0``); may differ from the previous call's — the slow components
            continue exactly from where the previous call (or :meth:`skip`) left them.

        Returns
        -------
        numpy.ndarray
            ``float64`` array of shape ``(n,)``.
        """
        n = int(n)
        dt_s = float(dt_s)
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
        if n == 0:
            return np.zeros(0)
        g = self._grid_for(dt_s)
        spec = self.spec
        m = self.n_components
        has_rw = spec.random_walk_fm_h_2 > 0.0
        has_resid = g.resid_std > 0.0
        n_cols = m + int(has_rw) + int(has_resid)
        if n_cols:
            # sample-major draw: the stream is consumed sample by sample (chunking-invariant)
            z = self.rng.standard_normal((n, n_cols))
            out, self._rw = _interval_means(
                z, g.innov_std, g.decay, g.mean_coef, g.innov_coef, self._ou,
                g.rw_std if has_rw else 0.0, self._rw, has_rw, g.resid_std, has_resid,
            )  # fmt: skip
        else:
            out = np.zeros(n)
        if spec.drift_per_s != 0.0:
            k = self._n_since_origin + np.arange(n, dtype=float)
            out += spec.drift_per_s * (self._t_origin_s + (k + 0.5) * dt_s)
        self._n_since_origin += n
        return out

    def skip(self, duration_s: float) -> None:
        """Advance the state by ``duration_s`` without producing samples (exact).

        The OU components get their exact conditional law ``a x + N(0, v (1 − a²))``, the random
        walk ``+ N(0, q T)``; white FM has no state. Consumes ``n_components + 1`` normals.
        """
        duration_s = float(duration_s)
        if not (duration_s >= 0.0 and math.isfinite(duration_s)):
            raise ValueError(f"duration_s must be finite and >= 0, got {duration_s!r}")
        if duration_s == 0.0:
            return
        self._rebase_time()
        self._grid = None
        self._t_origin_s += duration_s
        m = self.n_components
        has_rw = self.spec.random_walk_fm_h_2 > 0.0
        if m or has_rw:
            z = self.rng.standard_normal(m + int(has_rw))
            if m:
                u = self._lam * duration_s
                a = np.exp(-u)
                self._ou = a * self._ou + z[:m] * np.sqrt(self._var * (-np.expm1(-2.0 * u)))
            if has_rw:
                self._rw += float(z[m]) * math.sqrt(self.spec.rw_diffusion_per_s * duration_s)


def spec_for_allan(
    *,
    bias_instability_y: float,
    tau_bi_s: float,
    flicker_fraction: float = 0.5,
    convention: Literal["sigma_min", "ieee952"] = "sigma_min",
    drift_per_s: float = 0.0,
    flicker_f_min_hz: float = 1e-5,
    flicker_f_max_hz: float = 1e3,
) -> FrequencyNoiseSpec:
    """Noise levels whose Allan deviation has its minimum at ``tau_bi_s``.

    With ``σ²(τ) = A/τ + F + Cτ`` (``A = h0/2``, ``F = 2 ln2 h_-1``, ``C = (2π²/3) h_-2``) the
    minimum is at ``τ* = sqrt(A/C)`` with ``σ²_min = F + 2 sqrt(AC)``. Given ``σ_min``, ``τ*``
    and the flicker share ``φ = F / σ²_min``:
    ``A = (1 − φ) σ²_min τ*/2``, ``C = (1 − φ) σ²_min / (2 τ*)``, ``F = φ σ²_min``.

    Parameters
    ----------
    bias_instability_y
        Bias instability of ``y`` (dimensionless), see ``convention``.
    tau_bi_s
        Averaging time of the Allan minimum (s).
    flicker_fraction
        ``φ`` in ``[0, 1)``: share of the Allan *variance* at the minimum due to flicker FM
        (0: a sharp V of white and random-walk FM; → 1: a flat floor, the white level → 0).
        It fixes the (derived) white-FM level: ``sqrt(A) = σ_min sqrt((1 − φ) τ*/2)``.
    convention
        ``"sigma_min"`` (default): ``bias_instability_y`` is the minimum of the Allan deviation
        (the curve feature the thesis quotes). ``"ieee952"``: it is IEEE 952's
        ``B = σ_min / 0.664``, so the minimum is ``0.664 · bias_instability_y``.
    drift_per_s, flicker_f_min_hz, flicker_f_max_hz
        Passed to :class:`FrequencyNoiseSpec` (a drift moves the minimum; keep it 0 to hit the
        targets). The flicker band should satisfy ``f_min <~ 0.1/τ*`` and ``f_max >~ 1/τ*``.

    Returns
    -------
    FrequencyNoiseSpec
    """
    if not (bias_instability_y > 0.0 and math.isfinite(bias_instability_y)):
        raise ValueError(f"bias_instability_y must be > 0, got {bias_instability_y!r}")
    if not (tau_bi_s > 0.0 and math.isfinite(tau_bi_s)):
        raise ValueError(f"tau_bi_s must be > 0, got {tau_bi_s!r}")
    if not (0.0 <= flicker_fraction < 1.0):
        raise ValueError(f"flicker_fraction must be in [0, 1), got {flicker_fraction!r}")
    if convention == "sigma_min":
        sigma_min = bias_instability_y
    elif convention == "ieee952":
        sigma_min = IEEE952_BI_FACTOR * bias_instability_y
    else:
        raise ValueError(f"convention must be 'sigma_min' or 'ieee952', got {convention!r}")
    var_min = sigma_min**2
    a_white = (1.0 - flicker_fraction) * var_min * tau_bi_s / 2.0
    c_rw = (1.0 - flicker_fraction) * var_min / (2.0 * tau_bi_s)
    return FrequencyNoiseSpec(
        white_fm_h0=2.0 * a_white,
        flicker_fm_h_1=flicker_fraction * var_min / _TWO_LN2,
        random_walk_fm_h_2=c_rw * 3.0 / (2.0 * math.pi**2),
        drift_per_s=drift_per_s,
        flicker_f_min_hz=flicker_f_min_hz,
        flicker_f_max_hz=flicker_f_max_hz,
    )


def gyro_noise_spec(
    *,
    bias_instability_deg_per_h: float,
    tau_bi_s: float,
    f0_hz: float,
    scale_factor_hz_per_dps: float,
    flicker_fraction: float = 0.5,
    convention: Literal["sigma_min", "ieee952"] = "sigma_min",
    flicker_f_min_hz: float = 1e-5,
    flicker_f_max_hz: float = 1e3,
) -> FrequencyNoiseSpec:
    """:func:`spec_for_allan` in gyro units.

    The rate-equivalent noise of one mode is ``Ω = δf / SF`` (°/s) and ``y = δf / f0``, so
    ``σ_y = σ_Ω · SF / f0`` with ``σ_Ω`` in °/s (``bias_instability_deg_per_h / 3600``).

    Parameters
    ----------
    bias_instability_deg_per_h
        Bias instability of the rate (°/h), ``convention`` as in :func:`spec_for_allan`.
    tau_bi_s
        Averaging time of the Allan minimum (s).
    f0_hz
        Resonance frequency of the mode (Hz).
    scale_factor_hz_per_dps
        Frequency shift per °/s of that mode (Hz per °/s; thesis: 2.78e-3).
    flicker_fraction, convention, flicker_f_min_hz, flicker_f_max_hz
        As in :func:`spec_for_allan`.
    """
    if not (f0_hz > 0.0 and scale_factor_hz_per_dps > 0.0):
        raise ValueError("f0_hz and scale_factor_hz_per_dps must be > 0")
    return spec_for_allan(
        bias_instability_y=bias_instability_deg_per_h / 3600.0 * scale_factor_hz_per_dps / f0_hz,
        tau_bi_s=tau_bi_s,
        flicker_fraction=flicker_fraction,
        convention=convention,
        flicker_f_min_hz=flicker_f_min_hz,
        flicker_f_max_hz=flicker_f_max_hz,
    )
