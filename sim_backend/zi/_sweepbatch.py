"""The sweeper's due points in one compiled call (:func:`run_batch`).

A sweeper point in the per-point path is ~4 800 bytecodes of Python around a dozen compiled
calls: the grid node's write, the HF2's advance, the die's block and plan, each active
demodulator's baseband, noise, filter and samples, the overload flags, the record. When
the points whose end lies at or before the advance's target are held under the same
settings but for the grid node (an oscillator's frequency), no loop runs, one die is wired,
out of contact, in its linear regime, no fault is armed and the listeners are the
sweeper's, this module makes what depends on each point's frequency once per point
(tone frequencies, noise scales, filter poles: the same float operations as the per-point
path), draws the batch's normals in ONE ``Generator.standard_normal`` call laid out in the
per-point order (a Generator's normals in one call are those of the calls in sequence), runs
every point in :func:`sim_backend._sweepkernel.sweep_points` and leaves every state — the
die's envelopes and noise buffers, the oscillators' phases, the demodulators' filters and
sampling lattice, the input-peak cache, the overload flags, the HF2's clock and the grid
node — where the per-point path leaves it. The kernel stops before any point the batch
cannot hold (a bent resonance, a snap, a noise buffer that must draw, a point without
samples, an input peak the next clip check must see); the per-point path goes on there.

``BATCH_POINTS`` switches the batch off (the tests compare both paths bit for bit).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_backend._gyro import AXES
from sim_backend._gyro_params import BOLTZMANN_J_PER_K
from sim_backend._gyrodie import NEGLIGIBLE, PEAK_CHECK_POINTS, _drive_key
from sim_backend._sweepkernel import STOP_REASONS, sweep_points, thermal_counts
from sim_backend.zi._demod import enbw_hz
from sim_backend.zi._hf2 import (
    _DEMOD_BASEBAND,
    _DEMOD_GRID,
    _LOOP_ENABLES,
    _OSC_FREQS,
    _PHASORS,
    MAX_GRID_POINTS,
    SimHF2LI,
    rate_piece_times,
)

if TYPE_CHECKING:
    from sim_backend.zi._sweeper import SimSweeperModule

__all__ = ["BATCH_POINTS", "BatchStats", "run_batch"]

#: Run a sweeper's due points in one compiled call when they allow it (False: per point).
BATCH_POINTS = True
#: At most this many points per call (the arrays are sized by it).
MAX_BATCH = 256


class BatchStats:
    """Counts of what the batches did (tests and measurements read them)."""

    def __init__(self) -> None:
        self.batches = 0
        self.points = 0
        self.stops: dict[str, int] = {}


#: Process-wide counters (:class:`BatchStats`).
STATS = BatchStats()


def _due(sw: SimSweeperModule, t1: float, timing: tuple[Any, ...]) -> np.ndarray:
    """The ends of the points from the present one that end at or before ``t1`` (the one
    under way first, its grid value written at its start, when it has this timing): each
    ``start + settle + window``, start the previous end, summed in that order."""
    settle, window = timing[2], timing[4]
    last = min(len(sw._plan) - sw._point, MAX_BATCH)
    seq = np.empty(2 * last + 1)
    seq[0] = sw._t_next
    seq[1::2] = settle
    seq[2::2] = window
    t_ends = _ACCUMULATE(seq)[2::2]  # (an accumulation runs in order: ((t + s) + w) + s ...)
    t_ends = t_ends[: int(t_ends.searchsorted(t1, side="right"))]
    pending = sw._pending
    if pending is not None and t_ends.size:
        if pending[1:5] != (settle, timing[1], timing[0], timing[3]):
            return t_ends[:0]
        if pending[5] != sw._t_next or pending[6] != t_ends[0]:
            return t_ends[:0]
    return t_ends


def _held_state(sw: SimSweeperModule, hf2: SimHF2LI) -> tuple[Any, ...] | None:
    """What the batch holds over its points, or None when they cannot be held."""
    v = hf2.nodes.values
    grid = sw._gridnode
    parts = grid.split("/")
    if len(parts) != 3 or parts[0] != "oscs" or parts[2] != "freq" or parts[1] not in "01":
        return None
    if (
        any(_LOOP_ENABLES(v))
        or hf2.overload_held
        or len(hf2.attachments) != 1
        or hf2._held is not None
        or len(hf2.advance_hooks) != 1
    ):
        return None
    att = hf2.attachments[0]
    die = att.die
    if die.contact:
        return None
    active, dt, _, wants = hf2._open_setup()
    if not active or not wants:
        return None
    demods = sw._sub_demods()[0]
    if len(set(demods)) != len(demods):
        return None
    for d in active:
        names = list(hf2.demods[d].listeners)
        if names not in ([], [sw._id]):
            return None
        if names and hf2.demods[d].listeners[sw._id].chunks:
            return None
    if any(d not in active for d in demods):
        return None
    # a phase shift rotates the baseband by a complex product, which numpy's SIMD loop
    # makes with a fused multiply-add on this kind of CPU: the kernel's would differ in
    # the last bit, so a shifted demodulator's points stay on the per-point path
    if any(math.radians(float(_DEMOD_BASEBAND[d](v)[4])) != 0.0 for d in active):
        return None
    ent = hf2._derived_state(att)
    if ent.gains is None or ent.clipped:
        return None
    return att, active, dt, demods, ent, int(parts[1])


def _grid_steps(
    t_s: float, t_next: float, t_ends: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per point its grid (step, count) as ``SimHF2LI._advance_open`` makes it (the same
    operations, element by element); cut before a point that would be two grids, fewer
    than two steps, or start elsewhere than the HF2's present."""
    if t_next != t_s or not t_ends.size:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    starts = np.empty_like(t_ends)
    starts[0] = t_s
    starts[1:] = t_ends[:-1]
    span = t_ends - starts  # t_end - t_s, t_s the previous end
    ns = np.maximum(1.0, np.ceil(span / dt - 1e-9))
    steps = span / ns
    ok = (span > 0.0) & (ns >= 2) & (ns <= MAX_GRID_POINTS) & (ns * steps >= span - 1e-15)
    k = int(ok.argmin()) if not ok.all() else ok.size
    return steps[:k], ns[:k].astype(np.int64)


