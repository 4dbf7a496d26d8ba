"""The simulator's physics against independent computations.

Every expected value is derived here from the die's parameters (mass, Q, f0, electrode area,
gap, parasitic capacitance), physical constants from scipy, docs/physics.md and the noise
parameters — never from the simulator's own response functions. What is under test is the
bench seen through the HF2 nodes, :class:`~sim_backend._gyro.GyroModel` (statics,
eigenfrequencies, harmonic balance) and :class:`~sim_backend._gyrodie.GyroDie` (evolution).

Scaling conventions (``sim_backend/zi/_hf2.py``, docs/physics.md): an electrode sees
``V(t) = Vdc + Vac cos ωt``; a signal ``s(t) = c e^{jωt} + conj`` has the two-sided
coefficient ``c`` (amplitude ``2|c|``); the HF2TA turns the port current into a voltage with
gain ``G = currentgain × voltagegain`` and demodulator ``n`` of oscillator ``o`` reports
``Z = X + jY = G·√2·c_n`` (Vrms), ``c_n`` the current's coefficient at ``n f_o``.

Uncoupled drive mode (no rate, no quadrature coupling, sidewall electrode undriven) about the
static equilibrium ``u_s`` of the bottom electrode — ``k u_s (g − u_s)² = ε0 A ⟨V²⟩/2`` with
``⟨V²⟩ = Vdc² + Vac²/2`` — the linearised die has ``k_eff = k − ε0 A ⟨V²⟩/(g − u_s)³`` and
the damping ``c = m ω0/Q`` of the mechanical mode.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import pytest
from scipy import constants
from scipy.integrate import quad
from scipy.optimize import brentq

from labgyro.analysis import fit_resonance
from labgyro.catalog import device
from sim_backend import HF2Noise, SimBench, TaborStage
from sim_backend._gyro import ElectrodeDrive, GyroModel, Tone
from sim_backend._gyro_params import GyroParams
from sim_backend._gyrodie import GyroDie
from sim_backend.zi import enbw_hz, settling_tcs
from sim_backend.zi._demod import DemodEngine

if TYPE_CHECKING:
    from conftest import Rig, RigFactory

EPS0 = constants.epsilon_0  # CODATA 2022; the catalog's 2018 value differs by 7e-10
REL = 1e-9  # agreement expected of two exact computations with those constants
KB = constants.k
CLOCKBASE_HZ = 210e6
AXIS = {"bottom": "z", "side": "x"}
# detection chain with (almost) no electronic noise, for the deterministic checks
QUIET_NOISE = HF2Noise(
    hf2_input_noise_v_per_rthz=1e-12, ta_voltage_noise_v_per_rthz=0.0, temp_k=0.0
)


# ------------------------------------------------------------------ independent physics
def f0_hz(p: GyroParams, axis: str = "z") -> float:
    """Mechanical resonance of the mode on ``axis`` (catalog value)."""
    return p.drive.f0_hz if axis == "z" else p.sense.f0_hz


def q_of(p: GyroParams, axis: str = "z") -> float:
    """Mechanical quality factor of the mode on ``axis``."""
    return p.drive.q if axis == "z" else p.sense.q


def stiffness(p: GyroParams, axis: str = "z") -> float:
    """k = m ω0²."""
    return p.mass_kg * (2 * math.pi * f0_hz(p, axis)) ** 2


def damping(p: GyroParams, axis: str = "z") -> float:
    """c = m ω0 / Q."""
    return p.mass_kg * 2 * math.pi * f0_hz(p, axis) / q_of(p, axis)


def mean_square(vdc: float, vac: float) -> float:
    """⟨V²⟩ of Vdc + Vac cos ωt."""
    return vdc**2 + 0.5 * vac**2


def static_deflection(p: GyroParams, electrode: str, vdc: float, vac: float) -> float:
    """Stable root u_s of k u (g − u)² = ε0 A ⟨V²⟩ / 2 (towards the electrode)."""
    e = p.electrode(electrode)
    k, g = stiffness(p, AXIS[electrode]), e.gap_m
    rhs = 0.5 * EPS0 * e.area_m2 * mean_square(vdc, vac)
    if rhs == 0.0:
        return 0.0
    return float(brentq(lambda u: k * u * (g - u) ** 2 - rhs, 0.0, g / 3, xtol=1e-24, rtol=1e-15))


def k_eff(p: GyroParams, vdc: float, vac: float, electrode: str = "bottom") -> float:
    """k − ε0 A ⟨V²⟩ / (g − u_s)³."""
    e = p.electrode(electrode)
    gap = e.gap_m - static_deflection(p, electrode, vdc, vac)
    return stiffness(p, AXIS[electrode]) - EPS0 * e.area_m2 * mean_square(vdc, vac) / gap**3


def f_eff(p: GyroParams, vdc: float, vac: float, electrode: str = "bottom") -> float:
    """Softened (undamped) resonance f0·sqrt(k_eff/k) of the electrode's mode."""
    axis = AXIS[electrode]
    return f0_hz(p, axis) * math.sqrt(k_eff(p, vdc, vac, electrode) / stiffness(p, axis))


def damped_hz(p: GyroParams, f_natural_hz: float, axis: str = "z") -> float:
    """Damped eigenfrequency sqrt(f² − (c/(4π m))²) of a mode of natural frequency f."""
    gamma_hz = damping(p, axis) / (2 * p.mass_kg) / (2 * math.pi)
    return math.sqrt(f_natural_hz**2 - gamma_hz**2)


def bottom_tones(p: GyroParams, f_hz: float, vdc: float, vac: float) -> tuple[complex, complex]:
    """Two-sided displacement coefficients (X1 at f, X2 at 2f) of the uncoupled drive mode.

    Force ε0 A V² / (2 (g − u_s)²) = (C1/2) V² at the static gap, whose V² has the
    coefficients Vdc·Vac at ω and Vac²/4 at 2ω; X_h = F_h / (k_eff − m (hω)² + j hω c).
    """
    e = p.bottom
    c1 = EPS0 * e.area_m2 / (e.gap_m - static_deflection(p, "bottom", vdc, vac)) ** 2
    ke, m, c = k_eff(p, vdc, vac), p.mass_kg, damping(p)
    w = 2 * math.pi * f_hz
    x1 = 0.5 * c1 * vdc * vac / (ke - m * w**2 + 1j * w * c)
    x2 = 0.5 * c1 * vac**2 / 4 / (ke - m * (2 * w) ** 2 + 2j * w * c)
    return x1, x2


