"""Time-domain "truth" solver: the full nonlinear 2-DOF ODE of docs/physics.md.

This model is deliberately independent of the fast envelope / harmonic-balance model
(``sim_backend/_gyro.py``): it integrates the equations of motion with the actual electrode
waveforms and demodulates the port current digitally, so the two can be cross-checked.

Equations (SI, ``docs/physics.md``)::

    m z'' + c_z z' + (k_z − χ m Ω²) z + k_q x − 2 κ m Ω x' = F_b(z, V_b(t))
    m x'' + c_x x' + (k_x − χ m Ω²) x + k_q z + 2 κ m Ω z' = F_s(x, V_s(t))
    F_e(u, V) = ε0 A_e V² / (2 (g_e − u)²)          (towards the electrode, u → g_e)
    i_e = d/dt[(Cp_e + ε0 A_e / (g_e − u)) V_e]
        = ε0 A_e u' V_e / (g_e − u)² + (Cp_e + ε0 A_e / (g_e − u)) V_e'
    i_TA = i_bottom + i_side

The bottom electrode acts on ``z`` (drive mode), the side electrode on ``x`` (sense mode).

Conventions
-----------
* Drives: ``V_e(t) = vdc_v + vac_pk_v cos(2π freq_hz t + phase_rad)`` is the voltage *at the
  electrode* (after any amplifier); the proof mass is at the TA's virtual ground. An electrode
  missing from ``drives`` is at 0 V.
* Rate: ``rate_dps`` in °/s (a constant or a function of time in s), ``Ω = rate_dps · π/180``.
* Fourier coefficients are **two-sided**: a signal ``s(t) ≈ c e^{jωt} + c* e^{−jωt} + …`` has
  coefficient ``c`` at ``ω``, i.e. the amplitude of that component is ``2|c|`` and its rms value
  ``√2|c|`` (the HF2 reports ``Z = √2 · G · c``). The same convention is used for the current
  (:meth:`TimeDomainResult.coefficient`) and for any other record, e.g. the displacement
  (:meth:`TimeDomainResult.coefficient_of`). ``c = (1/N) Σ_k s(t_k) e^{−jω t_k}`` over the
  ``N`` samples of the window, with the absolute time ``t_k`` (phase referenced to ``t = 0``,
  where the drive phases are defined).
* Demodulation window: an integer number of periods of ``freq_hz`` ending at the last sample,
  inside ``[t_start_s, end]`` (default: the last 25 % of the record). The window length is
  chosen as the longest one that is *also* an integer number of periods of every AC drive
  frequency, so that the drive tones, their harmonics and intermodulation products (e.g. the
  large 1ω feedthrough when demodulating 3ω or 5ω) do not leak. The time step makes every
  drive period an integer number of steps for the highest drive frequency (and for any drive
  commensurate with it); if no such common window exists, the window is an integer number of
  periods of ``freq_hz`` alone (rounded to whole samples).
* Time step: ``dt = 1 / (samples_per_period · f_ref)`` with ``f_ref = K · f_max``, ``f_max``
  the highest AC drive frequency and ``K = max(5, ceil(2 f_mode,max / f_max))`` — i.e. at
  least ``samples_per_period`` steps per period of the 5th harmonic of the highest drive, and
  at least ``2 · samples_per_period`` steps per period of the faster mode. Without AC drives
  ``f_ref = 2 f_mode,max``. ``samples_per_period`` must be >= 20.
* Integrator: classical fixed-step RK4 (pure Python floats; see :func:`simulate` for speed).
* Contact: integration stops as soon as the plate reaches an electrode gap (``z >= g_b`` or
  ``x >= g_s``, checked at the end of every step and at the RK4 stage positions). The result
  then has ``contact=True``, ``contact_time_s`` (resolved to about one step) and the records
  end at the last sample before contact. Motion away from an electrode is unbounded. There
  is no separate "static equilibrium exists" test: above the static pull-in the plate simply
  runs into the gap. Note that a DC *step* applied to a plate at rest overshoots and sticks
  already from the dynamic pull-in voltage ≈ sqrt(27/32) · Vpi ≈ 0.92 Vpi (lightly damped),
  whereas a quasi-static approach (``initial_state`` at the equilibrium) holds up to Vpi.
* The current is computed analytically from the integrated state (``u``, ``u'``) and the
  analytic ``V_e``, ``V_e'`` — never by differentiating samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from labgyro.catalog import EPSILON_0_F_PER_M
from sim_backend._gyro_params import GyroParams

__all__ = [
    "ELECTRODES",
    "ElectrodeDrive",
    "TimeDomainResult",
    "simulate",
    "step_size_s",
]

ELECTRODES = ("bottom", "side")
HARMONIC_REACH = 5  # the step resolves this harmonic of the highest drive frequency
MODE_OVERSAMPLING = 2  # ... and this multiple of the highest mode frequency
MIN_SAMPLES_PER_PERIOD = 20
_COHERENCE_TOL_CYCLES = 1e-7
_SEARCH_CHUNK = 1 << 16


@dataclass(frozen=True)
class ElectrodeDrive:
    """Voltage at one electrode, ``V(t) = vdc_v + vac_pk_v cos(2π freq_hz t + phase_rad)``.

    Attributes
    ----------
    vdc_v : float
        DC bias at the electrode (V).
    vac_pk_v : float
        AC amplitude (V peak).
    freq_hz : float
        AC frequency (Hz).
    phase_rad : float
        AC phase at ``t = 0`` (rad).
    """

    vdc_v: float = 0.0
    vac_pk_v: float = 0.0
    freq_hz: float = 0.0
    phase_rad: float = 0.0

    @property
    def is_ac(self) -> bool:
        """True if the drive has an AC component at a non-zero frequency."""
        return self.vac_pk_v != 0.0 and self.freq_hz > 0.0

    def voltage(self, t_s: np.ndarray) -> np.ndarray:
        """``V(t)`` at the times ``t_s`` (s)."""
        w = 2.0 * math.pi * self.freq_hz
        return self.vdc_v + self.vac_pk_v * np.cos(w * t_s + self.phase_rad)

    def voltage_rate(self, t_s: np.ndarray) -> np.ndarray:
        """``dV/dt`` at the times ``t_s`` (V/s)."""
        w = 2.0 * math.pi * self.freq_hz
        return -self.vac_pk_v * w * np.sin(w * t_s + self.phase_rad)


@dataclass(frozen=True, eq=False)
class TimeDomainResult:
    """Records of one time-domain run (sampled at every RK4 step, ``t_s[k] = k · dt_s``).

    Attributes
    ----------
    t_s : numpy.ndarray
        Sample times (s).
    z_m, x_m : numpy.ndarray
        Drive-mode (towards the bottom electrode) and sense-mode (towards the side electrode)
        displacements (m).
    current_a : numpy.ndarray
        Port current ``i_TA`` = sum of the electrode currents (A).
    contact : bool
        True if the plate reached an electrode gap (the records stop just before).
    contact_time_s : float or None
        When it did (about one step resolution).
    dt_s : float
        Integration step (s).
    drive_freqs_hz : tuple of float
        AC drive frequencies of the run (used to choose leakage-free demodulation windows).
    """

    t_s: np.ndarray
    z_m: np.ndarray
    x_m: np.ndarray
    current_a: np.ndarray
    contact: bool
    contact_time_s: float | None
    dt_s: float = 0.0
    drive_freqs_hz: tuple[float, ...] = ()

    def coefficient(self, freq_hz: float, *, t_start_s: float | None = None) -> complex:
        """Two-sided Fourier coefficient of the port current at ``freq_hz``.

        Parameters
        ----------
        freq_hz : float
            Frequency (Hz) of the component.
        t_start_s : float, optional
            Earliest time of the window (default: the last 25 % of the record).

        Returns
        -------
        complex
            ``c`` with ``i(t) ≈ c e^{jωt} + conj`` (A); ``2|c|`` is the amplitude.
        """
        return self.coefficient_of(self.current_a, freq_hz, t_start_s=t_start_s)

    def coefficient_of(
        self, signal: np.ndarray, freq_hz: float, *, t_start_s: float | None = None
    ) -> complex:
        """Two-sided Fourier coefficient of any record (e.g. ``z_m``) at ``freq_hz``.

        The window is an integer number of periods of ``freq_hz`` (and, where possible, of
        every AC drive frequency) ending at the last sample and starting no earlier than
        ``t_start_s`` (default: the last 25 % of the record).

        Parameters
        ----------
        signal : numpy.ndarray
            Samples on ``t_s``.
        freq_hz : float
            Frequency (Hz); 0 gives the mean over the window.
        t_start_s : float, optional
            Earliest time of the window.

        Returns
        -------
        complex
            ``c`` with ``s(t) ≈ c e^{jωt} + conj``.
        """
        s = np.asarray(signal, dtype=float)
        if s.shape != self.t_s.shape:
            raise ValueError("signal must be sampled on t_s")
        n = len(s)
        if t_start_s is None:
            k0 = math.floor(0.75 * (n - 1))
        else:
            k0 = math.ceil(t_start_s / self.dt_s - 1e-9) if self.dt_s > 0 else 0
            k0 = min(max(k0, 0), n - 1)
        n_avail = n - k0
        length = self._window_length(freq_hz, n_avail)
        seg = s[n - length :]
        t = self.t_s[n - length :]
        w = 2.0 * math.pi * freq_hz
        return complex(np.dot(seg, np.exp(-1j * w * t)) / length)

    def envelope(self, freq_hz: float, window_periods: int) -> tuple[np.ndarray, np.ndarray]:
        """Sliding-window demodulated current coefficient versus time.

        See :meth:`envelope_of`.
        """
        return self.envelope_of(self.current_a, freq_hz, window_periods)

    def envelope_of(
        self, signal: np.ndarray, freq_hz: float, window_periods: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sliding-window two-sided coefficient of a record at ``freq_hz`` (for transients).

        Parameters
        ----------
        signal : numpy.ndarray
            Samples on ``t_s``.
        freq_hz : float
            Demodulation frequency (Hz), > 0.
        window_periods : int
            Window length in periods of ``freq_hz`` (rounded to whole samples).

        Returns
        -------
        t_s, c : numpy.ndarray
            Time of the *end* of each window and the coefficient over that window (the
            rectangular window delays the envelope by about half its length).
        """
        if freq_hz <= 0 or window_periods < 1:
            raise ValueError("need freq_hz > 0 and window_periods >= 1")
        s = np.asarray(signal, dtype=float)
        if s.shape != self.t_s.shape:
            raise ValueError("signal must be sampled on t_s")
        length = round(window_periods / (freq_hz * self.dt_s))
        if length > len(s) or length < 1:
            raise ValueError("record shorter than the window")
        prod = s * np.exp(-2j * math.pi * freq_hz * self.t_s)
        csum = np.concatenate(([0.0 + 0.0j], np.cumsum(prod)))
        c = (csum[length:] - csum[:-length]) / length
        return self.t_s[length - 1 :], c

    def _window_length(self, freq_hz: float, n_avail: int) -> int:
        """Longest leakage-free window (samples) of at most ``n_avail`` samples."""
        if n_avail < 1:
            raise ValueError("empty record")
        if freq_hz < 0:
            raise ValueError("freq_hz must be >= 0")
        tones = [f for f in self.drive_freqs_hz if f > 0]
        if freq_hz > 0:
            tones = [freq_hz, *tones]
        if not tones:
            return n_avail
        cps = np.asarray(tones) * self.dt_s  # cycles per sample of each tone
        need_period = freq_hz > 0
        # longest window coherent with every tone, else with freq_hz alone (chunked search
        # from the longest candidate down; the hit is normally in the first chunk)
        for columns in (slice(None), slice(0, 1)):
            for top in range(n_avail, 0, -_SEARCH_CHUNK):
                lengths = np.arange(top, max(top - _SEARCH_CHUNK, 0), -1)
                cycles = lengths[:, None] * cps[None, columns]
                ok = np.max(np.abs(cycles - np.rint(cycles)), axis=1) < _COHERENCE_TOL_CYCLES
                if need_period:
                    ok &= np.rint(lengths * cps[0]) >= 1
                if ok.any():
                    return int(lengths[int(np.argmax(ok))])
            if not need_period:
                return n_avail
        periods = math.floor(n_avail * cps[0])
        if periods < 1:
            raise ValueError("window shorter than one period of freq_hz")
        return max(1, min(n_avail, round(periods / cps[0])))


