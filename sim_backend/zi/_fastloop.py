"""Closed-loop stepping of the simulated HF2LI: PLLs and PIDs acting on the dies.

While a loop runs, the drive frequency (PLL) or amplitude (PID) changes at every step, so
the open-loop path — which holds the settings over a block and solves it at once — would
have to re-solve the die at every loop step. Here the die's response is written in its
modal form instead, which stays exact while only the frequency and amplitude move:

* for every driven tone ``(electrode, harmonic h)`` of a die, the slow flow at the plan's
  frequency ``ω_ref`` has eigenvalues ``λ_k`` and eigenvectors ``v_k``
  (:meth:`GyroModel.slow_flow`, rate and temperature included); in modal coordinates
  ``y_k`` the envelope obeys ``ẏ_k = (λ_k + j δω_k(t) − j h (ω_osc(t) − ω_ref)) y_k
  + b_k s(t)^h`` where ``b_k`` is the forcing at the plan's amplitude, ``s(t)`` the PID's
  amplitude ratio and ``δω_k`` the mode's frequency noise (the diagonal of the same
  ``j δω X`` term the open-loop path integrates). A moving drive frequency only moves the
  frame: ``Λ(ω+δ) = Λ(ω) − jδ`` up to ``δ/ω`` (< 1e-4 within a PLL's range).
* what departs from the plan within it is held per step as a coupling of a tone's two
  modal coordinates: the table rate (``δΩ V⁻¹ ∂Λ/∂Ω V``), the amplitude-dependent spring
  of the motion being stepped (``−κ a²`` per axis, ``a`` the largest 2|ΣX| of one phasor
  frame: the tones of one oscillator and harmonic added, :func:`dominant_amplitudes`, against
  the plan's, through ``j δk/(2ωm)`` on Λ's diagonal) and a PID's drive amplitude (the
  electrostatic spring of ⟨V²⟩, ``(s² − 1) V⁻¹ ∂Λ/∂(s²) V``). The spring thus follows the
  motion at every step, as it does on the die: held per poll, it delayed the amplitude-to-
  frequency path of a PLL on a bent resonance and made the tracked frequency 4.8x noisier;
* the port current seen by a demodulator is the same set of current lines
  (:meth:`GyroModel._line_table`) evaluated on ``X = Σ v_k y_k``, two-factor lines exactly
  at every step; a line's voltage factor scales with the PID's amplitude, a line at another
  oscillator rotates with the phase difference, the HF2TA gain and the input noise are
  those of the open-loop path;
* the demodulator filters, the PLL (:mod:`sim_backend.zi._pll` semantics) and the PID run
  at every grid step in the compiled loop :func:`sim_backend.zi._fastkernel.run_kernel`;
* the ADC's clipping is the open-loop path's (:meth:`SimHF2LI.clip_factor`): the lines of
  a clipping input are scaled by its factor, held over chunks of :data:`CLIP_CHUNK_S` (of
  :data:`CLIP_WATCH_S` while an input's peak is above :data:`NEAR_RANGE` of its range), and
  the overload flag latches the same way.

A plan is rebuilt at a :meth:`FastLoop.advance` (each poll) when anything it is built from
changed — rate, temperature, drive settings, demodulators, loops — or the oscillators moved
beyond the frame shift's window (:data:`REUSE_FREQ_REL`, :data:`REUSE_TOL_HZ`), a sampled
table rate more than :data:`REUSE_RATE_DPS` or a PID's amplitude more than
:data:`REUSE_AMP_SQ` in ``s²``; otherwise the last plan is reused with the dies' state. A
die in contact makes :meth:`FastLoop.advance` decline, and the caller steps the open-loop
path in loop steps instead. ``tests/sim_backend/test_fastloop.py`` checks both paths
against each other; ``test_fastloop_reuse.py`` a plan at its windows' edges.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from sim_backend._gyro import (
    AXES,
    ELECTRODES,
    ElectrodeDrive,
    dominant_amplitudes,
    electrode_volts,
    unstable_equilibrium_m,
)
from sim_backend._gyro_params import BOLTZMANN_J_PER_K
from sim_backend._gyrodie import NEGLIGIBLE, THERMAL_TONE_LINEWIDTHS
from sim_backend.zi._demod import enbw_hz
from sim_backend.zi._fastkernel import run_kernel

if TYPE_CHECKING:
    from sim_backend.zi._hf2 import Attachment, SimHF2LI

__all__ = ["FastLoop"]

MAX_STEPS = 1 << 16  # steps per compiled call (bounds the per-call arrays)
#: a plan taken at one table rate holds the rate's departure ``δΩ`` from it as a coupling
#: ``δΩ ∂Λ/∂Ω``, a coupling of each tone's two modal coordinates held over each step; Λ is
#: linear in Ω up to the centrifugal ``δΩ²`` (5e-11 of the stiffness at 100 °/s), and the
#: error goes as δΩ²: measured (no noise, 0.25 ms steps, steady state against
#: :meth:`GyroModel.steady_state` at 1500 °/s, the plan 20/100/200 °/s away) 6e-10/1.6e-8/
#: 6e-8 of the motion for the 1ω drive and 2.7e-9/6.8e-8/2.7e-7 for the circular orbit
#: (its phase 6.5e-8 rad at 100 °/s: 0.7 µHz of its frequency through the PLL). Beyond
#: this departure the plan is rebuilt (every 0.1 s of a 1000 °/s² ramp), and a plan is
#: reused within it (:data:`REUSE_RATE_DPS`):
#: ``test_fastloop_reuse.py::test_a_plan_at_the_rate_windows_edge_is_the_fresh_plans_state``
RATE_REPLAN_DPS = 100.0
RATE_STEP_DPS = 1.0  # central-difference step of ∂Λ/∂Ω
#: chunk length while an input clips: the ADC clip factor is held over a chunk (the
#: open-loop path holds it over a loop step of 1-5 ms); while an input's peak is above
#: NEAR_RANGE of its range, chunks of at most CLIP_WATCH_S, so that a clip that starts
#: mid-chunk is applied from the next chunk on (its flag latches at the advance's end anyway)
CLIP_CHUNK_S = 5e-3
CLIP_WATCH_S = 0.1
NEAR_RANGE = 0.5
AMP_STEP = 0.01  # central-difference step in s² of ∂Λ/∂(s²) for a PID's amplitude ratio s
SECOND_ORDER_TOL = 1e-4  # two-factor lines below this share of the signal are dropped
#: A plan is reused while the oscillators stay within this fraction of its frequencies
#: (40 kHz: 0.4 Hz): the forcing ``F/(2jωm)`` and the current lines' ``jω`` are then off by
#: at most this fraction (the 1e-5 budget of the rate coupling and the dropped two-factor
#: lines) ...
REUSE_FREQ_REL = 1e-5
#: ... and while the frame shift moves no mode's eigenvalue by more than this plus
#: REUSE_FREQ_REL of the mode's distance from its undisturbed frequency (its detuning from
#: the frame, or the shift a rate's Coriolis coupling gives it). The frame shift's error is
#: exact: ``Λ(ω+δ) = Λ(ω) − jδ + E(δ)``, ``E(δ) = (jδ/2)(1 − K/(m ω (ω+δ)))``
#: (:meth:`GyroModel.slow_flow`; ``C`` and ``G`` do not depend on ω), so a mode's eigenvalue
#: moves by ``(jδ/2)(ω² − κ + ωδ)/(ω(ω+δ))`` with ``κ = (V⁻¹ K V / m)_mm``: a part linear in
#: δ, ``δ (ω² − κ)/2ω²``, which REUSE_FREQ_REL bounds to 1e-5 of ``(ω² − κ)/2ω`` (of an
#: off-resonant mode's detuning: its response off by 1e-5; of an orbit's Coriolis shift:
#: its reading off by 10 ppm), and ``δ²/2ω``, which this bounds (a lock point's bias: at
#: 40 kHz, 2 µHz at 0.4 Hz) (:func:`_frame_shift_error_rad_s`, :func:`_frame_shift_ok`)
REUSE_TOL_HZ = 2e-6
REUSE_AMP_SQ = 0.01  # ... and a PID's amplitude ratio s has |s² − 1| below this
REUSE_RATE_DPS = RATE_REPLAN_DPS  # ... and a sampled table rate stays this close to the plan's
#: A plan of the same key is recalled from those kept (:meth:`FastLoop._recall`) when it
#: would be reused under the windows above had it been the last one, its sampled table rate
#: within this of the present one (half the rate window: a recalled plan serves at least
#: half a window of a ramp); a rate table's cycle visits most rates twice
RECALL_RATE_DPS = 0.5 * REUSE_RATE_DPS
KEPT_PLANS = 64  # plans kept per key (the oldest dropped)
KEPT_KEYS = 4  # keys kept (the oldest dropped)
#: PID input codes the simulation understands (demodulator X, Y, R, Theta)
PID_KINDS = {0: 0, 1: 1, 2: 2, 3: 3}


_Factor = tuple[int, bool]  # (kernel row, conjugated); row -1: the constant 1


@dataclass
class _Tone:
    att: int
    ti: int
    first: int  # index of its first modal coordinate
    vec: np.ndarray
    vinv: np.ndarray
    xss: np.ndarray
    out: int  # HF2 output driving the tone's electrode
    row: int  # kernel row of its axis-0 envelope (axis 1: row + 1)


@dataclass
class _Plan:
    dt: float
    demods: list[int]
    tones: list[_Tone] = field(default_factory=list)
    lam: list[complex] = field(default_factory=list)
    wref: list[float] = field(default_factory=list)
    osc: list[int] = field(default_factory=list)
    harm: list[float] = field(default_factory=list)
    b: list[complex] = field(default_factory=list)
    scale_out: list[int] = field(default_factory=list)
    scale_pow: list[float] = field(default_factory=list)
    y0: list[complex] = field(default_factory=list)
    mode_first: list[int] = field(default_factory=list)  # first modal coordinate of its tone
    g_rate: list[tuple[complex, complex]] = field(default_factory=list)  # ∂Λ/∂Ω row, 1/(s °/s)
    rate_dps: float = 0.0  # the table rate the plan was taken at
    m_grp: list[int] = field(default_factory=list)  # spring group of its die's axis 0
    g_spring: list[np.ndarray] = field(default_factory=list)  # (2 j, 2 axis) per N/m
    g_amp: list[np.ndarray] = field(default_factory=list)  # (2 output, 2 j) per unit s²
    r_grp: list[int] = field(default_factory=list)  # spring group of each row
    r_sum: list[int] = field(default_factory=list)  # the row its phasor frame adds into
    sp_kappa: list[float] = field(default_factory=list)  # per group, N/m per m²
    sp_dk0: list[float] = field(default_factory=list)  # per group, N/m held in Λ
    sp_floor: list[float] = field(default_factory=list)  # per group, m (held tones)
    fn_weight: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (att, (2,))
    kick_sd: list[float] = field(default_factory=list)
    rows: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (first mode, (2,))
    terms: list[tuple[int, _Factor, _Factor, complex, int, float, tuple[float, float]]] = field(
        default_factory=list
    )
    rest: list[tuple[int, int, np.ndarray, int, float]] = field(default_factory=list)
    moving: dict[int, tuple[bool, bool]] = field(default_factory=dict)
    piece_s: float | None = None  # re-plan after this long (amplitude spring follows motion)
    f_osc: tuple[float, float] = (0.0, 0.0)  # the oscillator frequencies it was taken at
    kappa: list[complex] = field(default_factory=list)  # (V⁻¹ K V / m)_mm per mode, rad²/s²
    #: per mode, what :func:`_frame_shift_ok` reads (made at its first call): ω_ref, κ,
    #: 2π·harmonic, oscillator, the eigenvalue error allowed (rad/s)
    frame: list[tuple[float, complex, float, int, float]] | None = None
    amp_ref: np.ndarray = field(default_factory=lambda: np.zeros(2))  # output amplitudes, V
    #: the kernel's arrays of what the plan holds fixed, made at its first call and kept
    #: while it is reused (the kernel does not write them)
    const: dict[str, np.ndarray] | None = None
    #: per electrode of each die: (die, electrode, axis, static deflection, unstable
    #: equilibrium), m,
    #: kept while no PID moves the drive's ⟨V²⟩
    gap_limits: list[tuple[int, str, int, float, float]] | None = None


@dataclass
class _KernelArrays:
    """What :func:`run_kernel` reads and updates, built once per plan (see its docstring)."""

    lam: np.ndarray
    wref: np.ndarray
    osc: np.ndarray
    harm: np.ndarray
    b: np.ndarray
    scale_out: np.ndarray
    scale_pow: np.ndarray
    y: np.ndarray
    mode_first: np.ndarray
    g_rate: np.ndarray
    m_grp: np.ndarray
    g_spring: np.ndarray
    g_amp: np.ndarray
    r_mode: np.ndarray
    r_vec: np.ndarray
    r_grp: np.ndarray
    r_sum: np.ndarray
    sp_kappa: np.ndarray
    sp_dk0: np.ndarray
    sp_floor: np.ndarray
    t_dem: np.ndarray
    t_ra: np.ndarray
    t_rb: np.ndarray
    t_ca: np.ndarray
    t_cb: np.ndarray
    t_coef: np.ndarray
    t_out: np.ndarray
    t_pow: np.ndarray
    t_dvec: np.ndarray
    d_order: np.ndarray
    d_tc: np.ndarray
    d_stages: np.ndarray
    d_sig: np.ndarray
    f_osc: np.ndarray
    ph_osc: np.ndarray
    amps: np.ndarray
    amp_ref: np.ndarray
    amp_max: np.ndarray
    pll_i: np.ndarray
    pll_f: np.ndarray
    pll_s: np.ndarray
    pid_i: np.ndarray
    pid_f: np.ndarray
    pid_s: np.ndarray
    kick_sd: np.ndarray


class FastLoop:
    """Closed-loop stepper bound to a :class:`SimHF2LI`."""

    def __init__(self, hf2: SimHF2LI) -> None:
        self.hf2 = hf2
        self.last_decline = ""
        self.unlock_events = [0, 0]
        #: the table's rate as a function of clock time while :meth:`advance_with_rate` runs
        self.rate_source: Callable[[np.ndarray], np.ndarray] | None = None
        self._kept: tuple[tuple[Any, ...], _Plan] | None = None  # the last plan and its key
        #: the plans kept by key (with the dies' models the key's ids name), newest key last
        self._library: dict[tuple[Any, ...], tuple[list[Any], list[_Plan]]] = {}
        self.plans_built = 0  # plans made (not recalled) since this stepper was made
        #: the PID-driven outputs during :meth:`advance` (no node a PID's enable or output
        #: is read from changes while it runs: nothing but the loop runs), else None
        self._pid_outs: set[int] | None = None

    def _plan_key(self, demods: list[int], dt: float) -> tuple[Any, ...]:
        """What a plan is built from, but the oscillator frequencies and the amplitudes a
        PID drives (the kernel holds those as departures: frame shift, ``s``)."""
        hf2 = self.hf2
        v = hf2.nodes.values
        pid_outs = self._pid_outputs()
        nodes = ("adcselect", "harmonic", "oscselect", "timeconstant", "phaseshift", "order")
        # with a rate source the kernel holds the rate's departure from the plan's (δΩ ∂Λ/∂Ω):
        # then the rate is judged by :meth:`_reusable`, not here
        sampled = self.rate_source is not None
        key: list[Any] = [tuple(demods), dt, tuple(sorted(pid_outs)), sampled]
        key += [tuple(v[f"demods/{d}/{nd}"] for nd in nodes) for d in demods]
        key += [hf2.transimpedance_v_per_a(i) for i in (0, 1)]
        for att in hf2.attachments:
            die = att.die
            key += [id(die.model), die.temp_c, None if sampled else die.rate_dps, die.contact]
            key += [att.input, tuple(sorted(att.electrodes.items()))]  # the wiring (faults)
            for name, d in sorted(hf2.die_drives(att).items()):
                held = att.electrodes[name] in pid_outs
                key.append((name, d.vdc_v, None if held else d.vac_pk_v, d.osc, d.phase_rad))
        return tuple(key)

    def _reusable(self, demods: list[int], dt: float) -> _Plan | None:
        """The last plan, when nothing it was built from has changed but the oscillator
        frequencies (within the frame shift's window, :func:`_frame_shift_ok`), the table
        rate (within :data:`REUSE_RATE_DPS`) and the PID amplitudes (``s²`` within
        :data:`REUSE_AMP_SQ` of 1: the ⟨V²⟩ spring's departure stays linear); its modal
        state is taken from the dies again. The amplitude springs follow the motion at every
        step anyway."""
        if self._kept is None:
            return None
        key, plan = self._kept
        if not self._fits(plan, REUSE_RATE_DPS, self._now()) or self._plan_key(demods, dt) != key:
            return None
        return self._resume(plan)

    def _now(self) -> tuple[tuple[float, float], np.ndarray | None]:
        """The oscillator frequencies and, with a PID running, the output amplitudes (what
        :meth:`_fits` judges a plan against)."""
        v = self.hf2.nodes.values
        f_now = (float(v["oscs/0/freq"]), float(v["oscs/1/freq"]))
        return f_now, (self._amplitudes()[0] if self._pid_outputs() else None)

    def _fits(
        self,
        plan: _Plan,
        rate_window_dps: float,
        now: tuple[tuple[float, float], np.ndarray | None],
    ) -> bool:
        """Whether ``plan`` may run now (``now`` from :meth:`_now`), its key aside: no
        amplitude-spring piece, a sampled table rate within ``rate_window_dps`` of its, the
        oscillators within its frame shift's window, the PID amplitudes within
        :data:`REUSE_AMP_SQ`."""
        if plan.piece_s is not None:
            return False
        if self.rate_source is not None and any(
            abs(a.die.rate_dps - plan.rate_dps) > rate_window_dps for a in self.hf2.attachments
        ):
            return False
        f_now, amps = now
        if not _frame_shift_ok(plan, f_now):
            return False
        if amps is not None:  # (no PID: no amplitude moves, none is read)
            for o in self._pid_outputs():
                ref = plan.amp_ref[o]
                if ref <= 0.0 or abs((amps[o] / ref) ** 2 - 1.0) > REUSE_AMP_SQ:
                    return False
        return True

    def _resume(self, plan: _Plan) -> _Plan:
        """``plan`` with its modal state taken from the dies."""
        for tn in plan.tones:
            y = tn.vinv @ self.hf2.attachments[tn.att].die.x[tn.ti]
            plan.y0[tn.first : tn.first + 2] = [complex(y[0]), complex(y[1])]
        return plan

    def _recall(self, key: tuple[Any, ...]) -> _Plan | None:
        """A kept plan of ``key`` that :meth:`_fits` within :data:`RECALL_RATE_DPS` of the
        sampled table rate (the nearest in rate that fits; of equal rates the newest), its
        modal state taken from the dies.

        It is what :meth:`_reusable` would reuse had it been the last plan, held to half
        the rate window so that it serves at least half a window of a ramp."""
        entry = self._library.get(key)
        if entry is None:
            return None
        rates = [a.die.rate_dps for a in self.hf2.attachments]
        near = sorted(
            (abs(p.rate_dps - rates[0]) if rates else 0.0, -i, p)
            for i, p in enumerate(entry[1])
            if all(abs(p.rate_dps - r) <= RECALL_RATE_DPS for r in rates)
        )
        if not near:
            return None
        now = self._now()
        for _d, _i, plan in near:
            if self._fits(plan, RECALL_RATE_DPS, now):
                return self._resume(plan)
        return None

    def _keep(self, key: tuple[Any, ...], plan: _Plan) -> None:
        """Keep ``plan`` under ``key`` (at most :data:`KEPT_PLANS` per key and
        :data:`KEPT_KEYS` keys, the oldest dropped; the dies' models are held with the key,
        so that the ``id`` in it names them while it is kept)."""
        self._kept = (key, plan)
        if plan.piece_s is not None:
            return  # (a piece's plan is never reused)
        entry = self._library.pop(key, None)
        if entry is None:
            entry = ([a.die.model for a in self.hf2.attachments], [])
        entry[1].append(plan)
        del entry[1][:-KEPT_PLANS]
        self._library[key] = entry  # (the newest key last)
        while len(self._library) > KEPT_KEYS:
            del self._library[next(iter(self._library))]

    def advance_with_rate(self, t1: float, source: Callable[[np.ndarray], np.ndarray]) -> bool:
        """Step towards ``t1`` with the loops running and the table's rate ``source``
        sampled at every grid step (no re-plan per rate piece).

        Returns False when no loop runs or the modal form does not apply (from ``hf2.t_s``
        on: the caller continues in rate pieces).
        """
        hf2 = self.hf2
        plls, pids = hf2._running_plls(), hf2._running_pids()
        if not plls and not pids:
            return False
        v = hf2.nodes.values
        for p in plls:  # as SimHF2LI._advance_to: the loops' demodulators and grid
            hf2._mirror_pll_demod(p)
        loop_demods = {int(v[f"plls/{p}/demodselect"]) for p in plls}
        loop_demods |= {int(v[f"pids/{q}/inputchannel"]) for q in pids}
        demods = sorted(set(hf2._active_demods()) | loop_demods)
        tcs = [float(v[f"demods/{d}/timeconstant"]) for d in demods]
        rates = [float(v[f"demods/{d}/rate"]) for d in demods]
        dt = min(1e-3, min((1.0 / r for r in rates if r > 0), default=1e-3), min(tcs) / 4.0)
        self.rate_source = source
        try:
            return self.advance(t1, demods, dt)
        finally:
            self.rate_source = None

    # ------------------------------------------------------------------ entry point
    def advance(self, t1: float, demods: list[int], dt: float) -> bool:
        """Step towards ``t1`` with the loops running.

        Returns False when the modal form does not apply (from ``hf2.t_s`` on, which may be
        part-way: the caller continues from there).
        """
        self._pid_outs = None
        self._pid_outs = self._pid_outputs()
        try:
            return self._advance(t1, demods, dt)
        finally:
            self._pid_outs = None

    def _advance(self, t1: float, demods: list[int], dt: float) -> bool:
        hf2 = self.hf2
        while hf2.t_s < t1 - 1e-15:
            if self.rate_source is not None:
                rate = float(np.asarray(self.rate_source(np.array([hf2.t_s + 0.5 * dt])))[0])
                for att in hf2.attachments:
                    att.die.rate_dps = rate
            plan = self._reusable(demods, dt)
            if plan is None:
                key = self._plan_key(demods, dt)
                plan = self._recall(key)
                if plan is None:
                    plan = self._plan(demods, dt)
                    if plan is None:
                        self._kept = None
                        return False
                    self.plans_built += 1
                self._keep(key, plan)
            t_end = t1 if plan.piece_s is None else min(t1, hf2.t_s + plan.piece_s)
            self._run(plan, t_end)
            if any(a.die.contact for a in hf2.attachments):
                return False  # the die snapped: the open-loop path holds contact
        return True

    def _run(self, plan: _Plan, t1: float) -> None:
        hf2 = self.hf2
        dt = plan.dt
        k = self._kernel_arrays(plan)
        n_d, m_n = len(plan.demods), len(plan.lam)
        v = hf2.nodes.values
        d_input = np.array([int(v[f"demods/{d}/adcselect"]) for d in plan.demods])
        # -- run in chunks
        while hf2.t_s < t1 - 1e-15:
            clip, near = self._clip_state(d_input)
            n_max = MAX_STEPS
            if near:
                n_max = max(1, round((CLIP_CHUNK_S if clip.min() < 1.0 else CLIP_WATCH_S) / dt))
            # equal steps up to t1 (none longer than the plan's): no short last chunk
            n_left = max(1, math.ceil((t1 - hf2.t_s) / dt - 1e-9))
            step = (t1 - hf2.t_s) / n_left
            n = int(min(n_max, n_left))
            rate_d, replan = self._rate_departure(plan, hf2.t_s, n, step)
            n = rate_d.size
            d_a = np.exp(-step / k.d_tc)
            dlam = np.zeros((m_n, n), dtype=complex)
            self._fill_noise(plan, dlam, n, step)
            kick = np.zeros((m_n, n), dtype=complex)
            if k.kick_sd.any():
                r = hf2.rng.standard_normal((m_n, n, 2)).view(np.complex128)[..., 0]
                kick = k.kick_sd[:, None] * r * math.sqrt(step / plan.dt)
            d_noise = (
                k.d_sig[:, None]
                * math.sqrt(plan.dt / step)
                * (hf2.rng.standard_normal((n_d, n, 2)).view(np.complex128)[..., 0])
            )
            z_out = np.empty((n_d, n), dtype=complex)
            f_out = np.empty((2, n))
            ymax = np.zeros(m_n)
            unlocked = np.zeros(2, dtype=np.int64)
            run_kernel(
                n, step, k.lam, k.wref, k.osc, k.harm, k.b, k.scale_out, k.scale_pow, k.y,
                dlam, kick, k.mode_first, k.g_rate, rate_d, k.m_grp, k.g_spring, k.g_amp,
                k.r_mode, k.r_vec, k.r_grp, k.r_sum, k.sp_kappa, k.sp_dk0, k.sp_floor, k.t_dem,
                k.t_ra, k.t_rb, k.t_ca, k.t_cb, k.t_coef * clip[k.t_dem], k.t_out, k.t_pow,
                k.t_dvec,
                k.d_order, d_a, k.d_stages, d_noise, k.f_osc, k.ph_osc, k.amps, k.amp_ref,
                k.amp_max, k.pll_i, k.pll_f, k.pll_s, k.pid_i, k.pid_f, k.pid_s,
                z_out, f_out, ymax, unlocked,
            )  # fmt: skip
            t0 = hf2.t_s
            self._emit(plan, t0, step, z_out, f_out, k.d_stages)
            hf2.t_s = t1 if n == n_left else t0 + step * n  # the last chunk ends at t1
            self.unlock_events[0] += int(unlocked[0])
            self.unlock_events[1] += int(unlocked[1])
            self._write_back(
                plan, k.y, k.f_osc, k.ph_osc, k.amps, k.amp_ref, k.pll_s, k.pid_s, ymax
            )
            if self.rate_source is not None:
                for att in hf2.attachments:
                    att.die.rate_dps = plan.rate_dps + float(rate_d[-1])
            if replan or any(a.die.contact for a in hf2.attachments):
                return

    def _clip_state(self, d_input: np.ndarray) -> tuple[np.ndarray, bool]:
        """Per plan demodulator, what the ADC's clipping leaves of its input's fundamental
        (:meth:`SimHF2LI.clip_factor`, which also latches the overload flag), and whether
        an input is near its range (then chunks of :data:`CLIP_WATCH_S`, of
        :data:`CLIP_CHUNK_S` while it clips): whether it would reach the range were the
        motion ``1/NEAR_RANGE`` times larger. A motional signal is near from
        :data:`NEAR_RANGE` of the range on; a steady feedthrough (the 3ω drive's 1ω line,
        ~90 % of the range) is not near while the motion's share leaves that margin."""
        hf2 = self.hf2
        v = hf2.nodes.values
        factor = {i: hf2.clip_factor(i) for i in (0, 1)}
        near = any(
            factor[i] < 1.0
            or hf2.input_peak_v(i, motion_scale=1.0 / NEAR_RANGE) >= float(v[f"sigins/{i}/range"])
            for i in set(d_input.tolist()) & {0, 1}
        )
        return np.array([factor.get(int(i), 1.0) for i in d_input]), near

    def _rate_departure(self, plan: _Plan, t0: float, n: int, dt: float) -> tuple[np.ndarray, bool]:
        """The table rate's departure from the plan's at each step's midpoint (°/s), cut
        before the first step beyond :data:`RATE_REPLAN_DPS` (then True: re-plan)."""
        if self.rate_source is None:
            return np.zeros(n), False
        t_mid = t0 + dt * (np.arange(n) + 0.5)
        d = np.asarray(self.rate_source(t_mid), dtype=float).reshape(n) - plan.rate_dps
        far = np.flatnonzero(np.abs(d) > RATE_REPLAN_DPS)
        if far.size:
            return d[: max(1, int(far[0]))], True
        return d, False

    def _kernel_arrays(self, plan: _Plan) -> _KernelArrays:
        """The plan, the demodulators, oscillators, PLLs and PIDs as the kernel's arrays:
        what the plan fixes made once per plan (:func:`_plan_arrays`), the states and the
        loops' settings at every call."""
        hf2 = self.hf2
        v = hf2.nodes.values
        if plan.const is None:
            plan.const = _plan_arrays(plan, v)
        amps, amp_max = self._amplitudes()
        psd: dict[tuple[int, float], float] = {}  # (input, frequency): V²/Hz, this call's
        pll_i, pll_f, pll_s = self._pll_arrays(plan, psd)
        pid_i, pid_f, pid_s = self._pid_arrays(plan)
        sig = [
            math.sqrt(
                _input_psd(hf2, psd, int(v[f"demods/{d}/adcselect"]), hf2.demod_freq_hz(d))
                / (2.0 * plan.dt)
            )
            for d in plan.demods
        ]
        return _KernelArrays(
            **plan.const,
            y=np.array(plan.y0, dtype=complex),
            d_stages=np.array([hf2.demods[d].stages for d in plan.demods], dtype=complex),
            d_sig=np.array(sig),
            f_osc=np.array([float(v[f"oscs/{o}/freq"]) for o in range(2)]),
            ph_osc=np.array([o.phase_rad for o in hf2.oscs]),
            amps=amps,
            amp_ref=plan.amp_ref.copy(),
            amp_max=amp_max,
            pll_i=pll_i,
            pll_f=pll_f,
            pll_s=pll_s,
            pid_i=pid_i,
            pid_f=pid_f,
            pid_s=pid_s,
        )

    # ------------------------------------------------------------------ planning
    def _plan(self, demods: list[int], dt: float) -> _Plan | None:
        hf2 = self.hf2
        v = hf2.nodes.values
        plan = _Plan(dt=dt, demods=list(demods))
        plan.rate_dps = hf2.attachments[0].die.rate_dps if hf2.attachments else 0.0
        w_osc = np.array([2 * math.pi * float(v[f"oscs/{o}/freq"]) for o in range(2)])
        plan.f_osc = (float(v["oscs/0/freq"]), float(v["oscs/1/freq"]))
        plan.amp_ref = self._amplitudes()[0]
        pid_outs = self._pid_outputs()
        for ai, att in enumerate(hf2.attachments):
            if not self._plan_attachment(plan, ai, att, w_osc, pid_outs):
                return None
        return plan

    def _plan_attachment(
        self, plan: _Plan, ai: int, att: Attachment, w_osc: np.ndarray, pid_outs: set[int]
    ) -> bool:
        """Add one die's modal tones and current terms to the plan (False: decline)."""
        die = att.die
        if die.contact:
            self.last_decline = "a die is in contact"
            return False
        drives = self.hf2.die_drives(att)
        model = die.model
        u, stuck = model.static_state(drives, contact=False)
        if stuck:
            self.last_decline = "static pull-in"
            return False
        p = model.params
        w_axes = np.array([p.drive.omega0_rad_s, p.sense.omega0_rad_s])
        K, C, G = model.matrices(drives, u, die.rate_dps)
        tone_info = linear = _tone_steady_states(model, die, drives, u, w_osc, (K, C, G))
        scale = max((float(np.abs(t[4]).max()) for t in tone_info), default=0.0)
        scale = max(scale, float(np.abs(die.x).max(initial=0.0)))
        # the amplitude-dependent spring of the present motion is held over a piece of a
        # quarter decay time (as the open-loop path does), then the plan is rebuilt
        frames = model.phasor_frames(drives)
        dk = model.amplitude_springs(drives, u, dominant_amplitudes(die.x, frames))
        # ... and at every step the kernel adds the spring of the motion it steps
        grp = len(plan.sp_kappa)
        plan.sp_kappa += [-k for k in model.amplitude_springs(drives, u, (1.0, 1.0))]
        plan.sp_dk0 += [float(dk[0]), float(dk[1])]
        plan.sp_floor += [0.0, 0.0]
        if dk != (0.0, 0.0):
            K, C, G = model.matrices(drives, u, die.rate_dps, amplitude_springs=dk)
            tone_info = _tone_steady_states(model, die, drives, u, w_osc, (K, C, G))
        _hold_piece(plan, model, die, drives, u, tone_info, linear, frames)
        kcg_rate = None  # (K, C, G) at the plan's rate ± RATE_STEP_DPS, for ∂Λ/∂Ω
        if self.rate_source is not None:
            kcg_rate = tuple(
                model.matrices(drives, u, die.rate_dps + s * RATE_STEP_DPS, amplitude_springs=dk)
                for s in (1.0, -1.0)
            )
        kcg_amp = _amplitude_derivative_matrices(model, att, drives, die.rate_dps, dk, pid_outs)
        plan.moving[ai] = _moving_axes(model, die, tone_info)
        nearest = _nearest_tones(tone_info, w_axes, w_axes / np.array([p.drive.q, p.sense.q]))
        tones_here: dict[int, _Tone] = {}
        frame_row: dict[int, int] = {}  # a phasor frame's first kernel row (its axis 0)
        for ti, tone, d, w, xss in tone_info:
            thermal_axes = [ax for ax in range(2) if nearest.get(ax, (0.0, -1))[1] == ti]
            out = att.electrodes[tone.electrode]
            if (
                not thermal_axes
                and float(np.abs(xss).max()) <= NEGLIGIBLE * scale
                and float(np.abs(die.x[ti]).max()) <= NEGLIGIBLE * scale
            ):
                pw = float(tone.harmonic) if out in pid_outs else 0.0
                plan.rest.append((ai, ti, xss, out, pw))
                for ax in range(2):
                    plan.sp_floor[grp + ax] = max(plan.sp_floor[grp + ax], 2.0 * abs(xss[ax]))
                continue
            tn = _add_modal_tone(plan, ai, ti, (K, C, G), model, die, d.osc, w, xss, out)
            plan.r_grp += [grp, grp + 1]
            first_row = frame_row.setdefault(frames[ti], tn.row)
            plan.r_sum += [first_row, first_row + 1]  # one frame's rows add as phasors
            _add_rate_coupling(plan, tn, model, w, kcg_rate)
            _add_spring_couplings(plan, tn, model, w, grp, kcg_amp)
            _add_thermal_kicks(plan, tn, model, die, C, w, thermal_axes, pid_outs, w_axes)
            tones_here[ti] = tn
        return self._terms(plan, att, drives, u, w_osc, tones_here, pid_outs)

    def _terms(
        self,
        plan: _Plan,
        att: Attachment,
        drives: dict[str, ElectrodeDrive],
        u: dict[str, float],
        w_osc: np.ndarray,
        tones: dict[int, _Tone],
        pid_outs: set[int],
    ) -> bool:
        hf2 = self.hf2
        v = hf2.nodes.values
        model = att.die.model
        tab = model._line_table(drives, 2)
        if tab is None:
            return True
        pv, kk, mult, order, elec, fa, fb = tab
        f_line = pv @ model._osc_freqs(drives, 2)
        caps = np.array([model.capacitance_coefficients(nm, u[nm]) for nm in ELECTRODES])
        volts = electrode_volts(drives)
        n_x = len(att.die.tones) * 2
        x_flat = np.concatenate([[1.0 + 0j], att.die.x.reshape(-1), np.conj(att.die.x.reshape(-1))])
        for tn in tones.values():  # judge line sizes at the larger of now and steady state
            x_flat[1 + tn.ti * 2 : 3 + tn.ti * 2] = np.where(
                np.abs(tn.xss) > np.abs(x_flat[1 + tn.ti * 2 : 3 + tn.ti * 2]),
                tn.xss,
                x_flat[1 + tn.ti * 2 : 3 + tn.ti * 2],
            )
        x_flat[1 + n_x :] = np.conj(x_flat[1 : 1 + n_x])
        rows = {ti: tn.row for ti, tn in tones.items()}
        for j, dm in enumerate(plan.demods):
            if int(v[f"demods/{dm}/adcselect"]) != att.input:
                continue
            g = hf2.transimpedance_v_per_a(att.input)
            if g == 0.0:
                continue
            harm = int(v[f"demods/{dm}/harmonic"])
            ref = np.zeros(2, dtype=int)
            ref[int(v[f"demods/{dm}/oscselect"])] = harm
            tc = float(v[f"demods/{dm}/timeconstant"])
            dvec = pv - ref
            exact = ~dvec.any(axis=1)
            dw = dvec @ w_osc
            near = (np.abs(dw) * plan.dt < 0.5) & (np.abs(dw) * tc < 200.0)
            keep = np.flatnonzero((f_line > 0.0) & (exact | near))
            if keep.size == 0:
                continue
            shift = math.radians(float(v[f"demods/{dm}/phaseshift"]))
            rot = complex(math.cos(shift), -math.sin(shift))
            gains = (
                1j * 2 * math.pi * f_line[keep] * volts[elec[keep], kk[keep] % 3]
                * mult[keep] * caps[elec[keep], order[keep]]
            ) * (g * math.sqrt(2.0) * rot)  # fmt: skip
            sizes = np.abs(gains * x_flat[fa[keep]] * x_flat[fb[keep]])
            top = float(sizes.max(initial=0.0))
            for li, line in enumerate(keep):
                a_row, b_row = int(fa[line]), int(fb[line])
                if a_row and b_row and sizes[li] <= SECOND_ORDER_TOL * top:
                    continue  # a two-factor line below 1e-4 of the signal
                ra, rb = _kernel_row(rows, n_x, a_row), _kernel_row(rows, n_x, b_row)
                if ra is None or rb is None:
                    continue  # a negligible tone (below 1 ppm of the motion)
                out = att.electrodes[ELECTRODES[int(elec[line])]]
                pw = 1.0 if (kk[line] != 0 and out in pid_outs) else 0.0
                dv = (float(dvec[line, 0]), float(dvec[line, 1]))
                plan.terms.append((j, ra, rb, complex(gains[li]), out, pw, dv))
        return True

    # ------------------------------------------------------------------ loop settings
    def _pid_outputs(self) -> set[int]:
        """Signal outputs whose amplitude a running PID drives (output code 0/1 = output);
        read once per :meth:`advance`."""
        if self._pid_outs is not None:
            return self._pid_outs
        v = self.hf2.nodes.values
        return {
            int(v[f"pids/{q}/output"])
            for q in range(4)
            if int(v[f"pids/{q}/enable"]) == 1 and int(v[f"pids/{q}/output"]) in (0, 1)
        }

    def _amplitudes(self) -> tuple[np.ndarray, np.ndarray]:
        hf2 = self.hf2
        v = hf2.nodes.values
        amps = np.zeros(2)
        amp_max = np.zeros(2)
        for o in range(2):
            rng_v = float(v[f"sigouts/{o}/range"])
            amps[o] = rng_v * abs(float(v[f"sigouts/{o}/amplitudes/{hf2.mixer_channel(o)}"]))
            amp_max[o] = rng_v
            for att in hf2.attachments:
                if o in att.electrodes.values() and att.tabor is not None:
                    vdc = rng_v * abs(float(v[f"sigouts/{o}/offset"]))
                    cap = att.tabor.max_output_v / att.tabor.gain_v_per_v - vdc
                    amp_max[o] = max(0.0, min(amp_max[o], cap))
        return amps, amp_max

    def _pll_arrays(
        self, plan: _Plan, psd: dict[tuple[int, float], float]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hf2 = self.hf2
        v = hf2.nodes.values
        pll_i = np.zeros((2, 2), dtype=np.int64)
        pll_f = np.zeros((2, 7))
        pll_s = np.zeros((2, 4))
        for p in range(2):
            if int(v[f"plls/{p}/enable"]) != 1:
                continue
            d = int(v[f"plls/{p}/demodselect"])
            order = int(v[f"plls/{p}/order"])
            tc = float(v[f"plls/{p}/timeconstant"])
            inp = int(v[f"plls/{p}/adcselect"])
            floor = math.sqrt(_input_psd(hf2, psd, inp, hf2.demod_freq_hz(d)) * enbw_hz(order, tc))
            pll_i[p] = (1, plan.demods.index(d))
            pll_f[p] = (
                float(v[f"plls/{p}/setpoint"]),
                float(v[f"plls/{p}/freqcenter"]),
                float(v[f"plls/{p}/freqrange"]),
                float(v[f"plls/{p}/p"]),
                float(v[f"plls/{p}/i"]),
                float(v[f"plls/{p}/d"]),
                floor,
            )
            st = hf2.plls[p]
            pll_s[p] = (
                st.integral_deg_s,
                st.last_error_deg,
                st.in_band_s,
                float(v[f"plls/{p}/locked"]),
            )
        return pll_i, pll_f, pll_s

    def _pid_arrays(self, plan: _Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hf2 = self.hf2
        v = hf2.nodes.values
        pid_i = np.zeros((4, 4), dtype=np.int64)
        pid_f = np.zeros((4, 6))
        pid_s = np.zeros((4, 3))
        for q in range(4):
            if int(v[f"pids/{q}/enable"]) != 1:
                continue
            d = int(v[f"pids/{q}/inputchannel"])
            pid_i[q] = (1, plan.demods.index(d), PID_KINDS[int(v[f"pids/{q}/input"])],
                        int(v[f"pids/{q}/output"]))  # fmt: skip
            pid_f[q] = (
                float(v[f"pids/{q}/setpoint"]),
                float(v[f"pids/{q}/center"]),
                float(v[f"pids/{q}/range"]),
                float(v[f"pids/{q}/p"]),
                float(v[f"pids/{q}/i"]),
                float(v[f"pids/{q}/d"]),
            )
            st = hf2.pids[q]
            pid_s[q] = (st.integral, st.last_error, float(v[f"pids/{q}/shift"]))
        return pid_i, pid_f, pid_s

    # ------------------------------------------------------------------ per chunk
    def _noise(self, a_idx: int, n: int, dt: float, moving: tuple[bool, bool]) -> np.ndarray | None:
        return self.hf2.attachments[a_idx].die._advance_noise(n, dt, moving)

    def _fill_noise(self, plan: _Plan, dlam: np.ndarray, n: int, dt: float) -> None:
        by_att: dict[int, np.ndarray | None] = {}
        for a_idx in {a for a, _ in plan.fn_weight} | set(plan.moving):
            by_att[a_idx] = self._noise(a_idx, n, dt, plan.moving.get(a_idx, (True, True)))
        for m, (a_idx, weight) in enumerate(plan.fn_weight):
            ys = by_att.get(a_idx)
            if ys is not None:
                # two products and a sum, not ``weight @ ys``: a matrix product over a long
                # chunk wakes OpenBLAS's threads, whose spinning after it counts as the
                # process's CPU (0.3-0.5 s more on a rate table, 2 cores)
                dlam[m] = weight[0] * ys[0] + weight[1] * ys[1]

    def _emit(
        self,
        plan: _Plan,
        t0: float,
        dt: float,
        z_out: np.ndarray,
        f_out: np.ndarray,
        d_stages: np.ndarray,
    ) -> None:
        hf2 = self.hf2
        v = hf2.nodes.values
        from sim_backend.zi._hf2 import CLOCKBASE_HZ

        for j, d in enumerate(plan.demods):
            eng = hf2.demods[d]
            eng.stages[:] = d_stages[j]
            harm = int(v[f"demods/{d}/harmonic"])
            freq = f_out[int(v[f"demods/{d}/oscselect"])] * harm
            eng.emit(
                t0,
                dt,
                z_out[j],
                freq,
                rate_hz=float(v[f"demods/{d}/rate"]),
                clockbase_hz=CLOCKBASE_HZ,
                emit=int(v[f"demods/{d}/enable"]) == 1
                or any(k.startswith("sweeper") for k in eng.listeners),
            )

    def _write_back(
        self,
        plan: _Plan,
        y: np.ndarray,
        f_osc: np.ndarray,
        ph_osc: np.ndarray,
        amps: np.ndarray,
        amp_ref: np.ndarray,
        pll_s: np.ndarray,
        pid_s: np.ndarray,
        ymax: np.ndarray,
    ) -> None:
        hf2 = self.hf2
        v = hf2.nodes.values
        for tn in plan.tones:
            die = hf2.attachments[tn.att].die
            die.x[tn.ti] = tn.vec @ y[tn.first : tn.first + 2]
        for a_idx, ti, xss, out, pw in plan.rest:
            sc = (amps[out] / amp_ref[out]) ** pw if pw and amp_ref[out] > 0 else 1.0
            hf2.attachments[a_idx].die.x[ti] = xss * sc
        for o in range(2):
            hf2.oscs[o].phase_rad = float(ph_osc[o])
        for p in range(2):
            if int(v[f"plls/{p}/enable"]) != 1:
                continue
            v[f"oscs/{p}/freq"] = float(f_osc[p])
            st = hf2.plls[p]
            st.integral_deg_s, st.last_error_deg, st.in_band_s = (
                float(pll_s[p, 0]), float(pll_s[p, 1]), float(pll_s[p, 2])
            )  # fmt: skip
            v[f"plls/{p}/freqdelta"] = float(f_osc[p] - float(v[f"plls/{p}/freqcenter"]))
            v[f"plls/{p}/error"] = float(pll_s[p, 1])
            v[f"plls/{p}/locked"] = int(pll_s[p, 3] > 0.5)
        for q in range(4):
            if int(v[f"pids/{q}/enable"]) != 1:
                continue
            pst = hf2.pids[q]
            pst.integral, pst.last_error = float(pid_s[q, 0]), float(pid_s[q, 1])
            v[f"pids/{q}/error"] = float(pid_s[q, 1])
            v[f"pids/{q}/shift"] = float(pid_s[q, 2])
        for o in range(2):
            if o in self._pid_outputs():
                rng_v = float(v[f"sigouts/{o}/range"])
                v[f"sigouts/{o}/amplitudes/{hf2.mixer_channel(o)}"] = (
                    float(amps[o] / rng_v) if rng_v else 0.0
                )
        self._check_gap(plan, ymax)

    def _check_gap(self, plan: _Plan, ymax: np.ndarray) -> None:
        """The largest motion of the block against each electrode's unstable equilibrium."""
        hf2 = self.hf2
        limits = plan.gap_limits
        if limits is None:
            limits = self._gap_limits()
            if not self._pid_outputs():  # the drives are the plan's: keep them with it
                plan.gap_limits = limits
        peaks = [np.zeros(2) for _ in hf2.attachments]
        for tn in plan.tones:
            peaks[tn.att] += 2.0 * (np.abs(tn.vec) @ ymax[tn.first : tn.first + 2])
        for a_idx, _ti, xss, _out, _pw in plan.rest:
            peaks[a_idx] += 2.0 * np.abs(xss)
        for ai, name, ax, u_m, limit_m in limits:
            if (u_m + peaks[ai][ax]) / limit_m >= 1.0:
                hf2.attachments[ai].die.stick(
                    f"{name} electrode: motion crossed the unstable equilibrium"
                )
                return

    def _gap_limits(self) -> list[tuple[int, str, int, float, float]]:
        """Per die and electrode (bottom, side): its name, axis, static deflection and
        unstable equilibrium under the present drive, m."""
        out: list[tuple[int, str, int, float, float]] = []
        for ai, att in enumerate(self.hf2.attachments):
            drives = self.hf2.die_drives(att)
            u, _ = att.die.model.static_state(drives, contact=False)
            p = att.die.model.params
            for name in ("bottom", "side"):
                e = p.electrode(name)
                d = drives.get(name)
                msq = d.mean_square_v2 if d is not None else 0.0
                limit = unstable_equilibrium_m(p.stiffness_n_per_m(e.axis), e, msq)
                out.append((ai, name, AXES.index(e.axis), u[name], limit))
        return out


_ToneInfo = tuple[int, Any, Any, float, np.ndarray]  # (index, tone, drive, ω, steady state)


def _input_psd(
    hf2: SimHF2LI, memo: dict[tuple[int, float], float], inp: int, freq_hz: float
) -> float:
    """An input's noise density at ``freq_hz`` (:meth:`SimHF2LI._noise_psd_v2_per_hz`),
    once per call of :meth:`FastLoop._kernel_arrays` for each (input, frequency): the
    demodulators' input noise and a PLL's lock floor read the same input at the same
    frequency (the same value, computed once)."""
    key = (inp, freq_hz)
    got = memo.get(key)
    if got is None:
        got = memo[key] = hf2._noise_psd_v2_per_hz(inp, freq_hz)
    return got


def _kernel_row(rows: dict[int, int], n_x: int, flat_row: int) -> _Factor | None:
    """A row of ``[1, X..., conj(X)...]`` (:meth:`GyroModel._line_table`) as a kernel factor.

    None: the row belongs to a tone this plan holds at its steady state (not modal).
    """
    if flat_row == 0:
        return (-1, False)
    conj = flat_row > n_x
    ti, ax = divmod(flat_row - 1 - (n_x if conj else 0), 2)
    first = rows.get(ti)
    return None if first is None else (first + ax, conj)


def _plan_arrays(plan: _Plan, v: dict[str, Any]) -> dict[str, np.ndarray]:
    """The kernel's arrays of what a plan holds fixed (its modes, couplings, current terms,
    the demodulators' order and filter time constants: part of the plan's key)."""
    n_t, n_m = len(plan.terms), len(plan.lam)
    return {
        "lam": np.array(plan.lam, dtype=complex),
        "wref": np.array(plan.wref),
        "osc": np.array(plan.osc, dtype=np.int64),
        "harm": np.array(plan.harm),
        "b": np.array(plan.b, dtype=complex),
        "scale_out": np.array(plan.scale_out, dtype=np.int64),
        "scale_pow": np.array(plan.scale_pow),
        "mode_first": np.array(plan.mode_first, dtype=np.int64),
        "g_rate": np.array(plan.g_rate, dtype=complex).reshape(n_m, 2),
        "m_grp": np.array(plan.m_grp, dtype=np.int64),
        "g_spring": np.array(plan.g_spring, dtype=complex).reshape(n_m, 2, 2),
        "g_amp": np.array(plan.g_amp, dtype=complex).reshape(n_m, 2, 2),
        "r_grp": np.array(plan.r_grp, dtype=np.int64),
        "r_sum": np.array(plan.r_sum, dtype=np.int64),
        "sp_kappa": np.array(plan.sp_kappa),
        "sp_dk0": np.array(plan.sp_dk0),
        "sp_floor": np.array(plan.sp_floor),
        "r_mode": np.array([r[0] for r in plan.rows], dtype=np.int64),
        "r_vec": np.array([r[1] for r in plan.rows], dtype=complex).reshape(len(plan.rows), 2),
        "t_dem": np.array([t[0] for t in plan.terms], dtype=np.int64),
        "t_ra": np.array([t[1][0] for t in plan.terms], dtype=np.int64),
        "t_rb": np.array([t[2][0] for t in plan.terms], dtype=np.int64),
        "t_ca": np.array([t[1][1] for t in plan.terms], dtype=np.bool_),
        "t_cb": np.array([t[2][1] for t in plan.terms], dtype=np.bool_),
        "t_coef": np.array([t[3] for t in plan.terms], dtype=complex),
        "t_out": np.array([t[4] for t in plan.terms], dtype=np.int64),
        "t_pow": np.array([t[5] for t in plan.terms]),
        "t_dvec": np.array([t[6] for t in plan.terms], dtype=float).reshape(n_t, 2),
        "d_order": np.array(
            [max(1, min(8, int(v[f"demods/{d}/order"]))) for d in plan.demods], dtype=np.int64
        ),
        "d_tc": np.array([float(v[f"demods/{d}/timeconstant"]) for d in plan.demods]),
        "kick_sd": np.array(plan.kick_sd),
    }


def _tone_steady_states(
    model: Any,
    die: Any,
    drives: dict[str, ElectrodeDrive],
    u: dict[str, float],
    w_osc: np.ndarray,
    kcg: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> list[_ToneInfo]:
    """Each driven tone of a die with its frequency and its steady state under ``K, C, G``."""
    out: list[_ToneInfo] = []
    for ti, tone in enumerate(die.tones):
        d = drives.get(tone.electrode)
        if d is None or d.freq_hz <= 0:
            continue
        w = tone.harmonic * w_osc[d.osc]
        xss = np.linalg.solve(model.dynamic_matrix(w, *kcg), model.tone_force(tone, drives, u))
        out.append((ti, tone, d, w, xss))
    return out


def _frame_shift_error_rad_s(kappa: Any, w_ref: Any, d_w: Any) -> Any:
    """Each mode's eigenvalue error when a plan taken at tone frequencies ``w_ref`` (rad/s)
    runs at ``w_ref + d_w`` through the frame shift alone (complex, rad/s).

    Parameters
    ----------
    kappa : complex or numpy.ndarray
        ``(V⁻¹ K V / m)_mm`` of each mode, rad²/s².
    w_ref, d_w : float or numpy.ndarray
        Each mode's tone frequency at the plan and its departure since, rad/s.

    Returns
    -------
    complex or numpy.ndarray
        ``(j δ/2)(1 − κ/(ω (ω + δ)))``: the exact ``Λ(ω+δ) − (Λ(ω) − jδ)`` of
        :meth:`GyroModel.slow_flow` seen by each mode (to first order in its eigenvector).
    """
    return 0.5j * d_w * (1.0 - kappa / (w_ref * (w_ref + d_w)))


def _frame_shift_ok(plan: _Plan, f_now: tuple[float, float]) -> bool:
    """Whether ``plan`` may run at the oscillator frequencies ``f_now``: each within
    :data:`REUSE_FREQ_REL` of the plan's, and no mode's eigenvalue off by more than
    :data:`REUSE_TOL_HZ` plus :data:`REUSE_FREQ_REL` of ``|ω² − κ|/2ω``, its distance from
    its undisturbed frequency."""
    d0, d1 = f_now[0] - plan.f_osc[0], f_now[1] - plan.f_osc[1]
    if abs(d0) > REUSE_FREQ_REL * max(abs(plan.f_osc[0]), 1.0) or abs(d1) > REUSE_FREQ_REL * max(
        abs(plan.f_osc[1]), 1.0
    ):
        return False
    if not plan.lam:
        return True
    if plan.frame is None:  # per mode: ω_ref, κ, 2π·harmonic, oscillator, error allowed
        plan.frame = [
            (
                w,
                k,
                2.0 * math.pi * h,
                o,
                2.0 * math.pi * REUSE_TOL_HZ + REUSE_FREQ_REL * abs(w * w - k) / (2.0 * w),
            )
            for w, k, h, o in zip(plan.wref, plan.kappa, plan.harm, plan.osc, strict=True)
        ]
    for w, k, h_2pi, o, allowed in plan.frame:  # a few modes: scalars beat numpy's calls
        if abs(_frame_shift_error_rad_s(k, w, h_2pi * (d1 if o else d0))) > allowed:
            return False
    return True


def _hold_piece(
    plan: _Plan,
    model: Any,
    die: Any,
    drives: dict[str, ElectrodeDrive],
    u: dict[str, float],
    tone_info_bent: list[_ToneInfo],
    tone_info_linear: list[_ToneInfo],
    frames: tuple[int, ...],
) -> None:
    """Shorten the plan to a quarter decay time while the amplitude spring moves.

    A steady motion (the amplitude within 1 % of its steady state under its own spring)
    keeps its spring: then the plan holds for the whole call.
    """
    p = model.params
    damping = p.mass_kg * p.drive.omega0_rad_s**2 / p.drive.q
    a_ss = (
        dominant_amplitudes(
            np.array([t[4] for t in tone_info_linear]), [frames[t[0]] for t in tone_info_linear]
        )
        if tone_info_linear
        else (0, 0)
    )
    a_now = dominant_amplitudes(die.x, frames)
    amp = (max(a_ss[0], a_now[0]), max(a_ss[1], a_now[1]))
    dk_max = model.amplitude_springs(drives, u, amp)
    a_bent = (
        dominant_amplitudes(
            np.array([t[4] for t in tone_info_bent]), [frames[t[0]] for t in tone_info_bent]
        )
        if tone_info_bent
        else (0, 0)
    )
    a_top = max(a_bent[0], a_bent[1], 1e-300)
    steady = all(abs(a_now[ax] - a_bent[ax]) <= 0.01 * a_top for ax in range(2))
    if max(abs(dk_max[0]), abs(dk_max[1])) > 1e-3 * damping and not steady:
        tau = min(md.q / (math.pi * md.f0_hz) for md in (p.drive, p.sense))
        piece = max(plan.dt, 0.25 * tau)
        plan.piece_s = piece if plan.piece_s is None else min(plan.piece_s, piece)


def _moving_axes(model: Any, die: Any, tone_info: list[_ToneInfo]) -> tuple[bool, bool]:
    """Whether each axis moves (driven, or more than 100x its thermal amplitude)."""
    p = model.params
    kt = BOLTZMANN_J_PER_K * (die.temp_c + 273.15)
    moving = tuple(
        any(bool(t[4][ax]) for t in tone_info)
        or float(np.abs(die.x[:, ax]).max()) > 100.0 * math.sqrt(kt / p.stiffness_n_per_m(AXES[ax]))
        for ax in range(2)
    )
    return moving  # type: ignore[return-value]


def _nearest_tones(
    tone_info: list[_ToneInfo], w_axes: np.ndarray, lws: np.ndarray
) -> dict[int, tuple[float, int]]:
    """For each axis, the tone nearest its resonance within the thermal-noise window."""
    nearest: dict[int, tuple[float, int]] = {}
    for ti, _tone, _d, w, _x in tone_info:
        for ax in range(2):
            off = abs(w - w_axes[ax])
            if off <= THERMAL_TONE_LINEWIDTHS * lws[ax] and off < nearest.get(ax, (1e300,))[0]:
                nearest[ax] = (off, ti)
    return nearest


def _add_modal_tone(
    plan: _Plan,
    ai: int,
    ti: int,
    kcg: tuple[np.ndarray, np.ndarray, np.ndarray],
    model: Any,
    die: Any,
    osc: int,
    w: float,
    xss: np.ndarray,
    out: int,
) -> _Tone:
    """The slow flow of one tone in modal form: its two modal coordinates join the plan."""
    lam, vec = np.linalg.eig(model.slow_flow(w, *kcg))
    vinv = np.linalg.inv(vec)
    tn = _Tone(ai, ti, len(plan.lam), vec, vinv, xss, out, len(plan.rows))
    kappa = np.diag(vinv @ kcg[0] @ vec) / model.m
    yss = vinv @ xss
    y0 = vinv @ die.x[ti]
    plan.tones.append(tn)
    plan.rows += [(tn.first, vec[0].copy()), (tn.first, vec[1].copy())]
    for m in range(2):
        plan.lam.append(complex(lam[m]))
        plan.wref.append(float(w))
        plan.osc.append(int(osc))
        plan.harm.append(float(die.tones[ti].harmonic))
        plan.b.append(complex(-lam[m] * yss[m]))
        plan.kappa.append(complex(kappa[m]))
        plan.y0.append(complex(y0[m]))
    return tn


def _add_rate_coupling(
    plan: _Plan,
    tn: _Tone,
    model: Any,
    w: float,
    kcg_rate: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...] | None,
) -> None:
    """Per modal coordinate of a tone: its row of ``V⁻¹ (∂Λ/∂Ω) V`` (1/(s °/s)), zero when
    the rate is held over the plan."""
    g = np.zeros((2, 2), dtype=complex)
    if kcg_rate is not None:
        hi, lo = kcg_rate
        d_flow = (model.slow_flow(w, *hi) - model.slow_flow(w, *lo)) / (2.0 * RATE_STEP_DPS)
        g = tn.vinv @ d_flow @ tn.vec
    for m in range(2):
        plan.mode_first.append(tn.first)
        plan.g_rate.append((complex(g[m, 0]), complex(g[m, 1])))


def _amplitude_derivative_matrices(
    model: Any,
    att: Attachment,
    drives: dict[str, ElectrodeDrive],
    rate_dps: float,
    dk: tuple[float, float],
    pid_outs: set[int],
) -> dict[int, tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]]:
    """Per output a running PID drives: ``(K, C, G)`` with that output's AC amplitude at
    ``s² = 1 ± AMP_STEP`` (its electrodes' ⟨V²⟩, hence their electrostatic springs and the
    static deflection, move with a PID's amplitude)."""
    out: dict[int, tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]] = {}
    for o in sorted(pid_outs):
        names = [nm for nm, oo in att.electrodes.items() if oo == o and nm in drives]
        if not names:
            continue
        mats = []
        for s2 in (1.0 + AMP_STEP, 1.0 - AMP_STEP):
            dr = dict(drives)
            for nm in names:
                dr[nm] = replace(dr[nm], vac_pk_v=dr[nm].vac_pk_v * math.sqrt(s2))
            u_s, _ = model.static_state(dr, contact=False)
            mats.append(model.matrices(dr, u_s, rate_dps, amplitude_springs=dk))
        out[o] = tuple(mats)
    return out


def _add_spring_couplings(
    plan: _Plan,
    tn: _Tone,
    model: Any,
    w: float,
    grp: int,
    kcg_amp: dict[int, tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]],
) -> None:
    """Per modal coordinate of a tone: ``V⁻¹ ∂Λ/∂k_axis V`` (a spring ``δk`` on an axis adds
    ``j δk/(2ωm)`` to Λ's diagonal) and ``V⁻¹ ∂Λ/∂(s²) V`` per PID-driven output."""
    g_amp = np.zeros((2, 2, 2), dtype=complex)  # [m, output, j]
    for o, (hi, lo) in kcg_amp.items():
        d_flow = (model.slow_flow(w, *hi) - model.slow_flow(w, *lo)) / (2.0 * AMP_STEP)
        g_amp[:, o, :] = tn.vinv @ d_flow @ tn.vec
    for m in range(2):
        plan.m_grp.append(grp)
        # [j, axis]: Σ_axis vinv[m, axis] (j/(2ωm)) vec[axis, j]
        plan.g_spring.append((tn.vinv[m, :, None] * tn.vec * (1j / (2.0 * w * model.m))).T)
        plan.g_amp.append(g_amp[m])


def _add_thermal_kicks(
    plan: _Plan,
    tn: _Tone,
    model: Any,
    die: Any,
    C: np.ndarray,
    w: float,
    thermal_axes: list[int],
    pid_outs: set[int],
    w_axes: np.ndarray,
) -> None:
    """Per modal coordinate of a tone: PID scaling, frequency-noise weight, thermal kick.

    The thermomechanical force on the axes whose resonance the tone is nearest enters each
    modal coordinate as an Ornstein–Uhlenbeck kick of variance ``|v⁻¹|² S (1 − e^{−2γ dt})/2γ``.
    """
    harmonic = float(die.tones[tn.ti].harmonic)
    kt = BOLTZMANN_J_PER_K * (die.temp_c + 273.15)
    c_diag = np.diag(C)
    for m in range(2):
        gam = max(-plan.lam[tn.first + m].real, 1e-12)
        plan.scale_out.append(tn.out if tn.out in pid_outs else -1)
        plan.scale_pow.append(harmonic)
        plan.fn_weight.append((tn.att, 1j * tn.vinv[m, :] * tn.vec[:, m] * w_axes))
        var = 0.0
        if die.thermomechanical:
            for ax in thermal_axes:
                intensity = kt * c_diag[ax] / (2 * w * w * model.m * model.m)
                var += (
                    abs(tn.vinv[m, ax]) ** 2
                    * intensity
                    * (1 - math.exp(-2 * gam * plan.dt))
                    / (2 * gam)
                )
        plan.kick_sd.append(math.sqrt(var / 2.0))
