"""Electrostatic mode matching, measured: tune a DC bias, measure the split, iterate.

A circular drive needs the two modes within a fraction of a linewidth (the catalog's
cantilever is 9 Hz = 0.4 linewidth apart, the crab leg 12 Hz = 2 linewidths). A real bench
cannot set the mismatch (``--mismatch-hz`` is the simulator's); it can soften the *higher*
mode with a DC bias on that mode's electrode (the sidewall for the sense mode, the bottom
electrode for the drive mode): ``Δf ≈ −f0 ε0 A V² / (2 k g³)``, linear in ``V²``.

Protocol. Each mode is located alone with the thesis's pure-AC 3ω probe (``probe_vpk`` at
f0/2 on its own electrode, the tuning bias held on the tuned electrode). The modes are
matched where the circular drive will run them: the sidewall probe's amplitude is the one
that balances the motion of both axes (:func:`procedures.blocks.balance_ratio` of the fits,
as the circular drive sets it), because the AC's own ⟨V²⟩ spring softens each mode too (at
equal probes the cantilever's split moved by ~1 Hz once the side ran at its balanced
amplitude: 0.05 linewidth, enough to bend the orbit's line by 4 % FS). The first tuning
voltage comes from the catalog's softening law; each next one from the secant of the measured
split against ``V²``. It stops when ``|split| <= tolerance_linewidths`` linewidths, records
every iteration (``/entry/iterations``) and the tuning voltage, and refuses (before setting
it) a voltage above the electrode's interlock limit less the probe amplitude.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from labgyro.catalog import EPSILON_0_F_PER_M, DeviceSpec
from labgyro.core import StationConfigError
from labgyro.run import DataStream, Field, Result
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    Probe,
    Progress,
    balance_ratio,
    configure_detection,
    locate,
    open_run,
    sweep_stream,
    wiring_probe,
)

__all__ = ["MatchModesConfig", "MatchModesOutcome", "run_match_modes"]

_ITER_FIELDS = [
    Field("iteration", "1", dtype="i8", long_name="iteration (0: no tuning bias)"),
    Field("tune_vdc", "V", long_name="DC bias on the tuned electrode (at the die)"),
    Field("f_drive", "Hz", long_name="located drive-mode frequency (3ω, bottom electrode)"),
    Field("f_sense", "Hz", long_name="located sense-mode frequency (3ω, sidewall electrode)"),
    Field("split", "Hz", long_name="f_sense - f_drive"),
]


@dataclass(frozen=True)
class MatchModesConfig:
    """Settings of a mode-matching run (voltages at the die)."""

    device: str = shared("--device")
    probe_vpk: float = field(
        default=0.8,
        metadata=param(
            "--probe-vpk", "V", "3ω probe: pure AC at f0/2 on each electrode (V peak)", metavar="V"
        ),
    )
    tolerance_linewidths: float = field(
        default=0.01,
        metadata=param("--tolerance-linewidths", "", "stop when |split| is below this"),
    )
    max_iterations: int = field(
        default=6, metadata=param("--max-iterations", "", "tuning steps at most")
    )
    current_gain_v_per_a: float = shared("--current-gain", 1e6)
    avg_tc: float = shared("--avg-tc", 40.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.probe_vpk) and self.probe_vpk > 0):
            raise ValueError(f"probe_vpk must be finite and > 0, got {self.probe_vpk}")
        if not 0 < self.tolerance_linewidths < 1:
            raise ValueError("tolerance_linewidths must be in (0, 1)")
        if not 1 <= self.max_iterations <= 20:
            raise ValueError("max_iterations must be in [1, 20]")
        if not self.avg_tc > 0:
            raise ValueError("avg_tc must be > 0")


@dataclass(frozen=True)
class MatchModesOutcome:
    """Results and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""


def softening_hz_per_v2(spec: DeviceSpec, electrode: str) -> float:
    """Catalog estimate of ``−df/d(V²)`` of the mode an electrode acts on (Hz/V²)."""
    geo = spec.geometry
    mode = "drive" if electrode == "bottom" else "sense"
    area = (
        spec.effective_electrode_area_m2
        if electrode == "bottom"
        else geo["thickness_m"] * geo["plate_length_m"]
    )
    f0 = spec.mode(mode).f0_hz
    k = spec.modal_mass_kg * (2.0 * math.pi * f0) ** 2
    return f0 * EPSILON_0_F_PER_M * area / (2.0 * k * geo["gap_m"] ** 3)


@dataclass
class _Session:
    station: Station
    cfg: MatchModesConfig
    spec: DeviceSpec
    bottom: Probe
    side: Probe
    sweeps: tuple[DataStream, DataStream]
    iterations: DataStream
    side_vpk: float = 0.0  # the sidewall probe: the balanced amplitude once it is known