def _frequencies(
    sw: SimSweeperModule, hf2: SimHF2LI, held: tuple[Any, ...], k_max: int
) -> tuple[list[float], list[tuple[float, float]]]:
    """The grid values written (clamped as :meth:`SimHF2LI.set` does) and both
    oscillators' frequencies per point, cut before a step that is not small (it clears
    the input's last peak), a value met twice or a settings key the input-peak cache has
    seen (it would answer from there)."""
    v = hf2.nodes.values
    att, ent, o = held[0], held[4], held[5]
    old = float(v[sw._gridnode])
    f_other = _OSC_FREQS(v)[1 - o]
    raw = np.array(sw._plan[sw._point : sw._point + k_max], dtype=float)
    news = np.minimum(100e6, np.maximum(0.0, raw))
    olds = np.empty_like(news)
    olds[0] = old
    olds[1:] = news[:-1]
    ok = (olds > 0.0) & (np.abs(news - olds) <= 0.01 * olds)
    if sw._pending is not None and news.size:  # the point under way: its value is the node's
        news[0], ok[0] = old, True
    k = int(ok.argmin()) if not ok.all() else ok.size
    values = news[:k].tolist()
    aid, snap, state_key = id(att), ent.snapshot, ent.state_key
    cache, pending = hf2._peak_cache, hf2._peak_pending
    seen: set[float] = set()
    freqs: list[tuple[float, float]] = []
    for new in values:
        pair = (new, f_other) if o == 0 else (f_other, new)
        key = (aid, snap, pair, state_key)
        if new in seen or key in cache or key in pending:
            break
        seen.add(new)
        freqs.append(pair)
    return values[: len(freqs)], freqs


def _die_inputs(sw: SimSweeperModule, att: Any, ent: Any) -> tuple[Any, ...]:
    """The die's batch inputs: its constants (:func:`_die_consts`, kept on the sweeper
    while the die, the drives' settings, statics, model, rate and temperature are those)
    and its noise buffers now."""
    die = att.die
    key = (
        ent.snapshot, ent.state_key, die.model, die.rate_dps, die.temp_c, tuple(die.noise),
        die.thermomechanical,
    )  # fmt: skip
    hit = sw._batch_consts.get("die")
    if hit is None or hit[0] != key or hit[1] is not die:
        hit = sw._batch_consts["die"] = (key, die, _die_consts(die, ent))
    noise_state = np.zeros((2, 5))
    bufs = []
    for ai, axis in enumerate(AXES):
        buf = die.noise.get(axis)
        if buf is None:
            bufs.append(_EMPTY)
            continue
        noise_state[ai] = (buf.t_s, buf.t0_s, buf.step_s, buf.skip_pending_s, 1.0)
        bufs.append(np.ascontiguousarray(buf.buf, dtype=float))
    return (*hit[2][:12], (bufs[0], bufs[1]), noise_state, np.zeros(2, dtype=np.int64), hit[2][12])


