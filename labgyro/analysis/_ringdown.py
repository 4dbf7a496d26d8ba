"""Ring-down: fit the complex envelope of a freely decaying resonance.

After the drive is switched off, a demodulator still referenced at the drive frequency
``f_ref`` sees ``Z(t) = A exp((−1/τ + j 2π Δf)(t − t0)) + B``: an amplitude decaying with the
amplitude time constant ``τ`` and rotating at the offset ``Δf`` of the free (damped)
oscillation from the reference. ``Q = π f0 τ`` with ``f0 = f_ref + Δf``; the feedthrough has
gone with the drive, so the fit needs no background model beyond a constant ``B`` (analysis.md:
no gain in record length beyond about three decay times).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["RingdownFit", "fit_ringdown"]


@dataclass(frozen=True)
class RingdownFit:
    """Decay time, frequency offset and the derived Q and f0, with 1-sigma errors."""

    tau_s: float
    tau_err_s: float
    freq_offset_hz: float
    freq_offset_err_hz: float
    f_ref_hz: float
    amplitude: complex
    offset: complex
    residual_rms: float
    n_points: int

    @property
    def f0_hz(self) -> float:
        """Free-oscillation frequency ``f_ref + Δf`` (Hz)."""
        return self.f_ref_hz + self.freq_offset_hz

    @property
    def q(self) -> float:
        """``π f0 τ``."""
        return math.pi * self.f0_hz * self.tau_s

    @property
    def q_err(self) -> float:
        """1-sigma error of Q (from τ; the frequency error is negligible)."""
        return math.pi * self.f0_hz * self.tau_err_s


def fit_ringdown(t_s: npt.ArrayLike, z: npt.ArrayLike, f_ref_hz: float) -> RingdownFit:
    """Fit ``A exp((−1/τ + j2πΔf) t) + B`` to a complex decay (``t`` from the fit start).

    Raises
    ------
    ValueError
        Fewer than 20 points, non-finite data, or no decay in the record.
    """
    from scipy.optimize import least_squares  # on first use (scipy: ~0.4 s of a report's start-up)

    t = np.asarray(t_s, dtype=float)
    zz = np.asarray(z, dtype=complex)
    if t.size < 20 or t.size != zz.size:
        raise ValueError(f"a ring-down fit needs >= 20 matching points, got {t.size}/{zz.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(zz))):
        raise ValueError("ring-down data contain non-finite values")
    t = t - t[0]
    mag = np.abs(zz)
    keep = mag > 0.05 * mag[0]  # the log slope only where the signal stands above the floor
    if keep.sum() < 10:
        raise ValueError("no decay: the signal is at the noise floor from the start")
    slope, _ = np.polyfit(t[keep], np.log(mag[keep]), 1)
    if slope >= 0:
        raise ValueError("no decay in the record (amplitude does not fall)")
    tau0 = -1.0 / slope
    ph = np.unwrap(np.angle(zz[keep]))
    dphi, _ = np.polyfit(t[keep], ph, 1)
    df0 = dphi / (2 * math.pi)
    scale = float(mag[0])

    def model(p: np.ndarray) -> np.ndarray:
        tau = tau0 * math.exp(p[0])
        df = df0 + p[1] / tau0
        a = scale * complex(p[2], p[3])
        b = scale * complex(p[4], p[5])
        return np.asarray(a * np.exp((-1.0 / tau + 2j * math.pi * df) * t) + b)

    def resid(p: np.ndarray) -> np.ndarray:
        r = (model(p) - zz) / scale
        return np.concatenate([r.real, r.imag])

    a0 = zz[0] / scale
    p0 = np.array([0.0, 0.0, a0.real, a0.imag, 0.0, 0.0])
    sol = least_squares(resid, p0, method="lm", x_scale="jac")
    dof = max(1, 2 * t.size - p0.size)
    s2 = float(np.sum(sol.fun**2)) / dof
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * s2
    tau = tau0 * math.exp(sol.x[0])
    return RingdownFit(
        tau_s=tau,
        tau_err_s=tau * math.sqrt(max(cov[0, 0], 0.0)),
        freq_offset_hz=df0 + sol.x[1] / tau0,
        freq_offset_err_hz=math.sqrt(max(cov[1, 1], 0.0)) / tau0,
        f_ref_hz=float(f_ref_hz),
        amplitude=scale * complex(sol.x[2], sol.x[3]),
        offset=scale * complex(sol.x[4], sol.x[5]),
        residual_rms=float(math.sqrt(s2 / 2.0)) * scale,
        n_points=int(t.size),
    )