def step_size_s(
    params: GyroParams,
    drives: Mapping[str, ElectrodeDrive],
    samples_per_period: int = 24,
) -> float:
    """The RK4 step :func:`simulate` uses (see the module docstring for the rule).

    Parameters
    ----------
    params : GyroParams
        The die.
    drives : Mapping[str, ElectrodeDrive]
        Electrode voltages keyed by electrode name.
    samples_per_period : int
        Steps per period of the reference frequency ``f_ref``.

    Returns
    -------
    float
        ``1 / (samples_per_period · f_ref)`` (s).
    """
    if samples_per_period < MIN_SAMPLES_PER_PERIOD:
        raise ValueError(f"samples_per_period must be >= {MIN_SAMPLES_PER_PERIOD}")
    f_mode = max(params.drive.f0_hz, params.sense.f0_hz)
    f_drive = max((d.freq_hz for d in drives.values() if d.is_ac), default=0.0)
    if f_drive > 0:
        mult = max(HARMONIC_REACH, math.ceil(MODE_OVERSAMPLING * f_mode / f_drive))
        f_ref = mult * f_drive
    else:
        f_ref = MODE_OVERSAMPLING * f_mode
    return 1.0 / (samples_per_period * f_ref)


def simulate(
    params: GyroParams,
    drives: Mapping[str, ElectrodeDrive],
    *,
    duration_s: float,
    rate_dps: float | Callable[[float], float] = 0.0,
    samples_per_period: int = 24,
    initial_state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
) -> TimeDomainResult:
    """Integrate the nonlinear 2-DOF equations of motion with fixed-step RK4.

    Parameters
    ----------
    params : GyroParams
        The die (modes, electrodes, κ, χ, ε_q).
    drives : Mapping[str, ElectrodeDrive]
        Voltages at the electrodes, keyed ``"bottom"`` / ``"side"``; missing ones are at 0 V.
    duration_s : float
        Length of the run (rounded up to a whole number of steps).
    rate_dps : float or callable
        Rate about the beam axis in °/s, constant or a function of time (s).
    samples_per_period : int
        Steps per period of the reference frequency (>= 20; see :func:`step_size_s`).
    initial_state : tuple of float
        ``(z, z', x, x')`` at ``t = 0`` (m, m/s).

    Returns
    -------
    TimeDomainResult
        Records at every step and the contact flag.

    Notes
    -----
    The loop runs on Python floats (no compiled code is available); it does about
    4.5–5 × 10⁵ RK4 steps per second on one core. Keep runs short by using moderate Q
    (``dataclasses.replace`` on the modes) and/or an ``initial_state`` near the expected
    motion.
    """
    _check_inputs(params, drives, duration_s)
    eb, es = params.bottom, params.side
    dt = step_size_s(params, drives, samples_per_period)
    n_steps = max(1, math.ceil(duration_s / dt - 1e-9))
    # everything that depends only on time, on the half-step grid t = j dt/2
    t_half = np.arange(2 * n_steps + 1) * (0.5 * dt)
    none = ElectrodeDrive()
    db, ds = drives.get("bottom", none), drives.get("side", none)
    tab = _tables(params, db, ds, t_half, rate_dps)
    zs, vzs, xs, vxs, contact_time = _rk4(tab, initial_state, dt, n_steps)
    z_a, vz_a = np.array(zs), np.array(vzs)
    x_a, vx_a = np.array(xs), np.array(vxs)
    t = t_half[: 2 * len(zs) - 1 : 2]
    current = _electrode_current(
        eb.area_m2, eb.gap_m, eb.parasitic_f, z_a, vz_a, db, t
    ) + _electrode_current(es.area_m2, es.gap_m, es.parasitic_f, x_a, vx_a, ds, t)
    return TimeDomainResult(
        t_s=t,
        z_m=z_a,
        x_m=x_a,
        current_a=current,
        contact=contact_time is not None,
        contact_time_s=contact_time,
        dt_s=dt,
        drive_freqs_hz=tuple(d.freq_hz for d in (db, ds) if d.is_ac),
    )


