"""Parameters of a simulated gyroscope die (see docs/physics.md for the equations).

Both solvers — the fast envelope model that feeds the HF2 emulation and the time-domain model
that integrates the nonlinear ODE — take a :class:`GyroParams`; neither reads the catalog.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from labgyro.catalog import EPSILON_0_F_PER_M, SILICON_DENSITY_KG_PER_M3, DeviceSpec

__all__ = [
    "BOLTZMANN_J_PER_K",
    "SILICON_DENSITY_KG_PER_M3",
    "ElectrodeParams",
    "GyroParams",
    "ModeParams",
    "effective_mass_kg",
]

BOLTZMANN_J_PER_K = 1.380649e-23


@dataclass(frozen=True)
class ModeParams:
    """One mode: mechanical (unbiased) resonance and quality factor."""

    name: str  # "drive" or "sense"
    axis: str  # "z" or "x"
    f0_hz: float
    q: float

    @property
    def omega0_rad_s(self) -> float:
        """2π f0."""
        return 2.0 * math.pi * self.f0_hz


@dataclass(frozen=True)
class ElectrodeParams:
    """An electrode acting on one axis: a parallel plate (``law="plate"``, the default) or
    a comb (``law="comb"``: ``C = parasitic_f + dcdx_f_per_m · u``, force ``½ V² dC/dx``
    independent of the position, linear up to ``travel_m``; ``area_m2`` is not used)."""

    name: str  # "bottom" or "side"
    axis: str  # "z" or "x"
    area_m2: float
    gap_m: float
    parasitic_f: float
    law: str = "plate"
    dcdx_f_per_m: float = 0.0
    travel_m: float = 0.0

    @property
    def is_comb(self) -> bool:
        """True for a comb electrode."""
        return self.law == "comb"

    @property
    def c0_f(self) -> float:
        """ε0 A / g of a plate; 0 for a comb (its rest capacitance is in ``parasitic_f``)."""
        if self.is_comb:
            return 0.0
        return EPSILON_0_F_PER_M * self.area_m2 / self.gap_m

    @property
    def contact_m(self) -> float:
        """Deflection at which the axis is in contact: the gap, or a comb's travel."""
        return self.travel_m if self.is_comb else self.gap_m

    @property
    def port_capacitance_f(self) -> float:
        """Cp + C0: what the 1ω feedthrough current measures."""
        return self.parasitic_f + self.c0_f


