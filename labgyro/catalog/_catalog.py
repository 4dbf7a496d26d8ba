"""The device catalog: thesis dies with their measured values and where each came from.

The catalog lives in :mod:`labgyro` (not in :mod:`sim_backend`) because the real bench needs it
too: the interlock derives a die's voltage limit from its pull-in voltage, and the sweep
procedure centres its span on the expected resonance. The simulated bench reads the same file.

Every value of ``devices.yaml`` is a node ``{value, source}``; where the thesis is inconsistent
the node also carries ``alternatives`` (each with ``rejected:`` or ``note:``) or a ``flag:`` on
the default itself. :attr:`DeviceSpec.inconsistencies` collects them as readable lines.
"""

from __future__ import annotations

import difflib
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from typing import Any

from labgyro.catalog._image import IMAGE_NAME, SOURCE_NAME, catalog_data
from labgyro.core import LabgyroError

__all__ = [
    "EPSILON_0_F_PER_M",
    "CatalogError",
    "DesignSpec",
    "DeviceSpec",
    "ModeSpec",
    "ThermalSpec",
    "device",
    "device_ids",
    "load_catalog",
]

EPSILON_0_F_PER_M = 8.8541878128e-12

#: Density of single-crystal silicon (kg/m³), for the modal mass.
SILICON_DENSITY_KG_PER_M3 = 2330.0

GYRO_DEFAULTS: Mapping[str, float] = {
    "angular_gain": 1.0,
    "quadrature_coupling": 0.0,
    "centrifugal_factor": 1.0,
}


class CatalogError(LabgyroError):
    """The catalog has no such device, or the catalog file is malformed."""


@dataclass(frozen=True)
class ModeSpec:
    """One vibration mode of a die as measured in the thesis.

    Attributes
    ----------
    q_aged_value : float or None
        Quality factor of the aged die, None where the thesis gives none (then
        :attr:`q_aged` raises and ``notes["q_aged"]`` says why).
    parasitic_capacitance_f : float or None
        Port capacitance of this mode's electrode where the thesis gives one per mode, F.
    f0_design_hz : Mapping[str, float]
        The thesis's design frequencies by method (``"rom"``, ``"fea"``); empty if none.
    """

    name: str
    axis: str
    f0_hz: float
    q_initial: float
    q_aged_value: float | None
    sources: Mapping[str, str] = field(default_factory=dict)
    parasitic_capacitance_f: float | None = None
    f0_design_hz: Mapping[str, float] = field(default_factory=dict)
    notes: Mapping[str, str] = field(default_factory=dict)

    @property
    def q_aged(self) -> float:
        """Q of the aged die; :class:`CatalogError` if the thesis gives none for this mode."""
        if self.q_aged_value is None:
            why = self.notes.get("q_aged", "not given by the thesis")
            raise CatalogError(f"mode {self.name!r} has no aged Q ({why})")
        return self.q_aged_value

    @property
    def has_aged_q(self) -> bool:
        """Whether the thesis gives an aged Q for this mode."""
        return self.q_aged_value is not None