def _electrode_current(
    area_m2: float,
    gap_m: float,
    parasitic_f: float,
    u: np.ndarray,
    du: np.ndarray,
    drive: ElectrodeDrive,
    t: np.ndarray,
) -> np.ndarray:
    """``d/dt[(Cp + ε0 A/(g − u)) V]`` from the state and the analytic ``V``, ``V'``."""
    ea = EPSILON_0_F_PER_M * area_m2
    gu = gap_m - u
    return ea * du / (gu * gu) * drive.voltage(t) + (parasitic_f + ea / gu) * drive.voltage_rate(t)


def _check_inputs(
    params: GyroParams, drives: Mapping[str, ElectrodeDrive], duration_s: float
) -> None:
    unknown = set(drives) - set(ELECTRODES)
    if unknown:
        raise ValueError(f"unknown electrode(s) {sorted(unknown)}; use {ELECTRODES}")
    if not duration_s > 0:
        raise ValueError("duration_s must be > 0")
    if params.bottom.axis != "z" or params.side.axis != "x":
        raise ValueError("the bottom electrode must act on z and the side electrode on x")
    if params.bottom.is_comb or params.side.is_comb:
        raise ValueError(
            f"{params.device_id}: the time-domain solver integrates parallel-plate electrodes "
            "only (a comb's law is checked against its analytic response, tests/sim_backend/"
            "test_comb.py)"
        )