_EMPTY = np.zeros(0)
_ACCUMULATE = np.add.accumulate  # (np.cumsum's Python wrapper: the same ufunc method)


def _die_consts(die: Any, ent: Any) -> tuple[Any, ...]:
    """(die_f, die_i, frames, tone_idx, force, cg, c_diag, terms, w_axes, window, floor,
    elec, plan base) of the die under the drives of settings entry ``ent``: what
    ``GyroDie.evolve`` and its plan read that does not depend on the frequencies."""
    model = die.model
    drives = ent.drives
    u, _ = model.static_state(drives, contact=False)
    volts, _, msq = _drive_key(drives)
    base = die._plan_base(drives, u, volts)
    die._plan_mats(drives, u, (0, 0), msq)
    k_pre, cent, cg, c_diag = die._mat_parts[(model, msq, die.rate_dps)]
    tau, damping, res = die._consts()
    kt = BOLTZMANN_J_PER_K * (die.temp_c + 273.15)
    die_f = np.array(
        [k_pre[0], k_pre[1], cent, res[0], res[1], model.params.quadrature_coupling,
         model.m, tau, damping, kt, NEGLIGIBLE],
    )  # fmt: skip
    die_i = np.array(
        [int(die.thermomechanical), PEAK_CHECK_POINTS, int(bool(die.noise))], dtype=np.int64
    )
    terms = model.amplitude_spring_terms(drives, u)
    terms_arr = np.array(terms, dtype=float).reshape(len(terms), 4)
    limits = die.gap_limits(msq)
    table = zip(model.electrode_table, limits, strict=True)
    elec = np.array([(u[name], ai, lim) for (name, ai, _, _), lim in table], dtype=float)
    elec = elec.reshape(-1, 3)
    p = model.params
    w_axes = np.array([p.drive.omega0_rad_s, p.sense.omega0_rad_s])
    frames = np.array(model.phasor_frames(drives), dtype=np.int64)
    return (
        die_f, die_i, frames, base.tone_idx, np.ascontiguousarray(base.force, dtype=complex),
        np.ascontiguousarray(cg, dtype=float), np.ascontiguousarray(c_diag, dtype=float),
        terms_arr, w_axes, np.array(base.window), np.array(die._thermal_floor(kt)), elec, base,
    )  # fmt: skip


def _demod_inputs(hf2: SimHF2LI, sw: SimSweeperModule, held: tuple[Any, ...]) -> tuple[Any, ...]:
    """:func:`_demod_consts` of the active demodulators, kept on the sweeper while the HF2,
    every node and listener they are made of and the input's die are those."""
    att, active, _, demods, _, _ = held
    v = hf2.nodes.values
    key = (
        tuple(active),
        tuple(demods),
        att.input,
        att.die.model,
        tuple(
            (_DEMOD_BASEBAND[d](v), _DEMOD_GRID[d](v), bool(hf2.demods[d].listeners))
            for d in active
        ),
        tuple(hf2.transimpedance_v_per_a(i) for i in (0, 1)),
        tuple(v[f"zctrls/{z}/tamp/{i}/currentgain"] for z in (0, 1) for i in (0, 1)),
        hf2.noise,
        len(hf2.attachments),
    )
    hit = sw._batch_consts.get("demods")
    if hit is None or hit[0] != key or hit[1] is not hf2:
        hit = sw._batch_consts["demods"] = (key, hf2, _demod_consts(hf2, held))
    return hit[2]