def _split(s: _Session, electrode: str, vdc: float, k: int) -> tuple[float, float, float]:
    """Locate both modes alone with the tuning bias ``vdc`` on ``electrode``; the sidewall
    probe's amplitude then balances the two fits' motion (for the next locate)."""
    st, cfg, spec, dev = s.station, s.cfg, s.spec, s.spec.id
    f: dict[str, float] = {}
    fits = []
    for name, probe, el, sweep, vpk in (
        ("drive", s.bottom, "bottom", s.sweeps[0], cfg.probe_vpk),
        ("sense", s.side, "side", s.sweeps[1], s.side_vpk or cfg.probe_vpk),
    ):
        other = "side" if el == "bottom" else "bottom"
        st.set_drive(dev, vdc_v=vdc if other == electrode else 0.0, vac_pk_v=0.0, electrode=other)
        bias = vdc if el == electrode else 0.0
        st.check_drive(dev, vdc_v=bias, vac_pk_v=vpk, electrode=el)
        st.set_drive(dev, vdc_v=bias, vac_pk_v=vpk, electrode=el)
        st.hf2.set_oscillator(probe.osc, spec.mode(name).f0_hz / probe.divisor)
        fits.append(locate(st, probe, spec, name, sweep=sweep, avg_tc=cfg.avg_tc))
        f[name] = fits[-1].f0_hz
        st.set_drive(dev, vdc_v=bias, vac_pk_v=0.0, electrode=el)
    side_used = s.side_vpk or cfg.probe_vpk
    ratio, _, _ = balance_ratio(fits[0], fits[1], bottom_vpk=cfg.probe_vpk, side_vpk=side_used)
    s.side_vpk = cfg.probe_vpk * ratio
    split = f["sense"] - f["drive"]
    s.iterations.append(
        iteration=[k], tune_vdc=[vdc], f_drive=[f["drive"]], f_sense=[f["sense"]], split=[split]
    )
    return f["drive"], f["sense"], split


def _probes(station: Station, cfg: MatchModesConfig) -> tuple[Probe, Probe]:
    bottom = wiring_probe(station, cfg.device, "bottom", harmonic=3, divisor=2, feedthrough=False)
    side = wiring_probe(station, cfg.device, "side", harmonic=3, divisor=2, feedthrough=False)
    if bottom is None or side is None:
        raise StationConfigError(
            station.source,
            "wiring",
            f"{cfg.device}: mode matching needs the bottom and the sidewall electrode on HF2 "
            "outputs (drive_output and sense_output)",
        )
    for el in ("bottom", "side"):
        station.check_drive(cfg.device, vdc_v=0.0, vac_pk_v=cfg.probe_vpk, electrode=el)
    return bottom, side


def _next_voltage(s: _Session, electrode: str, v2: float) -> float:
    """``sqrt(v2)``, refused above the electrode's limit less the probe amplitude."""
    amp = s.side_vpk if electrode == "side" and s.side_vpk else s.cfg.probe_vpk
    lim = s.station.die_voltage_limit_v(s.spec.id, electrode) - amp
    v = math.sqrt(max(v2, 0.0))
    if v > lim:
        # not an InterlockError ("nothing was sent"): the probes have driven the die by now
        raise RuntimeError(
            f"{s.spec.id}: matching needs {v:.3g} V DC on the {electrode} electrode, above its "
            f"limit less the probe ({lim:.3g} V): that bias was not applied; the modes cannot "
            "be matched on this electrode within the die's voltage limit"
        )
    return v


def run_match_modes(
    station: Station,
    cfg: MatchModesConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> MatchModesOutcome:
    """Tune the higher mode down onto the lower one (module docs); record the voltage."""
    spec = station.device_spec(cfg.device)
    bottom, side = _probes(station, cfg)
    report = progress or (lambda frac, msg: None)
    with open_run(station, "match-modes", cfg.device, asdict(cfg), out_path, overwrite) as run:
        s = _Session(
            station, cfg, spec, bottom, side,
            (sweep_stream(run, "sweep", "drive mode (3ω)"),
             sweep_stream(run, "sweep_sense", "sense mode (3ω)")),
            run.create_data("iterations", _ITER_FIELDS, signal="split", axes=["tune_vdc"]),
        )  # fmt: skip
        configure_detection(station, bottom, cfg.current_gain_v_per_a)
        report(0.0, "locating both modes without a tuning bias")
        _split(s, "side", 0.0, 0)  # equal probes: the balanced sidewall amplitude
        f_d, f_s, split0 = _split(s, "side", 0.0, 0)  # the split at the balanced amplitude
        electrode = "side" if split0 > 0 else "bottom"
        sign = 1.0 if split0 > 0 else -1.0
        slope = softening_hz_per_v2(spec, electrode)  # of the tuned-down mode's frequency
        lw = min(f_d / spec.mode("drive").q_initial, f_s / spec.mode("sense").q_initial)
        v2, split, k = 0.0, split0, 0
        while abs(split) > cfg.tolerance_linewidths * lw and k < cfg.max_iterations:
            k += 1
            v2_new = v2 + sign * split / slope
            vdc = _next_voltage(s, electrode, v2_new)
            report(k / (cfg.max_iterations + 1), f"iteration {k}: {electrode} at {vdc:.4g} V DC")
            f_d, f_s, split_new = _split(s, electrode, vdc, k)
            if v2_new != v2 and split_new != split:
                slope = sign * (split - split_new) / (v2_new - v2)  # secant in V²
            v2, split = vdc**2, split_new
        for el in ("bottom", "side"):
            station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, electrode=el)
        results = {
            "tuned_electrode": Result(electrode, None),
            "tune_vdc_v": Result(math.sqrt(v2), "V"),
            "split_hz": Result(split, "Hz"),
            "split_linewidths": Result(split / lw, None),
            "initial_split_hz": Result(split0, "Hz"),
            "f_drive_hz": Result(f_d, "Hz"),
            "f_sense_hz": Result(f_s, "Hz"),
            "linewidth_hz": Result(lw, "Hz"),
            "iterations": Result(k, None),
            "converged": Result(abs(split) <= cfg.tolerance_linewidths * lw, None),
            "softening_hz_per_v2": Result(slope, "Hz/V^2"),
            "probe_vpk": Result(cfg.probe_vpk, "V"),
            "side_probe_vpk": Result(s.side_vpk, "V"),
        }
        run.write_results(results)
        report(1.0, f"split {split:+.3g} Hz at {math.sqrt(v2):.4g} V on the {electrode}")
    return MatchModesOutcome(Path(out_path), run.results)
