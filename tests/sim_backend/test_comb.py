"""The comb electrode law against its analytic response, on both solvers.

A comb's capacitance is linear in the displacement along its axis, ``C = C_rest + C1 u``
(``C1 = dC/dx``), so its force ``½ C1 V²`` does not depend on the position: no electrostatic
spring, no pull-in, no amplitude spring (docs/physics.md, "Electrode laws"). Expected values
are computed here from the die's parameters only.

Pure AC ``V = A cos(ω_a t)`` at ``ω_a = ω0/2``: the force ``¼ C1 A² (1 + cos 2ω_a t)`` holds
the static deflection ``C1 A²/(4k)`` and rings the mode at ``2ω_a`` with ``X = Q F/k``
(``F = ¼ C1 A²``); ``q = (C_rest + C1 u) V`` then has lines at ``ω_a`` and ``3ω_a`` only:
``|i(3ω_a)| = (3/2) A ω_a C1 X`` and nothing at ``5ω_a`` (a plate's ``C2 u² V``), nothing at
the even harmonics.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from test_fastloop import _bias_drive, _lock, _track  # the loop helpers of the same folder

from labgyro.catalog import device
from sim_backend import HF2Noise, SimBench
from sim_backend._gyro import ElectrodeDrive, GyroModel
from sim_backend._gyro_params import ElectrodeParams, GyroParams

DCDX_F_PER_M = 2.27e-8
QUIET_NOISE = HF2Noise(
    hf2_input_noise_v_per_rthz=1e-12, ta_voltage_noise_v_per_rthz=0.0, temp_k=0.0
)


def _comb_params(q: float | None = None) -> GyroParams:
    """Crab-leg-2 with comb electrodes on both axes (dC/dx, travel 15 µm)."""
    p = GyroParams.from_catalog(device("crab-leg-2"))
    cp = device("crab-leg-2").parasitic_capacitance_f
    p = replace(
        p,
        bottom=ElectrodeParams("bottom", "z", 0.0, 2e-6, cp, "comb", DCDX_F_PER_M, 15e-6),
        side=ElectrodeParams("side", "x", 0.0, 2e-6, cp, "comb", DCDX_F_PER_M, 15e-6),
    )
    if q is not None:
        p = replace(p, drive=replace(p.drive, q=q), sense=replace(p.sense, q=q))
    return p


def _k(p: GyroParams) -> float:
    return p.mass_kg * (2 * math.pi * p.drive.f0_hz) ** 2


def test_the_catalog_crab_leg_is_a_comb_on_both_axes() -> None:
    p = GyroParams.from_catalog(device("crab-leg-2"))
    for e in (p.bottom, p.side):
        assert e.is_comb and e.dcdx_f_per_m == pytest.approx(DCDX_F_PER_M)
        assert e.port_capacitance_f == pytest.approx(5.6e-12)  # Table 6.2
    assert math.isinf(p.static_pull_in_v("bottom"))
    assert not GyroParams.from_catalog(device("cantilever-1")).bottom.is_comb


def test_static_deflection_is_half_dcdx_v2_over_k_and_meets_the_fea_28_nm() -> None:
    """15 V DC: ½ C1 V²/k. On the FEA model's stiffness (f 19.824 kHz, Table 6.2) that is
    Section 3.6.2's 28 nm (the calibration of C1, reproduced by the solver); the measured
    die, softer, deflects (19.824/17.283)² times more."""
    p = _comb_params()
    model = GyroModel(p)
    u, stuck = model.static_state({"bottom": ElectrodeDrive(15.0, 0.0, 1e4)})
    assert not stuck
    assert u["bottom"] == pytest.approx(0.5 * DCDX_F_PER_M * 225.0 / _k(p), rel=1e-12)
    fea = replace(p, drive=replace(p.drive, f0_hz=19824.0))
    u_fea, _ = GyroModel(fea).static_state({"bottom": ElectrodeDrive(15.0, 0.0, 1e4)})
    assert u_fea["bottom"] == pytest.approx(28e-9, rel=0.01)
    assert u["bottom"] == pytest.approx(28e-9 * (19824.0 / 17283.0) ** 2, rel=0.01)


@pytest.mark.parametrize("vdc", [0.0, 5.0, 11.0])
def test_no_frequency_shift_with_a_dc_bias(vdc: float) -> None:
    """No electrostatic spring from a comb: the biased mode is the mechanical one, and the
    amplitude spring is zero at any motion."""
    p = _comb_params()
    model = GyroModel(p)
    drives = {"bottom": ElectrodeDrive(vdc, 0.5, 1e4), "side": ElectrodeDrive(vdc, 0.0, 1e4)}
    fz, fx = model.mode_frequencies_hz(drives)
    assert fz == pytest.approx(p.drive.f0_hz, rel=1e-6)
    assert fx == pytest.approx(p.sense.f0_hz, rel=1e-6)
    u, _ = model.static_state(drives)
    assert model.amplitude_springs(drives, u, (5e-6, 5e-6)) == (0.0, 0.0)
    assert np.all(model.electrostatic_springs(drives, u) == 0.0)


def test_pure_ac_at_half_resonance_gives_q_f_over_k_and_only_the_3w_line() -> None:
    p = _comb_params()
    model = GyroModel(p)
    amp = 5.0  # the thesis's 10 Vpp (Table 6.2)
    fa = p.drive.f0_hz / 2
    ss = model.steady_state({"bottom": ElectrodeDrive(0.0, amp, fa)})
    k = _k(p)
    x_expect = p.drive.q * 0.25 * DCDX_F_PER_M * amp**2 / k
    x = 2 * abs(ss.displacement_coefficient("z", 2 * fa))
    assert x == pytest.approx(x_expect, rel=1e-3)
    assert x == pytest.approx(6.14e-6, rel=0.01)  # 3 gaps' worth, inside the 15 µm travel
    assert not ss.contact
    wa = 2 * math.pi * fa
    u_dc = DCDX_F_PER_M * amp**2 / (4 * k)
    i1 = amp * wa * (p.bottom.parasitic_f + DCDX_F_PER_M * u_dc)
    i3 = 1.5 * amp * wa * DCDX_F_PER_M * x_expect
    assert 2 * abs(ss.current_coefficient(fa)) == pytest.approx(i1, rel=2e-3)
    assert 2 * abs(ss.current_coefficient(3 * fa)) == pytest.approx(i3, rel=1e-3)
    # no 5ω line (C2 = 0, no 4ω force) and nothing at the even harmonics
    assert abs(ss.current_coefficient(5 * fa)) == 0.0
    for n in (2, 4):
        assert abs(ss.current_coefficient(n * fa)) < 1e-12 * i1


def test_a_comb_sticks_only_past_its_travel() -> None:
    """10 V pk at Q 3000 drives 24.6 µm: past the 15 µm travel, contact; at Q 300, 2.5 µm."""
    fa = _comb_params().drive.f0_hz / 2
    drives = {"bottom": ElectrodeDrive(0.0, 10.0, fa)}
    assert GyroModel(_comb_params()).steady_state(drives).contact is False  # statics only
    for q, sticks in ((3000.0, True), (300.0, False)):
        bench = SimBench(["crab-leg-2"], seed=3, die_params={"crab-leg-2": _comb_params(q)})
        die = bench.dies["crab-leg-2"]
        tau = q / (math.pi * die.params.drive.f0_hz)
        die.skip(10 * tau, drives)
        assert die.contact is sticks


def _bench_3w(fast: bool, amp_v: float) -> tuple[SimBench, complex, complex]:
    """3ω demodulation of a pure AC drive on the bench, on one path."""
    p = _comb_params(q=300.0)
    bench = SimBench(["crab-leg-2"], seed=5, noise=QUIET_NOISE, die_params={"crab-leg-2": p})
    h = bench.hf2
    h.fast_loops = fast
    g = bench.tabor.gain_v_per_v
    fa = p.drive.f0_hz / 2
    h.set("sigouts/0/on", 1)
    h.set("sigouts/0/range", 1.0)
    h.set("sigouts/0/enables/6", 1)
    h.set("sigouts/0/amplitudes/6", amp_v / g)
    h.set("oscs/0/freq", fa)
    h.set("zctrls/0/tamp/0/currentgain", 1e5)  # the 1.5 µA feedthrough within the input range
    for d, harm in ((0, 3), (1, 5)):
        h.set(f"demods/{d}/oscselect", 0)
        h.set(f"demods/{d}/harmonic", harm)
        h.set(f"demods/{d}/order", 4)
        h.set(f"demods/{d}/timeconstant", 0.005)
        h.set(f"demods/{d}/rate", 200.0)
        h.set(f"demods/{d}/enable", 1)
    bench.clock.sleep(0.2)  # 36 ring-up times at Q 300
    out = []
    for d in (0, 1):
        s = h.sample_now(d)
        out.append(complex(s["x"][0], s["y"][0]))
    return bench, out[0], out[1]


@pytest.mark.parametrize("fast", [True, False])
def test_the_bench_measures_the_analytic_3w_current_and_no_5w(fast: bool) -> None:
    amp = 5.0
    bench, z3, z5 = _bench_3w(fast, amp)
    p = bench.dies["crab-leg-2"].params
    fa = p.drive.f0_hz / 2
    x = p.drive.q * 0.25 * DCDX_F_PER_M * amp**2 / _k(p)
    i3 = 1.5 * amp * 2 * math.pi * fa * DCDX_F_PER_M * x
    assert abs(z3) == pytest.approx(1e5 * i3 / math.sqrt(2), rel=0.01)
    assert abs(z5) < 1e-3 * abs(z3)


def test_a_bias_does_not_move_the_tracked_comb_resonance_on_either_path() -> None:
    """A PLL locked on the 1ω motional current (DC bias + AC at f0) follows the mechanical
    f0 at 10 V and 11.5 V of bias (a 15 V-pull-in plate would sit ~1.1 kHz lower at 10 V), on the
    compiled and on the open-loop path alike. 1 V of AC: a comb's 1ω motional current is
    only ~4 % of the feedthrough at 10 V (it goes as Vdc²; at 5-7 V this lock does not
    hold)."""
    tracked = {}
    for fast in (True, False):
        for vdc in (10.0, 11.5):
            p = _comb_params(q=300.0)
            bench = SimBench(["crab-leg-2"], seed=8, die_params={"crab-leg-2": p})
            bench.hf2.fast_loops = fast
            f0 = p.drive.f0_hz
            _bias_drive(bench, 0, vdc, 1.0, f0)
            bench.hf2.set("zctrls/0/tamp/0/currentgain", 1e5)
            truth = bench.truth("crab-leg-2")
            assert truth["f_drive_hz"] == pytest.approx(f0, rel=1e-7)
            _lock(bench, 0, 0, f0, p.drive.q, bw_hz=10.0, range_hz=20 * f0 / p.drive.q)
            _track(bench, 0, 0.3)
            f = _track(bench, 0, 1.0)
            assert bench.hf2.nodes.values["plls/0/locked"] == 1
            if fast:
                assert bench.hf2.fastloop.last_decline == ""
            tracked[(fast, vdc)] = (float(f.mean()), float(f.std()) / math.sqrt(math.pi * 10))
    for f_mean, sem in tracked.values():
        assert abs(f_mean - _comb_params().drive.f0_hz) < max(5 * sem, 2e-3)
    for vdc in (10.0, 11.5):
        (ff, sf), (fo, so) = tracked[(True, vdc)], tracked[(False, vdc)]
        assert abs(ff - fo) < 5 * math.hypot(sf, so) + 1e-3


def test_the_interlock_holds_a_comb_die_at_its_thesis_voltage_limit() -> None:
    """No pull-in on a comb: the limit is the thesis's 15 V (its FEA voltage) x the station
    margin, 12 V: the thesis's 10 V pk drive passes, 12.5 V is refused before anything."""
    from labgyro import InterlockError
    from sim_backend import simulated_station

    st = simulated_station(["crab-leg-2"], seed=0)
    try:
        assert st.die_voltage_limit_v("crab-leg-2", "bottom") == pytest.approx(12.0)
        st.check_drive("crab-leg-2", vdc_v=0.0, vac_pk_v=10.0)
        with pytest.raises(InterlockError, match=r"voltage limit 15 V x margin 0\.8"):
            st.check_drive("crab-leg-2", vdc_v=0.0, vac_pk_v=12.5)
    finally:
        st.close()
