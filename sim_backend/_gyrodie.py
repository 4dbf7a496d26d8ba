"""State and time evolution of one simulated die (the fast envelope solver).

:class:`GyroDie` holds the tone envelopes of :class:`~sim_backend._gyro.GyroModel` and moves
them forward on a uniform grid: per tone, the slow flow ``Ẋ = Λ X + F/(2jωm)`` is split into
the eigenmodes of ``Λ`` and each modal coordinate is advanced exactly (``e^{λ dt}``), with

* thermomechanical noise on the tone nearest each mode's resonance — a complex white input of
  intensity ``kB T c / (2 ω² m²)`` per axis, discretised as an exact Ornstein–Uhlenbeck step,
  which gives ``⟨x²⟩ = kB T / k`` (equipartition);
* frequency noise ``y(t)`` of each mode entering as ``j δω(t) X`` (first order in δω:
  ``∂Λ/∂ω0 = j``), so the driven response's phase follows the wandering resonance through the
  mechanical low-pass, as a real resonator's does.

Contact: when the static equilibrium is lost or the peak motion reaches the gap, the die
sticks (no motion, plate resting near the electrode) until :meth:`GyroDie.reset`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from sim_backend._gyro import (
    AXES,
    ELECTRODES,
    ElectrodeDrive,
    GyroModel,
    Tone,
    amplitude_springs_of,
    dominant_amplitudes,
    unstable_equilibrium_m,
)
from sim_backend._gyro_params import BOLTZMANN_J_PER_K, GyroParams
from sim_backend._stepping import evolve_block, noise_gather, plan_tones

__all__ = ["FrequencyNoiseSource", "GyroDie", "ThermalTable"]

THERMAL_TONE_LINEWIDTHS = 100.0
PEAK_CHECK_POINTS = 64
NEGLIGIBLE = 1e-6  # a tone below 1 ppm of the motion cannot be told from the noise
#: A bent resonance's block is one piece where the amplitude spring cannot move by more than
#: this fraction of the plan's spring quantum (1e-5 of the damping) before the motion has
#: relaxed (GyroDie._spring_drift): half a quantum, the pieces' own rounding (on a strongly
#: bent resonance the pieces dither between two quanta: decisions.md)
SETTLED_DRIFT = 0.5
#: ... for at most this many quarter decay times (10 decay times), then judged again: the
#: frequency noise and the thermal kicks move the state in between (decisions.md)
SETTLED_PIECES = 40


class FrequencyNoiseSource(Protocol):
    """What the die needs of a frequency-noise generator (fractional y = δf/f0)."""

    def sample(self, n: int, dt_s: float) -> np.ndarray:
        """Next ``n`` values on a grid of step ``dt_s``."""
        ...

    def skip(self, duration_s: float) -> None:
        """Advance without samples."""
        ...


class ThermalTable(Protocol):
    """f(T)/f(22 °C) and Q(T)/Q(22 °C) of a die (catalog Table 6.4 data)."""

    def f_ratio(self, temp_c: float) -> float:
        """Frequency ratio."""
        ...

    def q_ratio(self, temp_c: float) -> float:
        """Quality-factor ratio."""
        ...


class _NoiseBuffer:
    """Frequency noise of one mode on a fixed grid of ``step_s``, fetched in large chunks.

    The resonator low-passes frequency noise with its own decay time (ms to tens of ms), so
    a 1 ms grid (held between grid points) is all the dynamics can see; fetching 2048 points
    at a time keeps the generator's per-call cost off the simulation's hot path.
    """

    def __init__(self, gen: FrequencyNoiseSource, step_s: float = 1e-3, chunk: int = 2048):
        self.gen = gen
        self.step_s = step_s
        self.chunk = chunk
        self.t0_s = 0.0  # time of buf[0]'s interval start
        self.buf = np.zeros(0)
        self.t_s = 0.0  # present time
        #: Time the generator is still to skip: skips are gathered until the next sample is
        #: needed (skip(a) then skip(b) has the law of skip(a + b): the OU and random-walk
        #: steps are exact), so an axis at rest does not pay a generator call per block.
        self.skip_pending_s = 0.0

    def _ensure(self, t_end_s: float) -> None:
        if self.skip_pending_s > 0.0:
            self.gen.skip(self.skip_pending_s)
            self.skip_pending_s = 0.0
        need = math.ceil((t_end_s - self.t0_s) / self.step_s) + 1
        if need > self.buf.size:
            extra = max(self.chunk, need - self.buf.size)
            self.buf = np.concatenate([self.buf, self.gen.sample(extra, self.step_s)])

    def values(self, t_rel_s: np.ndarray) -> np.ndarray:
        """y at ``present + t_rel`` (held on the grid); then present += t_rel[-1].

        A single time far ahead skips the generator (exact) instead of filling the gap.
        """
        if t_rel_s.size == 1 and t_rel_s[0] > self.chunk * self.step_s:
            self.advance(float(t_rel_s[0]))
            self._ensure(self.t_s)
            i = min(int((self.t_s - self.t0_s) / self.step_s), self.buf.size - 1)
            return self.buf[i : i + 1].copy()
        t_abs = self.t_s + t_rel_s
        self._ensure(float(t_abs[-1]))
        idx = np.minimum(((t_abs - self.t0_s) / self.step_s).astype(int), self.buf.size - 1)
        out = self.buf[idx]
        self.advance(float(t_rel_s[-1]))
        return out

    def fill(self, dt_s: float, out: np.ndarray) -> None:
        """:meth:`values` at ``dt_s · (1 .. n)`` (``n = out.size``) written into ``out``,
        gathered in one compiled call (:func:`noise_gather`: the same operations)."""
        n = out.size
        t_last = dt_s * float(n)  # t_rel[-1] of dt_s * arange(1, n + 1)
        if n == 1 and t_last > self.chunk * self.step_s:
            out[:] = self.values(np.array([t_last]))
            return
        self._ensure(self.t_s + t_last)
        noise_gather(self.buf, self.t_s, self.t0_s, self.step_s, dt_s, out)
        self.advance(t_last)

    def advance(self, duration_s: float) -> None:
        """Move the present on, dropping the past (long jumps skip the generator)."""
        self.t_s += duration_s
        drop = int((self.t_s - self.t0_s) / self.step_s)
        if drop >= self.buf.size:
            gap = (drop - self.buf.size) * self.step_s
            if gap > 0:
                self.skip_pending_s += gap
            self.t0_s += drop * self.step_s
            self.buf = np.zeros(0)
        elif drop > 0:
            self.buf = self.buf[drop:]
            self.t0_s += drop * self.step_s


#: The reductions of ``ndarray.max/sum/any`` called directly: the same ufunc reductions
#: without the Python wrappers numpy's methods go through (``numpy._core._methods``), one
#: Python call each per block.
_MAX = np.maximum.reduce
_SUM = np.add.reduce
_ANY = np.logical_or.reduce
_count_nonzero = np.count_nonzero

#: No frequency noise, no thermal kicks (empty arrays of the compiled tone step's types).
_NO_YS = np.zeros((0, 0))
_NO_KICKS = np.zeros((0, 2, 0), dtype=complex)

_TonePlan = tuple[int, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]


class _Stacked:
    """A plan's tones as the arrays :func:`evolve_block` takes (made once per plan)."""

    tone_idx: np.ndarray
    w_tone: np.ndarray
    lam: np.ndarray
    vec: np.ndarray
    vinv: np.ndarray
    xss: np.ndarray
    thermal: np.ndarray
    n_thermal: int
    forced: np.ndarray

    @classmethod
    def of(
        cls,
        tone_idx: np.ndarray,
        w_tone: np.ndarray,
        thermal: np.ndarray,
        arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        n_thermal: int | None = None,
    ) -> _Stacked:
        """The stacks made directly (:meth:`GyroDie._plan`: no per-tone lists first);
        ``n_thermal``: how many entries of ``thermal`` are set, when the caller counted."""
        st = cls.__new__(cls)
        st.lam, st.vec, st.vinv, st.xss = arrays
        st.tone_idx, st.w_tone, st.thermal = tone_idx, w_tone, thermal
        st.n_thermal = int(_count_nonzero(thermal)) if n_thermal is None else n_thermal
        st.forced = _ANY(np.abs(st.xss) > 0.0, axis=0)
        return st

    def __init__(
        self, plan: Sequence[_TonePlan], arrays: tuple[np.ndarray, ...] | None = None
    ) -> None:
        k = len(plan)
        if arrays is not None:  # plan_tones' own stacks
            self.lam, self.vec, self.vinv, self.xss = arrays
            self.tone_idx = np.array([pl[0] for pl in plan], dtype=np.int64)
            self.w_tone = np.array([pl[1] for pl in plan], dtype=float)
            self.thermal = np.zeros((k, 2), dtype=np.bool_)
            for j, pl in enumerate(plan):
                for ai in pl[6]:
                    self.thermal[j, ai] = True
            self.n_thermal = int(self.thermal.sum())
            self.forced = (np.abs(self.xss) > 0.0).any(axis=0)
            return
        self.tone_idx = np.array([pl[0] for pl in plan], dtype=np.int64)
        self.w_tone = np.array([pl[1] for pl in plan], dtype=float)
        self.lam = np.array([pl[2] for pl in plan], dtype=complex).reshape(k, 2)
        self.vec = np.array([pl[3] for pl in plan], dtype=complex).reshape(k, 2, 2)
        self.vinv = np.array([pl[4] for pl in plan], dtype=complex).reshape(k, 2, 2)
        self.xss = np.array([pl[5] for pl in plan], dtype=complex).reshape(k, 2)
        self.thermal = np.array(
            [[ai in pl[6] for ai in range(2)] for pl in plan], dtype=np.bool_
        ).reshape(k, 2)
        self.n_thermal = int(self.thermal.sum())
        self.forced = (np.abs(self.xss) > 0.0).any(axis=0) if k else np.zeros(2, dtype=bool)