def current_1w(p: GyroParams, f_hz: float, vdc: float, vac: float) -> complex:
    """Two-sided coefficient c_1 of the port current at f (A), bottom electrode driven.

    ``q = C(u) V`` with ``C = Cp + ε0 A/(g − u_s − δ) ≈ C_s + C1 δ + C2 δ²`` (``C_s = Cp +
    ε0A/(g − u_s)``, ``C1 = ε0A/(g − u_s)²``, ``C2 = ε0A/(g − u_s)³``), ``δ = X1 e^{jωt} +
    X2 e^{2jωt} + conj``, ``V = Vdc + v1 e^{jωt} + conj`` with ``v1 = Vac/2``. The lines at ω:
    ``C_s v1 + C1 (X1 Vdc + X2 v1) + C2 (2 X1* X2 Vdc + 2(|X1|² + |X2|²) v1 + X1² v1)``, times
    jω. The C2 terms matter: at 10 V / 0.1 V on resonance the motion is 28 % of the gap and
    they are 1e-3 of the current.
    """
    e = p.bottom
    gap = e.gap_m - static_deflection(p, "bottom", vdc, vac)
    ea = EPS0 * e.area_m2
    cs, c1, c2 = e.parasitic_f + ea / gap, ea / gap**2, ea / gap**3
    x1, x2 = bottom_tones(p, f_hz, vdc, vac)
    v1 = 0.5 * vac
    line = cs * v1 + c1 * (x1 * vdc + x2 * v1)
    line += c2 * (2 * np.conj(x1) * x2 * vdc + 2 * (abs(x1) ** 2 + abs(x2) ** 2) * v1 + x1**2 * v1)
    return complex(1j * 2 * math.pi * f_hz * line)


def demod_rms(gain_v_per_a: float, coefficient: complex) -> complex:
    """Demodulator output Z = G·√2·c_n (Vrms) of a current line with two-sided coefficient c_n."""
    return gain_v_per_a * math.sqrt(2.0) * coefficient


def split_damping_shift(p: GyroParams, s0_hz: float) -> tuple[float, float]:
    """Predicted relative shift of the eigenfrequency split by damping, and its uncertainty.

    Near the common resonance each tone's envelope obeys ``Ẋ = Λ X`` with ``Λ = diag(jδ_i −
    γ_i) + coupling`` (γ_i = ω_i/(2Q_i)). With a coupling that alone splits the undamped modes
    by ``s_c`` (``2κΩ`` Coriolis, ``ε_q ω0`` quadrature) and a mismatch Δ, the eigenvalue
    difference is ``j sqrt(Δ² + s_c² − Δγ² + 2jΔΔγ)``: its imaginary part, expanded in Δγ, is
    ``S0 (1 − Δγ² s_c² / (2 S0⁴))`` with ``S0² = Δ² + s_c²`` — no shift without coupling
    (then the modes are independent). Beyond that each damped mode is lowered by
    ``f/(8Q²)``; their difference bounds what the mixing of the modes does to it.
    """
    dgamma_hz = p.sense.f0_hz / (2 * p.sense.q) - p.drive.f0_hz / (2 * p.drive.q)
    delta_hz = p.sense.f0_hz - p.drive.f0_hz
    sc2 = max(s0_hz**2 - delta_hz**2, 0.0)
    shift = -(dgamma_hz**2) * sc2 / (2 * s0_hz**4)
    bound = abs(p.sense.f0_hz / (8 * p.sense.q**2) - p.drive.f0_hz / (8 * p.drive.q**2)) / s0_hz
    return shift, bound


# ------------------------------------------------------------------ (a) 1ω steady state
@pytest.mark.parametrize("detune_linewidths", [-14.0, -0.5, 0.0, 0.5, 1.0])
@pytest.mark.parametrize(("current_gain", "voltage_gain"), [(1e4, 1), (1e5, 10)])
def test_steady_state_demod_output_matches_closed_form(
    make_rig: RigFactory, detune_linewidths: float, current_gain: float, voltage_gain: int
) -> None:
    # deterministic: no electronic, thermomechanical or frequency noise (4.5 pm rms of thermal
    # motion is 8e-5 of the 0.01 V motion; the white FM, 3e-4 Hz over 0.2 s, 3e-5 of it)
    rig = make_rig(noise=QUIET_NOISE, seed=3, thermomechanical=False, frequency_noise=False)
    p = rig.params()
    # volts at the die (after the Tabor); small AC: D ~ 3e-4 of the gap keeps the
    # amplitude-dependent electrostatic spring at 3e-6 of the response (linear regime)
    vdc, vac = 10.0, 1e-4 if voltage_gain == 1 else 1e-5
    rig.set("zctrls/0/tamp/0/currentgain", current_gain)
    rig.set("zctrls/0/tamp/0/voltagegain", voltage_gain)
    rig.drive(0, vdc_die_v=vdc, vac_die_pk_v=vac)
    rig.demod(0, tc_s=0.01, order=4, rate_hz=1000.0)
    fr = f_eff(p, vdc, vac)
    f = fr + detune_linewidths * p.drive.f0_hz / p.drive.q  # linewidth c/(2π m) = f0/Q
    rig.set("oscs/0/freq", f)
    rig.bench.clock.sleep(1.0)  # ≫ ring-up 2Q/ω0 = 15 ms and the filter's settling
    z = rig.mean_z(0, 0.2)
    expected = demod_rms(current_gain * voltage_gain, current_1w(p, f, vdc, vac))
    # tolerance 1e-5: the amplitude spring (3e-6) and the 1e-12 V/√Hz input floor (2e-6)
    assert abs(z - expected) <= 1e-5 * abs(expected), (z, expected)
    # the bench reports the same port capacitance and the same softened resonance
    truth = rig.bench.truth("cantilever-1")
    e = p.bottom
    assert truth["port_capacitance_f"] == pytest.approx(
        e.parasitic_f + EPS0 * e.area_m2 / e.gap_m, rel=REL
    )
    # truth reports the natural frequency (where the fit finds it); the damped one sits
    # 1/(8Q²) = 4e-8 below it
    assert truth["f0_hz"] == pytest.approx(fr, rel=REL)
    assert truth["f_drive_damped_hz"] == pytest.approx(damped_hz(p, fr), rel=REL)