def _demod_consts(hf2: SimHF2LI, held: tuple[Any, ...]) -> tuple[Any, ...]:
    """Per active demodulator: its integers (lines, order, listened, record slot),
    floats (tc, gain·√2, rate), reference vector, and (input, osc, harmonic, tc, the
    noise density's frequency-free terms) for the per-point numbers."""
    att, active, _, demods, _, _ = held
    v = hf2.nodes.values
    dm_i = np.zeros((len(active), 4), dtype=np.int64)
    dm_f = np.zeros((len(active), 3))
    ref = np.zeros((len(active), 2), dtype=np.int64)
    per: list[tuple[Any, ...]] = []
    for j, d in enumerate(active):
        inp_v, harm_v, osc_v, tc_v, _ = _DEMOD_BASEBAND[d](v)
        inp, harm, osc, tc = int(inp_v), int(harm_v), int(osc_v), float(tc_v)
        _, order_v, tc_grid, rate_v, _ = _DEMOD_GRID[d](v)
        g = hf2.transimpedance_v_per_a(inp)
        listened = bool(hf2.demods[d].listeners)
        dm_i[j] = (
            int(g != 0.0 and att.input == inp),
            max(1, min(int(order_v), 8)),
            int(listened),
            demods.index(d) if listened else -1,
        )
        dm_f[j] = (tc, g * math.sqrt(2.0), float(rate_v))
        ref[j, osc] = harm
        osc_d, harm_d = int(v[f"demods/{d}/oscselect"]), int(v[f"demods/{d}/harmonic"])
        per.append((inp, osc_d, harm_d, float(tc_grid), hf2.noise_psd_terms(inp)))
    return dm_i, dm_f, ref, per


def _rate_held(hf2: SimHF2LI, t_ends: np.ndarray) -> bool:
    """True when the die's rate holds over the points ending at ``t_ends``: no rate source,
    or one (the rate table's) that reads the die's present rate, to the bit, at every time
    the per-point advances would sample it (:func:`rate_piece_times` of each point's
    advance) — a table at rest, which the lock's sweeps on a rate table meet. The per-point
    path then sets that same rate and advances as without a source."""
    source = hf2.rate_source
    if source is None:
        return True
    starts = [hf2.t_s, *t_ends[:-1].tolist()]
    mids = np.concatenate(
        [rate_piece_times(t0, t1)[1] for t0, t1 in zip(starts, t_ends.tolist(), strict=True)]
    )
    rates = np.asarray(source(mids), dtype=float).reshape(mids.size)
    now = np.array([att.die.rate_dps for att in hf2.attachments], dtype=float)
    return bool(
        np.all(rates[:, None] == now) and np.all(np.signbit(rates)[:, None] == np.signbit(now))
    )


def run_batch(sw: SimSweeperModule, t1: float, timing: tuple[Any, ...]) -> int:
    """Run the sweeper's due points (those ending at or before ``t1``, from the present
    one, the one under way included) in one compiled call when they can be held; the
    points done."""
    hf2 = sw._server.hf2
    if not BATCH_POINTS or sw._point < sw._batch_from:
        return 0
    t_ends = _due(sw, t1, timing)
    if not t_ends.size:
        return 0
    held = _held_state(sw, hf2)
    if held is None or not _rate_held(hf2, t_ends):
        return 0
    steps, ns = _grid_steps(hf2.t_s, sw._t_next, t_ends, held[2])
    news, freqs = _frequencies(sw, hf2, held, steps.size)
    k = len(news)
    if not k:
        return 0
    grid = (t_ends[:k], steps[:k], ns[:k])
    done = _run(sw, hf2, held, grid, news, freqs, timing)
    if done == 0:  # back off: the next points are tried one, two, four ... later
        sw._batch_backoff = min(16, 2 * sw._batch_backoff)
        sw._batch_from = sw._point + sw._batch_backoff
    else:
        sw._batch_backoff = 1
    return done


