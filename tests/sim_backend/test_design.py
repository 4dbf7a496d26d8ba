"""The geometric design model against known limits and against the thesis's design values.

Where the thesis is consistent (cantilevers 1, 3, 4) the model must land within 5 % of its
ROM/FEA frequencies; where thesis-notes.md says the tabulated geometry cannot produce the
measured frequencies (devices 6/7 and 13/14) the model must disagree by more than 20 %. The
disagreements are printed (``pytest -s``) and attached to the test report (``record_property``).
The last section checks the catalog data that the simulator reads beside the model (thermal
helpers, gyro defaults, Allan features, aged Q).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.optimize import brentq

from labgyro.catalog import (
    EPSILON_0_F_PER_M,
    CatalogError,
    DesignPrediction,
    cantilever_frequency_hz,
    crab_leg_stiffness_n_per_m,
    design_prediction,
    device,
    device_ids,
    frequency_determinant,
    frequency_parameter,
    parallel_plate_deflection_m,
    parallel_plate_pull_in_v,
    static_deflection_m,
    thesis_comparison,
    tilting_plate_pull_in,
    tip_stiffness_n_per_m,
)

Record = Callable[[str, object], None]

E_SI = 169e9
RHO_SI = 2330.0


def _report(record_property: Record, dev_id: str, rows: dict[str, float]) -> None:
    text = ", ".join(f"{k} {100 * v:+.1f} %" for k, v in rows.items())
    print(f"\n{dev_id}: model vs thesis: {text}")
    record_property(f"{dev_id} model vs thesis", text)


# --- frequency equation: known limits ---------------------------------------------------------


def test_bare_cantilever_gives_the_clamped_free_constant() -> None:
    beta = frequency_parameter(0.0, 0.0, 0.0)
    assert beta == pytest.approx(1.8751040687, rel=1e-9)
    # and the determinant reduces to 2 (1 + cos b cosh b)
    for b in (0.3, 1.0, 1.7, 2.5):
        expect = 2.0 * (1.0 + math.cos(b) * math.cosh(b))
        assert frequency_determinant(b, 0.0, 0.0, 0.0) == pytest.approx(expect, rel=1e-10)


@pytest.mark.parametrize("mu", [0.1, 0.5, 1.0, 3.37, 10.0, 100.0])
def test_point_tip_mass_matches_the_classical_equation(mu: float) -> None:
    # 1 + cos b cosh b + mu b (cos b sinh b - sin b cosh b) = 0
    def classical(b: float) -> float:
        c, s, ch, sh = math.cos(b), math.sin(b), math.cosh(b), math.sinh(b)
        return 1.0 + c * ch + mu * b * (c * sh - s * ch)

    grid = np.linspace(0.05, 1.876, 4000)
    vals = [classical(float(b)) for b in grid]
    i = next(i for i in range(len(grid) - 1) if (vals[i] > 0) != (vals[i + 1] > 0))
    expect = brentq(classical, grid[i], grid[i + 1], xtol=1e-14)
    assert frequency_parameter(mu, 0.0, 0.0) == pytest.approx(expect, rel=1e-10)


def test_tabulated_tip_mass_value() -> None:
    # M equal to the beam mass: beta = 1.24792 (classical tables)
    assert frequency_parameter(1.0, 0.0, 0.0) == pytest.approx(1.24792, abs=2e-5)


def test_large_tip_mass_is_the_spring_mass_limit() -> None:
    # omega = sqrt(3 EI / (L^3 M)) once the beam mass is negligible: beta^4 mu -> 3
    for mu in (1e4, 1e6):
        beta = frequency_parameter(mu, 0.0, 0.0)
        assert beta**4 * mu == pytest.approx(3.0 * mu / (mu + 33.0 / 140.0), rel=1e-6)
    length, ei, m_tip = 400e-6, 1e-8, 1e-6  # beam mass 2e-12 kg: negligible
    f = cantilever_frequency_hz(
        length_m=length,
        ei_n_m2=ei,
        mass_per_length_kg_per_m=5e-9,
        tip_mass_kg=m_tip,
        tip_offset_m=0.0,
        tip_inertia_kg_m2=0.0,
    )
    assert f == pytest.approx(math.sqrt(3 * ei / length**3 / m_tip) / (2 * math.pi), rel=1e-6)


def test_massless_beam_with_offset_and_rotary_inertia_is_the_two_dof_rigid_body() -> None:
    # body of mass M at offset c with inertia J on a massless cantilever: 2-DOF eigenproblem
    length, ei, mass, c, j = 400e-6, 1e-8, 3e-9, 109e-6, 3e-9 * (218e-6**2 + 30e-6**2) / 12
    compliance = np.array([[length**3 / 3, length**2 / 2], [length**2 / 2, length]]) / ei
    k_tip = np.linalg.inv(compliance)
    # body coordinates (centre deflection, rotation): tip = (w_c - c th, th)
    t = np.array([[1.0, -c], [0.0, 1.0]])
    k_body = t.T @ k_tip @ t
    m_body = np.diag([mass, j])
    omega2 = min(np.linalg.eigvals(np.linalg.solve(m_body, k_body)).real)
    f = cantilever_frequency_hz(
        length_m=length,
        ei_n_m2=ei,
        mass_per_length_kg_per_m=mass * 1e-6 / length,  # beam a millionth of the body
        tip_mass_kg=mass,
        tip_offset_m=c,
        tip_inertia_kg_m2=j,
    )
    assert f == pytest.approx(math.sqrt(omega2) / (2 * math.pi), rel=1e-5)


def test_thesis_boundary_condition_case() -> None:
    # the thesis's eq. 3.62 is J_c = M (2 Lc)^2 / 12: tip inertia 4/3 M Lc^2; rotary inertia
    # and offset both lower the frequency of a given tip mass
    mu, gamma = 3.37, 0.255
    b_point = frequency_parameter(mu, 0.0, 0.0)
    b_offset = frequency_parameter(mu, gamma, 0.0)
    b_thesis = frequency_parameter(mu, gamma, mu * (2 * gamma) ** 2 / 12)
    assert b_thesis < b_offset < b_point


def test_tip_stiffness_is_load_over_deflection_at_the_plate_centre() -> None:
    length, ei, c = 427.5e-6, 1.12e-8, 109e-6
    compliance = np.array([[length**3 / 3, length**2 / 2], [length**2 / 2, length]]) / ei
    tip = compliance @ np.array([1.0, c])  # unit force at the centre: force 1, moment c
    assert tip_stiffness_n_per_m(length, ei, c) == pytest.approx(1.0 / (tip[0] + c * tip[1]))
    assert tip_stiffness_n_per_m(length, ei, 0.0) == pytest.approx(3 * ei / length**3)


# --- electrostatics -----------------------------------------------------------------------------


def test_parallel_plate_pull_in_is_at_one_third_of_the_gap() -> None:
    k, g, a = 220.0, 2e-6, 218e-6 * 194e-6
    v_pi = parallel_plate_pull_in_v(k, g, a)
    assert v_pi == pytest.approx(math.sqrt(8 * k * g**3 / (27 * EPSILON_0_F_PER_M * a)))
    assert parallel_plate_deflection_m(k, g, a, v_pi) == pytest.approx(g / 3, rel=1e-9)
    # just below: the stable root, balancing the forces, below g/3
    for frac in (0.1, 0.5, 0.9, 0.999):
        v = frac * v_pi
        u = parallel_plate_deflection_m(k, g, a, v)
        assert 0 < u < g / 3
        assert k * u == pytest.approx(EPSILON_0_F_PER_M * a * v**2 / (2 * (g - u) ** 2), rel=1e-9)
    assert parallel_plate_deflection_m(k, g, a, -0.5 * v_pi) == parallel_plate_deflection_m(
        k, g, a, 0.5 * v_pi
    )
    assert parallel_plate_deflection_m(k, g, a, 0.0) == 0.0
    # no root above pull-in
    with pytest.raises(ValueError, match="above the pull-in"):
        parallel_plate_deflection_m(k, g, a, v_pi * (1 + 1e-6))


def test_deflection_grows_monotonically_up_to_pull_in() -> None:
    k, g, a = 100.0, 2e-6, 4e-8
    v_pi = parallel_plate_pull_in_v(k, g, a)
    us = [parallel_plate_deflection_m(k, g, a, v) for v in np.linspace(0, v_pi, 50)]
    assert all(b > a_ for a_, b in itertools.pairwise(us))


def test_tilting_plate_reduces_to_the_parallel_plate_for_a_small_plate() -> None:
    length, ei, c, g = 427.5e-6, 1.12e-8, 109e-6, 2e-6
    small = tilting_plate_pull_in(
        length_m=length,
        ei_n_m2=ei,
        tip_offset_m=c,
        plate_length_m=0.2e-6,
        plate_width_m=194e-6,
        gap_m=g,
    )
    k = tip_stiffness_n_per_m(length, ei, c)
    assert small.voltage_v == pytest.approx(parallel_plate_pull_in_v(k, g, 0.2e-6 * 194e-6), 1e-4)
    assert small.centre_deflection_m == pytest.approx(g / 3, rel=1e-3)
    big = tilting_plate_pull_in(
        length_m=length,
        ei_n_m2=ei,
        tip_offset_m=c,
        plate_length_m=218e-6,
        plate_width_m=194e-6,
        gap_m=g,
    )
    # the far edge closes first: lower pull-in, less centre travel than g/3
    assert big.voltage_v < parallel_plate_pull_in_v(k, g, 218e-6 * 194e-6)
    assert big.centre_deflection_m < g / 3 < big.far_edge_deflection_m
    assert big.tilt_rad > 0


# --- crab-leg frame -----------------------------------------------------------------------------


def test_crab_leg_frame_limits() -> None:
    l1, w, t, g_mod = 468e-6, 10e-6, 30e-6, 79.6e9
    kx, ky, kz = crab_leg_stiffness_n_per_m(
        l1_m=l1,
        l2_m=1e-4 * l1,
        width_m=w,
        thickness_m=t,
        youngs_modulus_pa=E_SI,
        shear_modulus_pa=g_mod,
    )
    # L2 -> 0 (its torsion then holds the knee rotation): L1 alone, fixed-guided in x and z
    assert kx == pytest.approx(E_SI * t * w**3 / l1**3, rel=1e-2)
    assert kz == pytest.approx(E_SI * w * t**3 / l1**3, rel=1e-2)
    assert ky == pytest.approx(E_SI * w * t / l1, rel=1e-2)
    # a real knee adds compliance
    kx2, _, kz2 = crab_leg_stiffness_n_per_m(
        l1_m=l1,
        l2_m=120e-6,
        width_m=w,
        thickness_m=t,
        youngs_modulus_pa=E_SI,
        shear_modulus_pa=g_mod,
    )
    assert kx2 < kx and kz2 < kz


# --- the thesis devices -------------------------------------------------------------------------


@pytest.mark.parametrize("dev_id", ["cantilever-1", "cantilever-3", "cantilever-4"])
def test_consistent_cantilevers_match_the_thesis_design_values(
    dev_id: str, record_property: Record
) -> None:
    spec = device(dev_id)
    assert spec.design.geometry_consistent is True
    pred = design_prediction(spec)
    cmp = thesis_comparison(spec, pred)
    _report(record_property, dev_id, cmp)
    for key in ("drive", "sense"):
        assert abs(cmp[f"{key}_vs_rom"]) < 0.05, key
        assert abs(cmp[f"{key}_vs_fea"]) < 0.05, key
        assert abs(cmp[f"{key}_vs_measured"]) < 0.05, key
    # the in-plane mode is the softer one (w = 29.5 um < t = 30 um)
    assert pred.f_sense_hz < pred.f_drive_hz
    assert pred.k_x_n_per_m < pred.k_z_n_per_m


def test_cantilever_1_numbers() -> None:
    pred = design_prediction(device("cantilever-1"))
    assert pred.f_drive_hz == pytest.approx(42.0e3, rel=0.01)  # thesis-notes: about 42/41 kHz
    assert pred.f_sense_hz == pytest.approx(40.9e3, rel=0.01)
    assert pred.k_z_n_per_m == pytest.approx(219.8, rel=1e-3)
    # modal mass: the tip mass plus a share of the beam (Rayleigh ~ 33/140 of 8.8e-10 kg)
    assert 2.97e-9 < pred.m_eff_kg < 2.97e-9 + 0.3 * 8.82e-10
    assert pred.static_gap_at_pull_in_m == pytest.approx(2 * pred.gap_m / 3)
    assert isinstance(pred, DesignPrediction)


def test_pull_in_disagrees_with_the_thesis_unless_the_electrode_is_smaller(
    record_property: Record,
) -> None:
    # full plate over 2 um: 37.3 V (36.4 V tilted) against 45.25 V ROM / 45.0 V measured
    c1 = device("cantilever-1")
    p1 = design_prediction(c1)
    assert p1.pull_in_tilt_v is not None and p1.pull_in_tilt_v < p1.pull_in_v
    for method in ("measured", "rom", "fea"):
        assert -0.22 < p1.pull_in_v / c1.design.pull_in_v[method] - 1 < -0.15
    # one effective-area factor fitted on device 1 predicts device 3's ROM pull-in within 5 %
    area_factor = (p1.pull_in_v / c1.design.pull_in_v["rom"]) ** 2
    assert area_factor == pytest.approx(0.68, abs=0.01)
    c3 = device("cantilever-3")
    v3 = design_prediction(c3).pull_in_v / math.sqrt(area_factor)
    assert v3 == pytest.approx(c3.design.pull_in_v["rom"], rel=0.05)
    # device 4: only with device 1's plate (the tabulated plate is inconsistent, see catalog)
    c4 = device("cantilever-4")
    v4_tab = design_prediction(c4).pull_in_v / math.sqrt(area_factor)
    v4_alt = design_prediction(
        c4, geometry={"plate_length_m": 218e-6, "plate_width_m": 194e-6}
    ).pull_in_v / math.sqrt(area_factor)
    assert abs(v4_alt / c4.design.pull_in_v["rom"] - 1) < 0.05
    assert abs(v4_tab / c4.design.pull_in_v["rom"] - 1) > 0.08
    text = (
        f"full-plate pull-in {p1.pull_in_v:.1f} V (tilt {p1.pull_in_tilt_v:.1f} V) vs ROM 45.25 V;"
        f" area factor {area_factor:.3f}; device 3 {v3:.1f} V vs 52.63 V;"
        f" device 4 {v4_tab:.1f} V (230x215 plate) / {v4_alt:.1f} V (218x194) vs 50.4 V"
    )
    print("\n" + text)
    record_property("pull-in", text)


@pytest.mark.parametrize(
    ("dev_id", "thesis_notes_khz"), [("cantilever-6", 24.0), ("cantilever-13", 30.0)]
)
def test_inconsistent_cantilevers_disagree_with_the_measured_frequency(
    dev_id: str, thesis_notes_khz: float, record_property: Record
) -> None:
    spec = device(dev_id)
    assert spec.design.geometry_consistent is False
    assert any("does not fit the measured" in line for line in spec.inconsistencies)
    pred = design_prediction(spec)
    cmp = thesis_comparison(spec, pred)
    _report(record_property, dev_id, cmp)
    assert cmp["drive_vs_measured"] < -0.20
    assert cmp["sense_vs_measured"] < -0.20
    # and the model lands where thesis-notes.md says the geometry goes
    assert pred.f_drive_hz / 1e3 == pytest.approx(thesis_notes_khz, rel=0.05)
    # the catalog keeps the measured frequency
    assert spec.mode("drive").f0_hz > 1.2 * pred.f_drive_hz


def test_crab_leg_against_fea_and_measurement(record_property: Record) -> None:
    spec = device("crab-leg-2")
    pred = design_prediction(spec)
    narrow = design_prediction(spec, geometry={"beam_width_m": 3.5e-6})
    cmp = thesis_comparison(spec, pred)
    _report(record_property, "crab-leg-2 (w 10 um)", cmp)
    _report(record_property, "crab-leg-2 (w 3.5 um)", thesis_comparison(spec, narrow))
    # Appendix D width: the in-plane (sense) mode is within 30 % of the FEA, the out-of-plane
    # mode is not near it: a 10 x 30 um member is (t/w)^2 = 9 x stiffer out of plane
    assert abs(cmp["sense_vs_fea"]) < 0.30
    assert cmp["drive_vs_fea"] > 1.0
    assert pred.f_drive_hz / pred.f_sense_hz > 1.8  # FEA: 19.8 / 20.1 = 0.99
    # Table 3.2 width: the in-plane mode collapses (w^3 scaling)
    assert narrow.f_sense_hz < 0.3 * spec.mode("sense").f0_design_hz["fea"]
    # the FEA pull-in (15 V) belongs to the soft z stiffness of its own frequency, not ours
    k_fea = spec.mode("drive").f0_design_hz["fea"] ** 2 * (2 * math.pi) ** 2 * pred.m_eff_kg
    v_fea = parallel_plate_pull_in_v(k_fea, pred.gap_m, pred.electrode_area_m2)
    assert v_fea == pytest.approx(spec.pull_in_v, rel=0.20)
    assert pred.pull_in_v > 2 * spec.pull_in_v
    assert pred.pull_in_tilt_v is None


def test_static_deflection_from_a_spec_or_a_prediction() -> None:
    spec = device("cantilever-1")
    pred = design_prediction(spec)
    u = static_deflection_m(spec, 15.0)
    assert u == static_deflection_m(pred, 15.0)
    f = EPSILON_0_F_PER_M * pred.electrode_area_m2 * 15.0**2 / (2 * (pred.gap_m - u) ** 2)
    assert pred.k_z_n_per_m * u == pytest.approx(f, rel=1e-9)
    assert static_deflection_m(pred, pred.pull_in_v) == pytest.approx(pred.gap_m / 3)
    with pytest.raises(ValueError):
        static_deflection_m(pred, 1.01 * pred.pull_in_v)


def test_every_catalog_device_has_a_prediction() -> None:
    for dev_id in device_ids():
        pred = design_prediction(device(dev_id))
        assert pred.f_drive_hz > 0 and pred.f_sense_hz > 0 and pred.pull_in_v > 0
        assert pred.m_eff_kg == pytest.approx(
            pred.k_z_n_per_m / (2 * math.pi * pred.f_drive_hz) ** 2
        )
    with pytest.raises(KeyError, match="no geometry keys"):
        design_prediction(device("cantilever-1"), geometry={"beam_lenght_m": 1e-4})


# --- catalog data read beside the model ----------------------------------------------------------


def test_all_appendix_d_devices_with_their_twins() -> None:
    twins = {device(d).thesis_devices: d for d in device_ids()}
    assert twins == {
        (1, 12): "cantilever-1",
        (2, 5, 8, 11): "crab-leg-2",
        (3, 10): "cantilever-3",
        (4, 9): "cantilever-4",
        (6, 7): "cantilever-6",
        (13, 14): "cantilever-13",
    }
    assert sorted(n for t in twins for n in t) == list(range(1, 15))


def test_per_mode_values_and_missing_aged_q() -> None:
    c3 = device("cantilever-3")
    assert c3.mode("drive").parasitic_capacitance_f == pytest.approx(3.2e-12)
    assert c3.mode("sense").parasitic_capacitance_f == pytest.approx(3.4e-12)
    assert c3.parasitic_capacitance_f == pytest.approx(3.2e-12)
    assert c3.mode("sense").f0_design_hz == {"rom": 46010.0, "fea": 46120.0}
    assert not c3.mode("drive").has_aged_q
    with pytest.raises(CatalogError, match="no aged Q"):
        _ = c3.mode("drive").q_aged
    assert device("cantilever-1").mode("drive").q_aged == 14.7
    assert c3.summary()["drive_q_aged"] is None
    # device 4's tabulated sweep misses its resonance: the default covers it
    c4 = device("cantilever-4")
    lo, hi = c4.sweep_hz
    assert lo < c4.mode("drive").f0_hz < hi
    assert [38000.0, 42000.0] in [a["value"] for a in c4.alternatives["test.sweep_hz"]]


def test_thermal_tables_and_interpolation() -> None:
    c1, c2 = device("cantilever-1"), device("crab-leg-2")
    assert device("cantilever-3").thermal is None
    t1, t2 = c1.thermal, c2.thermal
    assert t1 is not None and t2 is not None
    assert t1.drive_v_peak == 10.0 and t1.q_state == "aged"
    assert t1.temp_c[0] == 22.0 and t1.temp_c[-1] == 110.0 and len(t1.temp_c) == 10
    assert t1.f_ratio(22.0) == 1.0 and t1.q_ratio(22.0) == 1.0
    assert t1.f_ratio(110.0) == pytest.approx(40189.954 / 40195.437)
    assert t2.q_ratio(110.0) == pytest.approx(307.2 / 315.6)
    # piecewise linear between plateaus
    assert t1.f_at(35.0) == pytest.approx((40194.892 + 40194.375) / 2)
    # end-to-end coefficients of thesis-notes.md; least-squares slopes close to them
    assert (t1.f_ratio(110.0) - 1) / 88 * 1e6 == pytest.approx(-1.55, abs=0.01)
    assert (t2.f_ratio(110.0) - 1) / 88 * 1e6 == pytest.approx(-6.6, abs=0.05)
    assert t1.tcf_ppm_per_c == pytest.approx(-1.62, abs=0.01)
    # extrapolation: continuous at the ends, along the least-squares slope
    slope = t1.tcf_ppm_per_c * 1e-6
    assert t1.f_ratio(120.0) == pytest.approx(t1.f_ratio(110.0) + 10 * slope, rel=1e-12)
    assert t1.f_ratio(12.0) == pytest.approx(1.0 - 10 * slope, rel=1e-12)
    assert t1.f_ratio(110.0 + 1e-9) == pytest.approx(t1.f_ratio(110.0), abs=1e-12)
    with pytest.raises(ValueError):
        t1.f_ratio(math.nan)


def test_gyro_defaults_and_noise_features() -> None:
    for dev_id in device_ids():
        spec = device(dev_id)
        g = getattr(spec, "gyro", {})
        assert g == {"angular_gain": 1.0, "quadrature_coupling": 0.0, "centrifugal_factor": 1.0}
        for key in g:
            assert spec.sources[f"gyro.{key}"], (dev_id, key)
    n1, n2 = device("cantilever-1").noise, device("crab-leg-2").noise
    assert n1 is not None and n2 is not None
    assert (n1["bias_instability_deg_per_h"], n1["bias_instability_tau_s"]) == (30.0, 100.0)
    assert (n2["bias_instability_deg_per_h"], n2["bias_instability_tau_s"]) == (69.0, 27.0)
    assert device("cantilever-4").noise is None
    # the bound: white noise may not exceed the Allan minimum 0.664 B at tau_BI
    for n in (n1, n2):
        bound = 0.664 * n["bias_instability_deg_per_h"] * math.sqrt(n["bias_instability_tau_s"])
        assert n["angle_random_walk_max_deg_per_sqrt_h"] == pytest.approx(bound / 60, abs=0.01)
    # the thesis's ARW values are kept as rejected alternatives
    alts = device("cantilever-1").alternatives["noise.angle_random_walk_deg_per_sqrt_h"]
    assert alts[0]["value"] == 0.24 and "rejected" in alts[0]
    alts = device("crab-leg-2").alternatives["noise.angle_random_walk_deg_per_sqrt_h"]
    assert alts[0]["value"] == 1.25 and "rejected" in alts[0]


def test_design_data_and_recorded_inconsistencies() -> None:
    for dev_id in device_ids():
        spec = device(dev_id)
        assert spec.design.youngs_modulus_pa == 169e9
        assert spec.design.density_kg_per_m3 == RHO_SI
        assert spec.design.pull_in_v
        assert spec.pull_in_v in spec.design.pull_in_v.values()
        assert spec.inconsistencies, dev_id  # every Appendix D entry has at least one
    c1 = device("cantilever-1")
    assert c1.design.pull_in_v == {"measured": 45.0, "rom": 45.25, "fea": 45.2}
    assert any("41191" in line for line in c1.inconsistencies)