def test_port_capacitance_is_the_catalogs_measured_value(rig: Rig) -> None:
    """Off resonance the 1ω current is the feedthrough ω·(Cp + C0)·Vac of the thesis."""
    p = rig.params()
    measured = device("cantilever-1").parasitic_capacitance_f
    assert p.bottom.port_capacitance_f == pytest.approx(measured, rel=1e-12)
    e = p.bottom
    assert e.parasitic_f + EPS0 * e.area_m2 / e.gap_m == pytest.approx(measured, rel=REL)
    # the sidewall's parasitic is sized the same way (its own C0 is 29 fF)
    s = p.side
    assert s.parasitic_f + EPS0 * s.area_m2 / s.gap_m == pytest.approx(measured, rel=REL)
    assert rig.bench.truth("cantilever-1")["port_capacitance_side_f"] == pytest.approx(
        measured, rel=1e-12
    )


# ------------------------------------------------------------------ (b) softening
@pytest.mark.parametrize("vdc", [0.0, 5.0, 10.0, 20.0, 30.0])
def test_truth_follows_electrostatic_softening(make_rig: RigFactory, vdc: float) -> None:
    rig = make_rig()
    p = rig.params()
    vac = 0.1
    rig.drive(0, vdc_die_v=vdc, vac_die_pk_v=vac, range_v=1.0)
    truth = rig.bench.truth("cantilever-1")
    expected = f_eff(p, vdc, vac)
    assert truth["f0_hz"] == pytest.approx(expected, rel=REL)  # natural: where a fit finds it
    assert truth["f_drive_damped_hz"] == pytest.approx(damped_hz(p, expected), rel=REL)
    # the electrode is sized from the pull-in voltage: εA/(g³k) = 8/(27 V_pi²), so with
    # ξ = u_s/g solving ξ(1 − ξ)² = 4⟨V²⟩/(27 V_pi²) the softened resonance is
    # f0·sqrt(1 − 8⟨V²⟩/(27 V_pi² (1 − ξ)³)) — the catalog alone predicts it
    v_pi = device("cantilever-1").pull_in_v
    e = p.bottom
    assert EPS0 * e.area_m2 / (e.gap_m**3 * stiffness(p)) == pytest.approx(
        8 / (27 * v_pi**2), rel=REL
    )
    v2 = mean_square(vdc, vac)
    r = 4 * v2 / (27 * v_pi**2)
    xi = float(brentq(lambda x: x * (1 - x) ** 2 - r, 0.0, 1 / 3, xtol=1e-18)) if r else 0.0
    natural = p.drive.f0_hz * math.sqrt(1 - 8 * v2 / (27 * v_pi**2 * (1 - xi) ** 3))
    assert natural == pytest.approx(expected, rel=REL)
    # damping c = m ω0/Q is fixed: the softened mode has Q_eff = Q·f_eff/f0
    assert truth["q"] == pytest.approx(p.drive.q * expected / p.drive.f0_hz, rel=1e-7)
    assert truth["vdc_at_die_v"] == pytest.approx(vdc)
    # the sidewall electrode (output 1, off) leaves the sense mode unsoftened
    assert truth["f_sense_hz"] == pytest.approx(p.sense.f0_hz, rel=REL)
    assert truth["f_sense_damped_hz"] == pytest.approx(damped_hz(p, p.sense.f0_hz, "x"), rel=REL)


@pytest.mark.parametrize("vdc", [5.0, 25.0])
def test_swept_resonance_matches_truth(make_rig: RigFactory, vdc: float) -> None:
    # deterministic, and a small motion (Vdc·Vac = 5 mV², D = 0.14 %) so that the
    # amplitude-dependent spring shifts the peak by < 10 mHz even at 25 V
    rig = make_rig(noise=QUIET_NOISE, seed=11, thermomechanical=False, frequency_noise=False)
    vac = 0.005 / vdc
    rig.drive(0, vdc_die_v=vdc, vac_die_pk_v=vac)
    rig.demod(0, tc_s=5e-3, order=4, rate_hz=1000.0)
    truth = rig.bench.truth("cantilever-1")
    f0, lw = truth["f0_hz"], truth["f0_hz"] / truth["q"]
    rec = rig.sweep(
        f0 - 4 * lw,
        f0 + 4 * lw,
        61,
        settling__time=0.12,  # ≈ 8 ring-up times: the mode follows the sweep
        settling__inaccuracy=1e-3,
        averaging__sample=20,
    )
    fit = fit_resonance(rec["grid"], rec["x"] + 1j * rec["y"])
    assert abs(fit.f0_hz - f0) < 0.05, (fit.f0_hz, f0)
    assert fit.q == pytest.approx(truth["q"], rel=0.01)
    # and the softening is really there: 5 V moves it by −74 Hz, 25 V by −2209 Hz
    assert fit.f0_hz == pytest.approx(f_eff(rig.params(), vdc, vac), abs=0.05)


# ------------------------------------------------------------------ (c) ring-up
def test_ring_up_time_constant_is_2q_over_omega0(make_rig: RigFactory) -> None:
    rig = make_rig(noise=QUIET_NOISE, seed=5, thermomechanical=False, frequency_noise=False)
    p = rig.params()
    vdc, vac = 10.0, 0.0005  # small motion (D = 0.14 %): the linear ring-up law holds
    rig.set("oscs/0/freq", f_eff(p, vdc, vac))  # exactly on the softened resonance
    rig.drive(0, vdc_die_v=vdc, vac_die_pk_v=vac, on=False)
    rig.demod(0, tc_s=1e-4, order=1, rate_hz=20000.0)  # filter 150× faster than the mode
    node = rig.path("demods/0/sample")
    rig.conn.subscribe(node)
    rig.conn.poll(0.01, 100, 0, True)
    t_on = rig.bench.clock.now()
    rig.set("sigouts/0/on", 1)
    data = rig.conn.poll(0.3, 100, 0, True)[node]
    rig.conn.unsubscribe(node)
    t = data["timestamp"].astype(float) / CLOCKBASE_HZ - t_on
    z = data["x"] + 1j * data["y"]
    tau = 2 * p.drive.q / (2 * math.pi * p.drive.f0_hz)
    z_ss = np.mean(z[t > 12 * tau])
    # Z(t) = Z_feedthrough + Z_motional (1 − e^{−t/τ}): |Z_ss − Z(t)| decays as e^{−t/τ}
    sel = (t > 0.1 * tau) & (t < 4 * tau)
    slope, _ = np.polyfit(t[sel], np.log(np.abs(z_ss - z[sel])), 1)
    ratio = (-1.0 / slope) / tau
    assert ratio == pytest.approx(1.0, abs=0.03), ratio
    # the final value is the closed-form steady state
    expected = demod_rms(1e4, current_1w(p, f_eff(p, vdc, vac), vdc, vac))
    assert abs(z_ss - expected) <= 2e-3 * abs(expected)


