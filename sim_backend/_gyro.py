"""Fast model of a gyroscope die: statics, linearised 2-DOF dynamics, harmonic balance.

This is the solver behind the HF2 emulation (docs/physics.md gives the equations; the
time-domain solver in :mod:`sim_backend._timedomain` integrates the same equations and the
tests compare the two).

Method
------
* **Statics.** Each electrode pulls its axis with the mean of ``V²``; the static equilibrium
  ``k u = ε0 A ⟨V²⟩ / (2 (g − u)²)`` is solved exactly (stable root); when it does not exist
  the die is past pull-in.
* **Linearised dynamics about it.** Stiffness ``K = diag(k_z − k_ez, k_x − k_ex) − χ m Ω² +
  k_q`` (off-diagonal) with the electrostatic springs ``k_e = ε0 A ⟨V²⟩ / (g − u)³``, damping
  ``diag(c_z, c_x)``, gyroscopic matrix ``G = 2 κ m Ω [[0, −1], [1, 0]]``.
* **Tones.** The force of an electrode driven at ``ω_e`` has harmonics ``h ω_e`` (h = 1, 2; at
  the static gap). Each tone's displacement 2-vector obeys the slow flow
  ``Ẋ = Λ (X − X_ss)``, ``Λ = −(2 j ω M)⁻¹ D(ω)``, ``D(ω) = K − ω² M + j ω (C + G)``,
  ``X_ss = D(ω)⁻¹ F``: exact in steady state, exact for transients near resonance, and the
  eigenvalues of ``Λ`` carry the Coriolis split.
* **Current.** ``q_e = C_e(u) V_e`` with ``C_e`` expanded to second order about the static
  gap; the product of the displacement lines and the voltage lines gives every current line
  (1ω feedthrough, 3ω and 5ω motional current for a pure AC drive at ω0/2, mixing products
  between two driven electrodes). Each line carries an integer *phase vector* over the HF2
  oscillators, so a demodulator picks exactly the lines at its reference.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from labgyro.catalog import EPSILON_0_F_PER_M
from sim_backend._gyro_params import ElectrodeParams, GyroParams

__all__ = [
    "AXES",
    "ELECTRODES",
    "CurrentLine",
    "ElectrodeDrive",
    "GyroModel",
    "LineGains",
    "LineSelection",
    "SteadyState",
    "Tone",
    "amplitude_springs_of",
    "dominant_amplitudes",
    "linear_orbit_frequencies_hz",
]

AXES = ("z", "x")
ELECTRODES = ("bottom", "side")
HARMONICS = (1, 2)
DEG_TO_RAD = math.pi / 180.0
CONTACT_GAP_FRACTION = 0.02  # a stuck plate rests this fraction of the gap from the electrode


@dataclass(frozen=True)
class ElectrodeDrive:
    """Voltage at an electrode: ``V(t) = vdc_v + vac_pk_v cos(θ_osc(t) + phase_rad)``,
    θ' = 2π freq_hz.

    ``phase_rad`` is the phase of the AC against its oscillator (the HF2 MF option's
    per-channel phase shift: two electrodes on one oscillator, e.g. 90° apart).
    """

    vdc_v: float = 0.0
    vac_pk_v: float = 0.0
    freq_hz: float = 0.0
    osc: int = 0  # which HF2 oscillator sets the phase (phase-vector bookkeeping)
    phase_rad: float = 0.0

    def volt_lines(self) -> tuple[complex, complex, complex]:
        """Coefficients of ``V(t)`` at the voltage lines k = 0, +1, −1 (of e^{jkθ_osc})."""
        half = 0.5 * self.vac_pk_v
        rot = complex(math.cos(self.phase_rad), math.sin(self.phase_rad))
        return complex(self.vdc_v), half * rot, half * rot.conjugate()

    @property
    def mean_square_v2(self) -> float:
        """⟨V²⟩ = Vdc² + Vac²/2."""
        return self.vdc_v**2 + 0.5 * self.vac_pk_v**2


def electrode_volts(drives: Mapping[str, ElectrodeDrive]) -> np.ndarray:
    """(electrode, k) array of the voltage lines k = 0, +1, −1 (index ``k % 3``)."""
    volts = np.zeros((len(ELECTRODES), 3), dtype=complex)
    for ei, name in enumerate(ELECTRODES):
        d = drives.get(name)
        if d is not None:
            volts[ei] = d.volt_lines()
    return volts


@dataclass(frozen=True)
class Tone:
    """Harmonic ``harmonic`` of electrode ``electrode``'s drive: one displacement envelope."""

    electrode: str
    harmonic: int


@dataclass(frozen=True)
class CurrentLine:
    """One spectral line of the port current: ``coef × e^{j (phase_vector · θ)}``.

    ``factors`` lists what multiplies: ``("V", k)`` a voltage line ``k ∈ {-1, 0, 1}``,
    ``("X", tone_index, axis_index, conj)`` a displacement envelope (conjugated or not).
    ``order`` is the number of displacement factors (0 feedthrough, 1 or 2 motional).
    """

    electrode: str
    freq_hz: float
    phase_vector: tuple[int, ...]
    gain: complex  # constant part: j·2πf · C-coefficient · voltage factor
    factors: tuple[tuple[int, int, bool], ...]  # (tone index, axis index, conjugated)


def _axis_index(axis: str) -> int:
    return AXES.index(axis)