@dataclass(frozen=True)
class ThermalSpec:
    """Measured f(T) and Q(T) of a die (thesis Table 6.4), as plain tuples.

    Attributes
    ----------
    temp_c, f_hz, q : tuple of float
        Plateau temperatures (°C, increasing), resonance frequencies (Hz) and quality factors.
    reference_temp_c : float
        Temperature at which the ratios are 1 (22 °C, a table point).
    drive_v_peak : float or None
        Drive amplitude of the measurement (10 V peak for Table 6.4).
    q_state : str
        Which Q state the table was measured in (``"aged"`` for Table 6.4).

    Notes
    -----
    :meth:`f_ratio` and :meth:`q_ratio` interpolate piecewise-linearly between the plateaus.
    Outside the measured range they continue from the nearest end point along the
    least-squares line through the whole table (the mean coefficient over 22-110 °C), not
    along the last segment, whose slope is dominated by the readout scatter of two plateaus
    (the cantilever's 100-110 °C segment is -0.8 ppm/°C against a least-squares -1.62 ppm/°C).
    Apply the ratios to the catalog's f0 and Q: the table's absolute values belong to its own
    drive level and die state.
    """

    source: str
    temp_c: tuple[float, ...]
    f_hz: tuple[float, ...]
    q: tuple[float, ...]
    reference_temp_c: float = 22.0
    drive_v_peak: float | None = None
    q_state: str = "aged"
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.temp_c)
        if n < 2 or len(self.f_hz) != n or len(self.q) != n:
            raise CatalogError("thermal: temp_c, f_hz and q need the same length (>= 2)")
        if any(b <= a for a, b in itertools.pairwise(self.temp_c)):
            raise CatalogError("thermal: temp_c must increase")
        if self.reference_temp_c not in self.temp_c:
            raise CatalogError("thermal: reference_temp_c must be one of the table temperatures")

    def _interp(self, values: Sequence[float], temp_c: float) -> float:
        t = self.temp_c
        x = float(temp_c)
        if not math.isfinite(x):
            raise ValueError(f"temperature must be finite, not {temp_c!r}")
        if x < t[0] or x > t[-1]:
            slope = _ls_slope(t, values)
            end = 0 if x < t[0] else -1
            return values[end] + slope * (x - t[end])
        for i in range(len(t) - 1):
            if x <= t[i + 1]:
                w = (x - t[i]) / (t[i + 1] - t[i])
                return values[i] + w * (values[i + 1] - values[i])
        return values[-1]  # pragma: no cover - x == t[-1] returns in the loop

    def _reference(self, values: Sequence[float]) -> float:
        return values[self.temp_c.index(self.reference_temp_c)]

    def f_at(self, temp_c: float) -> float:
        """Interpolated table frequency at ``temp_c``, Hz (the table's own drive level)."""
        return self._interp(self.f_hz, temp_c)

    def q_at(self, temp_c: float) -> float:
        """Interpolated table Q at ``temp_c`` (the table's die state)."""
        return self._interp(self.q, temp_c)

    def f_ratio(self, temp_c: float) -> float:
        """f(T)/f(reference): 1 at 22 °C, piecewise linear, extrapolated as documented."""
        return self.f_at(temp_c) / self._reference(self.f_hz)

    def q_ratio(self, temp_c: float) -> float:
        """Q(T)/Q(reference): 1 at 22 °C, piecewise linear, extrapolated as documented."""
        return self.q_at(temp_c) / self._reference(self.q)

    @property
    def tcf_ppm_per_c(self) -> float:
        """Mean temperature coefficient of frequency (least-squares slope / f_ref), ppm/°C."""
        return 1e6 * _ls_slope(self.temp_c, self.f_hz) / self._reference(self.f_hz)


def _ls_slope(x: Sequence[float], y: Sequence[float]) -> float:
    n = len(x)
    mx = sum(x) / n
    my = sum(y) / n
    sxx = sum((a - mx) ** 2 for a in x)
    sxy = sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True))
    return sxy / sxx


ELECTRODE_LAWS = ("plate", "comb")


@dataclass(frozen=True)
class ElectrodeSpec:
    """The force law of one electrode of a die (docs/physics.md, "Electrode laws").

    Attributes
    ----------
    name : str
        ``"bottom"`` (acts on z, the drive mode) or ``"side"`` (acts on x, the sense mode).
    law : str
        ``"plate"``: gap-closing parallel plate (the default, both cantilever electrodes);
        ``"comb"``: comb fingers whose capacitance is linear in the displacement along the
        axis, ``C = C_rest + (dC/dx) u``: force ``½ V² dC/dx`` independent of ``u``, no
        electrostatic spring, no pull-in.
    dcdx_f_per_m : float or None
        ``dC/dx`` of a comb, F/m (None for a plate).
    travel_m : float or None
        A comb's linear range along its axis, m: motion beyond it is contact.
    """

    name: str
    law: str = "plate"
    dcdx_f_per_m: float | None = None
    travel_m: float | None = None
    sources: Mapping[str, str] = field(default_factory=dict)

    @property
    def is_comb(self) -> bool:
        """True for a comb electrode."""
        return self.law == "comb"


