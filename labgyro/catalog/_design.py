"""Design model of the thesis dies from their catalog geometry.

Cantilever (thesis 3.3.2): a clamped Euler–Bernoulli beam (length L, width w, thickness t,
Young's modulus E, density ρ) carrying a rigid tip plate of mass M whose centre sits a distance
Lc beyond the beam tip, with rotary inertia J about its centre. The harmonic boundary
conditions at the tip (beam coordinate y, deflection δ, θ = δ' the tip slope) are

    EI δ'''(L) = −ω² M (δ + Lc θ)
    EI δ''(L)  =  ω² (M Lc δ + (J + M Lc²) θ)

(the thesis's eq. 3.62 is the case J = M (2 Lc)²/12, its 4/3 Lc² M term). With the general
solution ξ = a1 cos βs + a2 sin βs + a3 cosh βs + a4 sinh βs (s = y/L,
β⁴ = ρA ω² L⁴ / EI) the clamped root and these two conditions form a 4×4 determinant whose
lowest zero is the fundamental mode; the rows are scaled by powers of β so that the
determinant stays finite (→ 4) as β → 0, and the root is bracketed by a scan and polished with
:func:`scipy.optimize.brentq`. The drive mode bends out of plane (I = w t³/12; the plate rotates
about the x axis, J = M (Lp² + t²)/12); the sense mode in plane (I = t w³/12, J = M (Lp² + wp²)/12).

Stiffness and modal mass are referred to the plate centre: k = load / deflection there for a
point load at the plate centre (the beam tip carries the load and the moment Lc·F),
k = EI / (L³/3 + Lc L² + Lc² L), and m_eff = k / ω² (Rayleigh: the mass that gives the exact
frequency on that spring).

Mass. M is the catalog tip mass, not the plate mass from its dimensions: M is the input of the
thesis's own model (Table 3.2, eq. 3.62), it equals the solid plate (ρ Lp wp t) within 0.5 %
for devices 1, 3 and 6, and where the two disagree (devices 4/9 and 13/14, whose tip mass and
offset are copied from another device) the tabulated mass is the one that reproduces the
thesis's ROM/FEA and measured frequencies of device 4. The plate dimensions enter J and the
electrode area. The notes of each prediction state the plate mass when it differs by > 2 %.

Electrostatics (bottom electrode, drive axis). Parallel plate at the plate centre:
k u = ε0 A V² / (2 (g − u)²), stable root u < g/3, pull-in V_pi = sqrt(8 k g³ / (27 ε0 A)) at
u = g/3. Tilting plate: the beam tip translates δ and rotates θ, so the gap under the plate is
g − δ − θ s (s from the beam tip); the force and moment of the pressure ε0 V² / (2 gap²) are
integrated over the plate (64-point Gauss–Legendre) and balanced by the beam's tip stiffness
matrix. Pull-in is the voltage maximum along the equilibrium branch, found by stepping the
plate-centre deflection and solving the tilt that balances the moment (a displacement-controlled
path, which has no turning-point trouble).

Crab leg: four identical two-segment legs, each an L-shaped frame of prismatic Euler–Bernoulli
members (L1 from the anchor along y, L2 along x to the plate; width w in plane, thickness t),
fixed at the anchor and guided at the plate (translation free, rotation held: the plate stays
level in its translational modes). Each member has axial, both bending and Saint-Venant torsion
stiffness (G, torsion constant of the w × t rectangle); the 3×3 translational stiffness at the
guided end follows by static condensation of the direct-stiffness matrix. The four legs are
mirror images, so the cross terms cancel and the suspension stiffness is 4 × the leg diagonal.
Sense (x): in-plane bending of L1 (with the knee rotation restrained by L2); drive (z): out of
plane, bending of both members and torsion; the stiff in-plane direction (y, bending of L2) is
reported in ``extra``. Mass: the catalog plate mass plus 13/35 of the legs (the fixed-guided
Rayleigh fraction); comb fingers are not modelled. With only two members the guided-leg limit
is exact: L2 → 0 gives the fixed-guided beam 12 EI / L1³.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from labgyro.catalog._catalog import EPSILON_0_F_PER_M, DeviceSpec

__all__ = [
    "LEG_MASS_FRACTION",
    "DesignPrediction",
    "TiltPullIn",
    "cantilever_frequency_hz",
    "crab_leg_stiffness_n_per_m",
    "design_prediction",
    "frequency_determinant",
    "frequency_parameter",
    "parallel_plate_deflection_m",
    "parallel_plate_pull_in_v",
    "static_deflection_m",
    "thesis_comparison",
    "tilting_plate_pull_in",
    "tip_stiffness_n_per_m",
]

LEG_MASS_FRACTION = 13.0 / 35.0
"""Rayleigh modal-mass fraction of a fixed-guided beam (crab-leg suspension mass)."""

_BETA_SCAN_MIN = 1e-4
_BETA_SCAN_MAX = 1.9  # the bare clamped–free root is 1.8751; added inertia only lowers it
_PULL_IN_TOL = 1e-12
_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(64)


# --- cantilever with a rigid tip body --------------------------------------------------------


def frequency_determinant(
    beta: float, mass_ratio: float, offset_ratio: float, inertia_ratio: float
) -> float:
    """Scaled 4×4 determinant of the clamped beam with a rigid tip body.

    Parameters
    ----------
    beta : float
        Frequency parameter β = (ρA ω² L⁴ / EI)^(1/4), > 0.
    mass_ratio : float
        μ = M / (ρ A L), tip mass over beam mass.
    offset_ratio : float
        γ = Lc / L, offset of the body's centre of mass beyond the tip over beam length.
    inertia_ratio : float
        j = J / (ρ A L³), rotary inertia of the body about its own centre, normalised.

    Returns
    -------
    float
        The determinant with rows scaled by β⁻¹, β⁻² and β⁻³ (finite, → 4 as β → 0); its zeros
        are the natural frequencies.
    """
    b = float(beta)
    c, s, ch, sh = math.cos(b), math.sin(b), math.cosh(b), math.sinh(b)
    phi = np.array([c, s, ch, sh])  # ξ(1)
    d1 = np.array([-s, c, sh, ch])  # ξ'(1) / β
    d2 = np.array([-c, -s, ch, sh])  # ξ''(1) / β²
    d3 = np.array([s, -c, sh, ch])  # ξ'''(1) / β³
    j_tip = inertia_ratio + mass_ratio * offset_ratio**2
    # ξ'' = β⁴ (μγ ξ + (j + μγ²) ξ')   and   ξ''' = −β⁴ μ (ξ + γ ξ')
    moment = d2 - b**2 * mass_ratio * offset_ratio * phi - b**3 * j_tip * d1
    shear = d3 + b * mass_ratio * phi + b**2 * mass_ratio * offset_ratio * d1
    mat = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], moment, shear])
    return float(np.linalg.det(mat))


def frequency_parameter(mass_ratio: float, offset_ratio: float, inertia_ratio: float) -> float:
    """Lowest root β of :func:`frequency_determinant` (β² = ω L² sqrt(ρA / EI)).

    Raises
    ------
    ValueError
        If a ratio is negative or no root is found below the bare-beam value.
    """
    from scipy.optimize import brentq  # on first use: the catalog loads without SciPy

    if min(mass_ratio, offset_ratio, inertia_ratio) < 0.0:
        raise ValueError("mass, offset and inertia ratios must be >= 0")

    def f(b: float) -> float:
        return frequency_determinant(b, mass_ratio, offset_ratio, inertia_ratio)

    grid = np.geomspace(_BETA_SCAN_MIN, _BETA_SCAN_MAX, 800)
    prev_b, prev_v = float(grid[0]), f(float(grid[0]))
    for b in grid[1:]:
        v = f(float(b))
        if v == 0.0:
            return float(b)
        if (v > 0.0) != (prev_v > 0.0):
            return float(brentq(f, prev_b, float(b), xtol=1e-15, rtol=1e-14))
        prev_b, prev_v = float(b), v
    raise ValueError(
        f"no frequency root for mu={mass_ratio}, gamma={offset_ratio}, j={inertia_ratio} "
        f"with beta in [{_BETA_SCAN_MIN}, {_BETA_SCAN_MAX}]"
    )


def cantilever_frequency_hz(
    *,
    length_m: float,
    ei_n_m2: float,
    mass_per_length_kg_per_m: float,
    tip_mass_kg: float,
    tip_offset_m: float,
    tip_inertia_kg_m2: float,
) -> float:
    """Fundamental frequency of a clamped beam with a rigid tip body, Hz.

    Parameters
    ----------
    length_m, ei_n_m2, mass_per_length_kg_per_m : float
        Beam length, bending stiffness EI and mass per unit length ρA.
    tip_mass_kg, tip_offset_m, tip_inertia_kg_m2 : float
        Body mass, offset of its centre beyond the beam tip, rotary inertia about its centre.
    """
    rho_a, length = mass_per_length_kg_per_m, length_m
    beta = frequency_parameter(
        tip_mass_kg / (rho_a * length),
        tip_offset_m / length,
        tip_inertia_kg_m2 / (rho_a * length**3),
    )
    omega = beta**2 * math.sqrt(ei_n_m2 / (rho_a * length**4))
    return omega / (2.0 * math.pi)


def _tip_compliance(length_m: float, ei_n_m2: float) -> NDArray[np.float64]:
    """Compliance of a cantilever tip: (δ, θ) per (force, moment)."""
    length = length_m
    return (
        np.array([[length**3 / 3.0, length**2 / 2.0], [length**2 / 2.0, length]], dtype=float)
        / ei_n_m2
    )


def tip_stiffness_n_per_m(length_m: float, ei_n_m2: float, tip_offset_m: float) -> float:
    """Static stiffness at the plate centre: EI / (L³/3 + Lc L² + Lc² L), N/m."""
    length, c = length_m, tip_offset_m
    return ei_n_m2 / (length**3 / 3.0 + c * length**2 + c**2 * length)


# --- electrostatics -------------------------------------------------------------------------


def parallel_plate_pull_in_v(stiffness_n_per_m: float, gap_m: float, area_m2: float) -> float:
    """Parallel-plate pull-in voltage sqrt(8 k g³ / (27 ε0 A)), V."""
    return math.sqrt(8.0 * stiffness_n_per_m * gap_m**3 / (27.0 * EPSILON_0_F_PER_M * area_m2))


def parallel_plate_deflection_m(
    stiffness_n_per_m: float, gap_m: float, area_m2: float, voltage_v: float
) -> float:
    """Stable static deflection of a parallel-plate actuator, m (towards the electrode).

    Solves k u = ε0 A V² / (2 (g − u)²) on the stable branch 0 <= u <= g/3.

    Raises
    ------
    ValueError
        Above the pull-in voltage (no static equilibrium exists).
    """
    from scipy.optimize import brentq  # on first use: the catalog loads without SciPy

    load = EPSILON_0_F_PER_M * area_m2 * voltage_v**2 / (2.0 * stiffness_n_per_m * gap_m**3)
    # x (1 - x)² = load with x = u/g; the stable branch ends at x = 1/3, load = 4/27
    limit = 4.0 / 27.0
    if load > limit * (1.0 + _PULL_IN_TOL):
        v_pi = parallel_plate_pull_in_v(stiffness_n_per_m, gap_m, area_m2)
        raise ValueError(
            f"{abs(voltage_v):.6g} V is above the pull-in voltage {v_pi:.6g} V: no equilibrium"
        )
    if load >= limit:
        return gap_m / 3.0
    if load == 0.0:
        return 0.0
    x = brentq(lambda x: x * (1.0 - x) ** 2 - load, 0.0, 1.0 / 3.0, xtol=1e-16, rtol=1e-15)
    return float(x) * gap_m


@dataclass(frozen=True)
class TiltPullIn:
    """Pull-in of the tilting plate: voltage, plate-centre deflection and tip slope."""

    voltage_v: float
    centre_deflection_m: float
    tilt_rad: float
    far_edge_deflection_m: float


def tilting_plate_pull_in(
    *,
    length_m: float,
    ei_n_m2: float,
    tip_offset_m: float,
    plate_length_m: float,
    plate_width_m: float,
    gap_m: float,
) -> TiltPullIn:
    """Pull-in of a rigid plate on a cantilever tip over a bottom electrode.

    The gap under the plate is g − δ − θ s for s (from the beam tip) over
    [Lc − Lp/2, Lc + Lp/2]; force and moment of the pressure ε0 V² / (2 gap²) are integrated
    over the plate and balance the tip stiffness matrix of the beam. The equilibrium path is
    followed in the plate-centre deflection u_c (θ solves the moment balance, V² then follows
    from the force balance); pull-in is the maximum of V along it.
    """
    from scipy.optimize import brentq, minimize_scalar  # on first use, as above

    stiff = np.linalg.inv(_tip_compliance(length_m, ei_n_m2))
    lc, half = tip_offset_m, plate_length_m / 2.0
    s0, s1 = lc - half, lc + half
    s = 0.5 * (s1 - s0) * _GAUSS_X + 0.5 * (s1 + s0)
    ws = 0.5 * (s1 - s0) * _GAUSS_W

    def load_per_v2(q: NDArray[np.float64]) -> NDArray[np.float64]:
        gap = gap_m - q[0] - q[1] * s
        p = EPSILON_0_F_PER_M * plate_width_m / (2.0 * gap**2)
        return np.array([np.sum(ws * p), np.sum(ws * p * s)])

    def state(uc: float) -> tuple[float, NDArray[np.float64]]:
        def residual(th: float) -> float:
            q = np.array([uc - lc * th, th])
            kq, fq = stiff @ q, load_per_v2(q)
            return float(kq[1] * fq[0] - kq[0] * fq[1])

        # θ where the beam load's force vanishes, and θ where the far edge touches
        th_zero_force = uc * stiff[0, 0] / (stiff[0, 0] * lc - stiff[0, 1])
        th_touch = (gap_m - uc) / max(s1 - lc, 1e-30)
        hi = min(th_zero_force, th_touch * (1.0 - 1e-9))
        th = float(brentq(residual, 0.0, hi, xtol=1e-20, rtol=1e-14))
        q = np.array([uc - lc * th, th])
        return float((stiff @ q)[0] / load_per_v2(q)[0]), q

    res = minimize_scalar(
        lambda u: -state(float(u))[0],
        bounds=(1e-3 * gap_m, 0.6 * gap_m),
        method="bounded",
        options={"xatol": 1e-9 * gap_m},
    )
    uc = float(res.x)
    v2, q = state(uc)
    return TiltPullIn(
        voltage_v=math.sqrt(v2),
        centre_deflection_m=uc,
        tilt_rad=float(q[1]),
        far_edge_deflection_m=float(q[0] + q[1] * s1),
    )


# --- crab leg ------------------------------------------------------------------------------


def _frame_element(
    length: float, e: float, g: float, area: float, i_y: float, i_z: float, j_t: float
) -> NDArray[np.float64]:
    """12×12 local stiffness of a 3-D Euler–Bernoulli frame member (x along the member)."""
    k = np.zeros((12, 12))

    def put(i: int, j: int, v: float) -> None:
        k[i, j] += v
        if i != j:
            k[j, i] += v

    ea, gj = e * area / length, g * j_t / length
    for i, j, v in ((0, 0, ea), (6, 6, ea), (0, 6, -ea), (3, 3, gj), (9, 9, gj), (3, 9, -gj)):
        put(i, j, v)
    ln = length
    bz = e * i_z / ln**3  # bending in the x-y plane: v (1, 7), θz (5, 11)
    for i, j, v in (
        (1, 1, 12.0),
        (1, 5, 6 * ln),
        (1, 7, -12.0),
        (1, 11, 6 * ln),
        (5, 5, 4 * ln**2),
        (5, 7, -6 * ln),
        (5, 11, 2 * ln**2),
        (7, 7, 12.0),
        (7, 11, -6 * ln),
        (11, 11, 4 * ln**2),
    ):
        put(i, j, bz * v)
    by = e * i_y / ln**3  # bending in the x-z plane: w (2, 8), θy (4, 10)
    for i, j, v in (
        (2, 2, 12.0),
        (2, 4, -6 * ln),
        (2, 8, -12.0),
        (2, 10, -6 * ln),
        (4, 4, 4 * ln**2),
        (4, 8, 6 * ln),
        (4, 10, 2 * ln**2),
        (8, 8, 12.0),
        (8, 10, 6 * ln),
        (10, 10, 4 * ln**2),
    ):
        put(i, j, by * v)
    return k


def _rect_torsion_constant(a: float, b: float) -> float:
    """Saint-Venant torsion constant of an a × b rectangle (Roark's approximation)."""
    long, short = max(a, b), min(a, b)
    return long * short**3 * (1.0 / 3.0 - 0.21 * short / long * (1.0 - short**4 / (12 * long**4)))


def crab_leg_stiffness_n_per_m(
    *,
    l1_m: float,
    l2_m: float,
    width_m: float,
    thickness_m: float,
    youngs_modulus_pa: float,
    shear_modulus_pa: float,
) -> tuple[float, float, float]:
    """Stiffness (k_x, k_y, k_z) of ONE crab leg at its guided end, N/m.

    L1 runs from the anchor along y, L2 from the knee along x to the plate; the anchor is
    fixed, the plate end guided (rotations held). x: L1 bends in plane; y: L2 bends in plane;
    z: both bend out of plane and twist.
    """
    w, t = width_m, thickness_m
    area, i_y, i_z = w * t, w * t**3 / 12.0, t * w**3 / 12.0  # local y in plane, z out of plane
    j_t = _rect_torsion_constant(w, t)
    big = np.zeros((18, 18))
    for node, axis, length in ((0, (0.0, 1.0, 0.0), l1_m), (1, (1.0, 0.0, 0.0), l2_m)):
        ex = np.array(axis)
        ez = np.array([0.0, 0.0, 1.0])
        rot = np.vstack([ex, np.cross(ez, ex), ez])
        t12 = np.kron(np.eye(4), rot)
        ke = (
            t12.T
            @ _frame_element(length, youngs_modulus_pa, shear_modulus_pa, area, i_y, i_z, j_t)
            @ t12
        )
        idx = np.arange(6 * node, 6 * node + 12)
        big[np.ix_(idx, idx)] += ke
    knee, end = np.arange(6, 12), np.arange(12, 15)  # the plate end's rotations are held
    k_kk, k_ke = big[np.ix_(knee, knee)], big[np.ix_(knee, end)]
    k_end = big[np.ix_(end, end)] - k_ke.T @ np.linalg.solve(k_kk, k_ke)  # static condensation
    return float(k_end[0, 0]), float(k_end[1, 1]), float(k_end[2, 2])


# --- the prediction for a catalog device ------------------------------------------------------


@dataclass(frozen=True)
class DesignPrediction:
    """What the geometry predicts for a die (see the module docstring for the models).

    Attributes
    ----------
    f_drive_hz, f_sense_hz : float
        Natural frequencies of the drive (z, out of plane) and sense (x, in plane) modes.
    k_z_n_per_m, k_x_n_per_m : float
        Static stiffness at the plate centre in z and x.
    m_eff_kg, m_eff_sense_kg : float
        Modal mass at the plate centre, k / ω², of the drive and sense modes.
    gap_m, electrode_area_m2 : float
        Bottom-electrode gap and area (the full plate).
    pull_in_v : float
        Parallel-plate pull-in of the bottom electrode on k_z.
    static_deflection_at_pull_in_m, static_gap_at_pull_in_m : float
        Plate-centre deflection (g/3) and the gap left (2g/3) at the parallel-plate pull-in.
    pull_in_tilt_v, static_deflection_at_pull_in_tilt_m : float or None
        The same with the plate tilt (cantilevers only).
    extra : Mapping[str, float]
        Further model outputs (crab leg: the stiff in-plane direction ``k_y``, ``f_y_hz``).
    """

    device_id: str
    model: str
    f_drive_hz: float
    f_sense_hz: float
    k_z_n_per_m: float
    k_x_n_per_m: float
    m_eff_kg: float
    m_eff_sense_kg: float
    gap_m: float
    electrode_area_m2: float
    pull_in_v: float
    static_deflection_at_pull_in_m: float
    static_gap_at_pull_in_m: float
    pull_in_tilt_v: float | None = None
    static_deflection_at_pull_in_tilt_m: float | None = None
    extra: Mapping[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


def _with_geometry(spec: DeviceSpec, overrides: Mapping[str, float] | None) -> DeviceSpec:
    if not overrides:
        return spec
    unknown = set(overrides) - set(spec.geometry)
    if unknown:
        raise KeyError(f"{spec.id}: no geometry keys {sorted(unknown)}")
    return replace(spec, geometry={**spec.geometry, **overrides})


def design_prediction(
    spec: DeviceSpec, *, geometry: Mapping[str, float] | None = None
) -> DesignPrediction:
    """Predict frequencies, stiffness, modal mass and pull-in from the catalog geometry.

    Parameters
    ----------
    spec : DeviceSpec
        A catalog device (family ``"cantilever"`` or ``"crab-leg"``).
    geometry : Mapping[str, float], optional
        Geometry values to use instead of the catalog defaults (e.g. an alternative of the
        catalog, ``{"beam_width_m": 3.5e-6}``).

    Returns
    -------
    DesignPrediction
    """
    spec = _with_geometry(spec, geometry)
    if spec.family == "cantilever":
        return _cantilever(spec)
    if spec.family == "crab-leg":
        return _crab_leg(spec)
    raise ValueError(f"{spec.id}: no design model for family {spec.family!r}")


def _cantilever(spec: DeviceSpec) -> DesignPrediction:
    geo, mat = spec.geometry, spec.design
    e, rho = mat.youngs_modulus_pa, mat.density_kg_per_m3
    length, w, t = geo["beam_length_m"], geo["beam_width_m"], geo["thickness_m"]
    lp, wp, gap = geo["plate_length_m"], geo["plate_width_m"], geo["gap_m"]
    lc, mass = geo["tip_offset_m"], geo["tip_mass_kg"]
    rho_a = rho * w * t
    notes: list[str] = [
        f"E = {e / 1e9:g} GPa, rho = {rho:g} kg/m3; M = catalog tip mass {mass:.4g} kg",
    ]
    plate_mass = rho * lp * wp * t
    if abs(plate_mass / mass - 1.0) > 0.02:
        notes.append(
            f"solid plate {lp * 1e6:g} x {wp * 1e6:g} x {t * 1e6:g} um would weigh "
            f"{plate_mass:.4g} kg ({100 * (plate_mass / mass - 1):+.1f} % vs the tip mass)"
        )
    if abs(lc / (lp / 2.0) - 1.0) > 0.02:
        notes.append(f"tip offset {lc * 1e6:g} um is not half the plate length ({lp * 1e6:g} um)")
    out = {}
    for axis, inertia, j_c in (
        ("z", w * t**3 / 12.0, mass * (lp**2 + t**2) / 12.0),
        ("x", t * w**3 / 12.0, mass * (lp**2 + wp**2) / 12.0),
    ):
        ei = e * inertia
        f = cantilever_frequency_hz(
            length_m=length,
            ei_n_m2=ei,
            mass_per_length_kg_per_m=rho_a,
            tip_mass_kg=mass,
            tip_offset_m=lc,
            tip_inertia_kg_m2=j_c,
        )
        k = tip_stiffness_n_per_m(length, ei, lc)
        out[axis] = (f, k, k / (2.0 * math.pi * f) ** 2)
    area = lp * wp
    tilt = tilting_plate_pull_in(
        length_m=length,
        ei_n_m2=e * w * t**3 / 12.0,
        tip_offset_m=lc,
        plate_length_m=lp,
        plate_width_m=wp,
        gap_m=gap,
    )
    return DesignPrediction(
        device_id=spec.id,
        model="cantilever: Euler-Bernoulli beam + rigid tip plate (exact frequency equation)",
        f_drive_hz=out["z"][0],
        f_sense_hz=out["x"][0],
        k_z_n_per_m=out["z"][1],
        k_x_n_per_m=out["x"][1],
        m_eff_kg=out["z"][2],
        m_eff_sense_kg=out["x"][2],
        gap_m=gap,
        electrode_area_m2=area,
        pull_in_v=parallel_plate_pull_in_v(out["z"][1], gap, area),
        static_deflection_at_pull_in_m=gap / 3.0,
        static_gap_at_pull_in_m=2.0 * gap / 3.0,
        pull_in_tilt_v=tilt.voltage_v,
        static_deflection_at_pull_in_tilt_m=tilt.centre_deflection_m,
        extra={"tilt_at_pull_in_rad": tilt.tilt_rad, "plate_mass_kg": plate_mass},
        notes=tuple(notes),
    )


def _crab_leg(spec: DeviceSpec) -> DesignPrediction:
    geo, mat = spec.geometry, spec.design
    e, g, rho = mat.youngs_modulus_pa, mat.shear_modulus_pa, mat.density_kg_per_m3
    l1, l2 = geo["beam_length_m"], geo["beam2_length_m"]
    w, t, gap = geo["beam_width_m"], geo["thickness_m"], geo["gap_m"]
    lp, wp = geo["plate_length_m"], geo["plate_width_m"]
    kx1, ky1, kz1 = crab_leg_stiffness_n_per_m(
        l1_m=l1, l2_m=l2, width_m=w, thickness_m=t, youngs_modulus_pa=e, shear_modulus_pa=g
    )
    kx, ky, kz = 4.0 * kx1, 4.0 * ky1, 4.0 * kz1
    legs = 4.0 * rho * w * t * (l1 + l2)
    mass = geo["tip_mass_kg"] + LEG_MASS_FRACTION * legs

    def freq(k: float) -> float:
        return math.sqrt(k / mass) / (2.0 * math.pi)

    area = lp * wp
    notes = (
        f"E = {e / 1e9:g} GPa, G = {g / 1e9:g} GPa; w = {w * 1e6:g} um, t = {t * 1e6:g} um",
        f"mass = plate {geo['tip_mass_kg']:.4g} kg + 13/35 of the legs ({legs:.3g} kg); "
        "comb fingers not modelled",
        "out-of-plane/in-plane stiffness of one member scales as (t/w)^2 = "
        f"{(t / w) ** 2:.3g}: the z and x modes cannot be matched by L1/L2 alone",
    )
    return DesignPrediction(
        device_id=spec.id,
        model="crab-leg: four L-shaped two-member frames, fixed anchor, guided plate",
        f_drive_hz=freq(kz),
        f_sense_hz=freq(kx),
        k_z_n_per_m=kz,
        k_x_n_per_m=kx,
        m_eff_kg=mass,
        m_eff_sense_kg=mass,
        gap_m=gap,
        electrode_area_m2=area,
        pull_in_v=parallel_plate_pull_in_v(kz, gap, area),
        static_deflection_at_pull_in_m=gap / 3.0,
        static_gap_at_pull_in_m=2.0 * gap / 3.0,
        extra={"k_y_n_per_m": ky, "f_y_hz": freq(ky)},
        notes=notes,
    )


def static_deflection_m(spec_or_pred: DeviceSpec | DesignPrediction, v: float) -> float:
    """Static plate-centre deflection under a DC voltage on the bottom electrode, m.

    Parallel-plate model on the predicted k_z with the full plate as the electrode; a
    :class:`DeviceSpec` is first turned into its :func:`design_prediction`.

    Raises
    ------
    ValueError
        Above the (parallel-plate) pull-in voltage.
    """
    pred = spec_or_pred if isinstance(spec_or_pred, DesignPrediction) else None
    if pred is None:
        assert isinstance(spec_or_pred, DeviceSpec)
        pred = design_prediction(spec_or_pred)
    return parallel_plate_deflection_m(pred.k_z_n_per_m, pred.gap_m, pred.electrode_area_m2, v)


def thesis_comparison(spec: DeviceSpec, pred: DesignPrediction) -> dict[str, float]:
    """Relative differences (model / thesis − 1) against every thesis value available.

    Keys: ``drive_vs_measured``, ``sense_vs_measured``, ``drive_vs_rom``, ``drive_vs_fea``,
    ``sense_vs_rom``, ``sense_vs_fea``, ``pull_in_vs_<method>``, ``pull_in_tilt_vs_<method>``
    (only those the thesis gives).
    """
    out: dict[str, float] = {}
    for name, f_model in (("drive", pred.f_drive_hz), ("sense", pred.f_sense_hz)):
        m = spec.mode(name)
        out[f"{name}_vs_measured"] = f_model / m.f0_hz - 1.0
        for method, f_thesis in m.f0_design_hz.items():
            out[f"{name}_vs_{method}"] = f_model / f_thesis - 1.0
    for method, v in spec.design.pull_in_v.items():
        out[f"pull_in_vs_{method}"] = pred.pull_in_v / v - 1.0
        if pred.pull_in_tilt_v is not None:
            out[f"pull_in_tilt_vs_{method}"] = pred.pull_in_tilt_v / v - 1.0
    return out
