"""Compiled recursions of the open-loop (stepwise) simulation path.

The open-loop path advances the dies and the demodulators a block at a time with their
settings held (a sweep point, a recorded poll). A tone's envelope over a block (exact
modal relaxation, frequency-noise and thermomechanical inputs, the modal recursion) and the
demodulator's cascade of first-order low-passes ran as some forty numpy calls per tone and
one ``scipy.signal.lfilter`` per filter stage, whose per-call overhead dominated the short
blocks of a sweep (100–400 grid steps). Both are written out here as plain loops compiled
by numba (``cache=True``, like the closed-loop kernel): the same arithmetic, term for
term. The first compiled call of a process loads numba's target (~0.35 s of CPU on the
development machine), which the closed-loop kernel pays too.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

__all__ = [
    "baseband_lines",
    "evolve_block",
    "evolve_tone",
    "plan_tones",
    "point_stats",
    "port_peak",
    "rc_cascade",
    "sample_block",
]

#: numba's options of these kernels: cached, no C wrapper (nothing takes their address; one
#: wrapper less to compile on a cold cache).
_KERNEL: dict[str, Any] = {"cache": True, "fastmath": False, "no_cfunc_wrapper": True}
_kernel = njit(**_KERNEL)


@_kernel
def rc_cascade(
    z_in: np.ndarray, a: float, stages: np.ndarray, n_ord: int
) -> np.ndarray:  # pragma: no cover - jit
    """``n_ord`` cascaded first-order low-passes ``y[k] = (1 − a) x[k] + a y[k−1]``.

    Stage ``s`` starts from ``stages[s]`` (its output before the block) and leaves its last
    output there; the last stage's outputs are returned (the HF2's demodulator filter, as
    ``lfilter([1 − a], [1, −a], x, zi=[a·stages[s]])`` stage after stage).

    Parameters
    ----------
    z_in : ndarray of complex, shape (n,)
        Input samples on the grid.
    a : float
        ``e^{−dt/tc}``.
    stages : ndarray of complex, shape (>= n_ord,)
        Filter state, updated in place.
    n_ord : int
        Filter order (stages used).

    Returns
    -------
    ndarray of complex, shape (n,)
    """
    n = z_in.size
    out = np.empty(n, dtype=np.complex128)
    b = 1.0 - a
    st = stages[:n_ord].copy()
    for k in range(n):
        x = z_in[k]
        for s in range(n_ord):
            x = b * x + a * st[s]
            st[s] = x
        out[k] = x
    if n:  # (element by element: no broadcast's shape checks compiled in)
        for s in range(n_ord):
            stages[s] = st[s]
    return out


@_kernel
def evolve_tone(
    x0: np.ndarray,
    xss: np.ndarray,
    lam: np.ndarray,
    vec: np.ndarray,
    vinv: np.ndarray,
    dt_s: float,
    n: int,
    ys: np.ndarray,
    w_axes: np.ndarray,
    kicks: np.ndarray,
    kick_sd: np.ndarray,
) -> np.ndarray:  # pragma: no cover - jit
    """One tone's envelope over ``n`` steps of ``dt_s`` (``GyroDie._evolve``'s tone step).

    The deterministic part relaxes exactly in the eigenbasis of the slow flow,
    ``X(t) = X_ss + V e^{Λt} V⁻¹ (X0 − X_ss)``; frequency noise enters as ``j δω X`` on that
    motion, held over each step (its modal input ``(e^{λdt} − 1)/λ · V⁻¹ (j ω y X)`` enters
    at the next step), thermomechanical kicks as exact Ornstein–Uhlenbeck increments; both
    are carried by the modal recursion ``w[k] = e^{λdt} w[k−1] + input[k]``.

    Parameters
    ----------
    x0, xss : ndarray of complex, shape (2,)
        Envelope now and its steady state.
    lam : ndarray of complex, shape (2,)
        Eigenvalues of the slow flow; ``vec``/``vinv`` (2, 2) its eigenvectors and inverse.
    dt_s : float
        Grid step.
    n : int
        Steps.
    ys : ndarray of float, shape (2, n) or (0, n)
        Fractional frequency noise per axis and step (no rows: none).
    w_axes : ndarray of float, shape (2,)
        Natural angular frequency of each axis.
    kicks : ndarray of complex, shape (K, 2, n)
        Unit complex normal draws of the K thermal axes this tone carries.
    kick_sd : ndarray of float, shape (K, 2)
        Their standard deviation per modal coordinate (``sqrt(var/2)``).

    Returns
    -------
    ndarray of complex, shape (2, n)
        The envelope at the end of each step.
    """
    d0 = x0[0] - xss[0]
    d1 = x0[1] - xss[1]
    y0 = (vinv[0, 0] * d0 + vinv[0, 1] * d1, vinv[1, 0] * d0 + vinv[1, 1] * d1)
    decay = (np.exp(lam[0] * dt_s), np.exp(lam[1] * dt_s))
    gain = (
        (decay[0] - 1.0) / lam[0] if lam[0] != 0 else complex(dt_s),
        (decay[1] - 1.0) / lam[1] if lam[1] != 0 else complex(dt_s),
    )
    noisy = ys.shape[0] == 2
    out = np.empty((2, n), dtype=np.complex128)
    w0 = 0j
    w1 = 0j
    held0 = 0j  # the frequency-noise input of the previous step, entering at this one
    held1 = 0j
    for k in range(n):
        t = (k + 1) * dt_s
        m0 = y0[0] * np.exp(lam[0] * t)
        m1 = y0[1] * np.exp(lam[1] * t)
        det0 = xss[0] + vec[0, 0] * m0 + vec[0, 1] * m1
        det1 = xss[1] + vec[1, 0] * m0 + vec[1, 1] * m1
        in0 = held0
        in1 = held1
        for q in range(kicks.shape[0]):
            in0 += kick_sd[q, 0] * kicks[q, 0, k]
            in1 += kick_sd[q, 1] * kicks[q, 1, k]
        w0 = decay[0] * w0 + in0
        w1 = decay[1] * w1 + in1
        out[0, k] = det0 + vec[0, 0] * w0 + vec[0, 1] * w1
        out[1, k] = det1 + vec[1, 0] * w0 + vec[1, 1] * w1
        if noisy:
            s0 = 1j * (w_axes[0] * ys[0, k]) * det0
            s1 = 1j * (w_axes[1] * ys[1, k]) * det1
            held0 = gain[0] * (vinv[0, 0] * s0 + vinv[0, 1] * s1)
            held1 = gain[1] * (vinv[1, 0] * s0 + vinv[1, 1] * s1)
    return out


@_kernel
def plan_tones(
    k_mat: np.ndarray, cg_mat: np.ndarray, m_kg: float, w_all: np.ndarray, force: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - jit
    """Every tone's slow-flow eigensystem and steady state (``GyroDie._plan``'s set-up).

    Per tone at ``ω``: ``D = K − ω² m + j ω (C + G)``, ``X_ss = D⁻¹ F`` and the eigensystem of
    ``Λ = −D / (2 j ω m)``, written out for 2 × 2 (what the stacked ``solve``/``eig``/``inv``
    computed): eigenvalues ``tr/2 ± √(tr²/4 − det)``, ordered as LAPACK's ``zgeev`` leaves a
    2 × 2 (the one nearer ``Λ₁₁`` second; a triangular ``Λ`` keeps its diagonal's order),
    eigenvectors of unit norm with their largest component real and positive (zgeev's
    normalisation), ``V⁻¹`` by the adjugate.

    Parameters
    ----------
    k_mat, cg_mat : ndarray of float, shape (2, 2)
        Stiffness ``K`` and ``C + G``.
    m_kg : float
        Modal mass.
    w_all : ndarray of float, shape (T,)
        Angular frequency of each tone.
    force : ndarray of complex, shape (T, 2)
        Force coefficient of each tone.

    Returns
    -------
    lam : ndarray of complex, shape (T, 2)
    vec, vinv : ndarray of complex, shape (T, 2, 2)
    xss : ndarray of complex, shape (T, 2)
    """
    nt = w_all.size
    lam = np.empty((nt, 2), dtype=np.complex128)
    vec = np.empty((nt, 2, 2), dtype=np.complex128)
    vinv = np.empty((nt, 2, 2), dtype=np.complex128)
    xss = np.empty((nt, 2), dtype=np.complex128)
    for t in range(nt):
        w = w_all[t]
        d00 = k_mat[0, 0] - w * w * m_kg + 1j * w * cg_mat[0, 0]
        d01 = k_mat[0, 1] + 1j * w * cg_mat[0, 1]
        d10 = k_mat[1, 0] + 1j * w * cg_mat[1, 0]
        d11 = k_mat[1, 1] - w * w * m_kg + 1j * w * cg_mat[1, 1]
        det_d = d00 * d11 - d01 * d10
        f0, f1 = force[t, 0], force[t, 1]
        xss[t, 0] = (d11 * f0 - d01 * f1) / det_d
        xss[t, 1] = (d00 * f1 - d10 * f0) / det_d
        s = -1.0 / (2j * w * m_kg)
        a, b, c, d = s * d00, s * d01, s * d10, s * d11
        if b == 0 and c == 0:
            l0, l1 = a, d
        else:
            half = 0.5 * (a + d)
            root = np.sqrt(0.25 * (a - d) * (a - d) + b * c)
            l0, l1 = half + root, half - root
            if abs(l0 - d) < abs(l1 - d):
                l0, l1 = l1, l0
        lam[t, 0], lam[t, 1] = l0, l1
        for q in range(2):
            lq = l0 if q == 0 else l1
            # (b, λ − a) and (λ − d, c) both solve (Λ − λ) v = 0: the longer one is the stabler
            p0, p1 = b, lq - a
            r0, r1 = lq - d, c
            if abs(r0) ** 2 + abs(r1) ** 2 > abs(p0) ** 2 + abs(p1) ** 2:
                p0, p1 = r0, r1
            nrm = np.sqrt(abs(p0) ** 2 + abs(p1) ** 2)
            if nrm == 0.0:  # a diagonal Λ: the unit vectors
                p0, p1, nrm = (1.0 + 0j, 0j, 1.0) if q == 0 else (0j, 1.0 + 0j, 1.0)
            p0, p1 = p0 / nrm, p1 / nrm
            big = p0 if abs(p0) >= abs(p1) else p1
            rot = np.conj(big) / abs(big)
            vec[t, 0, q] = p0 * rot
            vec[t, 1, q] = p1 * rot
        det_v = vec[t, 0, 0] * vec[t, 1, 1] - vec[t, 0, 1] * vec[t, 1, 0]
        vinv[t, 0, 0] = vec[t, 1, 1] / det_v
        vinv[t, 0, 1] = -vec[t, 0, 1] / det_v
        vinv[t, 1, 0] = -vec[t, 1, 0] / det_v
        vinv[t, 1, 1] = vec[t, 0, 0] / det_v
    return lam, vec, vinv, xss


@_kernel
def baseband_lines(
    pv: np.ndarray,
    base: np.ndarray,
    fa: np.ndarray,
    fb: np.ndarray,
    f_osc: np.ndarray,
    ref_vec: np.ndarray,
    w_osc: np.ndarray,
    phase0: np.ndarray,
    tc_s: float,
    dt_s: float,
    x: np.ndarray,
    t_rel: np.ndarray,
) -> np.ndarray:  # pragma: no cover - jit
    """The current a demodulator at ``ref_vec`` sees, summed over the lines it sees.

    ``GyroModel.select_lines`` + ``LineSelection.evaluate`` + the rotation and sum of
    ``SimHF2LI._baseband`` in one pass: a line (phase vector ``pv``, gain ``base·f_line``,
    factors ``fa``/``fb`` as rows of ``[1, X..., conj X...]``) counts when its frequency is
    positive and its phase vector equals the reference, or its offset ``Δω`` is resolved by
    the grid (``|Δω| dt < 0.5``) and not crushed by the filter (``|Δω| tc < 200``); exact
    lines add as they are, near ones rotated by ``e^{j(Δp·θ0 + Δω t)}``.

    Parameters
    ----------
    pv : ndarray of int, shape (L, n_osc)
    base : ndarray of complex, shape (L,)
        Gain per line without its frequency factor (:meth:`GyroModel.line_gains`).
    fa, fb : ndarray of int, shape (L,)
    f_osc : ndarray of float, shape (n_osc,)
        The drives' oscillator frequencies (the lines' frequencies).
    ref_vec : ndarray of int, shape (n_osc,)
    w_osc, phase0 : ndarray of float, shape (n_osc,)
        The oscillators' angular frequencies and phases now.
    tc_s, dt_s : float
    x : ndarray of complex, shape (n_tones, 2, N)
    t_rel : ndarray of float, shape (N,)

    Returns
    -------
    ndarray of complex, shape (N,)
    """
    n = t_rel.size
    n_x = x.shape[0] * x.shape[1]
    n_osc = f_osc.size
    flat = x.reshape((n_x, n))
    # the rows [1, X..., conj X...] the factors index, formed once
    rows = np.empty((2 * n_x + 1, n), dtype=np.complex128)
    for i in range(n):
        rows[0, i] = 1.0
    for r in range(n_x):
        for i in range(n):
            rows[1 + r, i] = flat[r, i]
            rows[1 + n_x + r, i] = np.conj(flat[r, i])
    out = np.zeros(n, dtype=np.complex128)
    rot_sum = np.zeros(n, dtype=np.complex128)
    for k in range(pv.shape[0]):
        f_line = 0.0
        dw = 0.0
        dphi = 0.0
        exact = True
        for o in range(n_osc):
            f_line += pv[k, o] * f_osc[o]
            dv = pv[k, o] - ref_vec[o]
            if dv != 0:
                exact = False
            dw += dv * w_osc[o]
            dphi += dv * phase0[o]
        if f_line <= 0.0:
            continue
        if not exact and not (abs(dw) * dt_s < 0.5 and abs(dw) * tc_s < 200.0):
            continue
        gain = base[k] * f_line
        ra = rows[fa[k]]
        rb = rows[fb[k]]
        if exact:
            for i in range(n):
                out[i] += gain * ra[i] * rb[i]
        else:
            for i in range(n):
                rot_sum[i] += gain * ra[i] * rb[i] * np.exp(1j * (dphi + dw * t_rel[i]))
    for i in range(n):
        out[i] += rot_sum[i]
    return out


@_kernel
def port_peak(
    pv: np.ndarray,
    base: np.ndarray,
    fa: np.ndarray,
    fb: np.ndarray,
    f_osc: np.ndarray,
    x: np.ndarray,
    phasors: np.ndarray,
) -> float:  # pragma: no cover - jit
    """Peak of the port current ``Σ 2 Re(c_k e^{j p_k·θ})`` for tone envelopes ``x``.

    ``GyroModel.line_values`` and ``_waveform_peak`` of the simulated HF2 in one pass: the
    positive-frequency lines' coefficients ``base · f_line · S[fa] · S[fb]``; on one
    oscillator the waveform, periodic in its phase, is read off the phases of ``phasors``
    (``e^{j h φ}``, harmonics 0 .. H−1, the lines of one harmonic added first); lines on two
    oscillators drift through every relative phase, so the peak is the sum of magnitudes.

    Parameters
    ----------
    pv, base, fa, fb, f_osc
        As :func:`baseband_lines`.
    x : ndarray of complex, shape (n_tones, 2)
        Tone envelopes now.
    phasors : ndarray of complex, shape (H, P)

    Returns
    -------
    float
    """
    n_l = pv.shape[0]
    n_osc = f_osc.size
    flat = x.reshape(-1)
    n_x = flat.size
    coefs = np.zeros(n_l, dtype=np.complex128)
    keep = np.zeros(n_l, dtype=np.bool_)
    used = np.zeros(n_osc, dtype=np.bool_)
    for k in range(n_l):
        f_line = 0.0
        for o in range(n_osc):
            f_line += pv[k, o] * f_osc[o]
        if f_line <= 0.0:
            continue
        keep[k] = True
        a, b = fa[k], fb[k]
        sa = 1.0 + 0j if a == 0 else (flat[a - 1] if a <= n_x else np.conj(flat[a - 1 - n_x]))
        sb = 1.0 + 0j if b == 0 else (flat[b - 1] if b <= n_x else np.conj(flat[b - 1 - n_x]))
        coefs[k] = base[k] * f_line * sa * sb
        for o in range(n_osc):
            if pv[k, o] != 0:
                used[o] = True
    n_used = 0
    col = 0
    for o in range(n_osc):
        if used[o]:
            n_used += 1
            col = o
    if n_used > 1:
        total = 0.0
        for k in range(n_l):
            if keep[k]:
                total += abs(coefs[k])
        return 2.0 * total
    h_max = 0
    for k in range(n_l):
        if keep[k] and n_used == 1:
            h_max = max(h_max, abs(pv[k, col]))
    per_h = np.zeros(2 * h_max + 1, dtype=np.complex128)
    for k in range(n_l):
        if keep[k]:
            h = pv[k, col] if n_used == 1 else 0
            per_h[h + h_max] += coefs[k]
    n_ph = phasors.shape[1]
    peak = 0.0
    for p in range(n_ph):
        wave = 0.0
        for hi in range(2 * h_max + 1):
            h = hi - h_max
            c = per_h[hi]
            if c == 0:
                continue
            if abs(h) < phasors.shape[0]:
                e = phasors[abs(h), p]
            else:
                e = np.exp(1j * abs(h) * (2.0 * np.pi * p / n_ph))
            # Re(c e^{jhφ}); for h < 0, Re(c conj(e^{j|h|φ}))
            if h >= 0:
                wave += 2.0 * (c.real * e.real - c.imag * e.imag)
            else:
                wave += 2.0 * (c.real * e.real + c.imag * e.imag)
        peak = max(peak, abs(wave))
    return peak


@_kernel
def point_stats(x: np.ndarray, y: np.ndarray, f: np.ndarray) -> np.ndarray:  # pragma: no cover
    """Means and standard deviations of a sweep point's samples (the sweeper's record).

    Rows ``x, y, r = hypot(x, y), phase = atan2(y, x), frequency``: ``out[0:5]`` their
    means, ``out[5:10]`` their (population) standard deviations, as ``np.mean`` and
    ``sqrt(mean(|s − mean|²))`` of each (summed in order; numpy's pairwise sum differs in
    the last bits).

    Parameters
    ----------
    x, y, f : ndarray of float, shape (n,), n >= 1

    Returns
    -------
    ndarray of float, shape (10,)
    """
    n = x.size
    out = np.zeros(10)
    r = np.empty(n)
    ph = np.empty(n)
    for i in range(n):
        r[i] = np.hypot(x[i], y[i])
        ph[i] = np.arctan2(y[i], x[i])
        out[0] += x[i]
        out[1] += y[i]
        out[2] += r[i]
        out[3] += ph[i]
        out[4] += f[i]
    for j in range(5):
        out[j] /= n
    for i in range(n):
        out[5] += (x[i] - out[0]) ** 2
        out[6] += (y[i] - out[1]) ** 2
        out[7] += (r[i] - out[2]) ** 2
        out[8] += (ph[i] - out[3]) ** 2
        out[9] += (f[i] - out[4]) ** 2
    for j in range(5, 10):
        out[j] = np.sqrt(out[j] / n)
    return out


@_kernel
def evolve_block(
    x: np.ndarray,
    tone_idx: np.ndarray,
    w_tone: np.ndarray,
    lam: np.ndarray,
    vec: np.ndarray,
    vinv: np.ndarray,
    xss: np.ndarray,
    thermal: np.ndarray,
    dt_s: float,
    n: int,
    ys: np.ndarray,
    w_axes: np.ndarray,
    kicks: np.ndarray,
    c_diag: np.ndarray,
    kt_j: float,
    m_kg: float,
    negligible: float,
    peak_points: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - jit
    """Every planned tone of a die over one block (``GyroDie._evolve``'s tone loop).

    Per tone of the plan (order kept): an (almost) unforced tone at (almost) rest, below
    ``negligible`` of the motion and carrying no thermal axis, is set to its steady state;
    any other is stepped by :func:`evolve_tone` with the thermomechanical kicks of its
    thermal axes (``kicks``: the unit draws of every thermal axis of every tone, in plan
    order, then axis order; standard deviation per modal coordinate
    ``sqrt(|V⁻¹[:, a]|² · kT c_a / (2 ω² m²) · (1 − e^{−2γ dt}) / (4γ))``); a block shorter
    than ``peak_points`` steps also looks for a ring-up peak between its grid points. ``x`` is
    left at the block's end.

    Parameters
    ----------
    x : ndarray of complex, shape (T, 2)
        Envelopes of every tone now; updated in place.
    tone_idx : ndarray of int, shape (K,)
        The planned tones' indices in ``x``; ``w_tone`` their angular frequencies,
        ``lam``/``vec``/``vinv``/``xss`` their plans (:func:`plan_tones`), ``thermal``
        (K, 2) whether each carries an axis's thermal motion.
    dt_s, n, ys, w_axes
        As :func:`evolve_tone`.
    kicks : ndarray of complex, shape (Q, 2, n)
        Unit complex normal draws (Q = 0: none).
    c_diag : ndarray of float, shape (2,)
        Damping per axis; ``kt_j`` kB·T, ``m_kg`` the modal mass.

    Returns
    -------
    traj : ndarray of complex, shape (T, 2, n)
        Envelopes at the end of each step (zero for tones not planned).
    fine_peak : ndarray of float, shape (T, 2)
        Envelope peaks between grid points (short blocks; zero otherwise).
    amps : ndarray of float, shape (2,)
        Per axis, the largest ``2 Σ_tones |X|`` over every 4th step.
    """
    nt = x.shape[0]
    nk = tone_idx.size
    traj = np.zeros((nt, 2, n), dtype=np.complex128)
    fine_peak = np.zeros((nt, 2))
    scale = 0.0
    for k in range(nk):
        for a in range(2):
            scale = max(scale, abs(xss[k, a]))
    for t in range(nt):
        for a in range(2):
            scale = max(scale, abs(x[t, a]))
    q = 0
    t_end = dt_s * n
    for k in range(nk):
        ti = tone_idx[k]
        n_th = int(thermal[k, 0]) + int(thermal[k, 1])
        xss_tone = max(abs(xss[k, 0]), abs(xss[k, 1]))
        x_tone = max(abs(x[ti, 0]), abs(x[ti, 1]))
        if n_th == 0 and xss_tone <= negligible * scale and x_tone <= negligible * scale:
            for a in range(2):
                x[ti, a] = xss[k, a]
                for i in range(n):
                    traj[ti, a, i] = xss[k, a]
            continue
        n_q = n_th if kicks.shape[0] else 0
        tone_kicks = np.zeros((n_q, 2, n), dtype=np.complex128)
        kick_sd = np.zeros((n_q, 2))
        j = 0
        w = w_tone[k]
        for ai in range(2):
            if not thermal[k, ai] or n_q == 0:
                continue
            intensity = kt_j * c_diag[ai] / (2 * w * w * m_kg * m_kg)
            for c in range(2):
                gam = max(-lam[k, c].real, 1e-12)
                weight = abs(vinv[k, c, ai]) ** 2
                var = weight * intensity * (1 - np.exp(-2 * gam * dt_s)) / (2 * gam)
                kick_sd[j, c] = np.sqrt(var / 2)
            for a in range(2):
                for i in range(n):
                    tone_kicks[j, a, i] = kicks[q, a, i]
            j += 1
            q += 1
        out = evolve_tone(
            x[ti].copy(), xss[k], lam[k], vec[k], vinv[k], dt_s, n, ys, w_axes, tone_kicks,
            kick_sd,
        )  # fmt: skip
        for a in range(2):
            for i in range(n):
                traj[ti, a, i] = out[a, i]
        if n < peak_points:
            # a ring-up overshoot may peak between sparse grid points: look closer
            d0 = x[ti, 0] - xss[k, 0]
            d1 = x[ti, 1] - xss[k, 1]
            y0 = vinv[k, 0, 0] * d0 + vinv[k, 0, 1] * d1
            y1 = vinv[k, 1, 0] * d0 + vinv[k, 1, 1] * d1
            for p in range(peak_points):
                tf = t_end * p / (peak_points - 1)
                m0 = y0 * np.exp(lam[k, 0] * tf)
                m1 = y1 * np.exp(lam[k, 1] * tf)
                fine_peak[ti, 0] = max(
                    fine_peak[ti, 0], abs(xss[k, 0] + vec[k, 0, 0] * m0 + vec[k, 0, 1] * m1)
                )
                fine_peak[ti, 1] = max(
                    fine_peak[ti, 1], abs(xss[k, 1] + vec[k, 1, 0] * m0 + vec[k, 1, 1] * m1)
                )
        x[ti, 0] = out[0, n - 1]
        x[ti, 1] = out[1, n - 1]
    amps = np.zeros(2)
    for a in range(2):
        for i in range(0, n, 4):
            s = 0.0
            for t in range(nt):
                s += abs(traj[t, a, i])
            amps[a] = max(amps[a], 2.0 * s)
    return traj, fine_peak, amps


@_kernel
def sample_block(
    y: np.ndarray, t0_s: float, dt_s: float, first_s: float, period_s: float, n_s: int,
    clockbase_hz: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:  # pragma: no cover - jit  # fmt: skip
    """The demodulator's samples of a filtered block (``DemodEngine.emit``'s sampling).

    Sample ``i`` at ``t = first + i·period`` takes the grid output at or before it (grid
    times ``t0 + (k+1) dt``; index clipped to the block), its timestamp ``round(t · clock)``.

    Returns
    -------
    timestamps : ndarray of uint64, shape (n_s,)
    x, y : ndarray of float, shape (n_s,)
    last_s : float
        Time of the last sample.
    """
    ticks = np.empty(n_s, dtype=np.uint64)
    xs = np.empty(n_s)
    ys = np.empty(n_s)
    t = first_s
    for i in range(n_s):
        t = first_s + period_s * i
        k = int(np.floor((t - t0_s) / dt_s + 1e-9)) - 1
        k = min(max(k, 0), y.size - 1)
        xs[i] = y[k].real
        ys[i] = y[k].imag
        ticks[i] = np.uint64(np.rint(t * clockbase_hz))
    return ticks, xs, ys, t


@_kernel
def noise_gather(
    buf: np.ndarray, t_s: float, t0_s: float, step_s: float, dt_s: float, out: np.ndarray
) -> None:  # pragma: no cover - compiled
    """A frequency-noise buffer held on its grid at ``t_s + dt_s (1 .. n)`` into ``out``
    (``n = out.size``): ``buf[min(int((t − t0_s) / step_s), buf.size − 1)]``, the same float
    operations in the same order as the numpy gather of ``_gyrodie._NoiseBuffer.values``
    (``t_rel = dt_s · arange(1, n + 1)``, ``t = t_s + t_rel``, truncation, clamp)."""
    last = buf.size - 1
    for i in range(out.size):
        t_abs = t_s + dt_s * (i + 1.0)
        k = int((t_abs - t0_s) / step_s)
        out[i] = buf[k if k < last else last]