@dataclass(frozen=True)
class DesignSpec:
    """Material data and the thesis's design values for the geometric model.

    Attributes
    ----------
    youngs_modulus_pa, density_kg_per_m3, shear_modulus_pa : float
        Material constants (<110> silicon unless the thesis states another).
    pull_in_v : Mapping[str, float]
        The thesis's pull-in values by method (``"measured"``, ``"rom"``, ``"fea"``).
    geometry_consistent : bool or None
        Whether the tabulated geometry fits the measured frequencies (None: not judged).
    """

    youngs_modulus_pa: float = 169.0e9
    density_kg_per_m3: float = 2330.0
    shear_modulus_pa: float = 79.6e9
    pull_in_v: Mapping[str, float] = field(default_factory=dict)
    geometry_consistent: bool | None = None
    sources: Mapping[str, str] = field(default_factory=dict)
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class DeviceSpec:
    """A catalog die: geometry, modes, capacitances, limits and test settings.

    Attributes
    ----------
    geometry : Mapping[str, float]
        Lengths in metres and masses in kilograms, keyed with their unit (``gap_m``...).
    parasitic_capacitance_f : float
        Port capacitance measured from the 1ω current (parasitic plus static), F; the drive
        (bottom-electrode) value where the thesis gives one per mode.
    pull_in_v : float
        Default pull-in voltage (measured where the thesis measured it), V.
    thesis_devices : tuple of int
        The twin dies Appendix D describes with this entry (``(3, 10)``).
    gyro : Mapping[str, float]
        Coupling defaults ``angular_gain``, ``quadrature_coupling``, ``centrifugal_factor``.
    noise : Mapping[str, float] or None
        Allan features (``bias_instability_deg_per_h``, ``bias_instability_tau_s``,
        ``angle_random_walk_max_deg_per_sqrt_h``) where the thesis measured them.
    thermal : ThermalSpec or None
        Table 6.4 data (devices 1 and 2 only).
    inconsistencies : tuple of str
        Every alternative and flag of the entry, as ``"path: ..."`` lines.
    """

    id: str
    thesis_device: int
    family: str
    description: str
    geometry: Mapping[str, float]
    modes: Mapping[str, ModeSpec]
    parasitic_capacitance_f: float
    pull_in_v: float
    test_drive_vpp: float
    sweep_hz: tuple[float, float]
    sources: Mapping[str, str] = field(default_factory=dict)
    thesis_devices: tuple[int, ...] = ()
    design: DesignSpec = field(default_factory=DesignSpec)
    gyro: Mapping[str, float] = field(default_factory=lambda: dict(GYRO_DEFAULTS))
    noise: Mapping[str, float] | None = None
    thermal: ThermalSpec | None = None
    alternatives: Mapping[str, tuple[Mapping[str, Any], ...]] = field(default_factory=dict)
    inconsistencies: tuple[str, ...] = ()
    electrodes: Mapping[str, ElectrodeSpec] = field(
        default_factory=lambda: {n: ElectrodeSpec(n) for n in ("bottom", "side")}
    )

    def electrode(self, name: str) -> ElectrodeSpec:
        """The law of electrode ``"bottom"`` or ``"side"`` (parallel plate unless the
        catalog says otherwise)."""
        if name not in ("bottom", "side"):
            raise CatalogError(f"electrode must be 'bottom' or 'side', not {name!r}")
        return self.electrodes.get(name, ElectrodeSpec(name))

    def electrode_slope_f_per_m(self, name: str) -> float:
        """``dC/du`` of an electrode at rest, F/m: a comb's ``dC/dx``; for a plate ``ε0 A/g²``
        (the bottom electrode with :attr:`effective_electrode_area_m2`, the sidewall with
        thickness × plate length). The force at ``f0`` of a pure AC ``A`` at ``f0/2`` is
        ``slope · A²/4``, the 3ω current ``(3/2) A ω_a · slope · X``."""
        e = self.electrode(name)
        if e.is_comb:
            return float(e.dcdx_f_per_m or 0.0)
        gap = self.geometry["gap_m"]
        if name == "bottom":
            area = self.effective_electrode_area_m2
        else:
            area = self.geometry["thickness_m"] * self.geometry["plate_length_m"]
        return EPSILON_0_F_PER_M * area / gap**2

    @property
    def electrode_area_m2(self) -> float:
        """Area of the drive (bottom) electrode: the tip plate, m²."""
        return self.geometry["plate_length_m"] * self.geometry["plate_width_m"]

    @property
    def modal_mass_kg(self) -> float:
        """Modal mass at the plate, kg: the tip mass, plus 33/140 of the beam for a cantilever
        (Rayleigh). The simulated die is built with it (``sim_backend.GyroParams``)."""
        mass = float(self.geometry["tip_mass_kg"])
        if self.family == "cantilever":
            geo = self.geometry
            beam = geo["beam_length_m"] * geo["beam_width_m"] * geo["thickness_m"]
            mass += 33.0 / 140.0 * SILICON_DENSITY_KG_PER_M3 * beam
        return mass

    @property
    def effective_electrode_area_m2(self) -> float:
        """Effective area of the bottom electrode, m²: the parallel-plate area whose pull-in on
        ``k_z = m ω0²`` (:attr:`modal_mass_kg`, the drive mode's f0) is the catalog pull-in.

        The plate tilts and the beam carries part of the load, so the full plate
        (:attr:`electrode_area_m2`) over-states the coupling (0.633 of it on cantilever-1).
        The simulated die's bottom electrode has this area; a motion/gap figure from the
        port current must use it too.
        """
        k_z = self.modal_mass_kg * (2.0 * math.pi * self.mode("drive").f0_hz) ** 2
        gap = self.geometry["gap_m"]
        return 8.0 * k_z * gap**3 / (27.0 * EPSILON_0_F_PER_M * self.pull_in_v**2)

    @property
    def static_capacitance_f(self) -> float:
        """Parallel-plate capacitance of the drive electrode at rest, F."""
        return EPSILON_0_F_PER_M * self.electrode_area_m2 / self.geometry["gap_m"]

    def mode(self, name: str) -> ModeSpec:
        """The mode called ``name`` (``"drive"`` or ``"sense"``)."""
        try:
            return self.modes[name]
        except KeyError:
            raise CatalogError(
                f"device {self.id!r} has no mode {name!r} (modes: {', '.join(self.modes)})"
            ) from None

    def summary(self) -> dict[str, Any]:
        """Plain dict of the headline values, for listings and run files (JSON-safe)."""
        out: dict[str, Any] = {
            "id": self.id,
            "thesis_device": self.thesis_device,
            "thesis_devices": list(self.thesis_devices),
            "family": self.family,
            "description": self.description,
            "parasitic_capacitance_f": self.parasitic_capacitance_f,
            "pull_in_v": self.pull_in_v,
            "test_drive_vpp": self.test_drive_vpp,
            "sweep_hz": list(self.sweep_hz),
        }
        for name, m in self.modes.items():
            out[f"{name}_f0_hz"] = m.f0_hz
            out[f"{name}_q_initial"] = m.q_initial
            out[f"{name}_q_aged"] = m.q_aged_value
        out["geometry"] = dict(self.geometry)
        out["electrode_laws"] = {n: self.electrode(n).law for n in ("bottom", "side")}
        out["gyro"] = dict(self.gyro)
        out["noise"] = None if self.noise is None else dict(self.noise)
        out["has_thermal"] = self.thermal is not None
        out["geometry_consistent"] = self.design.geometry_consistent
        out["inconsistencies"] = len(self.inconsistencies)
        return out