# ------------------------------------------------------------------ (d) output noise
def test_enbw_of_rc_cascades() -> None:
    for tc in (1e-4, 1e-3, 0.1):
        assert enbw_hz(1, tc) == pytest.approx(1 / (4 * tc), rel=1e-12)
    # against ∫0^∞ |H(f)|² df with |H|² = (1 + (2π f tc)²)^−n
    tc = 1e-3
    for n in range(1, 9):
        integral, _ = quad(lambda f, n=n: (1 + (2 * math.pi * f * tc) ** 2) ** -n, 0, np.inf)
        assert enbw_hz(n, tc) == pytest.approx(integral, rel=1e-7)


@pytest.mark.parametrize(
    ("current_gain", "order", "tc_s", "freq"),
    [
        (1e6, 1, 1e-3, 40e3),
        (1e4, 4, 1e-3, 40e3),
        (1e8, 2, 2e-3, 40e3),
        # e_n·ω·C_port dominates the feedback resistor's noise: sees both electrodes
        (1e8, 2, 2e-3, 400e3),
    ],
)
def test_output_noise_with_drive_off(
    make_rig: RigFactory, current_gain: float, order: int, tc_s: float, freq: float
) -> None:
    noise = HF2Noise()
    rig = make_rig(seed=7, noise=noise)
    rig.set("zctrls/0/tamp/0/currentgain", current_gain)
    rig.set("oscs/0/freq", freq)
    rig.demod(0, tc_s=tc_s, order=order, rate_hz=2000.0)
    rig.bench.clock.sleep(0.1)
    data = rig.stream(0, 20.0)
    # one-sided input density S_v: G²·(4kT/R + (e_n·ω·C_port)²) + e_hf2²; the port is the
    # proof mass, so C_port counts every electrode wired to it: bottom (output 0) and
    # sidewall (output 1), each Cp + ε0A/g = the measured 3.5 pF
    p = rig.params()
    c_port = sum(e.parasitic_f + EPS0 * e.area_m2 / e.gap_m for e in (p.bottom, p.side))
    assert c_port == pytest.approx(2 * device("cantilever-1").parasitic_capacitance_f)
    i2 = 4 * KB * noise.temp_k / current_gain
    i2 += (noise.ta_voltage_noise_v_per_rthz * 2 * math.pi * freq * c_port) ** 2
    s_v = current_gain**2 * i2 + noise.hf2_input_noise_v_per_rthz**2
    expected = math.sqrt(s_v * enbw_hz(order, tc_s))
    for quad_ in ("x", "y"):
        ratio = float(np.std(data[quad_])) / expected
        assert ratio == pytest.approx(1.0, abs=0.10), (quad_, ratio)
        assert abs(float(np.mean(data[quad_]))) < 0.1 * expected  # zero mean


# ------------------------------------------------------------------ (e) thermomechanical
def _thermal_run(
    p: GyroParams, drives: dict[str, ElectrodeDrive], dt: float, n: int, seed: int, **die: float
) -> tuple[GyroDie, np.ndarray]:
    """Envelopes (tones, 2, n) of an undriven die from rest, thermomechanical noise on."""
    gd = GyroDie(p)
    for key, value in die.items():
        setattr(gd, key, value)
    traj, _ = gd.evolve(dt, n, drives, np.random.default_rng(seed))
    return gd, traj


@pytest.mark.parametrize("rate_dps", [0.0, 1500.0])
def test_thermomechanical_envelope_variance_is_equipartition(rate_dps: float) -> None:
    """x(t) = 2 Re(X e^{jωt}) of the tone nearest resonance has ⟨x²⟩ = 2⟨|X|²⟩ = kB T / k.

    The Coriolis force does no work, so the rate leaves equipartition alone.
    """
    p = GyroParams.from_catalog(device("cantilever-1"))
    w0 = 2 * math.pi * p.drive.f0_hz
    gamma = w0 / (2 * p.drive.q)
    kt = KB * (p.temp_c + 273.15)
    dt = 0.5 / gamma
    off = {"bottom": ElectrodeDrive(vdc_v=0.0, vac_pk_v=0.0, freq_hz=p.drive.f0_hz)}
    gd, traj = _thermal_run(p, off, dt, 200_000, 2024, rate_dps=rate_dps)
    tone = gd.tones.index(Tone("bottom", 1))
    xz, xx = traj[tone, 0, 100:], traj[tone, 1, 100:]
    ratio = 2 * float(np.mean(np.abs(xz) ** 2)) / (kt / stiffness(p, "z"))
    assert ratio == pytest.approx(1.0, abs=0.02), ratio
    # the sense mode, 9 Hz away, rides on the same tone: its envelope at ω has
    # 2⟨|X|²⟩ = kB T / (m ω²), (f0x/f0z)² = 1 + 4e-4 times kB T / k_x
    ratio_x = 2 * float(np.mean(np.abs(xx) ** 2)) / (kt / stiffness(p, "x"))
    assert ratio_x == pytest.approx(1.0, abs=0.02), ratio_x
    if rate_dps:
        return
    # both quadratures alike, zero mean, OU correlation e^{−γ dt} between samples
    assert np.mean(xz.real**2) == pytest.approx(np.mean(xz.imag**2), rel=0.03)
    assert abs(np.mean(xz)) < 0.01 * math.sqrt(kt / stiffness(p))
    rho = np.mean(xz[1:] * np.conj(xz[:-1])) / np.mean(np.abs(xz) ** 2)
    assert rho.real == pytest.approx(math.exp(-gamma * dt), abs=0.01)
    # nothing thermal on the 2ω tone, 40 kHz from every resonance
    assert not np.any(traj[gd.tones.index(Tone("bottom", 2))])
    # uneven time steps take the same stationary law (blocks of random step)
    rng = np.random.default_rng(7)
    gd2 = GyroDie(p)
    xs = []
    for step in rng.uniform(0.2, 1.0, 2000) / gamma:
        traj2, _ = gd2.evolve(float(step), 10, off, rng)
        xs.append(traj2[tone, 0])
    x2 = np.concatenate(xs)[50:]
    assert 2 * float(np.mean(np.abs(x2) ** 2)) / (kt / stiffness(p)) == pytest.approx(1.0, abs=0.05)
    # without an rng the trajectory is the deterministic relaxation only
    traj3, _ = GyroDie(p).evolve(dt, 10, off, None)
    assert np.all(traj3 == 0)