def _point_numbers(
    hf2: SimHF2LI,
    per: list[tuple[Any, ...]],
    dts: list[float],
    freqs: list[tuple[float, float]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per point and demodulator the numbers the per-point path makes with Python floats
    (noise scale, filter pole, reference), made the same way: the noise density from
    :meth:`SimHF2LI.noise_psd_terms` as :meth:`SimHF2LI._noise_psd_v2_per_hz` makes it."""
    k, j_n = len(dts), len(per)
    sigs = np.empty((k, j_n))
    a_filts = np.empty((k, j_n))
    f_refs = np.empty((k, j_n))
    sqrt, exp = math.sqrt, math.exp
    for j, (_, osc, harm, tc, terms) in enumerate(per):
        g, i2, ta_2pi, c_port, floor_v2 = terms
        f_j = [pair[osc] * harm for pair in freqs]
        f_refs[:, j] = f_j
        if g > 0:
            psd = [g * g * (i2 + (ta_2pi * f * c_port) ** 2) + floor_v2 for f in f_j]
        else:
            psd = [g * g * i2 + floor_v2] * k
        sigs[:, j] = [sqrt(p / (2.0 * dt)) for p, dt in zip(psd, dts, strict=True)]
        a_filts[:, j] = [exp(-dt / tc) for dt in dts]
    return sigs, a_filts, f_refs


def _run(
    sw: SimSweeperModule,
    hf2: SimHF2LI,
    held: tuple[Any, ...],
    grid: tuple[np.ndarray, np.ndarray, np.ndarray],
    news: list[float],
    freqs: list[tuple[float, float]],
    timing: tuple[Any, ...],
) -> int:
    """The batch's arrays, its normals, the kernel and the commit; the points done."""
    att, active, _, demods, ent, _ = held
    die = att.die
    if die.x.dtype != np.complex128 or not die.x.flags.c_contiguous:
        die.x = np.ascontiguousarray(die.x, dtype=np.complex128)  # (as GyroDie._evolve does)
    dk = _die_inputs(sw, att, ent)
    base = dk[-1]
    dm_i, dm_f, ref, per = _demod_inputs(hf2, sw, held)
    t_ends, dts, ns = grid
    k = t_ends.size
    t0s = np.empty(k)
    t0s[0] = sw._t_next
    t0s[1:] = t_ends[:-1]
    ticks = np.maximum(0.0, np.ceil((t0s + timing[2]) * 210e6 - 0.5)).astype(np.int64)
    drives = ent.drives
    f_nodes = np.array(freqs, dtype=float)
    tone_osc = [drives[name].osc for name in base.electrode]
    w_tones = np.ascontiguousarray(base.w_per_hz[None, :] * f_nodes[:, tone_osc])
    f_oscs = f_nodes.copy()
    used_osc = {d.osc for d in drives.values()}
    for o in range(2):
        if o not in used_osc:
            f_oscs[:, o] = 0.0
    w_oscs = 2 * math.pi * f_nodes
    sigs, a_filts, f_refs = _point_numbers(hf2, per, dts.tolist(), freqs)
    n_th = thermal_counts(w_tones, dk[8], dk[9])
    kicks = 4 * int(die.thermomechanical)  # (real normals per thermal tone and step)
    total = int(((n_th * kicks + 2 * len(active)) * ns).sum())
    rng = hf2.rng
    state = rng.bit_generator.state
    normals = rng.standard_normal(total)
    engines = [hf2.demods[d] for d in active]
    stages = np.array([e.stages for e in engines], dtype=np.complex128)
    dm_state = np.array(
        [(e.next_sample_t, e.last["t"], e.last["x"], e.last["y"]) for e in engines], dtype=float
    )
    phases = np.array([o.phase_rad for o in hf2.oscs], dtype=float)
    y_acc = np.concatenate([die.y_integral_s, die.y_time_s]).astype(float)
    last_y = np.zeros(2)
    last_y[:] = die.last_y
    gains = ent.gains
    stats_out = np.zeros((k, len(demods), 10))
    counts_out = np.zeros((k, len(demods)), dtype=np.int64)
    peaks_out = np.zeros(k)
    x_out = np.zeros((k, *die.x.shape), dtype=np.complex128)
    stop = np.zeros(3, dtype=np.int64)
    g_in = hf2.transimpedance_v_per_a(att.input)
    limit = float(hf2.nodes.values[f"sigins/{att.input}/range"])
    kernel: Any = sweep_points  # (numba's stub types a dispatcher's call by its own)
    kernel(
        die.x, dts, ns, t0s, w_tones, f_oscs, w_oscs, f_nodes, sigs, a_filts, f_refs, ticks,
        normals, *dk[:15], y_acc, last_y, gains[0], gains[1], gains[2], gains[3], _PHASORS,
        dm_i, dm_f, ref, stages, dm_state, phases, g_in, limit, stats_out, counts_out,
        peaks_out, x_out, stop,
    )  # fmt: skip
    code, done, used = stop.tolist()
    if used != total:  # the draws of the points done, as the per-point path took them
        rng.bit_generator.state = state
        if used:
            rng.standard_normal(used)
    STATS.batches += 1
    STATS.points += done
    STATS.stops[STOP_REASONS[code]] = STATS.stops.get(STOP_REASONS[code], 0) + 1
    if done:
        _commit_die(die, dk, y_acc, last_y)
        _commit_hf2(hf2, held, engines, stages, dm_state, f_refs, phases, news, t_ends, done)
        _commit_peaks(hf2, held, x_out, peaks_out, freqs, (g_in, limit), done)
        _commit_records(sw, stats_out, counts_out, t_ends, timing, done)
        if code != 0:
            sw._batch_from = sw._point + 1  # the point that stopped it: the per-point path
    return done


def _commit_die(die: Any, dk: tuple[Any, ...], y_acc: np.ndarray, last_y: np.ndarray) -> None:
    """The die's noise buffers and truth integrals where the points left them."""
    bufs, state, offs = dk[12], dk[13], dk[14]
    for ai, axis in enumerate(AXES):
        buf = die.noise.get(axis)
        if buf is None:
            continue
        buf.t_s, buf.t0_s, _, buf.skip_pending_s, _ = state[ai].tolist()
        off = int(offs[ai])
        if off:
            buf.buf = bufs[ai][off:] if off < bufs[ai].size else np.zeros(0)
    die.y_integral_s[:] = y_acc[:2]
    die.y_time_s[:] = y_acc[2:]
    if die.noise:
        die.last_y = last_y.copy()


def _commit_hf2(
    hf2: SimHF2LI,
    held: tuple[Any, ...],
    engines: list[Any],
    stages: np.ndarray,
    dm_state: np.ndarray,
    f_refs: np.ndarray,
    phases: np.ndarray,
    news: list[float],
    t_ends: np.ndarray,
    done: int,
) -> None:
    """The grid node, clock, oscillators, demodulators and settings entry after ``done``."""
    hf2.nodes.values[f"oscs/{held[5]}/freq"] = news[done - 1]  # the grid node
    hf2.t_s = float(t_ends[done - 1])
    for o, ph in zip(hf2.oscs, phases.tolist(), strict=True):
        o.phase_rad = ph
    refs = f_refs[done - 1].tolist()
    for j, eng in enumerate(engines):
        eng.stages[:] = stages[j]
        nst, t_last, x_last, y_last = dm_state[j].tolist()
        eng.next_sample_t = nst
        eng.last = {"t": t_last, "x": x_last, "y": y_last, "freq": refs[j]}
    hf2._settings(held[0])  # the drives at the last point's frequency (as its advance left)


def _commit_peaks(
    hf2: SimHF2LI,
    held: tuple[Any, ...],
    x_out: np.ndarray,
    peaks_out: np.ndarray,
    freqs: list[tuple[float, float]],
    gain_range: tuple[float, float],
    done: int,
) -> None:
    """The input-peak cache's pairs of the points' keys as the per-point path makes them —
    the grid's clip check after the die's block (when the last peak was not far below
    the range), then the overload flags: :meth:`SimHF2LI._cached_peak` with the peaks the
    kernel computed — and the last point's overload flags."""
    att, ent = held[0], held[4]
    g, rng_v = gain_range
    peaks = peaks_out[:done].tolist()
    aid, snap, state_key = id(att), ent.snapshot, ent.state_key
    inp = att.input
    last = hf2._last_peak_v.get(inp, math.inf)
    cached = hf2._cached_peak
    for i in range(done):
        key = (aid, snap, freqs[i], state_key)
        if not last < 0.25 * rng_v:  # SimHF2LI.clip_factor computes input_peak_v
            cached(ent, key, x_out[i], peaks[i])
        last = g * cached(ent, key, x_out[i], peaks[i])
    hf2._clipped = set()
    hf2._overload_flags({inp: last})


def _commit_records(
    sw: SimSweeperModule,
    stats_out: np.ndarray,
    counts_out: np.ndarray,
    t_ends: np.ndarray,
    timing: tuple[Any, ...],
    done: int,
) -> None:
    """The points' record rows (:meth:`SimSweeperModule._record_point`'s), made column
    by column."""
    order, tc, settle = timing[0], timing[1], timing[2]
    same = (settle, tc, enbw_hz(order, tc))
    grid = sw._plan[sw._point : sw._point + done]
    stamps = list(map(round, (t_ends[:done] * 210e6).tolist()))
    for s_i, p in enumerate(sw._subs):
        c = stats_out[:done, s_i].T.tolist()
        counts = counts_out[:done, s_i].tolist()
        sw._current[p].extend(
            (g, *row, n, *same, t)
            for g, row, n, t in zip(
                grid,
                zip(c[4], c[0], c[1], c[2], map(math.atan2, c[1], c[0]), *c[5:10], strict=True),
                counts,
                stamps,
                strict=True,
            )
        )
    sw._t_next = float(t_ends[done - 1])
    sw._point += done
    sw._pending = None