# --- parsing ------------------------------------------------------------------------------


def _value(node: Any, where: str) -> Any:
    if isinstance(node, Mapping):
        if "value" not in node:
            raise CatalogError(f"catalog: {where}: no 'value'")
        return node["value"]
    return node


def _source(node: Any) -> str:
    if isinstance(node, Mapping):
        return str(node.get("source", ""))
    return ""


def _opt_float(node: Any, where: str) -> float | None:
    v = _value(node, where)
    return None if v is None else float(v)


def _walk_flags(node: Any, path: str, alts: dict[str, tuple[Mapping[str, Any], ...]]) -> list[str]:
    """Collect ``alternatives`` and ``flag`` entries below ``node`` as readable lines."""
    lines: list[str] = []
    if isinstance(node, Mapping):
        if "flag" in node:
            lines.append(f"{path}: {' '.join(str(node['flag']).split())}")
        raw_alts = node.get("alternatives")
        if raw_alts:
            if not isinstance(raw_alts, list):
                raise CatalogError(f"catalog: {path}: alternatives must be a list")
            alts[path] = tuple(dict(a) for a in raw_alts)
            for a in raw_alts:
                if not isinstance(a, Mapping) or "value" not in a or "source" not in a:
                    raise CatalogError(f"catalog: {path}: each alternative needs value and source")
                verdict = "rejected" if "rejected" in a else "kept open"
                why = " ".join(str(a.get("rejected", a.get("note", ""))).split())
                lines.append(
                    f"{path}: alternative {a['value']!r} ({a['source']}), {verdict}: {why}"
                )
        for key, sub in node.items():
            if key in ("alternatives", "flag", "flags"):
                continue
            lines.extend(_walk_flags(sub, f"{path}.{key}" if path else str(key), alts))
    return lines


