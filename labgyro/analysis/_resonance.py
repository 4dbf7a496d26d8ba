"""Fit of a mechanical resonance seen through a lock-in amplifier frequency sweep.

A lock-in sweeps the drive frequency across the resonance and records the complex
demodulator output ``z = X + jY`` (Vrms) at each frequency. The signal is the motional
resonance plus a complex feedthrough background (parasitic capacitance current, which is
proportional to frequency, hence constant plus linear over a narrow span). Instead of the
5th-order polynomial of the thesis we fit the physical model

.. math::

    Z(f) = a \\, \\frac{j f f_0 / Q}{f_0^2 - f^2 + j f f_0 / Q} + b_0 + b_1 (f - f_{ref})

by non-linear least squares on both quadratures (8 real parameters: ``f0``, ``Q``, and the
real and imaginary parts of ``a``, ``b0``, ``b1``), which reaches the Cramér–Rao bound.
``a`` is the motional response at ``f = f0`` and ``f_ref`` is fixed to the mean of the
swept frequencies.

The fit is seeded by :func:`phase_crossing_seed` (±90° crossings of the phase of the
response about the centre of its resonance circle, which is insensitive to a constant
background), refined by a linear least-squares step for ``a, b0, b1`` and finished by a
Levenberg–Marquardt fit with an analytic Jacobian in well-conditioned scaled parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from scipy.optimize import OptimizeResult

__all__ = [
    "ResonanceFit",
    "feedthrough_capacitance_f",
    "fit_resonance",
    "phase_crossing_seed",
    "resonance_crb",
    "resonance_model",
]

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: Names of the 8 real parameters, in the order of :attr:`ResonanceFit.covariance`.
PARAMETER_NAMES: tuple[str, ...] = (
    "f0_hz",
    "q",
    "amplitude_real",
    "amplitude_imag",
    "background_real",
    "background_imag",
    "background_slope_real",
    "background_slope_imag",
)

_MIN_POINTS = 10
_N_PARAMS = 8
#: Largest condition number of the scaled Jacobian for which the fit is considered determined.
_MAX_COND = 1e10
#: Minimum significance |a| / sigma(|a|) of the motional amplitude for a resonance to count.
_MIN_AMPLITUDE_SIGNIFICANCE = 5.0


# --------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------


def _lorentzian(f: FloatArray, f0: float, q: float) -> tuple[ComplexArray, ComplexArray]:
    """Normalised response ``L = N / D`` and its denominator ``D``."""
    num: ComplexArray = np.asarray(1j * f * (f0 / q), dtype=np.complex128)
    den: ComplexArray = (f0 - f) * (f0 + f) + num  # (f0 - f)(f0 + f) keeps precision near f0
    return num / den, den


def resonance_model(
    freq_hz: npt.ArrayLike,
    f0_hz: float,
    q: float,
    amplitude: complex,
    background: complex,
    background_slope_per_hz: complex,
    f_ref_hz: float,
) -> ComplexArray:
    """Complex lock-in response of a resonance plus a linear complex background.

    .. math::

        Z(f) = a \\, \\frac{j f f_0 / Q}{f_0^2 - f^2 + j f f_0 / Q} + b_0 + b_1 (f - f_{ref})

    Parameters
    ----------
    freq_hz : array_like
        Drive frequencies (Hz).
    f0_hz : float
        Resonance frequency (Hz), > 0.
    q : float
        Quality factor, > 0.
    amplitude : complex
        Motional response ``a`` at ``f = f0`` (Vrms).
    background : complex
        Feedthrough background ``b0`` at ``f_ref_hz`` (Vrms).
    background_slope_per_hz : complex
        Background slope ``b1`` (Vrms / Hz).
    f_ref_hz : float
        Reference frequency of the background (Hz).

    Returns
    -------
    numpy.ndarray
        Complex model ``Z(f)``, same shape as ``freq_hz``.
    """
    f = np.asarray(freq_hz, dtype=np.float64)
    lor, _ = _lorentzian(f, float(f0_hz), float(q))
    return (
        complex(amplitude) * lor
        + complex(background)
        + complex(background_slope_per_hz) * (f - float(f_ref_hz))
    )


# --------------------------------------------------------------------------------------
# Scaled parameterisation and Jacobian
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Scaling:
    """Map between scaled optimiser variables ``x`` and physical parameters.

    ``f0 = f0_s + gw * x0``, ``q = q_s * exp(x1)``, ``a = s (x2 + j x3)``,
    ``b0 = s (x4 + j x5)``, ``b1 = s / hs (x6 + j x7)``; residuals are divided by ``s``.
    """

    f0_s: float
    q_s: float
    gw: float  # linewidth of the seed (Hz)
    s: float  # signal scale (Vrms)
    hs: float  # half span of the sweep (Hz)

    def to_physical(self, x: FloatArray) -> tuple[float, float, complex, complex, complex]:
        f0 = self.f0_s + self.gw * float(x[0])
        q = self.q_s * math.exp(min(max(float(x[1]), -60.0), 60.0))
        a = self.s * complex(x[2], x[3])
        b0 = self.s * complex(x[4], x[5])
        b1 = self.s / self.hs * complex(x[6], x[7])
        return f0, q, a, b0, b1

    def to_scaled(self, f0: float, q: float, a: complex, b0: complex, b1: complex) -> FloatArray:
        b1s = b1 * self.hs / self.s
        return np.array(
            [
                (f0 - self.f0_s) / self.gw,
                math.log(q / self.q_s),
                a.real / self.s,
                a.imag / self.s,
                b0.real / self.s,
                b0.imag / self.s,
                b1s.real,
                b1s.imag,
            ]
        )

    def jacobian_diag(self, q: float) -> FloatArray:
        """``d(physical)/d(scaled)`` at the point where the quality factor is ``q``."""
        s, hs = self.s, self.hs
        return np.array([self.gw, q, s, s, s, s, s / hs, s / hs])


def _complex_columns(
    f: FloatArray, u: FloatArray, f0: float, q: float, a: complex, sc: _Scaling
) -> tuple[ComplexArray, ComplexArray]:
    """Model / s and its derivative columns with respect to the scaled variables."""
    lor, den = _lorentzian(f, f0, q)
    num = lor * den
    den2 = den * den
    dl_df0 = -(1j * f / q) * (f0 * f0 + f * f) / den2
    dl_dq = -(num / q) * ((f0 - f) * (f0 + f)) / den2
    cols = np.empty((f.size, _N_PARAMS), dtype=np.complex128)
    a_s = a / sc.s
    cols[:, 0] = a_s * dl_df0 * sc.gw
    cols[:, 1] = a_s * dl_dq * q
    cols[:, 2] = lor
    cols[:, 3] = 1j * lor
    cols[:, 4] = 1.0
    cols[:, 5] = 1j
    cols[:, 6] = u
    cols[:, 7] = 1j * u
    return lor, cols


def _stack(c: ComplexArray) -> FloatArray:
    return np.concatenate([c.real, c.imag], axis=0)


def _scaled_jacobian(
    f: FloatArray, u: FloatArray, f0: float, q: float, a: complex, sc: _Scaling
) -> FloatArray:
    _, cols = _complex_columns(f, u, f0, q, a, sc)
    return _stack(cols)


def _covariance_from_jacobian(
    js: FloatArray, diag: FloatArray, s: float, variance: float
) -> tuple[FloatArray, float]:
    """Physical covariance ``variance * (J^T J)^-1`` from the scaled Jacobian (SVD based).

    Returns the covariance and the condition number of the scaled Jacobian.
    """
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    inv_sv2 = np.where(sv > 0, 1.0 / np.maximum(sv, 1e-300) ** 2, 0.0)
    cov_s = (vt.T * inv_sv2) @ vt
    cov = cov_s * np.outer(diag, diag) * (variance / (s * s))
    cov = 0.5 * (cov + cov.T)
    return cov, cond


# --------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------


def _validate(freq_hz: npt.ArrayLike, z: npt.ArrayLike) -> tuple[FloatArray, ComplexArray]:
    """Check a sweep and return it as float / complex arrays in increasing frequency."""
    f = np.asarray(freq_hz)
    zz = np.asarray(z)
    if f.ndim != 1 or zz.ndim != 1:
        raise ValueError(f"freq_hz and z must be 1-D arrays, got shapes {f.shape} and {zz.shape}")
    if np.iscomplexobj(f):
        raise ValueError("freq_hz must be real-valued")
    if f.size != zz.size:
        raise ValueError(f"freq_hz and z must have equal lengths, got {f.size} and {zz.size}")
    if f.size < _MIN_POINTS:
        raise ValueError(f"a resonance fit needs at least {_MIN_POINTS} points, got {f.size}")
    try:
        f = f.astype(np.float64)
        zz = zz.astype(np.complex128)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"freq_hz and z must be numeric: {exc}") from exc
    bad_f = ~np.isfinite(f)
    if bad_f.any():
        raise ValueError(
            f"freq_hz has {int(bad_f.sum())} non-finite value(s), first at index "
            f"{int(np.argmax(bad_f))}"
        )
    bad_z = ~np.isfinite(zz)
    if bad_z.any():
        raise ValueError(
            f"z has {int(bad_z.sum())} non-finite value(s), first at index {int(np.argmax(bad_z))}"
        )
    df = np.diff(f)
    if np.all(df < 0):
        f = f[::-1].copy()
        zz = zz[::-1].copy()
    elif not np.all(df > 0):
        i = int(np.argmax(df <= 0)) if df[0] > 0 else int(np.argmax(df >= 0))
        raise ValueError(
            "freq_hz must be strictly monotonic (increasing or decreasing); it is not at "
            f"index {i + 1} ({f[i]!r} Hz -> {f[i + 1]!r} Hz)"
        )
    if f[0] <= 0:
        raise ValueError(f"freq_hz must be positive, got minimum {f[0]!r} Hz")
    return f, zz


# --------------------------------------------------------------------------------------
# Seeding
# --------------------------------------------------------------------------------------


def _smooth(y: FloatArray, w: int) -> FloatArray:
    """Centred moving average of odd width ``w`` (edges use the available points)."""
    if w <= 1:
        return y
    kernel = np.ones(w)
    num = np.convolve(y, kernel, mode="same")
    den = np.convolve(np.ones_like(y), kernel, mode="same")
    return np.asarray(num / den, dtype=np.float64)


def _linear_background(f: FloatArray, z: ComplexArray, idx: npt.NDArray[np.intp]) -> ComplexArray:
    """Complex line fitted to ``z[idx]`` and evaluated on all of ``f``."""
    fm = float(np.mean(f))
    hs = max(0.5 * float(f[-1] - f[0]), 1e-300)
    u = (f - fm) / hs
    basis = np.stack([np.ones_like(u), u], axis=1).astype(np.complex128)
    coef, *_ = np.linalg.lstsq(basis[idx], z[idx], rcond=None)
    return np.asarray(basis @ coef, dtype=np.complex128)


def _crossing(x: FloatArray, y: FloatArray, i0: int, level: float, step: int) -> float | None:
    """First ``x`` where ``y`` (starting above ``level`` at ``i0``) falls to ``level``.

    Walks from ``i0`` in direction ``step`` (±1) and interpolates linearly.
    """
    n = y.size
    i = i0
    while 0 <= i + step < n:
        j = i + step
        if y[j] <= level:
            dy = y[i] - y[j]
            t = 0.0 if dy <= 0 else (y[i] - level) / dy
            return float(x[i] + t * (x[j] - x[i]))
        i = j
    return None


def _width_from_profile(
    f: FloatArray, prof: FloatArray, i_pk: int, level: float
) -> tuple[float, float] | None:
    """Centre and full width of ``prof`` at ``level`` around its peak ``i_pk``."""
    lo = _crossing(f, prof, i_pk, level, -1)
    hi = _crossing(f, prof, i_pk, level, +1)
    fpk = float(f[i_pk])
    if lo is not None and hi is not None:
        return 0.5 * (lo + hi), hi - lo
    if lo is not None:
        return fpk, 2.0 * (fpk - lo)
    if hi is not None:
        return fpk, 2.0 * (hi - fpk)
    return None


def _magnitude_candidate(f: FloatArray, zm: ComplexArray, w: int) -> tuple[float, float] | None:
    """(f0, linewidth) from the peak and half-power width of ``|zm|^2``."""
    p = _smooth(np.abs(zm) ** 2, w)
    i_pk = int(np.argmax(p))
    return _width_from_profile(f, p, i_pk, 0.5 * float(p[i_pk]))


def _circle_candidate(f: FloatArray, zm: ComplexArray, w: int) -> tuple[float, float] | None:
    """(f0, linewidth) from the ±90° crossings of the phase about the resonance circle.

    The motional term traces a circle in the complex plane; its phase about the circle
    centre is ``theta0 ∓ 2 arctan(2 Q (f - f0) / f0)``. A constant background only moves
    the circle, so the phase steepest point (``f0``) and the points ±90° away from it
    (``f0 ± f0 / (2 Q)``) are independent of it.
    """
    x, y = zm.real, zm.imag
    basis = np.stack([x, y, np.ones_like(x)], axis=1)
    rhs = -(x * x + y * y)
    try:
        (d, e, _), *_ = np.linalg.lstsq(basis, rhs, rcond=None)
    except np.linalg.LinAlgError:
        return None
    centre = complex(-0.5 * d, -0.5 * e)
    if not np.isfinite(centre):
        return None
    theta = np.unwrap(np.angle(zm - centre))
    speed = _smooth(np.abs(np.diff(theta)) / np.diff(f), w)
    i_pk = int(np.argmax(speed))
    fm = 0.5 * (f[:-1] + f[1:])
    theta_m = 0.5 * (theta[:-1] + theta[1:])
    # distance in phase from the steepest point, as a profile peaking at the crossing
    prof = np.pi - np.abs(theta_m - theta_m[i_pk])
    return _width_from_profile(fm, prof, i_pk, np.pi / 2)


def _linear_step(
    f: FloatArray, z: ComplexArray, u: FloatArray, f0: float, q: float
) -> tuple[ComplexArray, float]:
    """For fixed ``f0, q`` solve ``a, b0, b1*hs`` by complex least squares; return cost too."""
    lor, _ = _lorentzian(f, f0, q)
    basis = np.stack([lor, np.ones_like(lor), u.astype(np.complex128)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, z, rcond=None)
    r = z - basis @ coef
    return np.asarray(coef, dtype=np.complex128), float(np.vdot(r, r).real)


def _seed(f: FloatArray, z: ComplexArray) -> tuple[float, float]:
    """Seed (f0, Q) for a validated sweep (see :func:`phase_crossing_seed`)."""
    n = f.size
    span = float(f[-1] - f[0])
    fm = float(np.mean(f))
    hs = 0.5 * span
    u = (f - fm) / hs
    step = span / (n - 1)
    k = max(3, n // 10)
    edges = np.concatenate([np.arange(k), np.arange(n - k, n)])
    bg = _linear_background(f, z, edges)
    widths = sorted({1, max(1, (n // 50) | 1)})

    tried: dict[tuple[float, float], float] = {}

    def consider(cand: tuple[float, float] | None) -> None:
        if cand is None:
            return
        f0, gw = cand
        if not (np.isfinite(f0) and np.isfinite(gw)):
            return
        f0 = min(max(f0, float(f[0])), float(f[-1]))
        gw = min(max(abs(gw), 0.5 * step), 4.0 * span)
        q = f0 / gw
        key = (f0, q)
        if key not in tried:
            tried[key] = _linear_step(f, z, u, f0, q)[1]

    for _ in range(2):
        zm = z - bg
        for w in widths:
            consider(_circle_candidate(f, zm, w))
            consider(_magnitude_candidate(f, zm, w))
        if not tried:
            break
        f0_best, q_best = min(tried, key=tried.__getitem__)
        # quick scan of Q around the best candidate: the width estimates can be biased
        for factor in (0.25, 0.5, 2.0, 4.0):
            consider((f0_best, f0_best / (q_best * factor)))
        f0_best, q_best = min(tried, key=tried.__getitem__)
        coef, _ = _linear_step(f, z, u, f0_best, q_best)
        bg = coef[1] + coef[2] * u  # background from the full linear model, for the next pass
    if not tried:
        raise ValueError(
            "no resonance in span: neither the phase of the response nor |z - background| "
            "shows a peak with a measurable width"
        )
    f0_best, q_best = min(tried, key=tried.__getitem__)
    return f0_best, q_best


def phase_crossing_seed(freq_hz: npt.ArrayLike, z: npt.ArrayLike) -> tuple[float, float]:
    """Initial guess of ``(f0, Q)`` that is robust to a large complex background.

    The linear complex background is first estimated from the sweep edges and removed.
    Candidates are then taken from (i) the ±90° crossings of the phase of the response about
    the centre of its resonance circle (the centre frequency is where that phase changes
    fastest, the −90° crossing of the displacement; a constant background only shifts the
    circle), and (ii) the peak and half-power width of ``|z - background|``. Each candidate
    is scored by the residual of the linear least-squares fit of ``a, b0, b1`` at fixed
    ``(f0, Q)``, the background is re-estimated from the best one and the procedure repeated
    once.

    Parameters
    ----------
    freq_hz : array_like
        Strictly monotonic drive frequencies (Hz), at least 10 points.
    z : array_like
        Complex demodulator output ``X + jY`` (Vrms) at each frequency.

    Returns
    -------
    tuple of float
        ``(f0_hz, q)`` seed, ``f0_hz`` inside the swept span.

    Raises
    ------
    ValueError
        If the input is invalid or no resonance can be located.
    """
    f, zz = _validate(freq_hz, z)
    return _seed(f, zz)


# --------------------------------------------------------------------------------------
# Fit result
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResonanceFit:
    """Result of :func:`fit_resonance`.

    The fitted model is

    .. math::

        Z(f) = a \\, \\frac{j f f_0 / Q}{f_0^2 - f^2 + j f f_0 / Q} + b_0 + b_1 (f - f_{ref})

    Attributes
    ----------
    f0_hz : float
        Resonance frequency (Hz).
    f0_err_hz : float
        1-sigma uncertainty of ``f0_hz`` (Hz) from the covariance.
    q : float
        Quality factor.
    q_err : float
        1-sigma uncertainty of ``q``.
    amplitude : complex
        Motional response ``a`` at ``f = f0`` (Vrms).
    background : complex
        Feedthrough background ``b0`` at ``f_ref_hz`` (Vrms).
    background_slope_per_hz : complex
        Background slope ``b1`` (Vrms / Hz).
    f_ref_hz : float
        Reference frequency of the background: mean of the swept frequencies (Hz).
    residual_rms : float
        RMS of ``|z - model| / sqrt(2)``, i.e. the residual per quadrature (Vrms).
    n_points : int
        Number of points in the sweep.
    covariance : numpy.ndarray
        8x8 covariance of ``[f0, q, Re a, Im a, Re b0, Im b0, Re b1, Im b1]``:
        ``(J^T J)^-1 s^2`` with ``s^2 = RSS / (2N - 8)`` or ``sigma^2`` if given.
    """

    f0_hz: float
    f0_err_hz: float
    q: float
    q_err: float
    amplitude: complex
    background: complex
    background_slope_per_hz: complex
    f_ref_hz: float
    residual_rms: float
    n_points: int
    covariance: FloatArray = field(repr=False, compare=False)

    @property
    def linewidth_hz(self) -> float:
        """Full width at half power ``f0 / Q`` (Hz)."""
        return self.f0_hz / self.q

    def model(self, freq_hz: npt.ArrayLike) -> ComplexArray:
        """Complex fitted model evaluated at ``freq_hz``.

        Parameters
        ----------
        freq_hz : array_like
            Frequencies (Hz).

        Returns
        -------
        numpy.ndarray
            Complex model values (Vrms).
        """
        return resonance_model(
            freq_hz,
            self.f0_hz,
            self.q,
            self.amplitude,
            self.background,
            self.background_slope_per_hz,
            self.f_ref_hz,
        )

    def background_at(self, freq_hz: float) -> complex:
        """Background ``b0 + b1 (f - f_ref)`` at one frequency.

        Parameters
        ----------
        freq_hz : float
            Frequency (Hz).

        Returns
        -------
        complex
            Background (Vrms).
        """
        return complex(
            self.background + self.background_slope_per_hz * (float(freq_hz) - self.f_ref_hz)
        )

    def residuals(self, freq_hz: npt.ArrayLike, z: npt.ArrayLike) -> ComplexArray:
        """Complex residuals ``z - model(freq_hz)``.

        Parameters
        ----------
        freq_hz : array_like
            Frequencies (Hz).
        z : array_like
            Measured complex response (Vrms), same shape as ``freq_hz``.

        Returns
        -------
        numpy.ndarray
            Complex residuals (Vrms).
        """
        zz = np.asarray(z, dtype=np.complex128)
        return np.asarray(zz - self.model(freq_hz), dtype=np.complex128)


# --------------------------------------------------------------------------------------
# Fit
# --------------------------------------------------------------------------------------


def fit_resonance(
    freq_hz: npt.ArrayLike, z: npt.ArrayLike, *, sigma: float | None = None
) -> ResonanceFit:
    """Fit a complex Lorentzian plus linear complex background to a lock-in sweep.

    The model is

    .. math::

        Z(f) = a \\, \\frac{j f f_0 / Q}{f_0^2 - f^2 + j f f_0 / Q} + b_0 + b_1 (f - f_{ref})

    with complex ``a`` (motional response at ``f0``), complex ``b0``, ``b1`` (per Hz), real
    ``f0 > 0`` and ``Q > 0``; ``f_ref`` is the mean of ``freq_hz`` and is not fitted. The
    in-phase and quadrature residuals are minimised jointly (non-linear least squares,
    Levenberg–Marquardt with analytic Jacobian) from the :func:`phase_crossing_seed` guess
    refined by a linear least-squares step for ``a, b0, b1``.

    Parameters
    ----------
    freq_hz : array_like
        Strictly monotonic drive frequencies (Hz), at least 10 points; a decreasing sweep
        is accepted.
    z : array_like
        Complex demodulator output ``X + jY`` (Vrms) at each frequency.
    sigma : float, optional
        Known noise standard deviation per quadrature (Vrms). If given, the covariance is
        ``sigma^2 (J^T J)^-1``; otherwise ``sigma^2`` is estimated as
        ``RSS / (2N - 8)``.

    Returns
    -------
    ResonanceFit
        Fitted parameters, 1-sigma uncertainties and covariance.

    Raises
    ------
    ValueError
        If the input is invalid (fewer than 10 points, non-finite values, unequal lengths,
        non-monotonic or non-positive frequencies, bad ``sigma``) or no resonance is found
        in the span (fitted ``f0`` outside the sweep, linewidth much wider than the span,
        amplitude not significant, parameters not determined).
    RuntimeError
        If the optimiser fails to converge.
    """
    if sigma is not None and not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive finite number, got {sigma!r}")
    f, zz = _validate(freq_hz, z)
    n = f.size
    span = float(f[-1] - f[0])
    f_ref = float(np.mean(f))
    hs = 0.5 * span
    u = (f - f_ref) / hs

    sc, x0 = _seeded_scaling(f, zz, u, hs)
    res = _solve(f, zz, u, sc, x0)
    x = np.asarray(res.x, dtype=np.float64)
    f0, q, a, b0, b1 = sc.to_physical(x)
    # A fit that wandered off (out of span, too wide, insignificant) means "no resonance";
    # those checks come first so that pure-noise sweeps give a ValueError.
    _check_in_span(f, f0, q)
    r = zz - resonance_model(f, f0, q, a, b0, b1, f_ref)
    rss = float(np.vdot(r, r).real)
    variance = sigma * sigma if sigma is not None else rss / (2 * n - _N_PARAMS)
    js = _scaled_jacobian(f, u, f0, q, a, sc)
    cov, cond = _covariance_from_jacobian(js, sc.jacobian_diag(q), sc.s, variance)
    if not np.isfinite(cond) or cond > _MAX_COND:
        raise ValueError(
            "no resonance in span: the fit parameters are not determined (Jacobian condition "
            f"number {cond:.3g}); the data look like background only"
        )
    _check_amplitude(a, cov, variance)
    if res.status <= 0:
        raise RuntimeError(f"resonance fit did not converge: {res.message}")
    cov.setflags(write=False)
    return ResonanceFit(
        f0_hz=f0,
        f0_err_hz=math.sqrt(max(float(cov[0, 0]), 0.0)),
        q=q,
        q_err=math.sqrt(max(float(cov[1, 1]), 0.0)),
        amplitude=a,
        background=b0,
        background_slope_per_hz=b1,
        f_ref_hz=f_ref,
        residual_rms=math.sqrt(rss / (2 * n)),
        n_points=n,
        covariance=cov,
    )


def _seeded_scaling(
    f: FloatArray, zz: ComplexArray, u: FloatArray, hs: float
) -> tuple[_Scaling, FloatArray]:
    """The starting point: phase-crossing seed, then a linear step for ``a, b0, b1``.

    Returns the scaling of the parameters (from the seed, so that every scaled parameter is
    of order one) and the scaled starting vector.
    """
    f0_s, q_s = _seed(f, zz)
    coef, _ = _linear_step(f, zz, u, f0_s, q_s)
    a_s, b0_s, b1_s = complex(coef[0]), complex(coef[1]), complex(coef[2]) / hs
    zmax = float(np.max(np.abs(zz)))
    if zmax == 0.0:
        raise ValueError("no resonance in span: z is identically zero")
    s = abs(a_s) if abs(a_s) > 1e-9 * zmax else zmax
    sc = _Scaling(f0_s=f0_s, q_s=q_s, gw=f0_s / q_s, s=s, hs=hs)
    return sc, sc.to_scaled(f0_s, q_s, a_s, b0_s, b1_s)


def _solve(
    f: FloatArray, zz: ComplexArray, u: FloatArray, sc: _Scaling, x0: FloatArray
) -> OptimizeResult:
    """Levenberg–Marquardt on the stacked in-phase and quadrature residuals (scaled)."""
    from scipy.optimize import least_squares  # on first use (scipy: ~0.4 s of a report's start-up)

    s, hs = sc.s, sc.hs
    zs = zz / s

    def fun(x: FloatArray) -> FloatArray:
        f0, q, a, b0, b1 = sc.to_physical(x)
        lor, _ = _lorentzian(f, f0, q)
        model = (a / s) * lor + (b0 / s) + (b1 * hs / s) * u
        return _stack(model - zs)

    def jac(x: FloatArray) -> FloatArray:
        f0, q, a, _, _ = sc.to_physical(x)
        return _scaled_jacobian(f, u, f0, q, a, sc)

    return least_squares(
        fun, x0, jac=jac, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400
    )


def _check_in_span(f: FloatArray, f0: float, q: float) -> None:
    """ "No resonance in span" when the fitted ``f0`` is outside the sweep or the line too wide."""
    span = float(f[-1] - f[0])
    if not (f[0] <= f0 <= f[-1]):
        raise ValueError(
            f"no resonance in span: fitted f0 = {f0:.6g} Hz lies outside the sweep "
            f"[{f[0]:.6g}, {f[-1]:.6g}] Hz"
        )
    if f0 / q > 2.0 * span:
        raise ValueError(
            f"no resonance in span: fitted linewidth {f0 / q:.4g} Hz is more than twice the "
            f"{span:.4g} Hz span (the sweep only sees a slope); sweep wider"
        )


def _check_amplitude(a: complex, cov: FloatArray, variance: float) -> None:
    """ "No resonance in span" when ``|a|`` is not significant against its uncertainty."""
    if abs(a) > 0:
        ua = np.array([a.real, a.imag]) / abs(a)
        var_abs_a = float(ua @ cov[2:4, 2:4] @ ua)
    else:
        var_abs_a = math.inf
    if variance > 0 and abs(a) < _MIN_AMPLITUDE_SIGNIFICANCE * math.sqrt(var_abs_a):
        raise ValueError(
            f"no resonance in span: motional amplitude |a| = {abs(a):.3g} Vrms is below "
            f"{_MIN_AMPLITUDE_SIGNIFICANCE:g} times its uncertainty "
            f"{math.sqrt(var_abs_a):.3g} Vrms"
        )


# --------------------------------------------------------------------------------------
# Cramér–Rao bound and feedthrough
# --------------------------------------------------------------------------------------


def resonance_crb(
    freq_hz: npt.ArrayLike,
    f0_hz: float,
    q: float,
    amplitude: complex,
    background: complex,
    background_slope_per_hz: complex,
    sigma: float,
) -> dict[str, float]:
    """Cramér–Rao 1-sigma bounds of the 8 real model parameters for a given sweep.

    The Fisher information of white Gaussian noise of standard deviation ``sigma`` in each
    quadrature is ``J^T J / sigma^2``, with ``J`` the Jacobian of the stacked real and
    imaginary model (see :func:`resonance_model`) with respect to
    ``[f0, q, Re a, Im a, Re b0, Im b0, Re b1, Im b1]``. ``f_ref`` is the mean of
    ``freq_hz``, as in :func:`fit_resonance`; ``background`` is ``b0`` at that reference.

    Parameters
    ----------
    freq_hz : array_like
        Swept frequencies (Hz).
    f0_hz, q : float
        Resonance frequency (Hz) and quality factor.
    amplitude : complex
        Motional response ``a`` at ``f0`` (Vrms).
    background : complex
        Background ``b0`` at the mean frequency (Vrms).
    background_slope_per_hz : complex
        Background slope ``b1`` (Vrms / Hz).
    sigma : float
        Noise standard deviation per quadrature (Vrms), > 0.

    Returns
    -------
    dict of str to float
        1-sigma bounds keyed by ``"f0_hz"``, ``"q"``, ``"amplitude_real"``,
        ``"amplitude_imag"``, ``"background_real"``, ``"background_imag"``,
        ``"background_slope_real"``, ``"background_slope_imag"`` (units of the parameter).
    """
    f = np.asarray(freq_hz, dtype=np.float64)
    if f.ndim != 1 or f.size < _MIN_POINTS // 2 + 1 or not np.all(np.isfinite(f)):
        raise ValueError("freq_hz must be a 1-D array of at least 6 finite frequencies")
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive finite number, got {sigma!r}")
    if not (f0_hz > 0 and q > 0):
        raise ValueError(f"f0_hz and q must be positive, got {f0_hz!r} and {q!r}")
    a = complex(amplitude)
    if a == 0:
        raise ValueError("amplitude must be nonzero (f0 and Q are undetermined otherwise)")
    f_ref = float(np.mean(f))
    hs = max(0.5 * float(np.max(f) - np.min(f)), 1e-300)
    u = (f - f_ref) / hs
    sc = _Scaling(f0_s=float(f0_hz), q_s=float(q), gw=float(f0_hz) / float(q), s=abs(a), hs=hs)
    js = _scaled_jacobian(f, u, float(f0_hz), float(q), a, sc)
    cov, _ = _covariance_from_jacobian(js, sc.jacobian_diag(float(q)), sc.s, sigma * sigma)
    return {name: math.sqrt(max(float(cov[i, i]), 0.0)) for i, name in enumerate(PARAMETER_NAMES)}


def feedthrough_capacitance_f(
    background: complex, freq_hz: float, drive_vrms: float, transimpedance_v_per_a: float
) -> float:
    """Parasitic feedthrough capacitance from the fitted background.

    The feedthrough current ``I = j 2 pi f C V_drive`` is converted by a transimpedance
    amplifier of gain ``G`` (V/A), so ``C = |b| / (2 pi f V_drive G)``.

    Parameters
    ----------
    background : complex
        Background at ``freq_hz`` (Vrms), e.g. :meth:`ResonanceFit.background_at`.
    freq_hz : float
        Frequency at which ``background`` applies (Hz), > 0.
    drive_vrms : float
        Drive amplitude (Vrms), > 0.
    transimpedance_v_per_a : float
        Transimpedance gain (V/A), > 0.

    Returns
    -------
    float
        Feedthrough capacitance (F).
    """
    for name, value in (
        ("freq_hz", freq_hz),
        ("drive_vrms", drive_vrms),
        ("transimpedance_v_per_a", transimpedance_v_per_a),
    ):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    b = complex(background)
    if not np.isfinite(b):
        raise ValueError(f"background must be finite, got {b!r}")
    return abs(b) / (2.0 * math.pi * freq_hz * drive_vrms * transimpedance_v_per_a)