def dominant_amplitudes(x: np.ndarray, frames: Sequence[int] | None = None) -> tuple[float, float]:
    """Peak amplitude of each axis's largest motion at one frequency (x: (n_tones, 2[, N])).

    Parameters
    ----------
    x : numpy.ndarray
        Tone envelopes ``X`` (the last time when 3-D).
    frames : sequence of int, optional
        Per tone, the phasor frame it is written in (:meth:`GyroModel.phasor_frames`):
        tones of one frame move at one frequency in one phase reference (one oscillator,
        one harmonic), so their envelopes add as phasors, ``2 |Σ X|``, the axis's real
        motion at that frequency (two electrodes on one oscillator: a circular orbit's
        axis). None, or every frame its own: ``2 |X|`` of the largest tone.

    Returns
    -------
    tuple of float
        Peak amplitude (m) of the z and x axes' largest such motion.
    """
    env = x if x.ndim == 2 else x[..., -1]
    if frames is not None and len(set(frames)) < len(frames):
        summed: dict[int, np.ndarray] = {}
        for fr, xt in zip(frames, env, strict=True):
            summed[fr] = summed[fr] + xt if fr in summed else xt
        env = np.array(list(summed.values())).reshape(-1, 2)
    # both axes' maxima in one reduction (the same maxima: a max is exact)
    peak_z, peak_x = np.abs(env).max(axis=0, initial=0.0).tolist()
    return 2.0 * peak_z, 2.0 * peak_x


def amplitude_springs_of(
    terms: tuple[tuple[int, float, float, float], ...], amplitude_m: tuple[float, float]
) -> tuple[float, float]:
    """:meth:`GyroModel.amplitude_springs` from its :meth:`GyroModel.amplitude_spring_terms`
    (N/m per axis): the same float operations in the same order."""
    out = [0.0, 0.0]
    for ai, f3, f2, k_lin in terms:
        a = amplitude_m[ai]
        if a == 0.0:
            continue
        out[ai] += -0.75 * f3 * a * a - (5.0 / 6.0) * f2 * f2 * a * a / k_lin
    return out[0], out[1]


def static_equilibrium_m(k_n_per_m: float, e: ElectrodeParams, mean_sq_v2: float) -> float | None:
    """Stable static deflection towards the electrode, or None past pull-in.

    Solves ``k u (g − u)² = ε0 A ⟨V²⟩ / 2`` for the root in [0, g/3]; a comb's deflection is
    ``½ (dC/dx) ⟨V²⟩ / k`` (None beyond its travel).
    """
    if mean_sq_v2 <= 0.0:
        return 0.0
    if e.is_comb:
        u = 0.5 * e.dcdx_f_per_m * mean_sq_v2 / k_n_per_m
        return u if u < e.travel_m else None
    g = e.gap_m
    rhs = 0.5 * EPSILON_0_F_PER_M * e.area_m2 * mean_sq_v2
    # f(u) = k u (g-u)^2 - rhs has its maximum on [0, g] at u = g/3
    if k_n_per_m * (g / 3.0) * (2.0 * g / 3.0) ** 2 < rhs:
        return None
    lo, hi = 0.0, g / 3.0
    for _ in range(80):  # bisection: robust and plenty fast for one call per block
        mid = 0.5 * (lo + hi)
        if k_n_per_m * mid * (g - mid) ** 2 < rhs:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def unstable_equilibrium_m(k_n_per_m: float, e: ElectrodeParams, mean_sq_v2: float) -> float:
    """The unstable static equilibrium (potential saddle) between g/3 and the gap.

    A plate whose motion carries it past this point is no longer held by the spring: it
    snaps to the electrode (dynamic pull-in). Without voltage it is the gap itself. A comb
    has no such point: the limit is its travel.
    """
    if e.is_comb:
        return e.travel_m
    g = e.gap_m
    rhs = 0.5 * EPSILON_0_F_PER_M * e.area_m2 * mean_sq_v2
    if rhs <= 0.0:
        return g
    lo, hi = g / 3.0, g
    if k_n_per_m * lo * (g - lo) ** 2 < rhs:
        return lo  # past static pull-in: no barrier at all
    for _ in range(80):  # k u (g-u)^2 decreases from g/3 to g
        mid = 0.5 * (lo + hi)
        if k_n_per_m * mid * (g - mid) ** 2 > rhs:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


