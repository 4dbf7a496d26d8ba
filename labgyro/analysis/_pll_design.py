"""PLL loop design for tracking a resonator (what the LabOne PLL advisor does, in closed form).

Near resonance the phase of the detected response lags the drive-frequency offset through the
mode's amplitude decay time ``τ = Q/(π f0)``: ``φ(s) = −G δf / (1 + s τ)`` with
``G = 360 τ · divisor · m`` degrees per hertz of oscillator frequency (``divisor`` = 2 for the
half-frequency 3ω drive; ``m`` = |motional| / |total| at resonance, the share of the detected
phase the motion moves when a feedthrough adds to it). A PI controller whose zero cancels the
mode's pole (``P = I τ``) leaves the open loop ``L(s) = G I / s · F(s)``: crossover
``ω_c = G I``, so ``I = 2π BW / G``. The detector filter ``F`` (``order`` RC stages of time
constant ``tc``) and the loop's update period cost phase; ``tc`` is chosen so that the phase
margin is ``margin_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PLLDesign", "design_pll"]


@dataclass(frozen=True)
class PLLDesign:
    """Gains, filter and the expected loop figures."""

    p_hz_per_deg: float
    i_hz2_per_deg: float
    tc_s: float
    order: int
    bandwidth_hz: float
    phase_margin_deg: float
    plant_gain_deg_per_hz: float
    tau_s: float
    update_period_s: float = 1e-3

    def _closed_loop(self) -> tuple[list[float], list[float]]:
        """Numerator and denominator of ``T = L / (1 + L)``, ``L = ω_c/s · F(s) · D(s)``
        with the detector filter ``F`` and the update delay ``D`` as a first-order Padé."""
        wc = 2 * math.pi * self.bandwidth_hz
        half = self.update_period_s / 2.0
        num = np.array([wc]) * np.array([-half / 2, 1.0])  # ω_c (1 − s h/2)
        den = np.array([1.0, 0.0])  # s
        den = np.polymul(den, [half / 2, 1.0])  # (1 + s h/2)
        for _ in range(self.order):
            den = np.polymul(den, [self.tc_s, 1.0])
        closed_den = np.polyadd(den, num)
        return list(num), list(closed_den)

    def step_t63_s(self) -> float:
        """Time the closed loop takes to reach 63 % of a frequency step (s).

        The step response of ``N/D`` from its poles ``p_k`` (distinct for these loops):
        ``y(t) = N(0)/D(0) + Σ N(p_k)/(p_k D'(p_k)) e^{p_k t}``, on the same 20001-point
        grid as ``scipy.signal.lti.step`` (which it falls back to for repeated poles: the
        partial fractions would not hold), without importing scipy.signal (~0.6 s).
        """
        num, den = self._closed_loop()
        t = np.linspace(0.0, 20.0 / (2 * math.pi * self.bandwidth_hz), 20001)
        poles = np.roots(den)
        gaps = np.abs(poles[:, None] - poles[None, :])
        np.fill_diagonal(gaps, np.inf)
        scale = float(np.abs(poles).max(initial=0.0))
        if poles.size > 1 and float(gaps.min()) > 1e-6 * scale and np.all(np.abs(poles) > 0):
            d_den = np.polyder(den)
            res = np.polyval(num, poles) / (poles * np.polyval(d_den, poles))
            y = (
                np.polyval(num, 0.0) / np.polyval(den, 0.0)
                + (res[None, :] * np.exp(np.outer(t, poles))).sum(axis=1).real
            )
        else:
            from scipy.signal import lti

            _, y = lti(num, den).step(T=t)
        return float(t[np.flatnonzero(y >= 1.0 - math.exp(-1.0))[0]])

    def closed_loop_bandwidth_hz(self) -> float:
        """−3 dB frequency of the closed loop's response to the resonator's frequency (Hz)."""
        num, den = self._closed_loop()
        f = np.logspace(-2, 2, 4001) * self.bandwidth_hz
        s_ = 2j * math.pi * f
        h = np.abs(np.polyval(num, s_) / np.polyval(den, s_))
        return float(f[np.flatnonzero(h < 1 / math.sqrt(2))[0]])


def design_pll(
    f0_hz: float,
    q: float,
    *,
    bandwidth_hz: float,
    divisor: int = 1,
    motional_fraction: float = 1.0,
    order: int = 4,
    margin_deg: float = 60.0,
    update_period_s: float = 1e-3,
    plant_gain_deg_per_hz: float | None = None,
) -> PLLDesign:
    """PI gains and detector filter for a loop bandwidth ``bandwidth_hz`` (see module doc).

    ``plant_gain_deg_per_hz`` overrides ``G`` with a measured ``−dφ/df`` at the lock point
    (e.g. from a fitted sweep model): with a feedthrough the detected phase may even turn the
    other way, and a negative ``G`` gives negative gains — still negative feedback.
    """
    if not (f0_hz > 0 and q > 0 and bandwidth_hz > 0 and 0 < motional_fraction <= 1):
        raise ValueError("f0, Q, bandwidth must be > 0 and motional_fraction in (0, 1]")
    tau = q / (math.pi * f0_hz)
    g = 360.0 * tau * divisor * motional_fraction
    if plant_gain_deg_per_hz is not None:
        if plant_gain_deg_per_hz == 0 or not math.isfinite(plant_gain_deg_per_hz):
            raise ValueError("the measured plant gain must be finite and non-zero")
        g = float(plant_gain_deg_per_hz)
    wc = 2 * math.pi * bandwidth_hz
    i = wc / g  # carries the sign of g
    p = i * tau
    delay_deg = math.degrees(wc * update_period_s / 2.0)  # zero-order hold of the updates
    budget = 90.0 - margin_deg - delay_deg
    if budget <= 0:
        raise ValueError(
            f"a {bandwidth_hz} Hz loop cannot keep {margin_deg}° of margin with updates every "
            f"{update_period_s * 1e3:g} ms"
        )
    tc = math.tan(math.radians(budget / order)) / wc
    margin = 90.0 - order * math.degrees(math.atan(wc * tc)) - delay_deg
    return PLLDesign(
        p_hz_per_deg=p,
        i_hz2_per_deg=i,
        tc_s=tc,
        order=order,
        bandwidth_hz=bandwidth_hz,
        phase_margin_deg=margin,
        plant_gain_deg_per_hz=g,
        tau_s=tau,
        update_period_s=update_period_s,
    )
