"""Virtual wafers: simulated dies drawn from a design's geometry and a tolerance spec.

A drawn die is its catalog die scaled by the design model (:mod:`labgyro.catalog`'s
geometry → frequency, stiffness, modal mass) between the nominal and the drawn geometry:

    f_mode(die) = f_mode(catalog) × F_mode(drawn) / F_mode(nominal)
    m(die)      = m(catalog)      × m_eff(drawn) / m_eff(nominal)

and the bottom electrode keeps its calibrated effective area (the one that makes the
catalog's pull-in) while its gap is the drawn gap, so the pull-in follows
sqrt(k g³) with k = m ω². The nominal draw (every deviation zero) is therefore the catalog
die exactly; the model's relative sensitivities, not its absolute values (the cantilever's
design model is 4.5 % above the measured 40.19 kHz), move the drawn dies. docs/physics.md
("Virtual wafers") states the model and its limits.

Tolerances are 1σ of independent normal deviations (absolute for lengths, relative for the
Young's modulus and the Q factors); draws beyond ``clip_sigma`` are redrawn (a truncated
normal), so no draw leaves the physical range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.catalog import (
    DeviceSpec,
    design_prediction,
    device,
    frequency_determinant,
    frequency_parameter,
    tip_stiffness_n_per_m,
)
from sim_backend._gyro_params import ElectrodeParams, GyroParams, ModeParams

__all__ = [
    "DEFAULT_TOLERANCES",
    "TOLERANCE_KEYS",
    "DrawnDie",
    "ToleranceSpec",
    "die_seed_sequence",
    "draw_die",
    "model_sensitivities",
    "nominal_die",
    "wafer_die_id",
    "wafer_model",
]

#: Tolerance keys → (what they perturb, units, absolute or relative).
TOLERANCE_KEYS: dict[str, tuple[str, str, str]] = {
    "beam_width_m": ("beam (leg) width, lithography and etch bias", "m", "abs"),
    "thickness_m": ("device-layer thickness (beams and plate)", "m", "abs"),
    "gap_m": ("bottom-electrode gap (sacrificial layer)", "m", "abs"),
    "youngs_modulus_rel": ("Young's modulus (doping, crystal orientation)", "", "rel"),
    "q_rel": ("quality factor of each mode (packaging pressure, anchor loss)", "", "rel"),
}

#: The default process spread (1σ) per design family: SOI bulk micromachining with a 30 µm
#: device layer and a 2 µm gap (the thesis dies, Section 4). The ± limits of issue 20
#: (width ± 0.3 µm, device layer ± 1 µm, gap ± 0.1 µm, E ± 2 %) as 3σ, the truncation of the
#: draws; Q 10 % (packaging pressure). docs/physics.md states them.
_SOI_30UM = {
    "beam_width_m": 0.1e-6,
    "thickness_m": 0.33e-6,
    "gap_m": 0.033e-6,
    "youngs_modulus_rel": 0.0067,
    "q_rel": 0.10,
}
DEFAULT_TOLERANCES: dict[str, dict[str, float]] = {
    "cantilever": dict(_SOI_30UM),
    "crab-leg": dict(_SOI_30UM),
}


@dataclass(frozen=True)
class ToleranceSpec:
    """1σ spreads of the fabrication parameters (keys of :data:`TOLERANCE_KEYS`).

    Attributes
    ----------
    sigmas : Mapping[str, float]
        1σ per key (metres for ``*_m``, fractions for ``*_rel``); missing keys do not vary.
    clip_sigma : float
        Draws beyond this many σ are redrawn.
    source : str
        Where the spec came from (a file, or the design family's default).
    """

    sigmas: Mapping[str, float]
    clip_sigma: float = 3.0
    source: str = "default"

    def __post_init__(self) -> None:
        unknown = sorted(set(self.sigmas) - set(TOLERANCE_KEYS))
        if unknown:
            raise ValueError(
                f"{self.source}: unknown tolerance keys {unknown}; known: "
                + ", ".join(TOLERANCE_KEYS)
            )
        for k, v in self.sigmas.items():
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{self.source}: tolerance {k} must be a number, got {v!r}")
            if v < 0:
                raise ValueError(f"{self.source}: tolerance {k} must be >= 0, got {v}")
        if not (isinstance(self.clip_sigma, int | float) and 1.0 <= self.clip_sigma <= 10.0):
            raise ValueError(f"{self.source}: clip_sigma must be in [1, 10], got {self.clip_sigma}")

    @classmethod
    def default_for(cls, spec: DeviceSpec) -> ToleranceSpec:
        """The design family's default process spread (:data:`DEFAULT_TOLERANCES`)."""
        if spec.family not in DEFAULT_TOLERANCES:
            raise ValueError(f"{spec.id}: no default tolerances for family {spec.family!r}")
        return cls(dict(DEFAULT_TOLERANCES[spec.family]), source=f"default ({spec.family})")

    @classmethod
    def from_mapping(cls, data: Any, *, source: str = "<mapping>") -> ToleranceSpec:
        """Validate ``{"tolerances": {key: sigma}, "clip_sigma": 3}`` (a YAML document)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{source}: a tolerance spec is a mapping, got {type(data).__name__}")
        extra = sorted(set(data) - {"tolerances", "clip_sigma", "process", "notes", "source"})
        if extra:
            raise ValueError(
                f"{source}: unknown top-level keys {extra} (tolerances, clip_sigma, process, notes)"
            )
        tol = data.get("tolerances")
        if not isinstance(tol, Mapping) or not tol:
            raise ValueError(f"{source}: 'tolerances' must be a non-empty mapping of key: sigma")
        return cls(
            {str(k): v for k, v in tol.items()},
            clip_sigma=data.get("clip_sigma", 3.0),
            source=str(data.get("source", source)),
        )

    @classmethod
    def from_yaml(cls, path: str | Path) -> ToleranceSpec:
        """Load a tolerance file with :func:`yaml.safe_load` and validate it."""
        import yaml

        p = Path(path)
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"{p}: tolerance file not found") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"{p}: not valid YAML ({exc})") from None
        return cls.from_mapping(data, source=str(p))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "tolerances": dict(self.sigmas),
            "clip_sigma": self.clip_sigma,
            "source": self.source,
        }


def _beta(mass_ratio: float, offset_ratio: float, inertia_ratio: float) -> float:
    """The frequency parameter of :func:`labgyro.catalog.frequency_parameter`, bracketed.

    A drawn die is within a few per cent of its design: the root is searched in ±25 % of
    the bare clamped-free β scaled by the tip load first (one brentq, no 800-point scan),
    and by the catalog's full scan when that bracket does not hold a sign change.
    """
    from scipy.optimize import brentq

    def f(b: float) -> float:
        return frequency_determinant(b, mass_ratio, offset_ratio, inertia_ratio)

    key = (round(mass_ratio, 1), round(offset_ratio, 2), round(inertia_ratio, 2))
    guess = _BETA_GUESS.get(key)
    if guess is not None:
        lo, hi = 0.75 * guess, 1.25 * guess
        if (f(lo) > 0.0) != (f(hi) > 0.0):
            return float(brentq(f, lo, hi, xtol=1e-15, rtol=1e-14))
    beta = frequency_parameter(mass_ratio, offset_ratio, inertia_ratio)
    _BETA_GUESS[key] = beta
    return beta


_BETA_GUESS: dict[tuple[float, float, float], float] = {}
_NOMINAL: dict[str, WaferModel] = {}


@dataclass(frozen=True)
class WaferModel:
    """What the design model gives for one set of fabrication parameters."""

    f_drive_hz: float
    f_sense_hz: float
    m_eff_kg: float
    k_z_n_per_m: float


def _perturbed_spec(spec: DeviceSpec, values: Mapping[str, float]) -> DeviceSpec:
    """The catalog spec with drawn geometry and modulus (the tip plate thins with the layer)."""
    geo = dict(spec.geometry)
    t0 = geo["thickness_m"]
    for key in ("beam_width_m", "thickness_m", "gap_m"):
        if key in values:
            geo[key] = values[key]
    geo["tip_mass_kg"] = spec.geometry["tip_mass_kg"] * geo["thickness_m"] / t0
    e = values.get("youngs_modulus_pa", spec.design.youngs_modulus_pa)
    g = spec.design.shear_modulus_pa * e / spec.design.youngs_modulus_pa
    return replace(
        spec, geometry=geo, design=replace(spec.design, youngs_modulus_pa=e, shear_modulus_pa=g)
    )


def wafer_model(spec: DeviceSpec, values: Mapping[str, float] | None = None) -> WaferModel:
    """The design model at the catalog geometry with ``values`` drawn.

    ``values`` keys: ``beam_width_m``, ``thickness_m``, ``gap_m``, ``youngs_modulus_pa``.
    The cantilever uses the exact beam-with-tip-body frequency equation (no pull-in search:
    the drawn die's pull-in follows from k and g, see the module docstring); the crab leg
    the frame model of :func:`labgyro.catalog.design_prediction`.
    """
    s = _perturbed_spec(spec, values or {})
    if s.family != "cantilever":
        p = design_prediction(s)
        return WaferModel(p.f_drive_hz, p.f_sense_hz, p.m_eff_kg, p.k_z_n_per_m)
    geo, e = s.geometry, s.design.youngs_modulus_pa
    length, w, t = geo["beam_length_m"], geo["beam_width_m"], geo["thickness_m"]
    lp, wp, lc, mass = (
        geo["plate_length_m"],
        geo["plate_width_m"],
        geo["tip_offset_m"],
        geo["tip_mass_kg"],
    )
    out: dict[str, tuple[float, float]] = {}
    for axis, inertia, j_c in (
        ("z", w * t**3 / 12.0, mass * (lp**2 + t**2) / 12.0),
        ("x", t * w**3 / 12.0, mass * (lp**2 + wp**2) / 12.0),
    ):
        rho_a = s.design.density_kg_per_m3 * w * t
        beta = _beta(mass / (rho_a * length), lc / length, j_c / (rho_a * length**3))
        f = beta**2 * math.sqrt(e * inertia / (rho_a * length**4)) / (2.0 * math.pi)
        out[axis] = (f, tip_stiffness_n_per_m(length, e * inertia, lc))
    k_z = out["z"][1]
    return WaferModel(out["z"][0], out["x"][0], k_z / (2 * math.pi * out["z"][0]) ** 2, k_z)


@dataclass(frozen=True)
class DrawnDie:
    """One die of a virtual wafer.

    Attributes
    ----------
    die_id : str
        ``<design>-w<index>`` (index zero-padded to 4 digits).
    design : str
        The catalog design (its id).
    index : int
        Position on the wafer (the seed's spawn key).
    parameters : dict
        The drawn fabrication values (``beam_width_m`` ...), their deviations from nominal
        (``d_beam_width_m`` ...), and what the die model makes of them (``f_drive_hz``,
        ``f_sense_hz``, ``mismatch_hz``, ``pull_in_v``, ``q_drive``, ``q_sense``, ``mass_kg``).
    params : GyroParams
        The die the simulated bench runs.
    bench_seed : int
        Seed of the die's simulated bench (spawned from the campaign seed).
    """

    die_id: str
    design: str
    index: int
    parameters: dict[str, float]
    params: GyroParams
    bench_seed: int
    notes: tuple[str, ...] = field(default=())


def wafer_die_id(design: str, index: int) -> str:
    """``<design>-w<index>``, the index zero-padded to 4 digits."""
    return f"{design}-w{int(index):04d}"


def die_seed_sequence(campaign_seed: int, index: int) -> np.random.SeedSequence:
    """The ``index``-th child of the campaign seed (the same whatever the die count)."""
    return np.random.SeedSequence(entropy=int(campaign_seed), spawn_key=(int(index),))


def _truncated_normal(rng: np.random.Generator, sigma: float, clip: float) -> float:
    if sigma == 0.0:
        return 0.0
    while True:
        z = float(rng.standard_normal())
        if abs(z) <= clip:
            return z * sigma


def _nominal_values(spec: DeviceSpec) -> dict[str, float]:
    geo = spec.geometry
    return {
        "beam_width_m": geo["beam_width_m"],
        "thickness_m": geo["thickness_m"],
        "gap_m": geo["gap_m"],
        "youngs_modulus_pa": spec.design.youngs_modulus_pa,
    }


def _build_die(
    spec: DeviceSpec, values: Mapping[str, float], q_factors: tuple[float, float], q_state: str
) -> tuple[GyroParams, dict[str, float]]:
    """The catalog die scaled by the design model from nominal to ``values``."""
    base = GyroParams.from_catalog(spec, q_state=q_state)
    nom = _NOMINAL.get(spec.id) or _NOMINAL.setdefault(spec.id, wafer_model(spec))
    drawn = wafer_model(spec, values)
    f_d = base.drive.f0_hz * drawn.f_drive_hz / nom.f_drive_hz
    f_s = base.sense.f0_hz * drawn.f_sense_hz / nom.f_sense_hz
    mass = base.mass_kg * drawn.m_eff_kg / nom.m_eff_kg
    t_ratio = values["thickness_m"] / spec.geometry["thickness_m"]
    gap = values["gap_m"]

    def electrode(e: ElectrodeParams, area: float) -> ElectrodeParams:
        return replace(e, area_m2=area, gap_m=gap)

    params = replace(
        base,
        mass_kg=mass,
        drive=ModeParams("drive", "z", f_d, base.drive.q * q_factors[0]),
        sense=ModeParams("sense", "x", f_s, base.sense.q * q_factors[1]),
        bottom=electrode(base.bottom, base.bottom.area_m2),
        side=electrode(base.side, base.side.area_m2 * t_ratio),
    )
    derived = {
        "f_drive_hz": f_d,
        "f_sense_hz": f_s,
        "mismatch_hz": f_s - f_d,
        "pull_in_v": params.static_pull_in_v("bottom") if not params.bottom.is_comb else math.nan,
        "q_drive": params.drive.q,
        "q_sense": params.sense.q,
        "mass_kg": mass,
    }
    return params, derived


def draw_die(
    design: str,
    index: int,
    *,
    campaign_seed: int,
    tolerances: ToleranceSpec | None = None,
    q_state: str = "initial",
) -> DrawnDie:
    """Draw die ``index`` of a wafer of ``design`` (a catalog id) from the campaign seed.

    The die's draws use the first child of :func:`die_seed_sequence`, its bench seed the
    second: the same die is drawn whatever the number of dies, workers or their order.
    """
    spec = device(design)
    tol = tolerances or ToleranceSpec.default_for(spec)
    ss = die_seed_sequence(campaign_seed, index)
    draw_ss, bench_ss = ss.spawn(2)
    rng = np.random.default_rng(draw_ss)
    nominal = _nominal_values(spec)
    sig, clip = tol.sigmas, tol.clip_sigma
    dev = {k: _truncated_normal(rng, float(sig.get(k, 0.0)), clip) for k in TOLERANCE_KEYS}
    values = {
        "beam_width_m": nominal["beam_width_m"] + dev["beam_width_m"],
        "thickness_m": nominal["thickness_m"] + dev["thickness_m"],
        "gap_m": nominal["gap_m"] + dev["gap_m"],
        "youngs_modulus_pa": nominal["youngs_modulus_pa"] * (1.0 + dev["youngs_modulus_rel"]),
    }
    q_dev = (dev["q_rel"], _truncated_normal(rng, float(sig.get("q_rel", 0.0)), clip))
    if min(values.values()) <= 0.0 or min(q_dev) <= -1.0:
        raise ValueError(f"{design} die {index}: tolerances draw a non-physical die {values}")
    params, derived = _build_die(spec, values, (1.0 + q_dev[0], 1.0 + q_dev[1]), q_state)
    parameters = {**values, **{f"d_{k}": v for k, v in dev.items() if k != "q_rel"}}
    parameters.update({"d_q_drive_rel": q_dev[0], "d_q_sense_rel": q_dev[1], **derived})
    return DrawnDie(
        die_id=wafer_die_id(design, index),
        design=design,
        index=index,
        parameters=parameters,
        params=replace(params, device_id=design),
        bench_seed=int(bench_ss.generate_state(1, dtype=np.uint32)[0]),
    )


def nominal_die(design: str, *, q_state: str = "initial") -> GyroParams:
    """The die of the nominal draw (every deviation zero): the catalog die, rebuilt."""
    spec = device(design)
    params, _ = _build_die(spec, _nominal_values(spec), (1.0, 1.0), q_state)
    return params


def model_sensitivities(design: str, *, rel_step: float = 1e-4) -> dict[str, dict[str, float]]:
    """∂(die quantity)/∂(parameter) of the die model at nominal, by central differences.

    Returns ``{quantity: {parameter: derivative}}`` for the quantities ``f_drive_hz``,
    ``f_sense_hz``, ``mismatch_hz`` and ``pull_in_v`` and the parameters ``beam_width_m``,
    ``thickness_m``, ``gap_m`` (per metre) and ``youngs_modulus_rel`` (per unit fraction).
    """
    spec = device(design)
    nominal = _nominal_values(spec)

    def quantities(values: Mapping[str, float]) -> dict[str, float]:
        return _build_die(spec, values, (1.0, 1.0), "initial")[1]

    out: dict[str, dict[str, float]] = {
        q: {} for q in ("f_drive_hz", "f_sense_hz", "mismatch_hz", "pull_in_v")
    }
    for key in ("beam_width_m", "thickness_m", "gap_m", "youngs_modulus_rel"):
        target = "youngs_modulus_pa" if key == "youngs_modulus_rel" else key
        h = nominal[target] * rel_step
        lo, hi = dict(nominal), dict(nominal)
        lo[target] -= h
        hi[target] += h
        q_lo, q_hi = quantities(lo), quantities(hi)
        per = nominal[target] if key == "youngs_modulus_rel" else 1.0
        for q in out:
            out[q][key] = (q_hi[q] - q_lo[q]) / (2.0 * h) * per
    return out