@dataclass(frozen=True)
class GyroParams:
    """Everything the solvers need about one die.

    Attributes
    ----------
    mass_kg : float
        Modal mass shared by both modes (the same proof mass moves).
    angular_gain : float
        κ: Coriolis coupling factor of the two modes.
    quadrature_coupling : float
        ε_q: stiffness coupling k_q = ε_q sqrt(k_z k_x).
    centrifugal_factor : float
        χ: fraction of m Ω² acting as negative stiffness on both modes.
    """

    device_id: str
    mass_kg: float
    drive: ModeParams
    sense: ModeParams
    bottom: ElectrodeParams
    side: ElectrodeParams
    angular_gain: float = 1.0
    quadrature_coupling: float = 0.0
    centrifugal_factor: float = 1.0
    temp_c: float = 22.0

    def mode(self, axis: str) -> ModeParams:
        """The mode on axis ``"z"`` (drive) or ``"x"`` (sense)."""
        return self.drive if axis == "z" else self.sense

    def electrode(self, name: str) -> ElectrodeParams:
        """``"bottom"`` or ``"side"``."""
        if name not in ("bottom", "side"):
            raise ValueError(f"electrode must be 'bottom' or 'side', not {name!r}")
        return self.bottom if name == "bottom" else self.side

    def stiffness_n_per_m(self, axis: str) -> float:
        """k = m ω0² of the mode on ``axis``."""
        return self.mass_kg * self.mode(axis).omega0_rad_s ** 2

    def damping_n_s_per_m(self, axis: str) -> float:
        """c = m ω0 / Q."""
        m = self.mode(axis)
        return self.mass_kg * m.omega0_rad_s / m.q

    @property
    def quadrature_n_per_m(self) -> float:
        """k_q."""
        return self.quadrature_coupling * math.sqrt(
            self.stiffness_n_per_m("z") * self.stiffness_n_per_m("x")
        )

    def static_pull_in_v(self, electrode: str = "bottom") -> float:
        """Parallel-plate pull-in voltage sqrt(8 k g³ / (27 ε0 A)) of an electrode's mode
        (``inf`` for a comb: its force does not grow with the deflection)."""
        e = self.electrode(electrode)
        if e.is_comb:
            return math.inf
        k = self.stiffness_n_per_m(e.axis)
        return math.sqrt(8 * k * e.gap_m**3 / (27 * EPSILON_0_F_PER_M * e.area_m2))

    def with_modes(self, *, drive: ModeParams, sense: ModeParams, temp_c: float) -> GyroParams:
        """A copy at another temperature (new mode values)."""
        return replace(self, drive=drive, sense=sense, temp_c=temp_c)

    @classmethod
    def from_catalog(cls, spec: DeviceSpec, *, q_state: str = "initial") -> GyroParams:
        """Build the die from its catalog entry.

        Modal mass: tip plate plus 33/140 of a cantilever beam (Rayleigh); the crab leg's
        plate alone. The bottom electrode's effective area makes the drive mode's
        parallel-plate pull-in equal to the catalog pull-in (the plate tilts and the beam
        carries part of the load, so the full plate area over-states the coupling). The side
        electrode is the plate's sidewall (thickness × plate length) across the same gap.
        Each electrode's parasitic is the measured port capacitance less its C0.
        """
        if q_state not in ("initial", "aged"):
            raise ValueError(f"q_state must be 'initial' or 'aged', not {q_state!r}")
        mass = effective_mass_kg(spec)
        modes = {}
        for name in ("drive", "sense"):
            m = spec.mode(name)
            modes[name] = ModeParams(
                name=name,
                axis="z" if name == "drive" else "x",
                f0_hz=m.f0_hz,
                q=m.q_initial if q_state == "initial" else m.q_aged,
            )
        geo = spec.geometry
        gap = geo["gap_m"]
        area_b = spec.effective_electrode_area_m2  # pull-in on k_z = the catalog's
        area_s = geo["thickness_m"] * geo["plate_length_m"]
        cp = spec.parasitic_capacitance_f

        def electrode(name: str, axis: str, area: float) -> ElectrodeParams:
            law = spec.electrode(name)
            if law.is_comb:  # the whole measured port capacitance is its rest capacitance
                dcdx, travel = float(law.dcdx_f_per_m or 0.0), float(law.travel_m or 0.0)
                return ElectrodeParams(name, axis, 0.0, gap, cp, "comb", dcdx, travel)
            c0 = EPSILON_0_F_PER_M * area / gap
            return ElectrodeParams(name, axis, area, gap, max(cp - c0, 0.0))

        extra = getattr(spec, "gyro", {}) or {}
        return cls(
            device_id=spec.id,
            mass_kg=mass,
            drive=modes["drive"],
            sense=modes["sense"],
            bottom=electrode("bottom", "z", area_b),
            side=electrode("side", "x", area_s),
            angular_gain=float(extra.get("angular_gain", 1.0)),
            quadrature_coupling=float(extra.get("quadrature_coupling", 0.0)),
            centrifugal_factor=float(extra.get("centrifugal_factor", 1.0)),
        )


def effective_mass_kg(spec: DeviceSpec) -> float:
    """Modal mass at the plate: tip mass (+ 33/140 of the beam for a cantilever)."""
    return spec.modal_mass_kg  # the catalog's definition, shared with the analysis