def test_thermal_motion_is_not_counted_twice_by_two_tones() -> None:
    """Both electrodes driven near resonance: the die still has ⟨z²⟩ = kB T / k_z in total."""
    p = GyroParams.from_catalog(device("cantilever-1"))
    gamma = 2 * math.pi * p.drive.f0_hz / (2 * p.drive.q)
    off = {
        "bottom": ElectrodeDrive(freq_hz=p.drive.f0_hz, osc=0),
        "side": ElectrodeDrive(freq_hz=p.drive.f0_hz, osc=1),  # same frequency: one line
    }
    gd, traj = _thermal_run(p, off, 0.5 / gamma, 100_000, 99)
    x = traj[gd.tones.index(Tone("bottom", 1)), 0] + traj[gd.tones.index(Tone("side", 1)), 0]
    ratio = 2 * float(np.mean(np.abs(x[100:]) ** 2)) / (KB * (p.temp_c + 273.15) / stiffness(p))
    assert ratio == pytest.approx(1.0, abs=0.03), ratio


def test_thermal_motion_survives_idle_periods(make_rig: RigFactory) -> None:
    """With no demodulator running the bench skips ahead; the die keeps its thermal motion."""
    rig = make_rig(seed=9)
    p = rig.params()
    rig.set("oscs/0/freq", p.drive.f0_hz)  # the bottom electrode's tone on resonance, drive off
    die = rig.bench.dies["cantilever-1"]
    tone = die.tones.index(Tone("bottom", 1))
    samples = []
    for _ in range(3000):
        rig.bench.clock.sleep(1.0)  # ≫ 2Q/ω0: successive states are independent
        rig.bench.hf2.advance()
        samples.append(complex(die.x[tone, 0]))
    x1 = np.array(samples)
    ratio = 2 * float(np.mean(np.abs(x1) ** 2)) / (KB * (p.temp_c + 273.15) / stiffness(p))
    assert ratio == pytest.approx(1.0, abs=0.08), ratio


# ------------------------------------------------------------------ (f) Tabor stage
def test_tabor_stage_gain_and_clipping(make_rig: RigFactory) -> None:
    rig = make_rig(tabor=TaborStage(gain_v_per_v=20.0, max_output_v=100.0))
    att = rig.bench.hf2.attachments[0]
    rig.set("sigouts/0/range", 10.0)
    rig.set("sigouts/0/offset", 0.2)  # 2 V
    rig.set("sigouts/0/amplitudes/6", 0.1)  # 1 Vpk
    rig.set("sigouts/0/enables/6", 1)
    rig.set("sigouts/0/on", 1)
    truth = rig.bench.truth("cantilever-1")
    assert (truth["vdc_at_die_v"], truth["vac_at_die_pk_v"]) == pytest.approx((40.0, 20.0))
    assert not att.clipped
    rig.set("sigouts/0/offset", 0.5)  # 5 V + 1 V → 120 V peak > 100 V
    truth = rig.bench.truth("cantilever-1")
    vdc, vac = truth["vdc_at_die_v"], truth["vac_at_die_pk_v"]
    assert vdc + vac == pytest.approx(100.0)
    assert vdc / vac == pytest.approx(5.0)
    assert att.clipped


def test_tabor_gain_scales_the_current(make_rig: RigFactory) -> None:
    """The same HF2 amplitude gives a feedthrough current proportional to the Tabor gain."""
    out, expected = {}, {}
    for gain in (50.0, 20.0):
        rig = make_rig(noise=QUIET_NOISE, tabor=TaborStage(gain_v_per_v=gain, max_output_v=400.0))
        rig.set("sigouts/0/range", 0.1)
        rig.set("sigouts/0/amplitudes/6", 0.5)
        rig.set("sigouts/0/enables/6", 1)
        rig.set("sigouts/0/on", 1)
        rig.set("oscs/0/freq", 30e3)  # no bias, far below resonance: pure feedthrough
        rig.demod(0, tc_s=0.01, order=4, rate_hz=200.0)
        rig.bench.clock.sleep(0.5)
        out[gain] = rig.mean_z(0, 0.2)
        expected[gain] = demod_rms(1e4, current_1w(rig.params(), 30e3, 0.0, gain * 0.05))
        assert abs(out[gain] - expected[gain]) <= 1e-6 * abs(expected[gain])
    # ∝ the gain, but for the static deflection under ⟨V²⟩ (C0·u_s/g: 8e-6 at 2.5 V)
    assert abs(out[50.0] / out[20.0]) == pytest.approx(2.5, rel=2e-5)
    assert abs(out[50.0] / out[20.0]) == pytest.approx(
        abs(expected[50.0] / expected[20.0]), rel=1e-6
    )


# ------------------------------------------------------------------ (g) seeds
def _noisy_record(seed: int) -> dict[str, np.ndarray]:
    bench = SimBench(("cantilever-1",), seed=seed)
    conn = bench.hf2_connection()
    conn.connectDevice(bench.hf2_serial)
    p = f"/{bench.hf2_serial}/"
    conn.set(
        [
            (p + "oscs/0/freq", 40e3),
            (p + "sigouts/0/offset", 0.2),
            (p + "sigouts/0/amplitudes/6", 0.002),
            (p + "sigouts/0/enables/6", 1),
            (p + "sigouts/0/on", 1),
            (p + "demods/0/timeconstant", 1e-3),
            (p + "demods/0/enable", 1),
        ]
    )
    bench.clock.sleep(0.2)
    conn.subscribe(p + "demods/0/sample")
    data: dict[str, np.ndarray] = conn.poll(0.2, 100, 0, True)[p + "demods/0/sample"]
    return data


def test_same_seed_same_samples_different_seed_different() -> None:
    a, b, c = _noisy_record(42), _noisy_record(42), _noisy_record(43)
    for k in ("timestamp", "x", "y"):
        np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_array_equal(a["timestamp"], c["timestamp"])
    assert not np.array_equal(a["x"], c["x"])
    # same signal, different noise: the means agree to well within the spread
    assert np.mean(a["x"]) == pytest.approx(np.mean(c["x"]), abs=5 * np.std(a["x"]))


# ------------------------------------------------------------------ (h) sweeper settling
def test_settling_tcs_is_the_inverse_gamma_tail() -> None:
    assert settling_tcs(1, math.exp(-5)) == pytest.approx(5.0, rel=1e-12)
    for n in range(1, 9):
        for eps in (1e-2, 1e-3, 1e-4):
            x = settling_tcs(n, eps)
            # step error of n RC stages: Q(n, x) = e^{−x} Σ_{k<n} x^k / k!
            tail = math.exp(-x) * sum(x**k / math.factorial(k) for k in range(n))
            assert tail == pytest.approx(eps, rel=1e-9)