@dataclass(frozen=True)
class _PlanBase:
    """What a plan needs that depends on neither the drives' frequencies nor the spring (one
    per voltages, statics and model): the driven tones (their indices, electrodes, ``2π h``
    per Hz of their drive) and their forces, each axis's resonance and thermal-tone window
    (rad/s)."""

    tone_idx: np.ndarray
    electrode: tuple[str, ...]
    w_per_hz: np.ndarray
    force: np.ndarray
    w_axes: tuple[float, float]
    window: tuple[float, float]


class _Plans(Sequence[_TonePlan]):
    """The tone plans of one configuration: their stacked arrays (:class:`_Stacked`, what a
    block steps) and, made on first use only (the tests' and stepwise references' view),
    the per-tone rows (index, ω, λ, V, V⁻¹, X_ss, thermal axes), the stacks' rows as views
    (made for every plan they were ~3.7 µs of a sweep point's ~140)."""

    def __init__(
        self, stacked: _Stacked | None = None, axes: list[tuple[int, ...]] | None = None
    ) -> None:
        self.stacked = stacked
        self._axes = axes if axes is not None else []
        self._rows: list[_TonePlan] | None = None if stacked is not None else []

    def _all(self) -> list[_TonePlan]:
        if self._rows is None:
            st = self.stacked
            assert st is not None
            self._rows = list(
                zip(
                    st.tone_idx.tolist(),
                    st.w_tone.tolist(),
                    st.lam,
                    st.vec,
                    st.vinv,
                    st.xss,
                    self._axes,
                    strict=True,
                )
            )
        return self._rows

    def __len__(self) -> int:
        return len(self._all())

    def __iter__(self) -> Iterator[_TonePlan]:
        return iter(self._all())

    def __getitem__(self, i: Any) -> Any:
        return self._all()[i]


