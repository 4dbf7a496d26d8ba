"""The noise budget: its formulas, the issue-16 estimates and the die-noise calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labgyro.analysis import (
    DieFrequencyNoise,
    ReadoutChain,
    calibrated_die_noise,
    half_frequency_drive,
    noise_budget,
)
from labgyro.catalog import device, die_noise_calibration, operating_point_budget

KB = 1.380649e-23


def _cantilever_budget(vac_pk_v: float, gain: float = 1e6):
    spec = device("cantilever-1")
    m = spec.mode("drive")
    drive = half_frequency_drive(
        vac_pk_v=vac_pk_v,
        mass_kg=spec.modal_mass_kg,
        f0_hz=m.f0_hz,
        q=m.q_initial,
        gap_m=spec.geometry["gap_m"],
        area_m2=spec.effective_electrode_area_m2,
    )
    chain = ReadoutChain(current_gain_v_per_a=gain, port_capacitance_f=7e-12)
    b = noise_budget(
        f0_hz=m.f0_hz,
        q=m.q_initial,
        mass_kg=spec.modal_mass_kg,
        motion_m=drive.motion_m,
        signal_rms_a=drive.current_3w_rms_a,
        detect_hz=drive.detect_hz,
        chain=chain,
        scale_factor_hz_per_dps=1 / 360,
        bandwidth_hz=10.0,
    )
    return drive, b


def test_thermomechanical_term_is_the_cleland_roukes_formula() -> None:
    """σ_y²(τ) = kB T / (m ω0³ Q X² τ), checked by hand for one set of numbers."""
    m, f0, q, x, t = 3e-9, 40e3, 1850.0, 0.4e-6, 295.15
    b = noise_budget(
        f0_hz=f0, q=q, mass_kg=m, motion_m=x, signal_rms_a=1.0, detect_hz=f0,
        chain=ReadoutChain(current_gain_v_per_a=1e6, port_capacitance_f=0.0),
        scale_factor_hz_per_dps=1 / 360, tau_s=np.array([1.0, 100.0]),
    )  # fmt: skip
    w0 = 2 * math.pi * f0
    sigma_y = math.sqrt(KB * t / (m * w0**3 * q * x**2 * 100.0))
    assert b.terms_deg_per_h["thermomechanical"][1] == pytest.approx(
        sigma_y * f0 * 360 * 3600, rel=1e-9
    )
    # white FM: −1/2 slope
    ratio = b.terms_deg_per_h["thermomechanical"][0] / b.terms_deg_per_h["thermomechanical"][1]
    assert ratio == pytest.approx(10.0)


def test_issue_estimate_white_term_below_30_dph_needs_about_a_fifth_of_the_gap() -> None:
    """Issue 16: with Johnson-limited readout the cantilever's white term at 100 s falls
    below 30 °/h only for motion ≳ 0.2 gap, about 1.7 V peak of pure AC."""
    drive, b = _cantilever_budget(1.7)
    at = b.at(100.0)
    white = math.hypot(at["readout"], at["thermomechanical"])
    assert drive.gap_fraction == pytest.approx(0.2, abs=0.02)
    assert 20.0 < white < 30.0
    _, b_lo = _cantilever_budget(1.5)
    assert math.hypot(b_lo.at(100.0)["readout"], b_lo.at(100.0)["thermomechanical"]) > 30.0
    # the Johnson noise of the feedback resistor dominates the readout at 1 MV/A
    assert b.readout_sources["hf2ta_johnson"] > 0.9


def test_thesis_drives_would_mean_contact() -> None:
    """15 Vpp (7.5 V peak) and 10 V peak at Q 1850: several gaps of motion (contact)."""
    for v in (7.5, 10.0):
        drive, _ = _cantilever_budget(v)
        assert drive.gap_fraction > 1.0


def test_thermomechanical_arw_at_a_fifth_of_the_gap_and_the_thesis_arw() -> None:
    """At 0.2 gap the thermomechanical ARW of the cantilever is about 0.46 °/√h: the thesis's
    0.24 °/√h needs ≥ 0.38 gap from that term alone (the readout adds to it)."""
    drive, b = _cantilever_budget(1.7)
    arw = b.arw_deg_per_sqrt_h["thermomechanical"]
    assert arw == pytest.approx(0.46, rel=0.05)
    needed_gap = drive.gap_fraction * arw / 0.24
    assert needed_gap > 0.35


def test_calibration_leaves_the_die_what_the_chain_does_not_take() -> None:
    sigma, tau = 5.76e-10, 100.0
    die0, ok0 = calibrated_die_noise(sigma_min_y=sigma, tau_min_s=tau, chain_white_fm_h0=0.0)
    assert ok0
    die, ok = calibrated_die_noise(
        sigma_min_y=sigma, tau_min_s=tau, chain_white_fm_h0=0.5 * die0.white_fm_h0
    )
    assert ok and die.white_fm_h0 == pytest.approx(0.5 * die0.white_fm_h0)
    taus = np.logspace(0, 4, 401)
    total = die.avar(taus) + 0.5 * die0.white_fm_h0 / (2 * taus)
    i = int(np.argmin(total))
    assert math.sqrt(total[i]) == pytest.approx(sigma, rel=1e-3)
    assert taus[i] == pytest.approx(tau, rel=0.03)
    _, ok_bad = calibrated_die_noise(
        sigma_min_y=sigma, tau_min_s=tau, chain_white_fm_h0=2.0 * die0.white_fm_h0
    )
    assert not ok_bad


@pytest.mark.parametrize(
    ("dev", "sigma_dph", "tau_s"), [("cantilever-1", 30.0, 100.0), ("crab-leg-2", 69.0, 27.0)]
)
def test_the_total_at_the_operating_point_is_the_thesis(
    dev: str, sigma_dph: float, tau_s: float
) -> None:
    """Every noise source on, at the catalog's operating point: σ_min and τ of the thesis."""
    cal = die_noise_calibration(device(dev))
    assert cal.reachable
    b = cal.budget
    assert b.sigma_min_deg_per_h == pytest.approx(sigma_dph, rel=0.01)
    assert b.tau_min_s == pytest.approx(tau_s, rel=0.05)
    assert b.limiting_term == "die_flicker"
    at = b.at(tau_s)
    assert at["readout"] > at["thermomechanical"] > 0  # both are in the total
    assert cal.chain_white_fm_h0 > 0


