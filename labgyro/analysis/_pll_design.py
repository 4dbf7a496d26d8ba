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

    def _closed_loop_ss(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C)`` of ``T = L / (1 + L)`` (no direct term): states the integrator
        ``ω_c/s``, the ``order`` RC stages of ``tc`` and the Padé section
        ``(1 − s a)/(1 + s a) = 2/(1 + s a) − 1`` (``a`` = a quarter update period), the
        output ``y = 2 z − x_order`` fed back as ``e = u − y``."""
        wc = 2 * math.pi * self.bandwidth_hz
        a_pade = self.update_period_s / 4.0
        n = self.order + 2
        a_mat = np.zeros((n, n))
        c_vec = np.zeros(n)
        c_vec[-1], c_vec[-2] = 2.0, -1.0  # y = 2 z − x_order
        a_mat[0, :] = -wc * c_vec  # integrator: x_i' = ω_c (u − y)
        for k in range(1, self.order + 1):  # RC stages
            a_mat[k, k - 1], a_mat[k, k] = 1.0 / self.tc_s, -1.0 / self.tc_s
        a_mat[-1, -2], a_mat[-1, -1] = 1.0 / a_pade, -1.0 / a_pade  # Padé: z' = (x − z)/a
        b_vec = np.zeros(n)
        b_vec[0] = wc
        return a_mat, b_vec, c_vec

    def step_response(self, t_s: np.ndarray) -> np.ndarray:
        """The closed loop's response to a unit frequency step at the times ``t_s``.

        The loop of :meth:`_closed_loop` as states of its blocks (the integrator, the
        detector's RC stages, the update delay's Padé section; the polynomial's canonical
        form spans 35 decades and loses the step), stepped exactly between the samples
        (``expm`` of the augmented matrix ``[[A, B], [0, 0]]``, exact for a step): what
        ``scipy.signal.lti(num, den).step(T=t_s)`` computes, without importing
        scipy.signal (~1 s of CPU, it imports scipy.stats) at the end of every track run.

        Parameters
        ----------
        t_s : numpy.ndarray
            Sample times (s), starting at 0, evenly spaced.

        Returns
        -------
        numpy.ndarray
            The response at ``t_s`` (1 = the step's size).
        """
        from scipy.linalg import expm

        a_mat, b_vec, c_vec = self._closed_loop_ss()
        n = a_mat.shape[0]
        dt = float(t_s[1] - t_s[0]) if t_s.size > 1 else 0.0
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n], aug[:n, n] = a_mat * dt, b_vec * dt
        phi = expm(aug)
        ad, bd = phi[:n, :n], phi[:n, n]
        # blocks of m samples: y[b + j] = c Ad^j x_b + c S_j, S_j = Σ_{i<j} Ad^i Bd
        m = min(256, max(1, t_s.size))
        rows, s_off = np.empty((m, n)), np.empty(m)
        power, s_j = np.eye(n), np.zeros(n)
        for j in range(m):
            rows[j], s_off[j] = c_vec @ power, c_vec @ s_j
            s_j = ad @ s_j + bd
            power = ad @ power
        x = np.zeros(n)
        y = np.empty(t_s.size)
        for b in range(0, t_s.size, m):
            k = min(m, t_s.size - b)
            y[b : b + k] = rows[:k] @ x + s_off[:k]
            x = power @ x + s_j
        return y

    def step_t63_s(self) -> float:
        """Time the closed loop takes to reach 63 % of a frequency step (s)."""
        t = np.linspace(0.0, 20.0 / (2 * math.pi * self.bandwidth_hz), 20001)
        y = self.step_response(t)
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
