"""Circular (quadrature-FM) drive on the simulated die: the physics the rate table relies on.

Both electrodes at f0/2 from one oscillator, 45° apart (forces 90° apart), amplitudes
balanced for equal motion: with matched modes only the circular mode of that orbit responds,
and a phase lock on the 3ω current moves by exactly k·Ω/360 with the rate — where a single
electrode's lock does not move at all (both circular modes excited, centre fixed). The
envelope model is checked against the independent time-domain integration of the nonlinear
equations of motion with the same drive.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import brentq

from sim_backend import SimBench
from sim_backend._gyro import ElectrodeDrive, GyroModel
from sim_backend._timedomain import ElectrodeDrive as TDDrive
from sim_backend._timedomain import simulate

A_B = 0.5  # V peak on the bottom electrode (motion ~1 % of the gap at the cantilever's Q)


def matched_bench() -> tuple[SimBench, float, float]:
    """Cantilever-1 with its modes matched under the pure-AC drive; (bench, f0, A_side)."""
    b = SimBench(["cantilever-1"], seed=0)
    info = b.set_circular_mismatch("cantilever-1", 0.0, bottom_vpk=A_B)
    return b, float(info["f_drive_hz"]), float(info["side_vpk"])


def lock_shift_hz(model: GyroModel, f0: float, drives_at: object, rate: float) -> float:
    """Where the 3ω current's phase equals its phase at f0 at rest (a PLL's lock point)."""

    def cur(f: float, r: float) -> complex:
        ss = model.steady_state(drives_at(f / 2), r)  # type: ignore[operator]
        return ss.current_coefficient(1.5 * f)

    ref = cur(f0, 0.0)
    return float(brentq(lambda f: np.angle(cur(f, rate) / ref), f0 - 8.0, f0 + 8.0, xtol=1e-8) - f0)


@pytest.mark.parametrize("orbit", [1, -1])
def test_balanced_orbit_lock_moves_by_k_omega_over_360(orbit: int) -> None:
    b, f0, a_s = matched_bench()
    die = b.dies["cantilever-1"]
    k = die.params.angular_gain

    def drives(fa: float) -> dict[str, ElectrodeDrive]:
        return {
            "bottom": ElectrodeDrive(0.0, A_B, fa, 0, 0.0),
            "side": ElectrodeDrive(0.0, a_s, fa, 0, orbit * math.pi / 4),
        }

    shifts = {r: lock_shift_hz(die.model, f0, drives, r) for r in (500.0, 1500.0, -1500.0)}
    for r, s in shifts.items():
        assert s == pytest.approx(orbit * k * r / 360.0, abs=3e-4)  # 4.1667 Hz to < 0.01 %
    # an imbalance of 1 % in amplitude already bends the line by ~0.1 Hz at full scale:
    # why the procedure balances by measurement

    def off(fa: float) -> dict[str, ElectrodeDrive]:
        d = drives(fa)
        d["side"] = replace(d["side"], vac_pk_v=1.01 * a_s)
        return d

    bent = lock_shift_hz(die.model, f0, off, 1500.0) + lock_shift_hz(die.model, f0, off, -1500.0)
    assert abs(bent) > 0.03


def test_single_electrode_lock_does_not_follow_the_rate() -> None:
    b, f0, _ = matched_bench()
    die = b.dies["cantilever-1"]

    def drives(fa: float) -> dict[str, ElectrodeDrive]:
        return {"bottom": ElectrodeDrive(0.0, A_B, fa, 0, 0.0)}

    for r in (750.0, 1500.0, -1500.0):
        assert abs(lock_shift_hz(die.model, f0, drives, r)) < 0.05 * abs(r) / 360.0


def test_envelope_orbit_matches_time_domain() -> None:
    """Low Q (fast to integrate), matched modes, 1500 °/s: the motion of both axes at 2 f_a
    from the envelope model and from RK4 on the nonlinear equations agree within 1 %."""
    b, f0, a_s = matched_bench()
    p = b.dies["cantilever-1"].params
    q = 200.0
    a_s *= math.sqrt(p.sense.q / p.drive.q)  # the balance for equal Qs
    p = replace(p, drive=replace(p.drive, q=q), sense=replace(p.sense, q=q))
    fa = f0 / 2 + 0.3 * f0 / q / 2  # 0.3 linewidths off the centre: a phase to compare
    rate = 1500.0
    ss = GyroModel(p).steady_state(
        {
            "bottom": ElectrodeDrive(0.0, A_B, fa, 0, 0.0),
            "side": ElectrodeDrive(0.0, a_s, fa, 0, math.pi / 4),
        },
        rate,
    )
    tau = 2 * q / p.drive.omega0_rad_s
    r = simulate(
        p,
        {"bottom": TDDrive(0.0, A_B, fa, 0.0), "side": TDDrive(0.0, a_s, fa, math.pi / 4)},
        duration_s=14 * tau,
        rate_dps=rate,
    )
    tail = r.t_s > 10 * tau
    for axis, series in (("z", r.z_m), ("x", r.x_m)):
        env = ss.displacement_coefficient(axis, 2 * fa)
        t = r.t_s[tail]
        td = 2 * np.mean(series[tail] * np.exp(-2j * math.pi * 2 * fa * t))
        assert abs(td / (2 * env) - 1) < 0.01, axis
    # a circular orbit: equal amplitudes, 90° apart
    z = ss.displacement_coefficient("z", 2 * fa)
    x = ss.displacement_coefficient("x", 2 * fa)
    assert abs(abs(x) / abs(z) - 1) < 0.02
    assert abs(abs(np.angle(x / z)) - math.pi / 2) < 0.02


def test_an_orbits_amplitude_spring_follows_its_motion_not_its_largest_tone() -> None:
    """A circular orbit's per-axis motion does not change with the rate (the drive follows
    the orbit's mode); the amplitude the spring is computed from does not either.

    Issue 16 (docs/physics.md, "the circular rate table's nonlinearity"): under rate each
    axis of the orbit moves with two tones at one frequency (both electrodes on one
    oscillator); the largest alone is 15 % below the motion at 1500 deg/s, and a spring
    taken from it weakened with the rate and bent the tuned cantilever's line to
    1520-1750 ppm FS. The spring's amplitude is the frame's phasor sum.
    """
    from sim_backend import dominant_amplitudes

    b, _f0, a_s = matched_bench()
    try:
        m = b.dies["cantilever-1"].model
        seen = {}
        for rate in (0.0, 1500.0):
            at_rest = {
                "bottom": ElectrodeDrive(0.0, A_B, 1.0),
                "side": ElectrodeDrive(0.0, a_s, 1.0, phase_rad=math.pi / 4),
            }
            f_orbit = m.orbit_frequencies_hz(at_rest, rate)[0]
            drives = {
                "bottom": ElectrodeDrive(0.0, A_B, f_orbit / 2, 0),
                "side": ElectrodeDrive(0.0, a_s, f_orbit / 2, 0, math.pi / 4),
            }
            x = m.steady_state(drives, rate).x
            h2 = [i for i, t in enumerate(m.tones()) if t.harmonic == 2]
            coherent = [2.0 * abs(x[h2, ax].sum()) for ax in range(2)]
            frames = m.phasor_frames(drives)
            # both electrodes' second harmonics share one frame (oscillator 0, h = 2)
            assert len({frames[i] for i in h2}) == 1
            largest = np.array(dominant_amplitudes(x))  # no frames: the largest tone
            seen[rate] = (np.array(dominant_amplitudes(x, frames)), np.array(coherent), largest)
        # the coherent motion is the same at rest and at full scale (the physics) ...
        assert seen[1500.0][1] == pytest.approx(seen[0.0][1], rel=1e-3)
        # ... and the spring's amplitude is it, at rest and at full scale ...
        for rate in (0.0, 1500.0):
            assert seen[rate][0] == pytest.approx(seen[rate][1], rel=1e-12)
        # ... where the largest tone alone would have fallen short of it (the artefact)
        assert np.all(seen[1500.0][2] < 0.9 * seen[1500.0][1])
    finally:
        b.close()


def test_a_tuned_orbits_bend_follows_the_split_left_by_the_matching() -> None:
    """With the orbit's spring from its motion (above), what bends a tuned orbit's line is
    the split the matching leaves in the orbit (docs/physics.md, "the circular rate table's
    nonlinearity"). Cantilever-1 as catalogued (modes 9 Hz apart), the sidewall's DC tuning
    it, the orbit at match-modes' 0.8 V with the balanced sidewall AC, the lock where the
    3w current's phase is its phase at the modes' centre at rest, no noise: the
    nonlinearity stays under the thesis's 500 ppm FS with the orbit's split at zero, and
    passes it (4x) at the -17 mHz the measured tuning (3.533 V) leaves; the even term goes
    with the split."""
    from sim_backend import dominant_amplitudes

    a_b = 0.8  # match-modes' probe, at which characterize runs the orbit
    b = SimBench(["cantilever-1"], seed=0)
    try:
        m = b.dies["cantilever-1"].model
        a_s = b.circular_side_vpk("cantilever-1", a_b)

        def drives(vdc: float, fa: float) -> dict[str, ElectrodeDrive]:
            return {
                "bottom": ElectrodeDrive(0.0, a_b, fa),
                "side": ElectrodeDrive(vdc, a_s, fa, 0, math.pi / 4),
            }

        def centre_hz(vdc: float) -> float:
            """The orbit's frequency at rest: the mean of the (linear) modes."""
            return float(np.mean(m.mode_frequencies_hz(drives(vdc, 1.0), 0.0)))

        def orbit_split_hz(vdc: float) -> float:
            """Sense minus drive mode with the springs of the orbit's motion at rest."""
            d = drives(vdc, centre_hz(vdc) / 2)
            u, _ = m.static_state(d)
            x = m.steady_state(d, 0.0).x
            dk = m.amplitude_springs(d, u, dominant_amplitudes(x, m.phasor_frames(d)))
            fz, fx = m.mode_frequencies_hz(d, 0.0, amplitude_springs=dk)
            return fx - fz

        def line(vdc: float) -> tuple[float, float]:
            """(nonlinearity ppm FS, even term Hz) of the lock over 0 → ±1500 in 250 °/s."""
            f0 = centre_hz(vdc)
            rates = np.concatenate([250.0 * np.arange(7), -250.0 * np.arange(1, 7)])
            ref = m.steady_state(drives(vdc, f0 / 2), 0.0).current_coefficient(1.5 * f0)

            def phase(f: float, rate: float) -> float:
                z = m.steady_state(drives(vdc, f / 2), rate).current_coefficient(1.5 * f)
                return float(np.angle(z / ref))

            s = np.array([brentq(phase, f0 - 8.0, f0 + 8.0, args=(r,), xtol=1e-7) for r in rates])
            fit = np.polyfit(rates, s, 1)
            bend = np.abs(s - np.polyval(fit, rates)).max() / abs(fit[0] * 1500.0)
            return 1e6 * float(bend), float((s[6] + s[12]) / 2 - s[0])

        vdc_0 = brentq(orbit_split_hz, 3.4, 3.6, xtol=1e-6)
        vdc_m17 = brentq(lambda v: orbit_split_hz(v) + 0.017, 3.4, 3.6, xtol=1e-6)
        vdc_p24 = brentq(lambda v: orbit_split_hz(v) - 0.024, 3.4, 3.6, xtol=1e-6)
        nl_0, even_0 = line(vdc_0)
        nl_m17, even_m17 = line(vdc_m17)
        _, even_p24 = line(vdc_p24)
        # (noise-free, the rest phase at the modes' centre: 112 and 784 ppm FS)
        assert nl_0 < 500.0
        assert nl_m17 > max(500.0, 4.0 * nl_0)
        assert even_m17 < even_0 < even_p24
    finally:
        b.close()