def _stacked(plan: Sequence[_TonePlan]) -> _Stacked:
    """The stacked arrays of ``plan`` (kept on it when it is a :class:`_Plans`)."""
    if isinstance(plan, _Plans):
        if plan.stacked is None:
            plan.stacked = _Stacked(plan)
        return plan.stacked
    return _Stacked(plan)


#: A plan's drive key (:func:`_drive_key`): per electrode in name order its voltages,
#: oscillator, phase and whether it is driven; the frequencies; :func:`_msq_key`.
_DriveKey = tuple[tuple[tuple[object, ...], ...], tuple[float, ...], tuple[float, ...]]


def _drive_key(drives: Mapping[str, ElectrodeDrive]) -> _DriveKey:
    """What :meth:`GyroDie._plan` keys its plans on (and the ⟨V²⟩ key of the matrices and
    the gap limits): made once per block, its pieces share it."""
    items = sorted(drives.items())
    volts = tuple(
        (name, d.vdc_v, d.vac_pk_v, d.osc, d.phase_rad, d.freq_hz > 0) for name, d in items
    )
    return volts, tuple([d.freq_hz for _, d in items]), _msq_key(drives)


def _msq_key(drives: Mapping[str, ElectrodeDrive]) -> tuple[float, ...]:
    """⟨V²⟩ of each electrode: what the statics and the stiffness depend on."""
    return tuple(
        d.mean_square_v2 if (d := drives.get(name)) is not None else 0.0 for name in ELECTRODES
    )