@pytest.mark.parametrize("order", [1, 4, 8])
def test_demod_filter_settles_in_settling_tcs(order: int) -> None:
    """The simulated filter's step response is within ``inaccuracy`` after settling_tcs·tc."""
    tc, eps = 1e-3, 1e-3
    t_settle = settling_tcs(order, eps) * tc
    dt = tc / 200
    k = round(t_settle / dt)
    eng = DemodEngine(0)
    eng.run(0.0, dt, np.ones(k, dtype=complex), order, tc, 0.0, 0.0, CLOCKBASE_HZ, False)
    assert eng.last["t"] == pytest.approx(t_settle, abs=dt)
    err = 1.0 - eng.last["x"]  # unit step in, error left after the settling time
    assert err == pytest.approx(eps, rel=0.05)


@pytest.mark.parametrize(
    ("nodes", "expected_tcs"),
    [
        ({"settling__inaccuracy": 1e-3}, settling_tcs(4, 1e-3)),
        ({"settling__inaccuracy": 1e-4, "settling__tc": 20.0}, 20.0),
        ({"settling__inaccuracy": 1e-3, "settling__time": 0.05}, 50.0),
    ],
)
def test_sweeper_settling_field(
    make_rig: RigFactory, nodes: dict[str, float], expected_tcs: float
) -> None:
    rig = make_rig()
    rig.demod(0, tc_s=1e-3, order=4, rate_hz=1000.0)
    rec = rig.sweep(1e3, 2e3, 5, averaging__sample=10, **nodes)
    np.testing.assert_allclose(rec["settling"], expected_tcs * 1e-3, rtol=1e-12)
    np.testing.assert_allclose(rec["tc"], 1e-3)
    np.testing.assert_allclose(rec["bandwidth"], enbw_hz(4, 1e-3))
    # each point takes settling + averaging (10 samples at 1 kHz)
    steps = np.diff(rec["timestamp"].astype(float)) / CLOCKBASE_HZ
    np.testing.assert_allclose(steps, expected_tcs * 1e-3 + 10e-3, atol=2 / CLOCKBASE_HZ)
    assert list(rec["count"]) == [10] * 5


# ------------------------------------------------------------------ (i) the coupled pair
@pytest.mark.parametrize("rate_dps", [0.0, 300.0, 1500.0])
def test_coriolis_split_matches_the_two_dof_result(rate_dps: float) -> None:
    """Undamped: the roots of (ωz² − ω²)(ωx² − ω²) = 4κ²Ω²ω² are split by exactly
    sqrt(Δω0² + 4κ²Ω²), i.e. sqrt(Δf0² + (κΩ/π)²) Hz (Ω in rad/s)."""
    p = GyroParams.from_catalog(device("cantilever-1"))
    omega = math.radians(rate_dps)
    s0 = math.hypot(p.sense.f0_hz - p.drive.f0_hz, p.angular_gain * omega / math.pi)
    lo, hi = GyroModel(p).eigenfrequencies_hz(rate_dps=rate_dps)
    shift, bound = split_damping_shift(p, s0)
    rel = (hi - lo) / s0 - 1
    # 1e-4 of the split, plus what the damping does to it (1.4e-4 at 1500 °/s: derived)
    assert abs(rel) <= 1e-4 + abs(shift) + bound, (rel, shift, bound)
    # and the damping shift is the predicted one
    assert rel == pytest.approx(shift, abs=bound), (rel, shift, bound)
    # the undamped product ω+ ω− = ωz ωx holds whatever the rate (the pair stays centred);
    # the damping lowers each by 1/(8Q²), the centrifugal term each ω² by Ω²
    rel_prod = 1 / (8 * p.drive.q**2) + 1 / (8 * p.sense.q**2)
    rel_prod += omega**2 / (2 * math.pi * p.drive.f0_hz) ** 2
    assert lo * hi == pytest.approx(p.drive.f0_hz * p.sense.f0_hz, rel=1.05 * rel_prod)


def test_orbit_frequencies_are_linear_in_rate_where_the_lower_mode_is_even() -> None:
    """Matched modes: the two circular modes sit at f0 ± κΩ/360 (Ω in °/s, up to the
    centrifugal Ω² term); named by orbit, each is linear in the rate (what a circular
    drive's PLL tracks), while the lower eigenmode is even in it (issue 16: the truth of a
    circular run used it and reported a scale factor of −2.5e-8)."""
    base = GyroParams.from_catalog(device("cantilever-1"))
    p = replace(base, sense=replace(base.sense, f0_hz=base.drive.f0_hz))
    model = GyroModel(p)
    rates = np.array([-1500.0, -750.0, 0.0, 750.0, 1500.0])
    plus = np.array([model.orbit_frequencies_hz(rate_dps=r)[0] for r in rates])
    minus = np.array([model.orbit_frequencies_hz(rate_dps=r)[1] for r in rates])
    lower = np.array([min(model.mode_frequencies_hz(rate_dps=r)) for r in rates])
    k_over_360 = p.angular_gain / 360.0
    slope_plus = np.polyfit(rates, plus, 1)[0]
    slope_minus = np.polyfit(rates, minus, 1)[0]
    assert abs(slope_plus) == pytest.approx(k_over_360, rel=1e-3)
    assert slope_minus == pytest.approx(-slope_plus, rel=1e-3)
    # the odd part carries the rate: f(+Ω) − f(−Ω) = ±2κΩ/360
    assert abs(plus[-1] - plus[0]) == pytest.approx(2 * 1500 * k_over_360, rel=1e-3)
    # the lower eigenmode is even: no linear part
    assert abs(lower[-1] - lower[0]) < 1e-6
    assert abs(np.polyfit(rates, lower, 1)[0]) < 1e-9


def test_quadrature_coupling_pushes_the_modes_apart() -> None:
    """K = [[kz, kq], [kq, kx]], kq = ε_q sqrt(kz kx): ω² = eigenvalues of M⁻¹K."""
    base = GyroParams.from_catalog(device("cantilever-1"))
    wz, wx = 2 * math.pi * base.drive.f0_hz, 2 * math.pi * base.sense.f0_hz
    splits = []
    for eq in (0.0, 1e-4, 5e-4, 2e-3):
        p = replace(base, quadrature_coupling=eq)
        mean, half = (wz**2 + wx**2) / 2, math.hypot((wx**2 - wz**2) / 2, eq * wz * wx)
        f_lo, f_hi = (
            math.sqrt(mean - half) / (2 * math.pi),
            math.sqrt(mean + half) / (2 * math.pi),
        )
        lo, hi = GyroModel(p).eigenfrequencies_hz()
        s0 = f_hi - f_lo
        shift, bound = split_damping_shift(p, s0)
        rel = (hi - lo) / s0 - 1
        assert abs(rel) <= 1e-4 + abs(shift) + bound, (eq, rel)
        assert rel == pytest.approx(shift, abs=bound), (eq, rel, shift, bound)
        # each mode where the 2×2 result puts it, less its damping shift f/(8Q²) (< 2 mHz)
        assert lo == pytest.approx(f_lo, abs=2e-3 + 1e-4 * s0)
        assert hi == pytest.approx(f_hi, abs=2e-3 + 1e-4 * s0)
        splits.append(hi - lo)
    assert splits == sorted(splits)
    assert splits[-1] > 8 * splits[0]  # 2e-3 of coupling: 80 Hz apart instead of 9 Hz