@dataclass(frozen=True)
class _Tables:
    """The equations' coefficients per unit mass, on the half-step grid where they vary."""

    pb: list[float]  # ε0 A_b V_b² / 2m
    ps: list[float]  # ε0 A_s V_s² / 2m
    kz: list[float]  # ω_z² − χΩ²
    kx: list[float]  # ω_x² − χΩ²
    gm: list[float]  # 2κΩ (Coriolis)
    cz: float
    cx: float
    kq: float  # quadrature stiffness / m
    gb: float  # gaps (m)
    gs: float


def _tables(
    params: GyroParams,
    db: ElectrodeDrive,
    ds: ElectrodeDrive,
    t_half: np.ndarray,
    rate_dps: float | Callable[[float], float],
) -> _Tables:
    eb, es = params.bottom, params.side
    m = params.mass_kg
    deg = math.pi / 180.0
    if callable(rate_dps):
        om = np.array([float(rate_dps(float(t))) for t in t_half]) * deg
    else:
        om = np.full(t_half.shape, float(rate_dps) * deg)
    chi, kappa = params.centrifugal_factor, params.angular_gain
    wz, wx = params.drive.omega0_rad_s, params.sense.omega0_rad_s
    return _Tables(
        pb=(EPSILON_0_F_PER_M * eb.area_m2 / (2.0 * m) * db.voltage(t_half) ** 2).tolist(),
        ps=(EPSILON_0_F_PER_M * es.area_m2 / (2.0 * m) * ds.voltage(t_half) ** 2).tolist(),
        kz=(wz * wz - chi * om * om).tolist(),
        kx=(wx * wx - chi * om * om).tolist(),
        gm=(2.0 * kappa * om).tolist(),
        cz=wz / params.drive.q,
        cx=wx / params.sense.q,
        kq=params.quadrature_n_per_m / m,
        gb=eb.gap_m,
        gs=es.gap_m,
    )


