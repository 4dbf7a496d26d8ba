"""A sweep's due points in one compiled call (the open-loop sweeper's batch).

:func:`sweep_points` runs ``K`` consecutive sweeper points of one die under one set of
settings but for the grid node (an oscillator's frequency): per point the plan of the die's
tones at the point's frequencies and the present spring quantum (:func:`plan_tones`), the
linear-regime judgement of ``GyroDie.evolve``, the frequency noise gathered from the die's
buffers, the block (:func:`evolve_block`) with its thermal kicks, the gap check, then per
active demodulator the input baseband (:func:`baseband_lines`), its noise, the filter
(:func:`rc_cascade`), the samples (:func:`sample_block`) and the point's statistics
(:func:`point_stats`), and the input's peak (:func:`port_peak`). Every step is the per-point
path's (``sim_backend/zi/_hf2.py``, ``_gyrodie.py``, ``zi/_demod.py``, ``zi/_sweeper.py``)
with the same float operations in the same order; what the batch cannot hold (a bent
resonance's pieces, a snap, a noise buffer that must draw, a point without samples) stops it
before that point with every state as it was, and the per-point path goes on from there.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from sim_backend._gyrodie import SETTLED_DRIFT, SETTLED_PIECES
from sim_backend._stepping import (
    baseband_lines,
    evolve_block,
    plan_tones,
    point_stats,
    port_peak,
    rc_cascade,
    sample_block,
)

__all__ = ["STOP_REASONS", "pairwise_sum", "sweep_points", "thermal_counts"]

#: numba's options of the kernels called from Python: cached, no C wrapper (nothing takes
#: their address; one wrapper less to compile on a cold cache).
_KERNEL: dict[str, Any] = {"cache": True, "fastmath": False, "no_cfunc_wrapper": True}
_kernel = njit(**_KERNEL)
#: The kernel's helpers: compiled only as sweep_points' callees, never called from Python
#: (no CPython or C wrapper to generate for each).
_inner = njit(**{**_KERNEL, "no_cpython_wrapper": True})

#: Why :func:`sweep_points` stopped (its ``stop[0]``), by code.
STOP_REASONS = (
    "done",
    "nonlinear",  # (not returned: a bent resonance's pieces run in the kernel)
    "noise",  # a frequency-noise buffer must draw (refill or pending skip)
    "snap",  # the motion reached an electrode's unstable equilibrium
    "no samples",  # a subscribed demodulator recorded nothing
    "clip",  # the input's peak after a point's block is above its range (its clip factor)
)


@_inner
def _put(dst: np.ndarray, src: np.ndarray) -> None:  # pragma: no cover - jit
    """``dst[...] = src`` for C-contiguous arrays of one shape, element by element (an
    array assignment's broadcast would compile its shape checks and their formatted error
    messages into every caller)."""
    d = dst.reshape(dst.size)
    s = src.reshape(src.size)
    for i in range(d.size):
        d[i] = s[i]


@_kernel
def pairwise_sum(a: np.ndarray) -> float:  # pragma: no cover - jit
    """numpy's ``add.reduce`` of a contiguous float array, bit for bit: its pairwise sum
    (blocks of up to 128 with eight accumulators, halves added)."""
    return _pairwise(a, np.int64(0), a.size)


@_inner
def _leaf(a: np.ndarray, i0: int, n: int) -> float:  # pragma: no cover - jit
    """numpy's pairwise sum of ``n <= 128`` elements from ``a[i0]``."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i0 + i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = a[i0 + j]
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[i0 + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[i0 + i]
        i += 1
    return res


@_inner
def _pairwise(a: np.ndarray, i0: int, n: int) -> float:  # pragma: no cover - jit
    """numpy's pairwise sum of ``n`` elements from ``a[i0]``: halves (rounded down to a
    multiple of 8) summed apart and added, down to blocks of 128 (its recursion, written
    with an explicit stack: a cached recursive kernel is not safe to load)."""
    if n <= 128:
        return _leaf(a, i0, n)
    s_i = np.empty(64, dtype=np.int64)
    s_n = np.empty(64, dtype=np.int64)
    s_ph = np.empty(64, dtype=np.int64)
    vals = np.empty(64)
    sp, vp = 1, 0
    s_i[0], s_n[0], s_ph[0] = i0, n, 0
    while sp > 0:
        i, m, ph = s_i[sp - 1], s_n[sp - 1], s_ph[sp - 1]
        if m <= 128:
            sp -= 1
            vals[vp] = _leaf(a, i, m)
            vp += 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        if ph == 0:
            s_ph[sp - 1] = 1
            s_i[sp], s_n[sp], s_ph[sp] = i, n2, 0
            sp += 1
        elif ph == 1:
            s_ph[sp - 1] = 2
            s_i[sp], s_n[sp], s_ph[sp] = i + n2, m - n2, 0
            sp += 1
        else:
            sp -= 1
            vp -= 1
            right = vals[vp]
            vals[vp - 1] = vals[vp - 1] + right
    return vals[0]


@_inner
def _dominant(x: np.ndarray, frames: np.ndarray) -> tuple[float, float]:  # pragma: no cover
    """``dominant_amplitudes(x, frames)``: the tones of one frame summed in tone order."""
    nt = x.shape[0]
    done = np.zeros(nt, dtype=np.bool_)
    p0 = 0.0
    p1 = 0.0
    for t in range(nt):
        if done[t]:
            continue
        s0 = x[t, 0]
        s1 = x[t, 1]
        for q in range(t + 1, nt):
            if frames[q] == frames[t]:
                s0 = s0 + x[q, 0]
                s1 = s1 + x[q, 1]
                done[q] = True
        p0 = max(p0, abs(s0))
        p1 = max(p1, abs(s1))
    return 2.0 * p0, 2.0 * p1


@_inner
def _springs(terms: np.ndarray, a0: float, a1: float) -> tuple[float, float]:  # pragma: no cover
    """``amplitude_springs_of``: rows (axis, F3, F2, k − F1), the same operations."""
    out0 = 0.0
    out1 = 0.0
    for i in range(terms.shape[0]):
        ai = int(terms[i, 0])
        f3, f2, k_lin = terms[i, 1], terms[i, 2], terms[i, 3]
        a = a0 if ai == 0 else a1
        if a == 0.0:
            continue
        v = -0.75 * f3 * a * a - (5.0 / 6.0) * f2 * f2 * a * a / k_lin
        if ai == 0:
            out0 += v
        else:
            out1 += v
    return out0, out1


@_kernel
def _thermal_tones(
    w: np.ndarray, w_axes: np.ndarray, window: np.ndarray
) -> tuple[np.ndarray, int]:  # pragma: no cover - jit
    """``GyroDie._plan``'s thermal-tone choice: per axis the first tone nearest its
    resonance within its window."""
    thermal = np.zeros((w.size, 2), dtype=np.bool_)
    n_th = 0
    for ai in range(2):
        best = -1
        best_off = 1e300
        for k in range(w.size):
            off = abs(w[k] - w_axes[ai])
            if off <= window[ai] and off < best_off:
                best = k
                best_off = off
        if best >= 0:
            thermal[best, ai] = True
            n_th += 1
    return thermal, n_th


@_kernel
def thermal_counts(
    w_tones: np.ndarray, w_axes: np.ndarray, window: np.ndarray
) -> np.ndarray:  # pragma: no cover - jit
    """Per point (rows of ``w_tones``) how many tones carry an axis's thermal motion: the
    kicks a point draws are ``count · 2 · n`` complex normals."""
    out = np.zeros(w_tones.shape[0], dtype=np.int64)
    for k in range(w_tones.shape[0]):
        out[k] = _thermal_tones(w_tones[k], w_axes, window)[1]
    return out


@_inner
def _noise_advance(
    t_s: float, t0: float, off: int, size: int, step: float, skip: float, dur: float
) -> tuple[float, float, int, float]:  # pragma: no cover - jit
    """``_NoiseBuffer.advance`` on (present, buffer start, first index kept, pending skip)."""
    t_s += dur
    drop = int((t_s - t0) / step)
    rem = size - off
    if drop >= rem:
        gap = (drop - rem) * step
        if gap > 0:
            skip += gap
        t0 += drop * step
        off = size
    elif drop > 0:
        off += drop
        t0 += drop * step
    return t_s, t0, off, skip


@_inner
def _plan_point(
    x: Any, w_k: Any, die_f: Any, frames: Any, terms: Any, force: Any, cg: Any, w_axes: Any,
    window: Any,
) -> Any:  # pragma: no cover - jit  # fmt: skip
    """``GyroDie._plan`` at the present motion: (its dominant amplitudes, λ, V, V⁻¹, X_ss,
    the thermal tones and their count) with the spring quantised from the motion."""
    k_pre0, k_pre1, cent, res0, res1 = die_f[0], die_f[1], die_f[2], die_f[3], die_f[4]
    qc, m_kg = die_f[5], die_f[6]
    a_now = _dominant(x, frames)
    dk = _springs(terms, a_now[0], a_now[1])
    q_0 = int(np.rint(dk[0] / res0))
    q_1 = int(np.rint(dk[1] / res1))
    k0 = (k_pre0 + q_0 * res0) - cent
    k1 = (k_pre1 + q_1 * res1) - cent
    kq = qc * math.sqrt(max(k0, 0.0) * max(k1, 0.0))
    k_mat = np.empty((2, 2))
    k_mat[0, 0], k_mat[0, 1], k_mat[1, 0], k_mat[1, 1] = k0, kq, kq, k1
    lam, vec, vinv, xss = plan_tones(k_mat, cg, m_kg, w_k, force)
    thermal, n_th = _thermal_tones(w_k, w_axes, window)
    return a_now, lam, vec, vinv, xss, thermal, n_th


@_inner
def _spring_drift(
    x: Any, tone_idx: Any, lam: Any, vec: Any, vinv: Any, xss: Any, terms: Any, a_now: Any,
    a_ss: Any, res0: float, res1: float,
) -> float:  # pragma: no cover - jit  # fmt: skip
    """``GyroDie._spring_drift``: the same operations (complex products and moduli)."""
    if tone_idx.size == 0:
        return math.inf
    for k in range(tone_idx.size):
        if lam[k, 0].real >= 0.0 or lam[k, 1].real >= 0.0:
            return math.inf
    delta0 = 0.0
    delta1 = 0.0
    for k in range(tone_idx.size):
        d0 = x[tone_idx[k], 0] - xss[k, 0]
        d1 = x[tone_idx[k], 1] - xss[k, 1]
        y0 = abs(vinv[k, 0, 0] * d0 + vinv[k, 0, 1] * d1)
        y1 = abs(vinv[k, 1, 0] * d0 + vinv[k, 1, 1] * d1)
        delta0 += 2.0 * (abs(vec[k, 0, 0]) * y0 + abs(vec[k, 0, 1]) * y1)
        delta1 += 2.0 * (abs(vec[k, 1, 0]) * y0 + abs(vec[k, 1, 1]) * y1)
    kappa = _springs(terms, 1.0, 1.0)
    worst = 0.0
    for ai in range(2):
        delta = delta0 if ai == 0 else delta1
        lo = max(0.0, min(a_now[ai], a_ss[ai] - delta))
        hi = max(a_now[ai], a_ss[ai] + delta)
        a2 = a_now[ai] * a_now[ai]
        drift = abs(kappa[ai]) * max(hi * hi - a2, a2 - lo * lo)
        worst = max(worst, drift / (res0 if ai == 0 else res1))
    return worst


@_inner
def _piece(
    x: Any, dt: float, n: int, plan: Any, normals: Any, q0: int, die_f: Any, die_i: Any,
    tone_idx: Any, c_diag: Any, w_axes: Any, floor: Any, elec: Any, nb_bufs: Any, st: Any,
    offs: Any, acc: Any, last_y: Any, w_k: Any,
) -> Any:  # pragma: no cover - jit  # fmt: skip
    """``GyroDie._evolve`` of one block of ``n`` steps under ``plan``: (code, traj, normals
    used); the noise state (``st``, ``offs``, ``acc``, ``last_y``) and ``x`` are updated
    in place (the caller gives them back, from its copies, on a code other than 0)."""
    lam, vec, vinv, xss, thermal, n_th = plan
    m_kg, kt, negligible = die_f[6], die_f[9], die_f[10]
    thermo, peak_points, has_noise = die_i[0], die_i[1], die_i[2]
    empty = np.zeros((x.shape[0], 2, 0), dtype=np.complex128)
    forced0 = False
    forced1 = False
    for k in range(tone_idx.size):
        forced0 = forced0 or abs(xss[k, 0]) > 0.0
        forced1 = forced1 or abs(xss[k, 1]) > 0.0
    xp0 = 0.0
    xp1 = 0.0
    for t in range(x.shape[0]):
        xp0 = max(xp0, abs(x[t, 0]))
        xp1 = max(xp1, abs(x[t, 1]))
    moving = (forced0 or xp0 > floor[0], forced1 or xp1 > floor[1])
    t_last = dt * float(n)
    ys = np.zeros((2, n)) if has_noise else np.zeros((0, 0))
    for ai in range(2):  # per axis st: present, buffer start, step, pending skip, has one
        if not has_noise or st[ai, 4] == 0.0:
            continue
        buf = nb_bufs[ai]
        size = buf.size
        if moving[ai]:
            if st[ai, 3] > 0.0:
                return 2, empty, 0
            need = math.ceil((st[ai, 0] + t_last - st[ai, 1]) / st[ai, 2]) + 1
            if need > size - offs[ai]:
                return 2, empty, 0
            last = size - offs[ai] - 1
            for i in range(n):
                t_abs = st[ai, 0] + dt * (i + 1.0)
                kk = int((t_abs - st[ai, 1]) / st[ai, 2])
                ys[ai, i] = buf[offs[ai] + (kk if kk < last else last)]
            acc[ai] += pairwise_sum(ys[ai]) * dt
            acc[2 + ai] += n * dt
        t_s, t0, off, skip = _noise_advance(
            st[ai, 0], st[ai, 1], offs[ai], size, st[ai, 2], st[ai, 3], t_last
        )
        st[ai, 0], st[ai, 1], st[ai, 3] = t_s, t0, skip
        offs[ai] = off
    if has_noise:
        last_y[0], last_y[1] = ys[0, n - 1], ys[1, n - 1]
    used = 0
    if thermo and n_th:
        kicks = np.empty((n_th, 2, n), dtype=np.complex128)
        for j in range(n_th):
            for a in range(2):
                for i in range(n):
                    o = q0 + ((j * 2 + a) * n + i) * 2
                    kicks[j, a, i] = complex(normals[o], normals[o + 1])
        used = n_th * 2 * n * 2
    else:
        kicks = np.zeros((0, 2, 0), dtype=np.complex128)
    traj, fine_peak, amps = evolve_block(
        x, tone_idx, w_k, lam, vec, vinv, xss, thermal, dt, n, ys, w_axes, kicks, c_diag, kt,
        m_kg, negligible, peak_points,
    )  # fmt: skip
    fine = np.zeros(2)
    for a in range(2):
        s = fine_peak[0, a]
        for t in range(1, fine_peak.shape[0]):
            s += fine_peak[t, a]
        fine[a] = 2.0 * s
    for e in range(elec.shape[0]):  # rows (static deflection, axis, unstable equilibrium)
        ai = int(elec[e, 1])
        if (elec[e, 0] + max(amps[ai], fine[ai])) / elec[e, 2] >= 1.0:
            return 3, empty, 0
    return 0, traj, used


@_inner
def _judge(
    x: Any, dt: float, n: int, a_now: Any, xss: Any, die_f: Any, frames: Any, tone_idx: Any,
    terms: Any,
) -> Any:  # pragma: no cover - jit  # fmt: skip
    """``GyroDie.evolve``'s judgement of a point's block under its first plan: (the planned
    tones' frames, a piece's steps — a quarter decay time —, the steady amplitudes, whether
    the block is linear: one piece)."""
    tau, damping = die_f[7], die_f[8]
    p_fr = np.empty(tone_idx.size, dtype=np.int64)
    for k in range(tone_idx.size):
        p_fr[k] = frames[tone_idx[k]]
    piece = max(1, int(0.25 * tau / dt))
    a_ss = (0.0, 0.0)
    linear = True
    if n > piece:
        a_ss = _dominant(xss, p_fr) if tone_idx.size else (0.0, 0.0)
        dk2 = _springs(terms, max(a_ss[0], a_now[0]), max(a_ss[1], a_now[1]))
        linear = max(abs(dk2[0]), abs(dk2[1])) <= 1e-3 * damping
    return p_fr, piece, a_ss, linear


@_inner
def _next_piece(
    linear: bool, skip: int, x: Any, tone_idx: Any, st_plan: Any, terms: Any, a_now: Any,
    a_ss: Any, die_f: Any, piece: int, dt: float, left: int,
) -> tuple[int, int]:  # pragma: no cover - jit  # fmt: skip
    """The next piece's steps and the runs still skipped (``GyroDie.evolve``): the whole
    block when linear; else a piece, or ``SETTLED_PIECES`` of them when the spring's drift
    under the judged plan (``st_plan``) is settled, the drift judged again after the
    pieces its bound says it cannot settle in."""
    if linear:
        return left, 0
    settled = False
    if skip > 0:
        skip -= 1
    else:
        drift = _spring_drift(
            x, tone_idx, st_plan[0], st_plan[1], st_plan[2], st_plan[3], terms, a_now, a_ss,
            die_f[3], die_f[4],
        )  # fmt: skip
        settled = drift <= SETTLED_DRIFT
        if not settled and math.isfinite(drift):
            skip = int(math.log(drift / SETTLED_DRIFT) / (2.0 * piece * dt / die_f[7]))
    return min(left, piece * SETTLED_PIECES if settled else piece), skip


@_inner
def _put_steps(traj: Any, tr: Any, i: int, n: int) -> Any:  # pragma: no cover - jit
    """``traj[:, :, i : i + m] = tr`` (``traj`` made, zero, of ``n`` steps when ``i`` is 0):
    a piece's steps into its block's."""
    if i == 0:
        traj = np.zeros((tr.shape[0], 2, n), dtype=np.complex128)
    for t in range(tr.shape[0]):
        for a in range(2):
            for e in range(tr.shape[2]):
                traj[t, a, i + e] = tr[t, a, e]
    return traj


@_inner
def _give_back(
    x: Any, stages: Any, dm_state: Any, nb_state: Any, nb_off: Any, y_acc: Any, last_y: Any,
    before: Any,
) -> None:  # pragma: no cover - jit  # fmt: skip
    """Every state as it was before the point (``before``: the copies in that order)."""
    _put(x, before[0])
    _put(stages, before[1])
    _put(dm_state, before[2])
    _put(nb_state, before[3])
    _put(nb_off, before[4])
    _put(y_acc, before[5])
    _put(last_y, before[6])


@_inner
def _demod_point(
    traj: Any,
    dt: Any,
    n: Any,
    t0: Any,
    j: Any,
    normals: Any,
    q: Any,
    lines: Any,
    f_osc: Any,
    w_osc: Any,
    phase0: Any,
    dm_i: Any,
    dm_f: Any,
    ref_vec: Any,
    stages: Any,
    dm_state: Any,
    sig: Any,
    a_filt: Any,
    f_ref: Any,
    first_tick: Any,
) -> tuple[np.ndarray, int, int]:  # pragma: no cover - jit
    """One active demodulator over one point: (filtered output, its samples' statistics,
    their count, normals used). ``stages`` and ``dm_state`` (next sample time, last output's
    time, x, y) are updated (the caller restores them when the point is given back)."""
    pv, base, fa, fb = lines
    has_lines, n_ord, listened = dm_i[j, 0], dm_i[j, 1], dm_i[j, 2]
    tc, c_gain, rate = dm_f[j, 0], dm_f[j, 1], dm_f[j, 2]
    z = np.zeros(n, dtype=np.complex128)
    if has_lines:
        t_rel = np.empty(n)
        for i in range(n):
            t_rel[i] = dt * (i + 1.0)
        total = baseband_lines(
            pv, base, fa, fb, f_osc, ref_vec[j], w_osc, phase0, tc, dt, traj, t_rel
        )
        cz = complex(c_gain, 0.0)
        for i in range(n):
            z[i] = z[i] + cz * total[i]
    cs = complex(sig, 0.0)
    for i in range(n):
        z[i] = z[i] + cs * complex(normals[q + 2 * i], normals[q + 2 * i + 1])
    y = rc_cascade(z, a_filt, stages, n_ord)
    stats = np.zeros(10)
    count = 0
    t_end = t0 + dt * n
    nst, last_t, last_x, last_yv = dm_state[j, 0], dm_state[j, 1], dm_state[j, 2], dm_state[j, 3]
    if listened and rate > 0:
        period = 1.0 / rate
        first = nst
        if first <= t0 + 1e-12 or abs(last_t - t0) > 1e-9:
            first = max(first, t0 + dt)
        n_s = math.floor((t_end - first) / period + 1e-9) + 1 if first <= t_end else 0
        if n_s > 0:
            if first < t0 + dt:  # hold the output at t0 (the previous block's last)
                ys_grid = np.empty(n + 1, dtype=np.complex128)
                ys_grid[0] = complex(last_x, last_yv)
                for i in range(n):
                    ys_grid[1 + i] = y[i]
                t0_grid = t0 - dt
            else:
                ys_grid = y
                t0_grid = t0
            ticks, xs, yv, t_last_s = sample_block(ys_grid, t0_grid, dt, first, period, n_s, 210e6)
            i0 = int(np.searchsorted(ticks, np.uint64(first_tick), side="left"))
            count = n_s - i0
            if count > 0:
                stats = point_stats(xs[i0:], yv[i0:], np.full(count, f_ref))
            nst = float(t_last_s + period)
    elif rate > 0 and nst < t_end:
        period = 1.0 / rate
        nst += period * math.ceil((t_end - nst) / period)
    dm_state[j, 0], dm_state[j, 1] = nst, t_end
    dm_state[j, 2], dm_state[j, 3] = y[n - 1].real, y[n - 1].imag
    return stats, count, 2 * n


@_kernel
def sweep_points(
    x: Any, dts: Any, ns: Any, t0s: Any, w_tones: Any, f_oscs: Any, w_oscs: Any, f_nodes: Any,
    sigs: Any, a_filts: Any, f_refs: Any, first_ticks: Any, normals: Any, die_f: Any,
    die_i: Any, frames: Any, tone_idx: Any, force: Any, cg: Any, c_diag: Any, terms: Any,
    w_axes: Any, window: Any, floor: Any, elec: Any, nb_bufs: Any, nb_state: Any, nb_off: Any,
    y_acc: Any, last_y: Any, pv: Any, base: Any, fa: Any, fb: Any, phasors: Any, dm_i: Any,
    dm_f: Any, ref_vec: Any, stages: Any, dm_state: Any, phases: Any, peak_gain: Any,
    peak_limit: Any, stats_out: Any, counts_out: Any, peaks_out: Any, x_out: Any, stop: Any,
) -> None:  # pragma: no cover - jit  # fmt: skip
    """``K`` sweeper points of one die in one call (the module's docstring).

    Per point ``k``: grid step ``dts[k]``, ``ns[k]`` steps from ``t0s[k]``; the planned
    tones' angular frequencies ``w_tones[k]``, the drives' oscillator frequencies
    ``f_oscs[k]``, the oscillators' ``w_oscs[k]`` and node frequencies ``f_nodes[k]``; per
    active demodulator ``j`` its noise scale ``sigs[k, j]``, filter pole ``a_filts[k, j]``,
    reference ``f_refs[k, j]``; the averaging's first tick ``first_ticks[k]``. ``normals``:
    the batch's standard normals in the per-point order (per point its kicks, then each
    demodulator's noise). Outputs per point: the statistics and counts of each demodulator
    (``stats_out``, ``counts_out``), the input's port peak after the die's block
    (``peaks_out``; ``peak_gain`` times it above the range ``peak_limit`` gives the point
    back) and the envelopes then (``x_out``);
    ``stop`` = (reason code, points done, normals used). The states (``x``, the noise
    buffers' ``nb_state``/``nb_off``/``y_acc``/``last_y``, ``stages``, ``dm_state``,
    ``phases``) are left where the per-point path leaves them after the points done.
    """
    lines = (pv, base, fa, fb)
    n_dm = dm_i.shape[0]
    q = np.int64(0)  # (a literal 0 would type the callees once more for Literal[int](0))
    for k in range(dts.size):
        dt, n, t0 = dts[k], ns[k], t0s[k]
        before = (
            x.copy(), stages.copy(), dm_state.copy(), nb_state.copy(), nb_off.copy(),
            y_acc.copy(), last_y.copy(),
        )  # fmt: skip
        # the die's block (GyroDie.evolve): pieces of a bent resonance, the plan made anew
        # from the motion after each (the loop here: its callee's code compiled once)
        a_now, lam, vec, vinv, xss, thermal, n_th = _plan_point(
            x, w_tones[k], die_f, frames, terms, force, cg, w_axes, window
        )
        plan = (lam, vec, vinv, xss, thermal, n_th)
        p_fr, piece, a_ss, linear = _judge(x, dt, n, a_now, xss, die_f, frames, tone_idx, terms)
        traj = np.zeros((x.shape[0], 2, 0), dtype=np.complex128)
        st_plan = plan  # the plan the drift is judged by (kept while runs are skipped)
        i, used, skip = np.int64(0), np.int64(0), np.int64(0)  # (no Literal[int] callees)
        while True:
            m, skip = _next_piece(
                linear, skip, x, tone_idx, st_plan, terms, a_now, a_ss, die_f, piece, dt, n - i
            )
            code, tr, u_m = _piece(
                x, dt, m, plan, normals, q + used, die_f, die_i, tone_idx, c_diag, w_axes,
                floor, elec, nb_bufs, nb_state, nb_off, y_acc, last_y, w_tones[k],
            )  # fmt: skip
            if code != 0:
                break
            traj = tr if m == n else _put_steps(traj, tr, i, n)
            used += u_m
            i += m
            if i >= n:
                break
            a_now, lam, vec, vinv, xss, thermal, n_th = _plan_point(
                x, w_tones[k], die_f, frames, terms, force, cg, w_axes, window
            )
            plan = (lam, vec, vinv, xss, thermal, n_th)
            if skip == 0:
                st_plan = plan
                a_ss = _dominant(xss, p_fr) if tone_idx.size else (0.0, 0.0)
        if code != 0:
            _give_back(x, stages, dm_state, nb_state, nb_off, y_acc, last_y, before)
            stop[0], stop[1], stop[2] = code, k, q
            return
        # the input's peak after the die's block, under the point's frequencies: what the
        # grid's clip check and the overload flags read (SimHF2LI._grid, _overload_flags)
        peak = port_peak(pv, base, fa, fb, f_oscs[k], x, phasors)
        if peak_gain * peak > peak_limit:  # the input clips: the per-point path
            code = 5
        qk = q + used
        for j in range(n_dm):
            st, cnt, used_j = _demod_point(
                traj, dt, n, t0, j, normals, qk, lines, f_oscs[k], w_oscs[k],
                phases, dm_i, dm_f, ref_vec, stages[j], dm_state, sigs[k, j], a_filts[k, j],
                f_refs[k, j], first_ticks[k],
            )  # fmt: skip
            qk += used_j
            slot = dm_i[j, 3]
            if slot >= 0:
                if cnt == 0:  # the per-point path raises "no samples" for it
                    code = 4
                _put(stats_out[k, slot], st)
                counts_out[k, slot] = cnt
        if code != 0:  # the point given back, every state as it was before it
            _give_back(x, stages, dm_state, nb_state, nb_off, y_acc, last_y, before)
            stop[0], stop[1], stop[2] = code, k, q
            return
        q = qk
        for o in range(phases.size):
            phases[o] = (phases[o] + 2 * math.pi * f_nodes[k, o] * dt * n) % (2 * math.pi)
        peaks_out[k] = peak
        _put(x_out[k], x)
    stop[0], stop[1], stop[2] = 0, dts.size, q
