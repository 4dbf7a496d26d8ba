"""The HF2LI's phase-locked loops, simulated on the bench clock.

PLL ``n`` drives oscillator ``n``. Its detector is demodulator ``demodselect`` (0 for PLL 0,
3 for PLL 1), which the PLL takes over: input ``adcselect``, harmonic, time constant and order
come from the PLL's nodes. Every loop step (a few per filter time constant) the loop reads the
detector's phase, forms the error ``e = phase − setpoint`` (deg, wrapped to ±180°) and sets

    f_osc = freqcenter + P e + I ∫ e dt        (P in Hz/deg, I in Hz²/deg),

clamped to ``freqcenter ± freqrange`` with the integrator held while clamped (anti-windup).
The sign makes a resonator's phase lag (which grows when the drive is above resonance) pull
the frequency down: negative feedback with positive gains. ``locked`` is set once the error
has stayed within ``LOCK_DEG`` for ``LOCK_TIME_S``, the output is not at
a range limit and the detector sees a signal above the noise (``|z|`` well above zero);
``freqdelta`` and ``error`` are published every step. The loop dynamics — bandwidth,
overshoot, lock-in time, loss of lock — follow from the gains and the simulated device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["LOCK_DEG", "LOCK_TIME_S", "PIDState", "PLLState"]

LOCK_DEG = 5.0
LOCK_TIME_S = 0.02  # in band this long counts as locked (20 loop steps of 1 ms)


@dataclass
class PLLState:
    """Integrator and lock bookkeeping of one PLL."""

    integral_deg_s: float = 0.0
    in_band_s: float = 0.0
    last_error_deg: float = 0.0

    def reset(self) -> None:
        """Start from scratch (the PLL was switched on)."""
        self.integral_deg_s = 0.0
        self.in_band_s = 0.0
        self.last_error_deg = 0.0

    def step(
        self,
        phase_deg: float,
        magnitude: float,
        noise_floor: float,
        dt_s: float,
        *,
        setpoint_deg: float,
        center_hz: float,
        range_hz: float,
        p: float,
        i: float,
        d: float,
    ) -> tuple[float, float, float, bool]:
        """One loop update: (oscillator frequency, freqdelta, error, locked)."""
        err = (phase_deg - setpoint_deg + 180.0) % 360.0 - 180.0
        deriv = (err - self.last_error_deg) / dt_s if dt_s > 0 else 0.0
        trial = self.integral_deg_s + err * dt_s
        delta = p * err + i * trial + d * deriv
        clamped = abs(delta) > range_hz
        if clamped:
            delta = math.copysign(range_hz, delta)  # hold the integrator (anti-windup)
        else:
            self.integral_deg_s = trial
        self.last_error_deg = err
        signal = magnitude > 10.0 * noise_floor
        if abs(err) < LOCK_DEG and not clamped and signal:
            self.in_band_s += dt_s
        else:
            self.in_band_s = 0.0
        return center_hz + delta, delta, err, self.in_band_s >= LOCK_TIME_S - 1e-12


@dataclass
class PIDState:
    """Integrator of one PID: ``shift = P e + I ∫e dt + D de/dt`` with ``e = setpoint − input``,
    clamped to ± range (integrator held while clamped); output = center + shift."""

    integral: float = 0.0
    last_error: float = 0.0

    def reset(self) -> None:
        """Start from scratch (the PID was switched on)."""
        self.integral = 0.0
        self.last_error = 0.0

    def step(
        self,
        value: float,
        dt_s: float,
        *,
        setpoint: float,
        center: float,
        range_: float,
        p: float,
        i: float,
        d: float,
    ) -> tuple[float, float, float]:
        """One update: (output, shift, error)."""
        err = setpoint - value
        deriv = (err - self.last_error) / dt_s if dt_s > 0 else 0.0
        trial = self.integral + err * dt_s
        shift = p * err + i * trial + d * deriv
        if abs(shift) > range_:
            shift = math.copysign(range_, shift)
        else:
            self.integral = trial
        self.last_error = err
        return center + shift, shift, err