def test_budget_without_the_die_names_the_readout() -> None:
    b = operating_point_budget(device("cantilever-1"))
    assert b.limiting_term == "readout"
    assert any("Tabor" in n for n in b.notes)
    assert b.tau_min_s == pytest.approx(b.tau_s[-1])  # white only: no minimum inside
    assert any("edge" in n for n in b.notes)


def test_compare_is_one_on_the_model() -> None:
    die = DieFrequencyNoise(1e-17, 1e-19, 1e-22)
    b = noise_budget(
        f0_hz=40e3, q=1850, mass_kg=3e-9, motion_m=0.5e-6, signal_rms_a=1e-8, detect_hz=60e3,
        chain=ReadoutChain(current_gain_v_per_a=1e6, port_capacitance_f=7e-12),
        scale_factor_hz_per_dps=1 / 360, die=die, bandwidth_hz=10.0,
    )  # fmt: skip
    taus = np.array([1.0, 10.0, 100.0])
    model = np.array([b.at(t)["total"] for t in taus])
    assert np.allclose(b.compare(taus, model), 1.0, rtol=0.02)


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(ValueError, match="current_gain"):
        ReadoutChain(current_gain_v_per_a=0.0, port_capacitance_f=1e-12)
    with pytest.raises(ValueError):
        half_frequency_drive(vac_pk_v=0.0, mass_kg=1, f0_hz=1, q=1, gap_m=1, area_m2=1)
    with pytest.raises(ValueError):
        calibrated_die_noise(sigma_min_y=1e-9, tau_min_s=10.0, chain_white_fm_h0=0.0,
                             flicker_fraction=1.0)  # fmt: skip