class GyroDie:
    """One die: parameters at the present temperature, tone envelopes, contact state.

    Parameters
    ----------
    params : GyroParams
        The die at the reference temperature (22 °C).
    thermal : ThermalTable or None
        Temperature dependence of f and Q (both modes scaled alike); None: constant.
    noise : mapping axis -> FrequencyNoiseSource, optional
        Frequency noise of each mode.
    """

    def __init__(
        self,
        params: GyroParams,
        *,
        thermal: ThermalTable | None = None,
        noise: Mapping[str, FrequencyNoiseSource] | None = None,
        thermomechanical: bool = True,
    ) -> None:
        self.params_ref = params
        self.thermal = thermal
        # the modes low-pass their frequency noise with their decay time: a noise grid of a
        # fifth of the shortest decay time (1 ms to 20 ms) resolves all the dynamics can see
        tau = min(m.q / (math.pi * m.f0_hz) for m in (params.drive, params.sense))
        step = min(20e-3, max(1e-3, tau / 5.0))
        self.noise = {axis: _NoiseBuffer(gen, step) for axis, gen in (noise or {}).items()}
        self.thermomechanical = thermomechanical
        self.model = GyroModel(params)
        self.tones = self.model.tones()
        self.x = np.zeros((len(self.tones), 2), dtype=complex)
        self.contact = False
        self.contact_reason = ""
        self.rate_dps = 0.0
        self.temp_c = params.temp_c
        self.last_y = np.zeros(2)
        #: ∫ y dt (s) of each axis's fractional frequency noise over the time it moved, and
        #: that time (s): the die's mean frequency noise between two instants is the
        #: difference of the integrals over the difference of the times (its truth)
        self.y_integral_s = np.zeros(2)
        self.y_time_s = np.zeros(2)
        self._plans: dict[tuple[object, ...], tuple[Sequence[_TonePlan], np.ndarray]] = {}
        self._bases: dict[tuple[object, ...], _PlanBase] = {}
        self._free: dict[
            tuple[object, ...], tuple[_PlanBase, tuple[np.ndarray, np.ndarray, np.ndarray]]
        ] = {}
        self._w_axes: tuple[GyroModel, np.ndarray] | None = None
        self._kcg: dict[tuple[object, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._limits: dict[tuple[GyroModel, tuple[float, ...]], tuple[float, ...]] = {}
        self._mat_parts: dict[
            tuple[object, ...], tuple[tuple[float, float], float, np.ndarray, np.ndarray]
        ] = {}
        self._force_cache: dict[tuple[object, ...], np.ndarray] = {}
        self._model_consts: tuple[GyroModel, tuple[float, float, tuple[float, float]]] | None = None
        self._floor: tuple[GyroModel, float, tuple[float, float]] | None = None

    # ------------------------------------------------------------------ environment
    @property
    def params(self) -> GyroParams:
        """Parameters at the present temperature."""
        return self.model.params

    def set_temperature(self, temp_c: float) -> None:
        """Move the die to ``temp_c``: f and Q of both modes follow the thermal table."""
        self.temp_c = float(temp_c)
        p = self.params_ref
        if self.thermal is None:
            self.model = GyroModel(replace(p, temp_c=self.temp_c))
            return
        fr = self.thermal.f_ratio(self.temp_c)
        qr = self.thermal.q_ratio(self.temp_c)
        drive = replace(p.drive, f0_hz=p.drive.f0_hz * fr, q=p.drive.q * qr)
        sense = replace(p.sense, f0_hz=p.sense.f0_hz * fr, q=p.sense.q * qr)
        self.model = GyroModel(p.with_modes(drive=drive, sense=sense, temp_c=self.temp_c))

    def reset(self) -> None:
        """Free a stuck die (the bench operator's reset): at rest, responsive again."""
        self.contact = False
        self.contact_reason = ""
        self.x[:] = 0.0

    def stick(self, reason: str) -> None:
        """The plate touched the electrode: it stays there until :meth:`reset`."""
        self.contact = True
        self.contact_reason = reason
        self.x[:] = 0.0

    # ------------------------------------------------------------------ evolution
    def _consts(self) -> tuple[float, float, tuple[float, float]]:
        """(shortest decay time, drive-mode damping stiffness m ω²/Q, the plan's spring
        quanta per axis) of the present model."""
        hit = self._model_consts
        if hit is None or hit[0] is not self.model:
            p = self.model.params
            tau = min(m.q / (math.pi * m.f0_hz) for m in (p.drive, p.sense))
            damping = p.mass_kg * p.drive.omega0_rad_s**2 / p.drive.q
            res = (
                1e-5 * p.mass_kg * p.drive.omega0_rad_s**2 / p.drive.q,
                1e-5 * p.mass_kg * p.sense.omega0_rad_s**2 / p.sense.q,
            )
            hit = self._model_consts = (self.model, (tau, damping, res))
        return hit[1]

    def _plan(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u: Mapping[str, float],
        a_now: tuple[float, float] | None = None,
        dkey: _DriveKey | None = None,
        terms: tuple[tuple[int, float, float, float], ...] | None = None,
    ) -> tuple[Sequence[_TonePlan], np.ndarray]:
        """Per-tone slow-flow eigensystems and steady states (cached per configuration);
        ``a_now``: the present motion's :func:`dominant_amplitudes` when known; ``dkey``:
        :func:`_drive_key` of the drives when known (a block's pieces share it); ``terms``:
        :meth:`GyroModel.amplitude_spring_terms` of the drives and statics when known.

        What does not depend on the drives' frequencies is made once: the driven tones and
        their forces per voltages (:meth:`_plan_base`), the matrices per voltages, rate and
        spring (:meth:`_plan_mats`); a new frequency (a sweep's next point) or spring (a
        bent resonance's next piece) costs the tones' frequencies, the thermal-tone choice
        and one compiled eigen set-up (:func:`plan_tones`).
        """
        model = self.model
        # amplitude-dependent electrostatic spring from the present motion, quantised to
        # 1e-5 of the damping so that steady blocks reuse their eigensystems (1e-3 was a
        # 0.0005-linewidth step of the mode, 11 mHz on cantilever-1: match-modes' phase
        # split, which resolves 0.1 mHz, read it as a 3-8 mHz offset; decisions.md)
        if a_now is None:
            a_now = dominant_amplitudes(self.x, model.phasor_frames(drives))
        if terms is None:
            terms = model.amplitude_spring_terms(drives, u)
        dk = amplitude_springs_of(terms, a_now)
        res = self._consts()[2]
        dk_q = (round(dk[0] / res[0]), round(dk[1] / res[1]))
        volts, freqs, msq = dkey if dkey is not None else _drive_key(drives)
        key = (volts, freqs, self.rate_dps, self.temp_c, id(self.model), dk_q)
        hit = self._plans.get(key)
        if hit is not None:
            return hit
        # the frequency-free part in one lookup per voltages, rate, model and spring (the
        # statics are those of the voltages: plans are made out of contact, as the key's)
        fkey = (volts, self.rate_dps, self.temp_c, model, dk_q)
        free = self._free.get(fkey)
        if free is None:
            free = (self._plan_base(drives, u, volts), self._plan_mats(drives, u, dk_q, msq))
            if len(self._free) > 256:
                self._free.clear()
            self._free[fkey] = free
        base, (k_mat, cg_mat, c_diag) = free
        plan: _Plans = _Plans()
        if base.tone_idx.size:
            w_all = base.w_per_hz * np.array([drives[name].freq_hz for name in base.electrode])
            lam_all, vec_all, vinv_all, xss_all = plan_tones(
                k_mat, cg_mat, model.m, w_all, base.force
            )
            # thermal motion of each axis is carried by ONE tone: the one nearest its
            # resonance, within THERMAL_TONE_LINEWIDTHS linewidths
            thermal = np.zeros((w_all.size, 2), dtype=np.bool_)
            w_list = w_all.tolist()
            ths: list[tuple[int, ...]] = [()] * len(w_list)  # per tone, the axes it carries
            n_thermal = 0
            for ai in range(2):
                w_axis, window = base.w_axes[ai], base.window[ai]
                best, best_off = -1, 1e300
                for k, w in enumerate(w_list):  # the first of equal offsets
                    off = abs(w - w_axis)
                    if off <= window and off < best_off:
                        best, best_off = k, off
                if best >= 0:
                    thermal[best, ai] = True
                    ths[best] += (ai,)
                    n_thermal += 1
            # per tone (index, ω, λ, V, V⁻¹, X_ss, thermal axes): the stacks' rows as views,
            # made when first asked for (_Plans)
            plan = _Plans(
                _Stacked.of(
                    base.tone_idx, w_all, thermal, (lam_all, vec_all, vinv_all, xss_all), n_thermal
                ),
                ths,
            )
        out = (plan, c_diag)
        if len(self._plans) > 64:
            self._plans.clear()
        self._plans[key] = out
        return out

    def _plan_base(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u: Mapping[str, float],
        volts: tuple[object, ...],
    ) -> _PlanBase:
        """The frequency- and spring-free part of a plan (cached per voltages, statics and
        model): the driven tones, their forces, the thermal windows."""
        bkey = (volts, tuple(u.items()), self.model)
        hit = self._bases.get(bkey)
        if hit is not None:
            return hit
        p = self.model.params
        w_axes = (p.drive.omega0_rad_s, p.sense.omega0_rad_s)
        lws = (w_axes[0] / p.drive.q, w_axes[1] / p.sense.q)
        driven = [
            (ti, tone)
            for ti, tone in enumerate(self.tones)
            if (d := drives.get(tone.electrode)) is not None and d.freq_hz > 0
        ]
        base = _PlanBase(
            tone_idx=np.array([ti for ti, _ in driven], dtype=np.int64),
            electrode=tuple(tone.electrode for _, tone in driven),
            w_per_hz=np.array([2 * math.pi * tone.harmonic for _, tone in driven], dtype=float),
            force=(
                self._forces(drives, u, [tone for _, tone in driven])
                if driven
                else np.zeros((0, 2), dtype=complex)
            ),
            w_axes=w_axes,
            window=(THERMAL_TONE_LINEWIDTHS * lws[0], THERMAL_TONE_LINEWIDTHS * lws[1]),
        )
        if len(self._bases) > 64:
            self._bases.clear()
        self._bases[bkey] = base
        return base

    def _plan_mats(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u: Mapping[str, float],
        dk_q: tuple[int, int],
        msq: tuple[float, ...] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(K, C + G, diag C)``: one set per model, voltage, rate and quantised spring
        (they do not depend on the frequencies); ``msq``: :func:`_msq_key` of the drives
        when known. What does not depend on the spring (``C + G``, ``diag C``, the parts
        of ``K``: :meth:`GyroModel.matrix_parts`) is made once per model, voltage and rate,
        so a bent resonance's next spring quantum costs ``K`` alone."""
        if msq is None:
            msq = _msq_key(drives)
        mkey = (self.model, msq, self.rate_dps, dk_q)
        hit = self._kcg.get(mkey)
        if hit is None:
            pkey = mkey[:3]
            parts = self._mat_parts.get(pkey)
            if parts is None:
                k_pre, cent, C, G = self.model.matrix_parts(drives, u, self.rate_dps)
                if len(self._mat_parts) > 64:
                    self._mat_parts.clear()
                parts = self._mat_parts[pkey] = (k_pre, cent, C + G, np.diag(C).copy())
            k_pre, cent, cg, c_diag = parts
            res = self._consts()[2]
            K = self.model.stiffness_matrix(k_pre, cent, (dk_q[0] * res[0], dk_q[1] * res[1]))
            if len(self._kcg) > 256:
                self._kcg.clear()
            hit = self._kcg[mkey] = (K, cg, c_diag)
        return hit

    def _forces(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u: Mapping[str, float],
        tones: list[Tone],
    ) -> np.ndarray:
        """Force coefficients (tones, 2) of ``tones`` (cached: they do not depend on the
        frequencies, only on the voltages, phases and static gaps)."""
        key = (
            self.model,
            tuple(
                (d.vdc_v, d.vac_pk_v, d.phase_rad) if (d := drives.get(n)) is not None else None
                for n in ELECTRODES
            ),
            tuple(u.get(n, 0.0) for n in ELECTRODES),
            tuple(tones),
        )
        hit = self._force_cache.get(key)
        if hit is None:
            if len(self._force_cache) > 64:
                self._force_cache.clear()
            hit = self._force_cache[key] = np.array(
                [self.model.tone_force(tone, drives, u) for tone in tones]
            )
        return hit

    def evolve(
        self,
        dt_s: float,
        n: int,
        drives: Mapping[str, ElectrodeDrive],
        rng: np.random.Generator | None,
    ) -> tuple[np.ndarray, dict[str, float]]:
        """Advance ``n`` steps of ``dt_s``; return envelopes ``(n_tones, 2, n)`` and statics.

        The envelopes are those at the end of each step (times ``dt, 2dt, ..., n dt``).
        When the amplitude-dependent spring matters, the block is split into pieces of a
        quarter decay time so that the spring follows the motion (a bent resonance); from a
        piece's start at which the motion is settled (:meth:`_spring_drift` below
        ``SETTLED_DRIFT``: the spring cannot move by half the plan's quantum before the
        motion has relaxed) the next ``SETTLED_PIECES`` pieces are one piece, whose spring is
        then constant to that half quantum.
        """
        model = self.model
        u, stuck = model.static_state(drives, contact=self.contact)
        if stuck or self.contact or n <= 1:
            return self._evolve(dt_s, n, drives, rng, (u, stuck))
        # judge by the larger of the present motion and where the drive takes it
        frames = model.phasor_frames(drives)
        a_now = dominant_amplitudes(self.x, frames)
        dkey = _drive_key(drives)
        terms = model.amplitude_spring_terms(drives, u)  # held over the block's pieces
        planned = self._plan(drives, u, a_now, dkey, terms)
        st = _stacked(planned[0])
        a_ss = self._steady_amplitudes(st, frames)
        amp = (max(a_ss[0], a_now[0]), max(a_ss[1], a_now[1]))
        dk = amplitude_springs_of(terms, amp)
        tau, damping, _ = self._consts()
        piece = max(1, int(0.25 * tau / dt_s))
        if n <= piece or max(abs(dk[0]), abs(dk[1])) <= 1e-3 * damping:
            return self._evolve(dt_s, n, drives, rng, (u, stuck), planned, dkey[2])
        parts: list[np.ndarray] = []
        # a piece's offsets decay at most as e^{-2 m dt / tau} in the spring (the fastest
        # mode, squared): a drift D cannot be settled within ln(D / SETTLED_DRIFT) / that
        # many pieces, so they are not judged (which only ever keeps a piece)
        per_piece = 2.0 * piece * dt_s / tau
        i = skip = 0
        while True:
            settled = False
            if skip > 0:
                skip -= 1
            else:
                drift = self._spring_drift(st, terms, a_now, a_ss)
                settled = drift <= SETTLED_DRIFT
                if not settled and math.isfinite(drift):
                    skip = int(math.log(drift / SETTLED_DRIFT) / per_piece)
            m = min(n - i, piece * SETTLED_PIECES if settled else piece)
            traj, u_out = self._evolve(dt_s, m, drives, rng, (u, stuck), planned, dkey[2])
            parts.append(traj)
            i += m
            if i >= n:
                return np.concatenate(parts, axis=2), u_out
            if self.contact:  # stuck in this piece: the rest at rest, against the electrode
                traj, u_out = self._evolve(dt_s, n - i, drives, rng)
                return np.concatenate([*parts, traj], axis=2), u_out
            a_now = dominant_amplitudes(self.x, frames)
            planned = self._plan(drives, u, a_now, dkey, terms)
            if skip == 0:
                st = _stacked(planned[0])
                a_ss = self._steady_amplitudes(st, frames)

    @staticmethod
    def _steady_amplitudes(st: _Stacked, frames: tuple[int, ...]) -> tuple[float, float]:
        """:func:`dominant_amplitudes` of a plan's steady state."""
        if not st.tone_idx.size:
            return (0.0, 0.0)
        return dominant_amplitudes(st.xss, [frames[ti] for ti in st.tone_idx.tolist()])

    def _spring_drift(
        self,
        st: _Stacked,
        terms: tuple[tuple[int, float, float, float], ...],
        a_now: tuple[float, float],
        a_ss: tuple[float, float],
    ) -> float:
        """Bound on how far the amplitude spring can move while the plan's tones relax from
        the present state, in units of the plan's spring quantum (the larger axis).

        Per planned tone the offset from its steady state relaxes as ``V e^{Λt} V⁻¹ (X − X_ss)``
        with ``|e^{λt}| <= 1``: every axis's envelope stays within ``Σ_c |V_ac| |(V⁻¹ ΔX)_c|``
        of its steady state, so the axis's :func:`dominant_amplitudes` (``2 |Σ X|``) within
        ``δ = 2 Σ_tones`` of that of ``a_ss``, and the spring, ``−κ a²`` per axis
        (:meth:`GyroModel.amplitude_springs`), within ``κ max |a² − a_now²|`` over
        ``[a_ss − δ, a_ss + δ]`` (and ``a_now``) of the one the plan was made with. Tones not
        in the plan (no drive) are not bounded here: their stale envelopes are in ``a_now``
        and not in ``a_ss``, so they show as an offset.
        """
        if not st.tone_idx.size or bool((st.lam.real >= 0.0).any()):
            return math.inf  # nothing planned, or a mode that does not decay: no bound
        # a few 2x2 products: Python floats beat numpy's per-call cost here
        offsets = (self.x[st.tone_idx] - st.xss).tolist()  # (K, 2)
        delta = [0.0, 0.0]
        for (d0, d1), ((w00, w01), (w10, w11)), ((v00, v01), (v10, v11)) in zip(
            offsets, st.vinv.tolist(), st.vec.tolist(), strict=True
        ):
            y0, y1 = abs(w00 * d0 + w01 * d1), abs(w10 * d0 + w11 * d1)
            delta[0] += 2.0 * (abs(v00) * y0 + abs(v01) * y1)
            delta[1] += 2.0 * (abs(v10) * y0 + abs(v11) * y1)
        kappa = amplitude_springs_of(terms, (1.0, 1.0))  # the drives' and statics' terms
        res = self._consts()[2]
        worst = 0.0
        for ai in range(2):
            lo = max(0.0, min(a_now[ai], a_ss[ai] - delta[ai]))
            hi = max(a_now[ai], a_ss[ai] + delta[ai])
            a2 = a_now[ai] * a_now[ai]
            drift = abs(kappa[ai]) * max(hi * hi - a2, a2 - lo * lo)
            worst = max(worst, drift / res[ai])
        return worst

    def _evolve(
        self,
        dt_s: float,
        n: int,
        drives: Mapping[str, ElectrodeDrive],
        rng: np.random.Generator | None,
        statics: tuple[dict[str, float], bool] | None = None,
        planned: tuple[Sequence[_TonePlan], np.ndarray] | None = None,
        msq: tuple[float, ...] | None = None,
    ) -> tuple[np.ndarray, dict[str, float]]:
        """One block with the drives held; ``planned``: the plan of this state and drives
        (:meth:`evolve` has just made it); ``msq``: :func:`_msq_key` of the drives."""
        model = self.model
        u, stuck = statics or model.static_state(drives, contact=self.contact)
        if stuck and not self.contact:
            self.stick("static pull-in: no equilibrium under the applied voltage")
        if self.contact:
            self._advance_noise(n, dt_s)
            return np.zeros((len(self.tones), 2, n), dtype=complex), u
        if self.x.dtype != np.complex128 or not self.x.flags.c_contiguous:
            self.x = np.ascontiguousarray(self.x, dtype=np.complex128)  # stepped in place
        plan, c_diag = planned if planned is not None else self._plan(drives, u)
        # an axis with no driven motion (only its thermal jitter) cannot show its frequency
        # noise: jδω acts on the deterministic motion
        kt = BOLTZMANN_J_PER_K * (self.temp_c + 273.15)
        st = _stacked(plan)
        x_peak = _MAX(np.abs(self.x), axis=0).tolist()
        floor = self._thermal_floor(kt)
        forced = st.forced
        moving = (
            bool(forced[0]) or x_peak[0] > floor[0],
            bool(forced[1]) or x_peak[1] > floor[1],
        )
        ys = self._advance_noise(n, dt_s, (moving[0], moving[1]))  # enters as j δω X
        ys_in = _NO_YS if ys is None else np.ascontiguousarray(ys)
        kicks = _NO_KICKS
        if self.thermomechanical and rng is not None and st.n_thermal:
            # the draws the stepper always took, tone by tone, axis by axis: one call (a
            # Generator's normals in one call are those of the calls in sequence)
            kicks = np.ascontiguousarray(
                rng.standard_normal((st.n_thermal, 2, n, 2)).view(np.complex128)[..., 0]
            )
        w_axes = self._w_axes
        if w_axes is None or w_axes[0] is not model:
            p = model.params
            w_axes = self._w_axes = (
                model,
                np.array([p.drive.omega0_rad_s, p.sense.omega0_rad_s]),
            )
        # every planned tone in one compiled call (the numpy loop it replaced:
        # tests/sim_backend/test_stepping.py)
        traj, fine_peak, amps = evolve_block(
            self.x, st.tone_idx, st.w_tone, st.lam, st.vec, st.vinv, st.xss, st.thermal,
            dt_s, n, ys_in, w_axes[1], kicks, c_diag, kt, model.m, NEGLIGIBLE, PEAK_CHECK_POINTS,
        )  # fmt: skip
        peak = self._peak_motion(amps, u, fine_peak, _msq_key(drives) if msq is None else msq)
        for name, frac in peak.items():
            if frac >= 1.0:
                self.stick(f"{name} electrode: motion crossed the unstable equilibrium")
                traj[:] = 0.0
                u, _ = model.static_state(drives, contact=True)
                break
        return traj, u

    def _thermal_floor(self, kt_j: float) -> tuple[float, float]:
        """Per axis 100 thermal rms amplitudes, ``100 sqrt(kB T / k)``: an axis whose envelope
        is below it, undriven, shows no frequency noise (cached per model and temperature)."""
        hit = self._floor
        if hit is None or hit[0] is not self.model or hit[1] != kt_j:
            p = self.model.params
            floor = (
                100.0 * math.sqrt(kt_j / p.stiffness_n_per_m(AXES[0])),
                100.0 * math.sqrt(kt_j / p.stiffness_n_per_m(AXES[1])),
            )
            hit = self._floor = (self.model, kt_j, floor)
        return hit[2]

    def _peak_motion(
        self,
        amps: np.ndarray,
        u: Mapping[str, float],
        fine_peak: np.ndarray,
        msq: tuple[float, ...],
    ) -> dict[str, float]:
        """Largest (static + dynamic) deflection towards each electrode, as a fraction of
        the distance to the unstable equilibrium (the gap without voltage): >= 1 snaps.

        ``amps``: per axis the largest ``2 Σ |X|`` of the block (every 4th point: the
        envelope moves on the mechanical time scale, which the grid over-resolves);
        ``fine_peak`` holds per-tone envelope peaks found between grid points (short blocks);
        ``msq``: each electrode's ⟨V²⟩ (:func:`_msq_key`).
        """
        model = self.model
        fine = (2.0 * _SUM(fine_peak, axis=0)).tolist()  # (Python floats: no scalar indexing)
        amp_axes = amps.tolist()
        limits = self.gap_limits(msq)
        return {
            name: (u[name] + max(amp_axes[ai], fine[ai])) / limit
            for (name, ai, _, _), limit in zip(model.electrode_table, limits, strict=True)
        }

    def gap_limits(self, msq: tuple[float, ...]) -> tuple[float, ...]:
        """Per electrode of the model's table, the deflection of its unstable equilibrium
        (m) under ⟨V²⟩ ``msq`` (:func:`_msq_key`): kept per model and voltages."""
        model = self.model
        key = (model, msq)  # the model itself: an id could be reused
        limits = self._limits.get(key)
        if limits is None:  # a bisection per electrode: once per model and voltages
            limits = tuple(
                unstable_equilibrium_m(k_axis, e, m)
                for (_, _, e, k_axis), m in zip(model.electrode_table, msq, strict=True)
            )
            if len(self._limits) > 256:
                self._limits.clear()
            self._limits[key] = limits
        return limits

    def _advance_noise(
        self, n: int, dt_s: float, moving: tuple[bool, bool] = (True, True)
    ) -> np.ndarray | None:
        """Frequency noise of each mode over the block; an axis that does not move (no drive,
        no state) cannot show its frequency noise, so its generator just skips ahead."""
        if not self.noise:
            return None
        ys = np.zeros((2, n))
        t_last = dt_s * float(n)  # the block's last time (dt_s * arange(1, n + 1))[-1]
        for ai, axis in enumerate(AXES):
            buf = self.noise.get(axis)
            if buf is None:
                continue
            if moving[ai]:
                row = ys[ai]
                buf.fill(dt_s, row)  # the buffer's values() gathered in one compiled call
                self.y_integral_s[ai] += float(_SUM(row)) * dt_s
                self.y_time_s[ai] += n * dt_s
            else:
                buf.advance(t_last)
        self.last_y = ys[:, -1].copy()
        return ys

    def skip(
        self,
        duration_s: float,
        drives: Mapping[str, ElectrodeDrive],
        rng: np.random.Generator | None = None,
    ) -> dict[str, float]:
        """Advance without a grid: envelopes relax exactly (one exact Ornstein–Uhlenbeck step
        keeps the thermal motion), noise generators move on, the gap check looks between."""
        p = self.model.params
        tau = min(m.q / (math.pi * m.f0_hz) for m in (p.drive, p.sense))
        # with the amplitude-dependent spring the motion must be followed in pieces (a
        # quarter decay time each, for up to 50 decay times); after that it has settled
        n = int(min(200, max(1, math.ceil(min(duration_s, 50 * tau) / (0.25 * tau)))))
        if n > 1:
            head = min(duration_s, 50 * tau)
            _, u = self.evolve(head / n, n, drives, rng)
            if duration_s > head:
                _, u = self.evolve(duration_s - head, 1, drives, rng)
            return u
        _, u = self.evolve(duration_s, 1, drives, rng)
        return u