def _parse_mode(dev_id: str, name: str, m: Mapping[str, Any]) -> ModeSpec:
    where = f"{dev_id}.modes.{name}"
    msrc = {k: _source(v) for k, v in m.items() if isinstance(v, Mapping)}
    notes = {
        k: " ".join(str(v["note"]).split())
        for k, v in m.items()
        if isinstance(v, Mapping) and "note" in v
    }
    design_node = m.get("f0_design_hz", {}) or {}
    f0_design = {
        k: float(v) for k, v in design_node.items() if k in ("rom", "fea") and v is not None
    }
    cp_node = m.get("parasitic_capacitance_f")
    q_aged = _opt_float(m["q_aged"], f"{where}.q_aged")
    if q_aged is None and "q_aged" not in notes:
        raise CatalogError(f"catalog: {where}.q_aged: null needs a 'note' saying why")
    return ModeSpec(
        name=name,
        axis=str(m["axis"]),
        f0_hz=float(_value(m["f0_hz"], f"{where}.f0_hz")),
        q_initial=float(_value(m["q_initial"], f"{where}.q_initial")),
        q_aged_value=q_aged,
        sources=msrc,
        parasitic_capacitance_f=(
            None if cp_node is None else _opt_float(cp_node, f"{where}.parasitic_capacitance_f")
        ),
        f0_design_hz=f0_design,
        notes=notes,
    )


def _parse_design(dev_id: str, raw: Mapping[str, Any], pull_in: Mapping[str, Any]) -> DesignSpec:
    node = raw.get("design", {}) or {}
    sources = {k: _source(v) for k, v in node.items() if isinstance(v, Mapping)}
    kwargs: dict[str, float] = {}
    for key in ("youngs_modulus_pa", "density_kg_per_m3", "shear_modulus_pa"):
        if key in node:
            kwargs[key] = float(_value(node[key], f"{dev_id}.design.{key}"))
    consistent = None
    if "geometry_consistent" in node:
        consistent = bool(_value(node["geometry_consistent"], f"{dev_id}.design.geometry"))
    pull = {k: float(pull_in[k]) for k in ("measured", "rom", "fea") if k in pull_in}
    notes = tuple(" ".join(str(f["reason"]).split()) for f in raw.get("flags", []) or [])
    return DesignSpec(
        pull_in_v=pull,
        geometry_consistent=consistent,
        sources=sources,
        notes=notes,
        **kwargs,
    )