#: A die's lines as ``(pv, base, fa, fb)`` (:meth:`GyroModel.line_gains`).
LineGains = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class GyroModel:
    """Fast model of one die (stateless: the state lives in :class:`sim_backend.GyroDie`)."""

    def __init__(self, params: GyroParams) -> None:
        self.params = params
        self.m = params.mass_kg
        self._lines_cache: dict[tuple[object, ...], list[CurrentLine]] = {}
        self._select_cache: dict[tuple[object, ...], LineSelection | None] = {}
        self._table_cache: dict[tuple[object, ...], tuple[np.ndarray, ...] | None] = {}
        self._values_cache: dict[tuple[object, ...], tuple[np.ndarray, ...]] = {}
        self._static_cache: dict[tuple[object, ...], tuple[dict[str, float], bool]] = {}
        self._gains_cache: dict[tuple[object, ...], LineGains | None] = {}
        self._frames_cache: dict[tuple[object, ...], tuple[int, ...]] = {}
        #: per electrode: (name, axis index, its parameters, the axis's stiffness m ω0²), read
        #: by every block's spring and gap checks
        self.electrode_table: tuple[tuple[str, int, ElectrodeParams, float], ...] = tuple(
            (name, _axis_index(e.axis), e, params.stiffness_n_per_m(e.axis))
            for name in ELECTRODES
            for e in (params.electrode(name),)
        )

    # ---------------------------------------------------------------- statics
    def static_state(
        self, drives: Mapping[str, ElectrodeDrive], *, contact: bool = False
    ) -> tuple[dict[str, float], bool]:
        """Static gap-closing deflection per electrode, and whether the die is past pull-in.

        Cached per electrode ⟨V²⟩ and contact (an 80-step bisection per electrode: a sweep
        asks at every point, with only the frequency changed); a fresh dict each call.
        """
        msqs = tuple(
            d.mean_square_v2 if (d := drives.get(name)) is not None else 0.0 for name in ELECTRODES
        )
        key = (msqs, contact)
        hit = self._static_cache.get(key)
        if hit is None:
            if len(self._static_cache) > 256:
                self._static_cache.clear()
            hit = self._static_cache[key] = self._static_state(msqs, contact)
        return dict(hit[0]), hit[1]

    def _static_state(
        self, msqs: tuple[float, ...], contact: bool
    ) -> tuple[dict[str, float], bool]:
        p = self.params
        u: dict[str, float] = {}
        stuck = contact
        for name, msq in zip(ELECTRODES, msqs, strict=True):
            e = p.electrode(name)
            if stuck:
                u[name] = e.contact_m * (1.0 - CONTACT_GAP_FRACTION) if name == "bottom" else 0.0
                continue
            sol = static_equilibrium_m(p.stiffness_n_per_m(e.axis), e, msq)
            if sol is None:
                stuck = True
                u[name] = e.contact_m * (1.0 - CONTACT_GAP_FRACTION)
            else:
                u[name] = sol
        return u, stuck

    def electrostatic_springs(
        self, drives: Mapping[str, ElectrodeDrive], u_static: Mapping[str, float]
    ) -> np.ndarray:
        """k_e per axis: ε0 A ⟨V²⟩ / (g − u)³ (none from a comb)."""
        ke = np.zeros(2)
        for name in ELECTRODES:
            d = drives.get(name)
            if d is None:
                continue
            e = self.params.electrode(name)
            if e.is_comb:
                continue
            gap = e.gap_m - u_static[name]
            ke[_axis_index(e.axis)] += EPSILON_0_F_PER_M * e.area_m2 * d.mean_square_v2 / gap**3
        return ke

    def amplitude_springs(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u_static: Mapping[str, float],
        amplitude_m: tuple[float, float],
    ) -> tuple[float, float]:
        """Describing-function spring of the electrostatic nonlinearity, N/m per axis.

        About the static point the force is ``F1 δ + F2 δ² + F3 δ³`` with ``F1 = εA⟨V²⟩/(g−u)³``,
        ``F2 = (3/2) εA⟨V²⟩/(g−u)⁴``, ``F3 = 2 εA⟨V²⟩/(g−u)⁵``. For a motion of amplitude ``a``
        the first-order averaging (Nayfeh) gives the frequency shift of a quadratic-cubic
        oscillator, i.e. an effective spring ``−(3/4) F3 a² − (5/6) F2² a² / (k − F1)``: the
        resonance softens with amplitude, which bends a strongly driven biased resonance.
        """
        out = [0.0, 0.0]
        for name, ai, e, k_axis in self.electrode_table:
            d = drives.get(name)
            if d is None or e.is_comb:  # a comb's force does not depend on the position
                continue
            msq = d.mean_square_v2
            a = amplitude_m[ai]
            if msq == 0.0 or a == 0.0:
                continue
            gap = e.gap_m - u_static[name]
            ev2 = EPSILON_0_F_PER_M * e.area_m2 * msq
            f1, f2, f3 = ev2 / gap**3, 1.5 * ev2 / gap**4, 2.0 * ev2 / gap**5
            k_lin = k_axis - f1
            out[ai] += -0.75 * f3 * a * a - (5.0 / 6.0) * f2 * f2 * a * a / k_lin
        return out[0], out[1]

    def amplitude_spring_terms(
        self, drives: Mapping[str, ElectrodeDrive], u_static: Mapping[str, float]
    ) -> tuple[tuple[int, float, float, float], ...]:
        """What :meth:`amplitude_springs` computes before the amplitudes: per electrode whose
        force bends the motion (driven, not a comb, ⟨V²⟩ > 0) its axis index, ``F3``, ``F2``
        and ``k − F1`` (N/m per m², N/m per m, N/m). A block's pieces, whose drives and
        statics are held, share them (:func:`amplitude_springs_of`)."""
        terms: list[tuple[int, float, float, float]] = []
        for name, ai, e, k_axis in self.electrode_table:
            d = drives.get(name)
            if d is None or e.is_comb:
                continue
            msq = d.mean_square_v2
            if msq == 0.0:
                continue
            gap = e.gap_m - u_static[name]
            ev2 = EPSILON_0_F_PER_M * e.area_m2 * msq
            f1, f2, f3 = ev2 / gap**3, 1.5 * ev2 / gap**4, 2.0 * ev2 / gap**5
            terms.append((ai, f3, f2, k_axis - f1))
        return tuple(terms)

    # ---------------------------------------------------------------- dynamics
    def matrices(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u_static: Mapping[str, float],
        rate_dps: float,
        freq_scale: tuple[float, float] = (1.0, 1.0),
        amplitude_springs: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(K, C, G) of the linearised 2-DOF system.

        ``freq_scale`` multiplies ω_z, ω_x; ``amplitude_springs`` adds the amplitude-dependent
        electrostatic springs of :meth:`amplitude_springs` (N/m per axis).
        """
        k_pre, cent, C, G = self.matrix_parts(drives, u_static, rate_dps, freq_scale)
        return self.stiffness_matrix(k_pre, cent, amplitude_springs), C, G

    def matrix_parts(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u_static: Mapping[str, float],
        rate_dps: float,
        freq_scale: tuple[float, float] = (1.0, 1.0),
    ) -> tuple[tuple[float, float], float, np.ndarray, np.ndarray]:
        """What :meth:`matrices` computes before the amplitude springs: per axis
        ``m ω² − k_e`` (N/m), the centrifugal ``c m Ω²`` (N/m), ``C`` and ``G`` (a bent
        resonance's pieces change only the springs: :meth:`stiffness_matrix`)."""
        p = self.params
        omega = rate_dps * DEG_TO_RAD
        w = np.array([p.drive.omega0_rad_s * freq_scale[0], p.sense.omega0_rad_s * freq_scale[1]])
        q = np.array([p.drive.q, p.sense.q])
        k = (self.m * w**2 - self.electrostatic_springs(drives, u_static)).tolist()
        cent = p.centrifugal_factor * self.m * omega**2
        C = np.diag(self.m * w / q)
        g = 2.0 * p.angular_gain * self.m * omega
        G = np.array([[0.0, -g], [g, 0.0]])
        return (k[0], k[1]), cent, C, G

    def stiffness_matrix(
        self,
        k_pre: tuple[float, float],
        cent_n_per_m: float,
        amplitude_springs: tuple[float, float] = (0.0, 0.0),
    ) -> np.ndarray:
        """``K`` of :meth:`matrices` from its :meth:`matrix_parts` and the amplitude springs
        (N/m per axis): the same float operations in the same order."""
        k0 = (k_pre[0] + amplitude_springs[0]) - cent_n_per_m
        k1 = (k_pre[1] + amplitude_springs[1]) - cent_n_per_m
        kq = self.params.quadrature_coupling * math.sqrt(max(k0, 0.0) * max(k1, 0.0))
        return np.array([[k0, kq], [kq, k1]], dtype=float)

    def dynamic_matrix(
        self, omega_rad_s: float, K: np.ndarray, C: np.ndarray, G: np.ndarray
    ) -> np.ndarray:
        """D(ω) = K − ω² M + j ω (C + G)."""
        return K - omega_rad_s**2 * self.m * np.eye(2) + 1j * omega_rad_s * (C + G)

    def slow_flow(
        self, omega_rad_s: float, K: np.ndarray, C: np.ndarray, G: np.ndarray
    ) -> np.ndarray:
        """Λ = −(2 j ω M)⁻¹ D(ω): the envelope's relaxation matrix in the frame at ω."""
        return -self.dynamic_matrix(omega_rad_s, K, C, G) / (2j * omega_rad_s * self.m)

    def eigenfrequencies_hz(
        self,
        drives: Mapping[str, ElectrodeDrive] | None = None,
        rate_dps: float = 0.0,
        freq_scale: tuple[float, float] = (1.0, 1.0),
    ) -> tuple[float, float]:
        """Damped eigenfrequencies (low, high) of the coupled 2-DOF system, Hz.

        Roots of det(K + s (C + G) + s² M) = 0 (the quadratic eigenvalue problem).
        """
        drives = drives or {}
        u, _ = self.static_state(drives)
        K, C, G = self.matrices(drives, u, rate_dps, freq_scale)
        m = self.m
        a = np.zeros((4, 4))
        a[:2, 2:] = np.eye(2)
        a[2:, :2] = -K / m
        a[2:, 2:] = -(C + G) / m
        ev = np.linalg.eigvals(a)
        f = np.sort(np.abs(ev[ev.imag > 0].imag)) / (2 * math.pi)
        return float(f[0]), float(f[-1])

    def mode_frequencies_hz(
        self,
        drives: Mapping[str, ElectrodeDrive] | None = None,
        rate_dps: float = 0.0,
        *,
        damped: bool = False,
        amplitude_springs: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[float, float]:
        """(drive-mode, sense-mode) eigenfrequencies, Hz.

        ``amplitude_springs`` (N/m per axis, :meth:`amplitude_springs`) gives the frequencies
        of a resonance bent by its own motion (what a PLL locked on it tracks).

        ``damped=False`` (default) gives the natural frequencies of the conservative system
        (Coriolis kept, damping dropped): where a driven mode's velocity response peaks and its
        phase crosses −90°, i.e. what a resonance fit measures. ``damped=True`` gives the
        free-decay frequencies, lower by about f/(8Q²) (23 Hz on an aged cantilever, Q 14.7).
        Each eigenfrequency is named by its eigenvector: the one whose motion is mostly ``z``
        is the drive mode (naming by frequency fails once biasing moves one mode past the
        other).
        """
        drives = drives or {}
        u, _ = self.static_state(drives)
        K, C, G = self.matrices(drives, u, rate_dps, amplitude_springs=amplitude_springs)
        if not damped:
            C = np.zeros_like(C)
        m = self.m
        a = np.zeros((4, 4))
        a[:2, 2:] = np.eye(2)
        a[2:, :2] = -K / m
        a[2:, 2:] = -(C + G) / m
        ev, vec = np.linalg.eig(a)
        pos = [i for i in range(4) if ev[i].imag > 0]
        zshare = {i: abs(vec[0, i]) / max(np.abs(vec[:2, i]).sum(), 1e-300) for i in pos}
        f = {i: abs(ev[i].imag) / (2 * math.pi) for i in pos}
        if len(pos) == 2:
            i_z, i_x = sorted(pos, key=lambda i: -zshare[i])
            return float(f[i_z]), float(f[i_x])
        # past a pull-in only one mode still oscillates (or none): name it by its motion
        drive = next((f[i] for i in pos if zshare[i] >= 0.5), math.nan)
        sense = next((f[i] for i in pos if zshare[i] < 0.5), math.nan)
        return float(drive), float(sense)

    def orbit_frequencies_hz(
        self,
        drives: Mapping[str, ElectrodeDrive] | None = None,
        rate_dps: float = 0.0,
        *,
        amplitude_springs: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[float, float]:
        """Natural frequencies of the two eigenmodes named by their orbit, Hz.

        ``(f_plus, f_minus)``: ``plus`` is the eigenmode whose ``x`` motion leads ``z`` (phase
        of ``x/z`` in ``(0, π)``), ``minus`` the one where it lags. With matched modes under
        rate these are the two circular modes, ``f0 ± κΩ/2π`` — what a PLL on a circular
        drive tracks; the drive/sense naming of :meth:`mode_frequencies_hz` (by the larger
        axis) is then arbitrary. Damping dropped (where the phase crosses −90°). NaN where a
        mode no longer oscillates.
        """
        drives = drives or {}
        u, _ = self.static_state(drives)
        K, _C, G = self.matrices(drives, u, rate_dps, amplitude_springs=amplitude_springs)
        return linear_orbit_frequencies_hz(K, G, self.m)

    # ---------------------------------------------------------------- forcing
    def tones(self) -> list[Tone]:
        """Every tone the model tracks (both electrodes, harmonics 1 and 2)."""
        return [Tone(e, h) for e in ELECTRODES for h in HARMONICS]

    def phasor_frames(self, drives: Mapping[str, ElectrodeDrive]) -> tuple[int, ...]:
        """Per tone of :meth:`tones`, the phasor frame its envelope is written in.

        A tone's envelope ``X`` is referred to ``e^{j h θ_osc}`` of its electrode's
        oscillator (the electrode's phase shift is in its force), so the tones of one
        oscillator and harmonic share a frame and a frequency: they are one motion at that
        frequency, ``Σ X``. Every other tone (another oscillator or harmonic, an electrode
        not driven) is its own frame. Two oscillators set to one frequency stay apart: the
        die is not told their relative phase.
        """
        key = tuple(
            (name, d.osc, d.freq_hz > 0)
            for name in ELECTRODES
            if (d := drives.get(name)) is not None
        )
        hit = self._frames_cache.get(key)
        if hit is not None:
            return hit
        first: dict[tuple[int, int], int] = {}
        frames = []
        for ti, tone in enumerate(self.tones()):
            d = drives.get(tone.electrode)
            if d is None or d.freq_hz <= 0:
                frames.append(ti)
                continue
            frames.append(first.setdefault((d.osc, tone.harmonic), ti))
        out = self._frames_cache[key] = tuple(frames)
        return out

    def tone_force(
        self, tone: Tone, drives: Mapping[str, ElectrodeDrive], u_static: Mapping[str, float]
    ) -> np.ndarray:
        """Force coefficient 2-vector (two-sided) of a tone, N."""
        f = np.zeros(2, dtype=complex)
        d = drives.get(tone.electrode)
        if d is None:
            return f
        e = self.params.electrode(tone.electrode)
        if e.is_comb:
            half_c1 = 0.5 * e.dcdx_f_per_m
        else:
            gap = e.gap_m - u_static[tone.electrode]
            half_c1 = 0.5 * EPSILON_0_F_PER_M * e.area_m2 / gap**2
        _v0, a, _am = d.volt_lines()  # a = (Vac/2)·e^{jφ}
        v2 = d.vdc_v * 2 * a if tone.harmonic == 1 else a * a  # coefficients of V² at h ω
        f[_axis_index(e.axis)] = half_c1 * v2
        return f

    # ---------------------------------------------------------------- current
    def current_lines(
        self,
        drives: Mapping[str, ElectrodeDrive],
        n_osc: int = 2,
    ) -> list[CurrentLine]:
        """Every line of the port current (summed over electrodes), symbolic in the tones.

        Cached per drive configuration (the lines are pure functions of it).
        """
        key = (tuple(sorted(drives.items())), n_osc)
        hit = self._lines_cache.get(key)
        if hit is not None:
            return hit
        if len(self._lines_cache) > 256:
            self._lines_cache.clear()
        lines = self._current_lines(drives, n_osc)
        self._lines_cache[key] = lines
        return lines

    @staticmethod
    def _structure_key(drives: Mapping[str, ElectrodeDrive]) -> tuple[object, ...]:
        """What the line structure depends on: which electrodes are driven, how, on which
        oscillator (not the frequencies or voltages)."""
        return tuple(
            (name, d.osc, d.vdc_v != 0.0, d.vac_pk_v != 0.0)
            for name in ELECTRODES
            if (d := drives.get(name)) is not None
        )

    def _line_structure(
        self, drives: Mapping[str, ElectrodeDrive], n_osc: int
    ) -> list[tuple[str, int, tuple[tuple[int, int, bool], ...], tuple[int, ...], float]]:
        """Every product term of C(u)·V: (electrode, voltage line k, factors, phase vector,
        multiplicity), before frequencies and voltages are put in."""
        tones = self.tones()
        out: list[tuple[str, int, tuple[tuple[int, int, bool], ...], tuple[int, ...], float]] = []
        for name in ELECTRODES:
            d = drives.get(name)
            if d is None or (d.vdc_v == 0.0 and d.vac_pk_v == 0.0):
                continue
            ax = _axis_index(self.params.electrode(name).axis)
            ks = [0, 1, -1] if d.vac_pk_v else [0]
            # displacement lines on this electrode's axis: (+tone) and (−tone, conjugated)
            xlines: list[tuple[tuple[int, ...], tuple[int, int, bool]]] = []
            for ti, t in enumerate(tones):
                td = drives.get(t.electrode)
                if td is None:
                    continue
                vec = [0] * n_osc
                vec[td.osc] = t.harmonic
                xlines.append((tuple(vec), (ti, ax, False)))
                xlines.append((tuple(-v for v in vec), (ti, ax, True)))
            combos: list[tuple[tuple[tuple[int, int, bool], ...], tuple[int, ...]]] = [
                ((), tuple([0] * n_osc))
            ]
            combos += [((xl[1],), xl[0]) for xl in xlines]
            combos += [
                ((a[1], b[1]), tuple(i + j for i, j in zip(a[0], b[0], strict=True)))
                for a, b in itertools.combinations_with_replacement(xlines, 2)
            ]
            for factors, vec_x in combos:
                mult = float(self._c_factor(len(factors), factors).real)
                for k in ks:
                    vec = list(vec_x)
                    vec[d.osc] += k
                    out.append((name, k, factors, tuple(vec), mult))
        return out

    @staticmethod
    def _osc_freqs(drives: Mapping[str, ElectrodeDrive], n_osc: int) -> np.ndarray:
        f = np.zeros(n_osc)
        for d in drives.values():
            f[d.osc] = d.freq_hz
        return f

    def _current_lines(self, drives: Mapping[str, ElectrodeDrive], n_osc: int) -> list[CurrentLine]:
        f_osc = self._osc_freqs(drives, n_osc)
        out: list[CurrentLine] = []
        for name, k, factors, vec, mult in self._line_structure(drives, n_osc):
            f = float(np.dot(vec, f_osc))
            if f <= 0.0:
                continue  # keep positive-frequency lines (the rest are conjugates)
            d = drives[name]
            vk = d.volt_lines()[k % 3]
            out.append(
                CurrentLine(
                    electrode=name,
                    freq_hz=f,
                    phase_vector=vec,
                    gain=1j * 2 * math.pi * f * vk * mult,
                    factors=factors,
                )
            )
        return out

    @staticmethod
    def _c_factor(order: int, factors: tuple[tuple[int, int, bool], ...]) -> complex:
        """Multiplicity of a term of the expansion: (δ1 + δ2)² = δ1² + 2 δ1 δ2 + δ2²."""
        if order < 2:
            return complex(1.0)
        a, b = factors
        return complex(1.0 if a == b else 2.0)

    def capacitance_coefficients(self, electrode: str, u_static_m: float) -> tuple[float, ...]:
        """(C_s, C1, C2) of C(u) ≈ C_s + C1 δ + C2 δ² about the static gap (a comb's is
        exact: ``C_s = C_rest + (dC/dx) u``, ``C1 = dC/dx``, ``C2 = 0``)."""
        e = self.params.electrode(electrode)
        if e.is_comb:
            return (e.parasitic_f + e.dcdx_f_per_m * u_static_m, e.dcdx_f_per_m, 0.0)
        gap = e.gap_m - u_static_m
        eps_a = EPSILON_0_F_PER_M * e.area_m2
        return (e.parasitic_f + eps_a / gap, eps_a / gap**2, eps_a / gap**3)

    # ---------------------------------------------------------------- steady state
    def steady_state(
        self,
        drives: Mapping[str, ElectrodeDrive],
        rate_dps: float = 0.0,
        freq_scale: tuple[float, float] = (1.0, 1.0),
    ) -> SteadyState:
        """Steady-state response to constant drives (the envelopes at rest)."""
        u, stuck = self.static_state(drives)
        amp = (0.0, 0.0)
        x = np.zeros((len(self.tones()), 2), dtype=complex)
        frames = self.phasor_frames(drives)
        for _ in range(40):  # fixed point on the amplitude-dependent spring
            K, C, G = self.matrices(
                drives, u, rate_dps, freq_scale, self.amplitude_springs(drives, u, amp)
            )
            x = self._tone_responses(drives, u, K, C, G, stuck)
            new = dominant_amplitudes(x, frames)
            if max(abs(n - o) for n, o in zip(new, amp, strict=True)) <= 1e-9 * max(
                max(new), 1e-30
            ):
                break
            amp = tuple(0.5 * (n + o) for n, o in zip(new, amp, strict=True))  # type: ignore[assignment]
        return SteadyState(self, dict(drives), u, x, stuck)

    def _tone_responses(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u: Mapping[str, float],
        K: np.ndarray,
        C: np.ndarray,
        G: np.ndarray,
        stuck: bool,
    ) -> np.ndarray:
        x = np.zeros((len(self.tones()), 2), dtype=complex)
        for ti, t in enumerate(self.tones()):
            d = drives.get(t.electrode)
            if stuck or d is None or d.freq_hz <= 0:
                continue
            w = 2 * math.pi * t.harmonic * d.freq_hz
            x[ti] = np.linalg.solve(self.dynamic_matrix(w, K, C, G), self.tone_force(t, drives, u))
        return x

    def select_lines(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u_static: Mapping[str, float],
        ref_vec: tuple[int, ...],
        w_osc: tuple[float, ...],
        tc_s: float,
        dt_s: float,
        n_osc: int = 2,
    ) -> LineSelection | None:
        """Lines a demodulator at phase vector ``ref_vec`` sees (cached); None if none.

        A line counts when its phase vector equals the reference, or when its frequency
        offset is resolved by the grid (``|Δω| dt < 0.5``) and not crushed by the filter
        (``|Δω| tc < 200``).
        """
        key = (
            tuple(sorted(drives.items())),
            tuple(sorted(u_static.items())),
            ref_vec,
            w_osc,
            tc_s,
            dt_s,
            n_osc,
        )
        cache = self._select_cache
        if key in cache:
            return cache[key]
        tab = self._line_table(drives, n_osc)
        sel = None
        if tab is not None:
            pv, kk, mult, order, elec, fa, fb = tab
            f_line = pv @ self._osc_freqs(drives, n_osc)
            dvec = pv - np.array(ref_vec)
            exact = ~dvec.any(axis=1)
            dw = dvec @ np.array(w_osc)
            near = (np.abs(dw) * dt_s < 0.5) & (np.abs(dw) * tc_s < 200.0)
            keep = (f_line > 0.0) & (exact | near)
            if keep.any():
                caps = np.array(
                    [self.capacitance_coefficients(name, u_static[name]) for name in ELECTRODES]
                )  # (electrode, order)
                volts = electrode_volts(drives)
                idx = np.flatnonzero(keep)
                gains = (
                    1j
                    * 2
                    * math.pi
                    * f_line[idx]
                    * volts[elec[idx], kk[idx] % 3]
                    * mult[idx]
                    * caps[elec[idx], order[idx]]
                )
                ex = exact[idx]
                sel = LineSelection(
                    gains=gains.astype(complex),
                    factor_a=fa[idx],
                    factor_b=fb[idx],
                    static=np.flatnonzero(ex),
                    rotating=np.flatnonzero(~ex),
                    dvec=dvec[idx][~ex].astype(float),
                    dw=dw[idx][~ex],
                )
        if len(cache) > 256:
            cache.clear()
        cache[key] = sel
        return sel

    def _line_table(
        self, drives: Mapping[str, ElectrodeDrive], n_osc: int
    ) -> tuple[np.ndarray, ...] | None:
        """The line structure as arrays (cached per structure, whatever the frequencies and
        voltages): phase vectors, voltage-line index k, multiplicity, expansion order,
        electrode index, and the two factor rows."""
        key = (self._structure_key(drives), n_osc)
        if key in self._table_cache:
            return self._table_cache[key]
        lines = self._line_structure(drives, n_osc)
        out: tuple[np.ndarray, ...] | None = None
        if lines:
            n_x = len(self.tones()) * 2
            fa, fb = [], []
            for _, _, factors, _, _ in lines:
                idx = [1 + ti * 2 + ai + (n_x if conj else 0) for ti, ai, conj in factors]
                idx += [0] * (2 - len(idx))
                fa.append(idx[0])
                fb.append(idx[1])
            out = (
                np.array([ln[3] for ln in lines], dtype=int),
                np.array([ln[1] for ln in lines], dtype=int),
                np.array([ln[4] for ln in lines], dtype=float),
                np.array([len(ln[2]) for ln in lines], dtype=int),
                np.array([ELECTRODES.index(ln[0]) for ln in lines], dtype=int),
                np.array(fa, dtype=int),
                np.array(fb, dtype=int),
            )
        if len(self._table_cache) > 64:
            self._table_cache.clear()
        self._table_cache[key] = out
        return out

    def line_gains(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u_static: Mapping[str, float],
        n_osc: int = 2,
    ) -> LineGains | None:
        """Every line of :meth:`_line_table` with its gain but for the frequency factor.

        ``(pv, base, fa, fb)``: a line's gain is ``base · f_line`` with ``f_line = pv · f_osc``
        (``j 2π · voltage line · multiplicity · capacitance coefficient``, as in
        :meth:`select_lines`). Cached per structure, voltages and static gaps, whatever the
        frequencies (a sweep's points share one); None without lines.
        """
        key = (
            self._structure_key(drives),
            tuple(
                (name, d.vdc_v, d.vac_pk_v, d.phase_rad)
                for name in ELECTRODES
                if (d := drives.get(name)) is not None
            ),
            tuple(sorted(u_static.items())),
            n_osc,
        )
        cache = self._gains_cache
        if key in cache:
            return cache[key]
        tab = self._line_table(drives, n_osc)
        out: LineGains | None = None
        if tab is not None:
            pv, kk, mult, order, elec, fa, fb = tab
            caps = np.array(
                [self.capacitance_coefficients(name, u_static[name]) for name in ELECTRODES]
            )
            volts = electrode_volts(drives)
            base = 1j * 2 * math.pi * volts[elec, kk % 3] * mult * caps[elec, order]
            out = (
                np.ascontiguousarray(pv, dtype=np.int64),
                np.ascontiguousarray(base, dtype=complex),
                np.ascontiguousarray(fa, dtype=np.int64),
                np.ascontiguousarray(fb, dtype=np.int64),
            )
        if len(cache) > 256:
            cache.clear()
        cache[key] = out
        return out

    def osc_freqs(self, drives: Mapping[str, ElectrodeDrive], n_osc: int) -> np.ndarray:
        """The drives' oscillator frequencies (what the lines' frequencies are made of)."""
        return self._osc_freqs(drives, n_osc)

    def line_values(
        self,
        drives: Mapping[str, ElectrodeDrive],
        u_static: Mapping[str, float],
        x: np.ndarray,
        n_osc: int = 2,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Phase vectors ``(L, n_osc)`` and coefficients ``(L,)`` of every positive-frequency
        line for tone envelopes ``x`` (n_tones, 2): :meth:`current_lines` evaluated by
        :meth:`evaluate_lines`, from the cached structure table (no per-frequency lines)."""
        key = (tuple(sorted(drives.items())), tuple(sorted(u_static.items())), n_osc)
        hit = self._values_cache.get(key)
        if hit is None:
            tab = self._line_table(drives, n_osc)
            if tab is None:
                return np.zeros((0, n_osc), dtype=int), np.zeros(0, dtype=complex)
            pv, kk, mult, order, elec, fa, fb = tab
            f_line = pv @ self._osc_freqs(drives, n_osc)
            k = np.flatnonzero(f_line > 0.0)
            caps = np.array([self.capacitance_coefficients(nm, u_static[nm]) for nm in ELECTRODES])
            volts = electrode_volts(drives)
            gains = (
                1j * 2 * math.pi * f_line[k] * volts[elec[k], kk[k] % 3] * mult[k]
                * caps[elec[k], order[k]]
            )  # fmt: skip
            if len(self._values_cache) > 64:
                self._values_cache.clear()
            hit = self._values_cache[key] = (pv[k], gains, fa[k], fb[k])
        pv_k, gains, fa_k, fb_k = hit
        flat = x.reshape(-1)
        rows = np.concatenate([[1.0 + 0j], flat, np.conj(flat)])
        return pv_k, gains * rows[fa_k] * rows[fb_k]

    def evaluate_lines(
        self,
        lines: list[CurrentLine],
        x: np.ndarray,
        u_static: Mapping[str, float],
    ) -> np.ndarray:
        """Coefficients of ``lines`` for tone envelopes ``x`` of shape (n_tones, 2[, N])."""
        out = []
        tail = x.shape[2:]
        caps = {name: self.capacitance_coefficients(name, u_static[name]) for name in ELECTRODES}
        for ln in lines:
            c = caps[ln.electrode]
            val: complex | np.ndarray = ln.gain * c[len(ln.factors)]
            for ti, ai, conj in ln.factors:
                xv = x[ti, ai]
                val = val * (np.conj(xv) if conj else xv)
            out.append(np.broadcast_to(val, tail))
        return np.array(out)


@dataclass(frozen=True)
class LineSelection:
    """The current lines one demodulator sees, pre-arranged for vectorised evaluation.

    ``factor_a``/``factor_b`` index rows of ``[1, X..., conj(X)...]`` (the flattened tone
    envelopes), so a line's value is ``gain · S[a] · S[b]``.
    """

    gains: np.ndarray
    factor_a: np.ndarray
    factor_b: np.ndarray
    static: np.ndarray  # indices of lines exactly at the reference (no rotation)
    rotating: np.ndarray  # indices of nearby lines that rotate at dw
    dvec: np.ndarray  # (n_rotating, n_osc) phase-vector differences
    dw: np.ndarray  # (n_rotating,) rad/s

    def evaluate(self, x: np.ndarray) -> np.ndarray:
        """Line values for envelopes ``x`` of shape (n_tones, 2, N)."""
        flat = x.reshape(-1, x.shape[-1])
        n_x = flat.shape[0]
        rows = np.union1d(self.factor_a, self.factor_b)
        stack = np.empty((rows.size, flat.shape[1]), dtype=complex)
        pos = np.empty(2 * n_x + 1, dtype=int)
        for k, r in enumerate(rows):  # only the rows some line uses (a handful)
            pos[r] = k
            if r == 0:
                stack[k] = 1.0
            elif r <= n_x:
                stack[k] = flat[r - 1]
            else:
                stack[k] = np.conj(flat[r - 1 - n_x])
        a = stack[pos[self.factor_a]]
        b = stack[pos[self.factor_b]]
        return np.asarray(self.gains[:, None] * a * b)


@dataclass
class SteadyState:
    """Steady-state tones of a die under constant drives."""

    model: GyroModel
    drives: dict[str, ElectrodeDrive]
    u_static: dict[str, float]
    x: np.ndarray  # (n_tones, 2)
    contact: bool

    def current_coefficient(self, freq_hz: float, *, rel_tol: float = 1e-9) -> complex:
        """Two-sided coefficient of the port current at ``freq_hz`` (A)."""
        lines = self.model.current_lines(self.drives)
        vals = self.model.evaluate_lines(lines, self.x, self.u_static)
        tot = 0j
        for ln, v in zip(lines, vals, strict=True):
            if abs(ln.freq_hz - freq_hz) <= rel_tol * max(freq_hz, 1.0):
                tot += complex(v)
        return tot

    def displacement_coefficient(self, axis: str, freq_hz: float) -> complex:
        """Two-sided displacement coefficient of ``axis`` at ``freq_hz`` (m)."""
        ai = _axis_index(axis)
        tot = 0j
        for ti, t in enumerate(self.model.tones()):
            d = self.drives.get(t.electrode)
            if d is not None and math.isclose(t.harmonic * d.freq_hz, freq_hz, rel_tol=1e-9):
                tot += complex(self.x[ti, ai])
        return tot


def linear_orbit_frequencies_hz(
    K: np.ndarray, G: np.ndarray, mass_kg: float
) -> tuple[float, float]:
    """The orbit pair ``(f_plus, f_minus)`` of stiffness ``K`` and gyroscopic ``G`` from the
    4×4 eigenproblem, Hz (damping dropped): :meth:`GyroModel.orbit_frequencies_hz` of the
    matrices it builds, and a truth row's at rest (given the matrices it has already made).
    ``plus``: the eigenmode whose ``x`` leads ``z`` (phase of ``x/z`` in ``(0, π)``).
    """
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = -K / mass_kg
    a[2:, 2:] = -G / mass_kg
    ev, vec = np.linalg.eig(a)
    plus, minus = math.nan, math.nan
    for i in range(4):
        if ev[i].imag <= 0:
            continue
        f = float(abs(ev[i].imag) / (2 * math.pi))
        z, x = vec[0, i], vec[1, i]
        lead = float(np.angle(x / z)) if abs(z) > 1e-300 else math.pi / 2
        if 0.0 < lead < math.pi and math.isnan(plus):
            plus = f
        elif math.isnan(minus):
            minus = f
        else:
            plus = f
    return plus, minus
