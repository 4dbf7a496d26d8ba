"""Compiled inner loop of the closed-loop simulation (PLLs and PIDs running).

One call advances ``n`` grid steps of ``dt``: the modal envelopes of every driven tone
(exact exponential step with the step's detuning), the demodulator inputs and filters, the
PLLs (phase detector, PI(D), clamp, lock detection) and the PIDs (AGC on a demodulator's R,
X, Y or phase, driving a signal output's amplitude). The physics it integrates — modal
eigenvalues, forcing, current coefficients, noise — is prepared in Python by
:mod:`sim_backend.zi._fastloop` from the same model the open-loop path uses; this module
only does the arithmetic, step by step, because a loop closes at every step.

Array layouts (``M`` modal coordinates, ``L`` current terms, ``D`` demodulators):

* rate: ``mode_first`` (M,) the first modal coordinate of the mode's tone, ``g_rate``
  (M, 2) its row of ``V⁻¹ ∂Λ/∂Ω V`` per °/s, ``rate_d`` (n,) the table rate's departure
  from the plan's at each step (°/s).
* departures held per step: ``m_grp`` (M,) the spring group ``2·die`` of the tone's die,
  ``g_spring`` (M, 2, 2) ``[m, j, axis]`` the row of ``V⁻¹ ∂Λ/∂k_axis V`` (per N/m of
  amplitude spring), ``g_amp`` (M, 2, 2) ``[m, output, j]`` the row of ``V⁻¹ ∂Λ/∂(s²) V``
  for a PID's amplitude ratio ``s`` on each output (the electrostatic spring goes as ⟨V²⟩).
* amplitude springs (``G`` = 2 per die, one per axis): ``r_grp`` (R,) a row's group,
  ``sp_kappa`` (G,) ``−k_amp/a²`` (N/m per m² of peak amplitude), ``sp_dk0`` (G,) the
  spring the plan's eigenvalues hold, ``sp_floor`` (G,) the amplitude of the tones the plan
  holds at their steady state, ``r_sum`` (R,) the row a row's phasor frame adds into (the
  tones of one oscillator and harmonic are one motion). At every step the spring of the
  present motion, ``−κ a²`` (``a`` = 2|ΣX| of the axis's largest frame), departs from the
  plan's by ``ddk``.
* modes: ``lam`` (M,) complex eigenvalue at the plan's frequency, ``wref`` (M,) the tone's
  angular frequency at the plan, ``osc`` (M,) oscillator, ``harm`` (M,) tone harmonic,
  ``b`` (M,) forcing at the plan's amplitude, ``scale_out``/``scale_pow`` (M,) which output's
  amplitude scales the forcing and with which power, ``y`` (M,) state; per step ``dlam``
  (M, n) frequency noise (j δω) and ``kick`` (M, n) thermomechanical increments.
* rows (``R`` tone envelopes ``X``): ``r_mode`` (R,) the tone's first modal coordinate,
  ``r_vec`` (R, 2) its eigenvector row, so ``X_r = r_vec[r] · y[r_mode[r]:r_mode[r]+2]``.
* terms (current lines ``coef · S_a · S_b`` with ``S`` a row, its conjugate or 1):
  ``t_dem``, ``t_ra``/``t_rb`` (row, -1: the constant 1), ``t_ca``/``t_cb`` (conjugate),
  ``t_coef``, ``t_out``, ``t_pow``, ``t_dvec`` (L, 2) phase-vector difference to the
  demodulator's reference. A line with two displacement factors is thus evaluated exactly
  at every step, as the open-loop path does.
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
    mode_first: np.ndarray,
    g_rate: np.ndarray,
    rate_d: np.ndarray,
    m_grp: np.ndarray,
    g_spring: np.ndarray,
    g_amp: np.ndarray,
    r_mode: np.ndarray,
    r_vec: np.ndarray,
    r_grp: np.ndarray,
    r_sum: np.ndarray,
    sp_kappa: np.ndarray,
    sp_dk0: np.ndarray,
    sp_floor: np.ndarray,
    t_dem: np.ndarray,
    t_ra: np.ndarray,
    t_rb: np.ndarray,
    t_ca: np.ndarray,
    t_cb: np.ndarray,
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
    """Advance every state in place (see the module docstring for the layouts).

    The die's step (resonators, current lines, filters) is written out here and the loops'
    in :func:`_pll_step` and :func:`_step_pids` (inlined): each compiled call that takes the
    arrays cost ~0.1 µs per step (measured: five helpers made a step 1.45x slower than one
    body). The oscillators' frequencies and phases and the PLLs' states are scalars over
    the steps, written back to their arrays at the end: kept in the arrays, the PLL's
    stores at every step made the compiler reload every value the step reads from the
    others (it cannot tell that the arrays do not overlap) — 245 → 153 ns per step
    (zero-rate, microbenchmark), the same operations in the same order, bit for bit. Magnitudes
    are compared and kept squared (the amplitude springs go as a², ``ymax`` is the root
    of the largest |y|² at the end, the PLL's signal check compares |z|²), the step's
    ``e^{λ dt}`` is ``e^{Re λ dt}(cos + j sin)`` and ``(e − 1)/λ`` is divided in real
    arithmetic: numba's complex ``abs``, ``exp`` and division (hypot, special-value
    checks) were a quarter of a step (zero-rate: 300 → 240 ns per step, microbenchmark).
    The same values up to rounding (a few ulps).
    """
    zin = np.zeros(d_order.size, dtype=np.complex128)
    x_rows = np.zeros(r_mode.size, dtype=np.complex128)
    s_out = np.ones(amps.size)
    y_old = np.zeros(y.size, dtype=np.complex128)
    amp_g = np.zeros(sp_kappa.size)
    x_sum = np.zeros(r_mode.size, dtype=np.complex128)
    ddk = np.zeros(sp_kappa.size)
    for r in range(r_mode.size):
        x_rows[r] = r_vec[r, 0] * y[r_mode[r]] + r_vec[r, 1] * y[r_mode[r] + 1]
    floor2 = sp_floor * sp_floor
    ymax2 = np.zeros(ymax.size)
    # the oscillators and PLLs as scalars over the loop (written back at the end): kept in
    # arrays, every store to them made the compiler reload what the step reads
    fo0, fo1 = f_osc[0], f_osc[1]
    ph0, ph1 = ph_osc[0], ph_osc[1]
    on0, on1 = pll_i[0, 0] != 0, pll_i[1, 0] != 0
    dm0, dm1 = pll_i[0, 1], pll_i[1, 1]
    i0, e0, b0, l0 = pll_s[0, 0], pll_s[0, 1], pll_s[0, 2], pll_s[0, 3]
    i1, e1, b1, l1 = pll_s[1, 0], pll_s[1, 1], pll_s[1, 2], pll_s[1, 3]
    lost0 = lost1 = 0
    for k in range(n):
        for o in range(amps.size):  # the PIDs' amplitude ratios to the plan's
            s_out[o] = amps[o] / amp_ref[o] if amp_ref[o] > 0.0 else 1.0
        # -- the amplitude springs of the present motion (per axis the largest motion at
        # one frequency: a phasor frame's rows added), as a departure from the plan's
        x_sum[:] = 0.0
        for r in range(r_mode.size):
            x_sum[r_sum[r]] += x_rows[r]
        amp_g[:] = floor2  # squared amplitudes: a² = 4|ΣX|²
        for r in range(r_mode.size):
            xs = x_sum[r_sum[r]]
            amp_g[r_grp[r]] = max(amp_g[r_grp[r]], 4.0 * (xs.real * xs.real + xs.imag * xs.imag))
        for g in range(ddk.size):
            ddk[g] = -sp_kappa[g] * amp_g[g] - sp_dk0[g]
        # -- resonators: exact step with this step's detuning, forcing and noise; the
        # departures from the plan (table rate, amplitude springs, a PID's drive amplitude)
        # couple a tone's modes, held over the step
        y_old[:] = y
        for m in range(lam.size):
            fm = fo0 if osc[m] == 0 else fo1
            lam_k = lam[m] + dlam[m, k] - 1j * (harm[m] * TWO_PI * fm - wref[m])
            lr, li = lam_k.real, lam_k.imag
            ex = math.exp(lr * dt)
            e = complex(ex * math.cos(li * dt), ex * math.sin(li * dt))
            force = b[m]
            if scale_out[m] >= 0:
                force = force * _power(s_out[scale_out[m]], scale_pow[m])
            g0 = m_grp[m]
            dk0, dk1 = ddk[g0], ddk[g0 + 1]
            c0 = rate_d[k] * g_rate[m, 0] + g_spring[m, 0, 0] * dk0 + g_spring[m, 0, 1] * dk1
            c1 = rate_d[k] * g_rate[m, 1] + g_spring[m, 1, 0] * dk0 + g_spring[m, 1, 1] * dk1
            for o in range(amps.size):
                e2 = s_out[o] * s_out[o] - 1.0
                c0 += g_amp[m, o, 0] * e2
                c1 += g_amp[m, o, 1] * e2
            f0 = mode_first[m]
            force += c0 * y_old[f0] + c1 * y_old[f0 + 1]
            den = lr * lr + li * li
            if den != 0.0:  # (e − 1)/λ in real arithmetic (numba's complex division checks)
                er, ei = e.real - 1.0, e.imag
                phi = complex((er * lr + ei * li) / den, (ei * lr - er * li) / den)
                y[m] = y[m] * e + force * phi + kick[m, k]
            else:
                y[m] = y[m] + force * dt + kick[m, k]
            ym = y[m]
            ymax2[m] = max(ymax2[m], ym.real * ym.real + ym.imag * ym.imag)
        ph0 = (ph0 + TWO_PI * fo0 * dt) % TWO_PI
        ph1 = (ph1 + TWO_PI * fo1 * dt) % TWO_PI
        # -- demodulator inputs: the current lines at each reference, plus input noise
        for r in range(r_mode.size):
            m0 = r_mode[r]
            x_rows[r] = r_vec[r, 0] * y[m0] + r_vec[r, 1] * y[m0 + 1]
        for d in range(zin.size):
            zin[d] = d_noise[d, k]
        for t in range(t_dem.size):
            c = t_coef[t]
            if t_ra[t] >= 0:
                c = c * (np.conj(x_rows[t_ra[t]]) if t_ca[t] else x_rows[t_ra[t]])
            if t_rb[t] >= 0:
                c = c * (np.conj(x_rows[t_rb[t]]) if t_cb[t] else x_rows[t_rb[t]])
            if t_out[t] >= 0 and t_pow[t] != 0.0:
                c = c * _power(s_out[t_out[t]], t_pow[t])
            phase = t_dvec[t, 0] * ph0 + t_dvec[t, 1] * ph1
            if phase != 0.0:
                c = c * np.exp(1j * phase)
            zin[t_dem[t]] += c
        # -- demodulator filters: cascaded first-order low-passes
        for d in range(zin.size):
            x = zin[d]
            for st in range(d_order[d]):
                x = (1.0 - d_a[d]) * x + d_a[d] * d_stages[d, st]
                d_stages[d, st] = x
            z_out[d, k] = x
        if on0:
            fo0, i0, e0, b0, l0, lost = _pll_step(z_out[dm0, k], dt, pll_f[0], i0, e0, b0, l0)
            lost0 += lost
        if on1:
            fo1, i1, e1, b1, l1, lost = _pll_step(z_out[dm1, k], dt, pll_f[1], i1, e1, b1, l1)
            lost1 += lost
        _step_pids(k, dt, z_out, amps, amp_max, pid_i, pid_f, pid_s)
        f_out[0, k] = fo0
        f_out[1, k] = fo1
    f_osc[0], f_osc[1] = fo0, fo1
    ph_osc[0], ph_osc[1] = ph0, ph1
    pll_s[0, 0], pll_s[0, 1], pll_s[0, 2], pll_s[0, 3] = i0, e0, b0, l0
    pll_s[1, 0], pll_s[1, 1], pll_s[1, 2], pll_s[1, 3] = i1, e1, b1, l1
    unlocked_steps[0] += lost0
    unlocked_steps[1] += lost1
    for m in range(ymax.size):
        ymax[m] = max(ymax[m], math.sqrt(ymax2[m]))


@njit(cache=True, fastmath=False, inline="always")
def _power(x: float, p: float) -> float:
    """``x ** p``, without the general power for the usual first and second harmonics."""
    if p == 1.0:
        return x
    if p == 2.0:
        return x * x
    if p == 0.0:
        return 1.0
    return x**p


@njit(cache=True, fastmath=False, inline="always")
def _pll_step(
    z: complex,
    dt: float,
    f: np.ndarray,
    integral: float,
    last_err: float,
    in_band: float,
    locked_before: float,
) -> tuple[float, float, float, float, float, int]:
    """One PLL step on its filter output ``z``: phase detector, PI(D), clamp with
    anti-windup, lock detection.

    ``f`` is the PLL's row of ``pll_f`` (setpoint, center, range, P, I, D, floor); returns
    the oscillator frequency, the integral, the error, the in-band time, the lock flag
    (1.0 or 0.0) and whether the lock was lost at this step (1 or 0)."""
    ph = math.degrees(math.atan2(z.imag, z.real))
    err = (ph - f[0] + 180.0) % 360.0 - 180.0
    deriv = (err - last_err) / dt
    trial = integral + err * dt
    delta = f[3] * err + f[4] * trial + f[5] * deriv
    clamped = abs(delta) > f[2]
    if clamped:
        delta = math.copysign(f[2], delta)
    else:
        integral = trial
    # |z| > 10 × the noise floor, compared squared (no hypot per step)
    strong = z.real * z.real + z.imag * z.imag > 100.0 * f[6] * f[6]
    if abs(err) < LOCK_DEG and not clamped and strong:
        in_band += dt
    else:
        in_band = 0.0
    locked = in_band >= LOCK_TIME_S - 1e-12
    lost = 1 if (locked_before > 0.5 and not locked) else 0
    return f[1] + delta, integral, err, in_band, 1.0 if locked else 0.0, lost


@njit(cache=True, fastmath=False, inline="always")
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
    """The PIDs on this step's filter outputs: e = setpoint - input; output = center +
    shift within ± range."""
    for q in range(pid_i.shape[0]):
        if pid_i[q, 0] == 0:
            continue
        zq = z_out[pid_i[q, 1], k]
        kind = pid_i[q, 2]
        if kind == 0:
            inp = zq.real
        elif kind == 1:
            inp = zq.imag
        elif kind == 2:
            inp = abs(zq)
        else:
            inp = math.degrees(math.atan2(zq.imag, zq.real))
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