def _parse_noise(dev_id: str, node: Any, sources: dict[str, str]) -> dict[str, float] | None:
    if node is None:
        return None
    out: dict[str, float] = {}
    for key, sub in node.items():
        if key == "source":
            continue
        v = _opt_float(sub, f"{dev_id}.noise.{key}")
        if v is not None:
            out[key] = v
        sources[f"noise.{key}"] = _source(sub) or str(node.get("source", ""))
    for key in ("bias_instability_deg_per_h", "bias_instability_tau_s"):
        if key not in out:
            raise CatalogError(f"catalog: {dev_id}.noise: missing {key}")
    return out


def _parse_thermal(dev_id: str, node: Any) -> ThermalSpec | None:
    if node is None:
        return None
    drive = node.get("drive_v_peak")
    return ThermalSpec(
        source=str(node["source"]),
        temp_c=tuple(float(t) for t in node["temp_c"]),
        f_hz=tuple(float(f) for f in node["f_hz"]),
        q=tuple(float(q) for q in node["q"]),
        reference_temp_c=float(node.get("reference_temp_c", 22.0)),
        drive_v_peak=None if drive is None else float(drive),
        q_state=str(node.get("q_state", "aged")),
        notes=tuple(" ".join(str(n).split()) for n in node.get("notes", []) or []),
    )


def _parse_gyro(dev_id: str, node: Any, sources: dict[str, str]) -> dict[str, float]:
    out = dict(GYRO_DEFAULTS)
    for key, sub in (node or {}).items():
        if key not in GYRO_DEFAULTS:
            raise CatalogError(
                f"catalog: {dev_id}.gyro.{key}: unknown (known: {', '.join(GYRO_DEFAULTS)})"
            )
        out[key] = float(_value(sub, f"{dev_id}.gyro.{key}"))
        sources[f"gyro.{key}"] = _source(sub)
    return out


def _parse_device(dev_id: str, raw: Mapping[str, Any]) -> DeviceSpec:
    sources: dict[str, str] = {}
    geometry: dict[str, float] = {}
    for key, node in raw["geometry"].items():
        geometry[key] = float(_value(node, f"{dev_id}.geometry.{key}"))
        sources[f"geometry.{key}"] = _source(node)
    modes = {name: _parse_mode(dev_id, name, m) for name, m in raw["modes"].items()}
    sweep = _value(raw["test"]["sweep_hz"], f"{dev_id}.test.sweep_hz")
    sources["parasitic_capacitance_f"] = _source(raw["parasitic_capacitance_f"])
    sources["pull_in_v"] = _source(raw["pull_in_v"])
    sources["test.drive_vpp"] = _source(raw["test"]["drive_vpp"])
    sources["test.sweep_hz"] = _source(raw["test"]["sweep_hz"])
    alternatives: dict[str, tuple[Mapping[str, Any], ...]] = {}
    lines = _walk_flags({k: v for k, v in raw.items() if k != "flags"}, "", alternatives)
    for f in raw.get("flags", []) or []:
        lines.append(f"{f['about']}: {' '.join(str(f['reason']).split())}")
    pull_node = raw["pull_in_v"] if isinstance(raw["pull_in_v"], Mapping) else {}
    thesis_devices = tuple(int(d) for d in raw.get("thesis_devices", [raw["thesis_device"]]))
    if int(raw["thesis_device"]) != thesis_devices[0]:
        raise CatalogError(f"catalog: {dev_id}: thesis_devices must start with thesis_device")
    return DeviceSpec(
        id=dev_id,
        thesis_device=int(raw["thesis_device"]),
        family=str(raw["family"]),
        description=str(raw.get("description", "")),
        geometry=geometry,
        modes=modes,
        parasitic_capacitance_f=float(
            _value(raw["parasitic_capacitance_f"], f"{dev_id}.parasitic_capacitance_f")
        ),
        pull_in_v=float(_value(raw["pull_in_v"], f"{dev_id}.pull_in_v")),
        test_drive_vpp=float(_value(raw["test"]["drive_vpp"], f"{dev_id}.test.drive_vpp")),
        sweep_hz=(float(sweep[0]), float(sweep[1])),
        sources=sources,
        thesis_devices=thesis_devices,
        design=_parse_design(dev_id, raw, pull_node),
        gyro=_parse_gyro(dev_id, raw.get("gyro"), sources),
        noise=_parse_noise(dev_id, raw.get("noise"), sources),
        thermal=_parse_thermal(dev_id, raw.get("thermal")),
        alternatives=alternatives,
        inconsistencies=tuple(lines),
        electrodes=_parse_electrodes(dev_id, raw.get("electrodes"), sources),
    )


