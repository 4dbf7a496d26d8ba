"""Compiled inner loop of the closed-loop simulation (PLLs and PIDs running).

One call advances ``n`` grid steps of ``dt``: the modal envelopes of every driven tone
(exact exponential step with the step's detuning), the demodulator inputs and filters, the
PLLs (phase detector, PI(D), clamp, lock detection) and the PIDs (AGC on a demodulator's R,
X, Y or phase, driving a signal output's amplitude). The physics it integrates — modal
eigenvalues, forcing, current coefficients, noise — is prepared in Python by
:mod:`sim_backend.zi._fastloop` from the same model the open-loop path uses; this module
only does the arithmetic, step by step, because a loop closes at every step.

Array layouts (``M`` modal coordinates, ``L`` current terms, ``D`` demodulators):

* modes: ``lam`` (M,) complex eigenvalue at the plan's frequency, ``wref`` (M,) the tone's
  angular frequency at the plan, ``osc`` (M,) oscillator, ``harm`` (M,) tone harmonic,
  ``b`` (M,) forcing at the plan's amplitude, ``scale_out``/``scale_pow`` (M,) which output's
  amplitude scales the forcing and with which power, ``y`` (M,) state; per step ``dlam``
  (M, n) frequency noise (j δω) and ``kick`` (M, n) thermomechanical increments.
* terms: ``t_dem``, ``t_mode`` (-1: constant), ``t_conj``, ``t_coef``, ``t_out``,
  ``t_pow``, ``t_dvec`` (L, 2) phase-vector difference to the demodulator's reference.
* demods: ``d_order``, ``d_a`` (e^{-dt/tc}), ``d_stages`` (D, 8), ``d_noise`` (D, n).
* PLL ``p``: ``pll_i`` (2, 2) [on, demod], ``pll_f`` (2, 7) [setpoint, center, range, P, I,
  D, floor], ``pll_s`` (2, 4) [integral, last error, in-band time, locked].
* PID ``q``: ``pid_i`` (4, 4) [on, demod, input kind, output], ``pid_f`` (4, 6) [setpoint,
  center, range, P, I, D], ``pid_s`` (4, 3) [integral, last error, shift].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_backend.zi._pll import LOCK_DEG, LOCK_TIME_S

__all__ = ["run_kernel"]

TWO_PI = 2.0 * math.pi


@njit(cache=True, fastmath=False)
def run_kernel(
    n: int,
    dt: float,
    lam: np.ndarray,
    wref: np.ndarray,
    osc: np.ndarray,
    harm: np.ndarray,
    b: np.ndarray,
    scale_out: np.ndarray,
    scale_pow: np.ndarray,
    y: np.ndarray,
    dlam: np.ndarray,
    kick: np.ndarray,
    t_dem: np.ndarray,
    t_mode: np.ndarray,
    t_conj: np.ndarray,
    t_coef: np.ndarray,
    t_out: np.ndarray,
    t_pow: np.ndarray,
    t_dvec: np.ndarray,
    d_order: np.ndarray,
    d_a: np.ndarray,
    d_stages: np.ndarray,
    d_noise: np.ndarray,
    f_osc: np.ndarray,
    ph_osc: np.ndarray,
    amps: np.ndarray,
    amp_ref: np.ndarray,
    amp_max: np.ndarray,
    pll_i: np.ndarray,
    pll_f: np.ndarray,
    pll_s: np.ndarray,
    pid_i: np.ndarray,
    pid_f: np.ndarray,
    pid_s: np.ndarray,
    z_out: np.ndarray,
    f_out: np.ndarray,
    ymax: np.ndarray,
    unlocked_steps: np.ndarray,
) -> None:
    """Advance every state in place (see the module docstring for the layouts)."""
    n_dem = d_order.size
    zin = np.zeros(n_dem, dtype=np.complex128)
    for k in range(n):
        _step_resonators(k, dt, lam, wref, osc, harm, b, scale_out, scale_pow, y, dlam, kick,
                         f_osc, amps, amp_ref, ymax)  # fmt: skip
        for o in range(f_osc.size):
            ph_osc[o] = (ph_osc[o] + TWO_PI * f_osc[o] * dt) % TWO_PI
        _demod_inputs(k, zin, d_noise, y, t_dem, t_mode, t_conj, t_coef, t_out, t_pow,
                      t_dvec, ph_osc, amps, amp_ref)  # fmt: skip
        _filter(k, zin, d_order, d_a, d_stages, z_out)
        _step_plls(k, dt, z_out, f_osc, pll_i, pll_f, pll_s, unlocked_steps)
        _step_pids(k, dt, z_out, amps, amp_max, pid_i, pid_f, pid_s)
        for o in range(f_osc.size):
            f_out[o, k] = f_osc[o]


@njit(cache=True, fastmath=False)
def _step_resonators(
    k: int,
    dt: float,
    lam: np.ndarray,
    wref: np.ndarray,
    osc: np.ndarray,
    harm: np.ndarray,
    b: np.ndarray,
    scale_out: np.ndarray,
    scale_pow: np.ndarray,
    y: np.ndarray,
    dlam: np.ndarray,
    kick: np.ndarray,
    f_osc: np.ndarray,
    amps: np.ndarray,
    amp_ref: np.ndarray,
    ymax: np.ndarray,
) -> None:
    """Resonators: exact step with this step's detuning, forcing and noise."""
    for m in range(lam.size):
        w_now = harm[m] * TWO_PI * f_osc[osc[m]]
        lam_k = lam[m] + dlam[m, k] - 1j * (w_now - wref[m])
        e = np.exp(lam_k * dt)
        force = b[m]
        o = scale_out[m]
        if o >= 0 and amp_ref[o] > 0.0:
            force = force * (amps[o] / amp_ref[o]) ** scale_pow[m]
        if lam_k != 0:
            y[m] = y[m] * e + force * (e - 1.0) / lam_k + kick[m, k]
        else:
            y[m] = y[m] + force * dt + kick[m, k]
        ay = abs(y[m])
        if ay > ymax[m]:
            ymax[m] = ay