def _rk4(
    tab: _Tables,
    initial_state: tuple[float, float, float, float],
    dt: float,
    n_steps: int,
) -> tuple[list[float], list[float], list[float], list[float], float | None]:
    """Fixed-step RK4 on Python floats (unrolled: the hot loop), stopping at contact.

    Returns the states ``z, z', x, x'`` at every step and the contact time (None: none).
    """
    pb, ps, kz_l, kx_l, gm_l = tab.pb, tab.ps, tab.kz, tab.kx, tab.gm
    cz, cx, kq, gb, gs = tab.cz, tab.cx, tab.kq, tab.gb, tab.gs
    z, vz, x, vx = (float(v) for v in initial_state)
    if z >= gb or x >= gs:
        raise ValueError("initial state at or beyond an electrode gap")
    zs, vzs, xs, vxs = [z], [vz], [x], [vx]
    h, hh, h6 = dt, 0.5 * dt, dt / 6.0
    contact_time: float | None = None
    for k in range(n_steps):
        j = 2 * k
        pb0, pb1, pb2 = pb[j], pb[j + 1], pb[j + 2]
        ps0, ps1, ps2 = ps[j], ps[j + 1], ps[j + 2]
        kz0, kz1, kz2 = kz_l[j], kz_l[j + 1], kz_l[j + 2]
        kx0, kx1, kx2 = kx_l[j], kx_l[j + 1], kx_l[j + 2]
        g0, g1, g2 = gm_l[j], gm_l[j + 1], gm_l[j + 2]
        # stage 1
        d = gb - z
        e = gs - x
        a1z = pb0 / (d * d) - cz * vz - kz0 * z - kq * x + g0 * vx
        a1x = ps0 / (e * e) - cx * vx - kx0 * x - kq * z - g0 * vz
        # stage 2
        z2 = z + hh * vz
        x2 = x + hh * vx
        vz2 = vz + hh * a1z
        vx2 = vx + hh * a1x
        d = gb - z2
        e = gs - x2
        if d <= 0.0 or e <= 0.0:
            contact_time = k * h + hh
            break
        a2z = pb1 / (d * d) - cz * vz2 - kz1 * z2 - kq * x2 + g1 * vx2
        a2x = ps1 / (e * e) - cx * vx2 - kx1 * x2 - kq * z2 - g1 * vz2
        # stage 3
        z3 = z + hh * vz2
        x3 = x + hh * vx2
        vz3 = vz + hh * a2z
        vx3 = vx + hh * a2x
        d = gb - z3
        e = gs - x3
        if d <= 0.0 or e <= 0.0:
            contact_time = k * h + hh
            break
        a3z = pb1 / (d * d) - cz * vz3 - kz1 * z3 - kq * x3 + g1 * vx3
        a3x = ps1 / (e * e) - cx * vx3 - kx1 * x3 - kq * z3 - g1 * vz3
        # stage 4
        z4 = z + h * vz3
        x4 = x + h * vx3
        vz4 = vz + h * a3z
        vx4 = vx + h * a3x
        d = gb - z4
        e = gs - x4
        if d <= 0.0 or e <= 0.0:
            contact_time = (k + 1) * h
            break
        a4z = pb2 / (d * d) - cz * vz4 - kz2 * z4 - kq * x4 + g2 * vx4
        a4x = ps2 / (e * e) - cx * vx4 - kx2 * x4 - kq * z4 - g2 * vz4
        zn = z + h6 * (vz + 2.0 * (vz2 + vz3) + vz4)
        xn = x + h6 * (vx + 2.0 * (vx2 + vx3) + vx4)
        if zn >= gb or xn >= gs:
            contact_time = (k + 1) * h
            break
        vz += h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
        vx += h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
        z, x = zn, xn
        zs.append(z)
        vzs.append(vz)
        xs.append(x)
        vxs.append(vx)

    return zs, vzs, xs, vxs, contact_time