def test_centrifugal_softening_lowers_both_modes() -> None:
    """−χ m Ω² on both modes lowers every ω² by χΩ²: each mode by χΩ²/(8π² f)."""
    p = GyroParams.from_catalog(device("cantilever-1"))
    rate = 1500.0
    omega = math.radians(rate)
    with_cf = np.array(GyroModel(p).eigenfrequencies_hz(rate_dps=rate))
    without = np.array(
        GyroModel(replace(p, centrifugal_factor=0.0)).eigenfrequencies_hz(rate_dps=rate)
    )
    predicted = -p.centrifugal_factor * omega**2 / (8 * math.pi**2 * with_cf)  # −0.22 mHz
    # first order in Ω²/ω²; the Coriolis mixing of the pair changes it by < split/f = 3e-4
    np.testing.assert_allclose(with_cf - without, predicted, rtol=1e-3)
    assert np.all(with_cf < without)


# ------------------------------------------------------------------ (j) 3ω / 5ω lines
def test_pure_ac_drive_at_half_resonance_gives_the_small_motion_harmonics() -> None:
    """V = A cos(ω_a t), ω_a = ω_eff/2: the 2ω_a force rings the drive mode, u/g = D cos(2ω_a t
    + φ), and q = C(u)V has lines at ω_a, 3ω_a, 5ω_a (docs/physics.md):

    ``|i(ω_a)| ≈ A ω_a (Cp + C0)``, ``|i(3ω_a)| ≈ (3/2) A ω_a C0 D``, ``|i(5ω_a)| ≈ (5/4) A ω_a
    C0 D²``. Thesis eq. 2.34 has 3/4 for both; its own expansion (2.33) gives 3/2 and 5/4.
    Neglected: −(3/4) A ω_a C0 D² at 3ω_a (D/2 of it) and the static deflection (3e-6 of g).
    """
    p = GyroParams.from_catalog(device("cantilever-1"))
    e = p.bottom
    g, c0 = e.gap_m, EPS0 * e.area_m2 / e.gap_m
    # D on resonance: |X2| = (C1/2)(A²/4) / (ω c) with C1 ≈ ε0A/g², so A for D ≈ 0.5 %
    w0 = 2 * math.pi * p.drive.f0_hz
    amp = math.sqrt(0.005 * g * 4 * w0 * damping(p) / (EPS0 * e.area_m2 / g**2))
    fa = f_eff(p, 0.0, amp) / 2
    _, x2 = bottom_tones(p, fa, 0.0, amp)
    d = 2 * abs(x2) / g
    assert d == pytest.approx(0.005, rel=0.01)
    ss = GyroModel(p).steady_state({"bottom": ElectrodeDrive(0.0, amp, fa)})
    assert 2 * abs(ss.displacement_coefficient("z", 2 * fa)) / g == pytest.approx(d, rel=1e-6)
    wa = 2 * math.pi * fa
    expected = {
        1: amp * wa * (e.parasitic_f + c0),
        3: 1.5 * amp * wa * c0 * d,
        5: 1.25 * amp * wa * c0 * d**2,
    }
    for n, amplitude in expected.items():
        got = 2 * abs(ss.current_coefficient(n * fa))  # amplitude of a two-sided line
        assert got == pytest.approx(amplitude, rel=0.01), (n, got / amplitude - 1)
    # nothing at the even harmonics of ω_a: V has no DC, C(u) V only odd lines
    assert abs(ss.current_coefficient(2 * fa)) < 1e-9 * expected[1]


# ------------------------------------------------------------------ (k) contact
def test_dc_above_static_pull_in_sticks_the_die_until_reset(make_rig: RigFactory) -> None:
    """Past pull-in the die sticks: the 3ω motional current is gone until the reset."""
    rig = make_rig(noise=QUIET_NOISE, seed=21)
    p = rig.params()
    e = p.bottom
    v_pi = math.sqrt(8 * stiffness(p) * e.gap_m**3 / (27 * EPS0 * e.area_m2))
    assert v_pi == pytest.approx(rig.bench.truth("cantilever-1")["static_pull_in_v"], rel=REL)
    amp = 0.5  # pure AC at the die; 3ω method, D ≈ 1.7 %
    fa = f_eff(p, 0.0, amp) / 2
    rig.set("oscs/0/freq", fa)
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=amp)
    rig.demod(0, tc_s=0.01, order=4, rate_hz=200.0, harmonic=3)
    rig.bench.clock.sleep(0.5)  # 34 ring-up times
    z_free = rig.mean_z(0, 0.2)
    _, x2 = bottom_tones(p, fa, 0.0, amp)
    d = 2 * abs(x2) / e.gap_m
    i3 = 1.5 * amp * 2 * math.pi * fa * EPS0 * e.area_m2 / e.gap_m * d  # amplitude
    assert abs(z_free) == pytest.approx(1e4 * i3 / math.sqrt(2), rel=0.01)
    assert not rig.bench.truth("cantilever-1")["contact"]
    # 10 % above the static pull-in, then back to pure AC: still stuck
    rig.drive(0, vdc_die_v=1.1 * v_pi, vac_die_pk_v=amp)
    rig.bench.clock.sleep(0.05)
    assert rig.bench.truth("cantilever-1")["contact"]
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=amp)
    rig.bench.clock.sleep(0.5)
    truth = rig.bench.truth("cantilever-1")
    assert truth["contact"]
    z_stuck = rig.mean_z(0, 0.2)
    assert abs(z_stuck) < 1e-4 * abs(z_free), (z_stuck, z_free)
    # the bench operator's reset frees it: the motional current comes back
    rig.bench.reset_device("cantilever-1")
    assert not rig.bench.truth("cantilever-1")["contact"]
    rig.bench.clock.sleep(0.5)
    z_again = rig.mean_z(0, 0.2)
    assert abs(z_again - z_free) < 1e-3 * abs(z_free), (z_again, z_free)