def _parse_electrodes(dev_id: str, node: Any, sources: dict[str, str]) -> dict[str, ElectrodeSpec]:
    out = {n: ElectrodeSpec(n) for n in ("bottom", "side")}
    for name, sub in (node or {}).items():
        where = f"catalog: {dev_id}.electrodes.{name}"
        if name not in out:
            raise CatalogError(f"{where}: unknown electrode (known: bottom, side)")
        law = str(sub.get("law", "plate"))
        if law not in ELECTRODE_LAWS:
            raise CatalogError(f"{where}.law: {law!r} (known: {', '.join(ELECTRODE_LAWS)})")
        srcs = {k: _source(v) for k, v in sub.items() if isinstance(v, Mapping)}
        if law == "plate":
            out[name] = ElectrodeSpec(name, sources=srcs)
            continue
        vals = {}
        for key in ("dcdx_f_per_m", "travel_m"):
            if key not in sub:
                raise CatalogError(f"{where}: a comb needs {key}")
            vals[key] = float(_value(sub[key], f"{dev_id}.electrodes.{name}.{key}"))
            if not vals[key] > 0.0:
                raise CatalogError(f"{where}.{key}: must be > 0, not {vals[key]}")
        for key, src in srcs.items():
            sources[f"electrodes.{name}.{key}"] = src
        out[name] = ElectrodeSpec(name, "comb", vals["dcdx_f_per_m"], vals["travel_m"], srcs)
    return out


@cache
def load_catalog() -> Mapping[str, DeviceSpec]:
    """Load the packaged catalog (``labgyro/catalog/devices.yaml``), safely (its JSON image
    ``devices.json`` when that was made from the same text: :mod:`labgyro.catalog._image`).

    Returns
    -------
    Mapping[str, DeviceSpec]
        Devices by id, in file order.
    """
    files = resources.files("labgyro.catalog")
    text = files.joinpath(SOURCE_NAME).read_text("utf-8")
    try:
        image: str | None = files.joinpath(IMAGE_NAME).read_text("utf-8")
    except OSError:
        image = None
    # its JSON image while made from this very text (~0.3 ms), else the YAML through the
    # safe loader (libyaml's CSafeLoader when PyYAML has it, else SafeLoader: ~5-9 ms)
    raw = catalog_data(text, image)
    out: dict[str, DeviceSpec] = {}
    for dev_id, node in raw["devices"].items():
        try:
            out[dev_id] = _parse_device(dev_id, node)
        except CatalogError as exc:
            if dev_id in str(exc):
                raise
            raise CatalogError(f"catalog: device {dev_id!r}: {exc}") from exc
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise CatalogError(f"catalog: device {dev_id!r}: malformed entry ({exc})") from exc
    return out


def device_ids() -> list[str]:
    """Ids of every catalog device."""
    return list(load_catalog())


def device(dev_id: str) -> DeviceSpec:
    """The catalog device ``dev_id``; :class:`CatalogError` naming the known ids otherwise."""
    cat = load_catalog()
    try:
        return cat[dev_id]
    except KeyError:
        close = difflib.get_close_matches(str(dev_id), list(cat), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise CatalogError(
            f"unknown device {dev_id!r}{hint}; known devices: {', '.join(cat)}"
        ) from None