@njit(cache=True, fastmath=False)
def _demod_inputs(
    k: int,
    zin: np.ndarray,
    d_noise: np.ndarray,
    y: np.ndarray,
    t_dem: np.ndarray,
    t_mode: np.ndarray,
    t_conj: np.ndarray,
    t_coef: np.ndarray,
    t_out: np.ndarray,
    t_pow: np.ndarray,
    t_dvec: np.ndarray,
    ph_osc: np.ndarray,
    amps: np.ndarray,
    amp_ref: np.ndarray,
) -> None:
    """Demodulator inputs: the current terms seen at each reference, plus input noise."""
    for d in range(zin.size):
        zin[d] = d_noise[d, k]
    for t in range(t_dem.size):
        val = 1.0 + 0.0j  # a constant term
        if t_mode[t] >= 0:
            val = np.conj(y[t_mode[t]]) if t_conj[t] else y[t_mode[t]]
        c = t_coef[t] * val
        o = t_out[t]
        if o >= 0 and t_pow[t] != 0.0 and amp_ref[o] > 0.0:
            c = c * (amps[o] / amp_ref[o]) ** t_pow[t]
        phase = t_dvec[t, 0] * ph_osc[0] + t_dvec[t, 1] * ph_osc[1]
        if phase != 0.0:
            c = c * np.exp(1j * phase)
        zin[t_dem[t]] += c


@njit(cache=True, fastmath=False)
def _filter(
    k: int,
    zin: np.ndarray,
    d_order: np.ndarray,
    d_a: np.ndarray,
    d_stages: np.ndarray,
    z_out: np.ndarray,
) -> None:
    """Demodulator filters: cascaded first-order low-passes."""
    for d in range(zin.size):
        a = d_a[d]
        x = zin[d]
        for s in range(d_order[d]):
            x = (1.0 - a) * x + a * d_stages[d, s]
            d_stages[d, s] = x
        z_out[d, k] = x


@njit(cache=True, fastmath=False)
def _step_plls(
    k: int,
    dt: float,
    z_out: np.ndarray,
    f_osc: np.ndarray,
    pll_i: np.ndarray,
    pll_f: np.ndarray,
    pll_s: np.ndarray,
    unlocked_steps: np.ndarray,
) -> None:
    """PLLs: phase detector, PI(D), clamp with anti-windup, lock detection."""
    for p in range(2):
        if pll_i[p, 0] == 0:
            continue
        z = z_out[pll_i[p, 1], k]
        ph = math.degrees(math.atan2(z.imag, z.real))
        err = (ph - pll_f[p, 0] + 180.0) % 360.0 - 180.0
        deriv = (err - pll_s[p, 1]) / dt
        trial = pll_s[p, 0] + err * dt
        delta = pll_f[p, 3] * err + pll_f[p, 4] * trial + pll_f[p, 5] * deriv
        clamped = abs(delta) > pll_f[p, 2]
        if clamped:
            delta = math.copysign(pll_f[p, 2], delta)
        else:
            pll_s[p, 0] = trial
        pll_s[p, 1] = err
        f_osc[p] = pll_f[p, 1] + delta
        if abs(err) < LOCK_DEG and not clamped and abs(z) > 10.0 * pll_f[p, 6]:
            pll_s[p, 2] += dt
        else:
            pll_s[p, 2] = 0.0
        locked = pll_s[p, 2] >= LOCK_TIME_S - 1e-12
        if pll_s[p, 3] > 0.5 and not locked:
            unlocked_steps[p] += 1
        pll_s[p, 3] = 1.0 if locked else 0.0


@njit(cache=True, fastmath=False)
def _step_pids(
    k: int,
    dt: float,
    z_out: np.ndarray,
    amps: np.ndarray,
    amp_max: np.ndarray,
    pid_i: np.ndarray,
    pid_f: np.ndarray,
    pid_s: np.ndarray,
) -> None:
    """PIDs: e = setpoint - input; output = center + shift within ± range."""
    for q in range(pid_i.shape[0]):
        if pid_i[q, 0] == 0:
            continue
        z = z_out[pid_i[q, 1], k]
        kind = pid_i[q, 2]
        if kind == 0:
            inp = z.real
        elif kind == 1:
            inp = z.imag
        elif kind == 2:
            inp = abs(z)
        else:
            inp = math.degrees(math.atan2(z.imag, z.real))
        err = pid_f[q, 0] - inp
        deriv = (err - pid_s[q, 1]) / dt
        trial = pid_s[q, 0] + err * dt
        shift = pid_f[q, 3] * err + pid_f[q, 4] * trial + pid_f[q, 5] * deriv
        if abs(shift) > pid_f[q, 2]:
            shift = math.copysign(pid_f[q, 2], shift)
        else:
            pid_s[q, 0] = trial
        pid_s[q, 1] = err
        pid_s[q, 2] = shift
        o = pid_i[q, 3]
        amps[o] = min(amp_max[o], max(0.0, pid_f[q, 1] + shift))