def test_motion_past_the_unstable_equilibrium_sticks_whether_or_not_sampled() -> None:
    """A drive that carries the plate past the potential's saddle (0.92 g at 10 V) snaps it
    to the electrode, whether the bench samples the motion (a demodulator runs) or skips
    through it (idle); a weaker drive does neither."""
    p = GyroParams.from_catalog(device("cantilever-1"))
    vdc = 10.0
    lw = p.drive.f0_hz / p.drive.q
    for vac, sticks in ((1.0, True), (0.05, False)):
        f = GyroModel(p).mode_frequencies_hz({"bottom": ElectrodeDrive(vdc, vac, 4e4)})[0]
        drives = {"bottom": ElectrodeDrive(vdc, vac, f - 2 * lw)}
        sampled, skipped = GyroDie(p, thermomechanical=False), GyroDie(p, thermomechanical=False)
        sampled.evolve(1e-4, 5000, drives, None)  # what the bench does with a demodulator on
        skipped.skip(0.5, drives)  # and with none
        assert sampled.contact is sticks
        assert skipped.contact is sticks


# ------------------------------------------------------------------ (l) temperature
@pytest.mark.parametrize("device_id", ["cantilever-1", "crab-leg-2"])
def test_die_temperature_follows_the_catalog_thermal_table(device_id: str) -> None:
    """f and Q of both modes scale as the table's f(T)/f(22 °C) and Q(T)/Q(22 °C).

    Expected from the table's own columns: at its plateaus, and halfway between two of them
    (piecewise-linear, as the catalog documents).
    """
    spec = device(device_id)
    table = getattr(spec, "thermal", None)
    if table is None:
        pytest.skip("the catalog has no thermal table (DeviceSpec.thermal) yet")
    temps, f_col, q_col = (list(map(float, c)) for c in (table.temp_c, table.f_hz, table.q))
    ref = temps.index(float(table.reference_temp_c))
    points = [
        (t, f / f_col[ref], q / q_col[ref]) for t, f, q in zip(temps, f_col, q_col, strict=True)
    ]
    mid_t = 0.5 * (temps[1] + temps[2])
    points.append(
        (mid_t, 0.5 * (f_col[1] + f_col[2]) / f_col[ref], 0.5 * (q_col[1] + q_col[2]) / q_col[ref])
    )
    bench = SimBench((device_id,), seed=0)
    fz, fx = spec.mode("drive").f0_hz, spec.mode("sense").f0_hz
    qz = spec.mode("drive").q_initial
    for temp, fr, qr in points:
        bench.set_die_temperature(device_id, temp)
        truth = bench.truth(device_id)  # drive off: no softening
        q = qz * qr
        assert truth["temp_c"] == temp
        assert truth["q_mechanical"] == pytest.approx(q, rel=1e-12)
        assert truth["f0_mechanical_hz"] == pytest.approx(fz * fr, rel=1e-12)
        assert truth["f_sense_mechanical_hz"] == pytest.approx(fx * fr, rel=1e-12)
        # eigenfrequencies are the damped ones: 1/(8Q²) below the natural ones
        found = sorted((truth["f_drive_hz"], truth["f_sense_hz"]))
        assert found == pytest.approx(sorted((fz * fr, fx * fr)), rel=1 / (4 * q**2) + 1e-12)
    # a real shift: both tables fall, −136 ppm (cantilever) and −580 ppm (crab leg) at 110 °C
    assert points[len(temps) - 1][1] < 1 - 1e-4


def test_dominant_amplitudes_are_each_axis_largest_frame_motion() -> None:
    """The two axes' maxima of one reduction against the per-axis peaks written out: every
    tone its own frame, two tones sharing one (their phasors added), no tones at all."""
    from sim_backend import dominant_amplitudes

    rng = np.random.default_rng(7)
    x = rng.standard_normal((4, 2)) + 1j * rng.standard_normal((4, 2))
    own = dominant_amplitudes(x)
    mag = np.abs(x)  # the per-column maxima it replaced: bit for bit
    assert own == (float(2.0 * mag[:, 0].max()), float(2.0 * mag[:, 1].max()))
    assert own == pytest.approx(
        (2.0 * max(abs(x[k, 0]) for k in range(4)), 2.0 * max(abs(x[k, 1]) for k in range(4))),
        rel=1e-15,
    )
    shared = dominant_amplitudes(x, (0, 0, 1, 2))  # tones 0 and 1: one motion
    z = [x[0] + x[1], x[2], x[3]]
    assert shared == pytest.approx(
        (2.0 * max(abs(v[0]) for v in z), 2.0 * max(abs(v[1]) for v in z)), rel=1e-15
    )
    traj = np.stack([x, 2.0 * x], axis=2)  # 3-D: the last time
    assert dominant_amplitudes(traj) == tuple(2.0 * a for a in own)
    assert dominant_amplitudes(np.zeros((0, 2), dtype=complex)) == (0.0, 0.0)


@pytest.mark.parametrize("dev", ["cantilever-1", "crab-leg-2"])
def test_amplitude_spring_terms_are_the_amplitude_springs(dev: str) -> None:
    """``amplitude_springs_of(amplitude_spring_terms(...))`` (a block's pieces share the
    terms) is ``GyroModel.amplitude_springs`` bit for bit: one and two electrodes, zero
    and unequal amplitudes, an electrode at 0 V, a comb die (no terms)."""
    from sim_backend._gyro import amplitude_springs_of

    model = SimBench([dev], seed=0).dies[dev].model
    cases: tuple[dict[str, ElectrodeDrive], ...] = (
        {"bottom": ElectrodeDrive(vdc_v=3.0, vac_pk_v=0.2, freq_hz=4e4)},
        {"bottom": ElectrodeDrive(3.0, 0.2, 4e4), "side": ElectrodeDrive(7.5, 1.1, 4e4, osc=1)},
        {"bottom": ElectrodeDrive(0.0, 0.0, 4e4), "side": ElectrodeDrive(12.0, 0.0, 0.0)},
        {},
    )
    for drives in cases:
        u, _ = model.static_state(drives)
        terms = model.amplitude_spring_terms(drives, u)
        for amp in ((0.0, 0.0), (1e-7, 0.0), (0.0, 3e-8), (2.5e-7, 4e-9), (1.0, 1.0)):
            assert amplitude_springs_of(terms, amp) == model.amplitude_springs(drives, u, amp)
    if dev == "cantilever-1":
        assert model.amplitude_spring_terms(cases[1], model.static_state(cases[1])[0])
