"""Characterize a die: the thesis sequence, one run file per step, an index, a summary.

Steps, in order (each optional): ``three-omega`` (f0, Q and port capacitance of both modes
by single-port 3ω detection), ``softening`` (resonance against DC bias in the safe range,
pull-in estimate), ``ringdown`` (Q from the free decay), ``rate-table`` (scale factor,
nonlinearity; when the station has a table), ``zero-rate`` (Allan deviation), ``thermal``
(f(T), Q(T), 22–110 °C; long; skipped without a hot plate). Each step writes its own NeXus
file into ``out_dir``; ``index.json`` lists them with their status and results, and the
summary compares the measured values with the catalog (the thesis's tables).

A step that fails is recorded (its file says why) and the sequence goes on with the next:
one bad fit must not cost the scientist the rest of the day. The instruments are made safe
at the end of every step by the step's own run.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labgyro.core import dumps_strict
from labgyro.station import Station
from procedures._registry import get_procedure, param
from procedures._shared_options import shared
from procedures.blocks import Progress

__all__ = [
    "ALL_STEPS",
    "DEFAULT_STEPS",
    "CharacterizeConfig",
    "CharacterizeOutcome",
    "run_characterize",
]

ALL_STEPS = ("three-omega", "softening", "ringdown", "rate-table", "zero-rate", "thermal")
#: the thesis's sequence; a step whose instrument the station lacks (table, hot plate) is skipped
DEFAULT_STEPS = ALL_STEPS


@dataclass(frozen=True)
class CharacterizeConfig:
    """Which steps, and the few settings a campaign needs (the rest are each step's defaults).

    ``zero_rate_s`` defaults to the thesis's 3 hours; ``rate_dwell_s`` is the dwell per
    rate-table step (120 s: enough for the < 0.05 % FS nonlinearity claim, decisions.md).
    """

    device: str = shared("--device", help="catalog device id")
    steps: tuple[str, ...] = field(
        default=DEFAULT_STEPS,
        metadata=param(
            "--steps",
            "",
            "steps to run, in order (default: all the station can run)",
            choices=ALL_STEPS,
        ),
    )
    zero_rate_s: float = field(
        default=3 * 3600.0, metadata=param("--zero-rate-s", "s", "zero-rate record (lab s)")
    )
    rate_dwell_s: float = field(
        default=120.0, metadata=param("--rate-dwell-s", "s", "dwell per rate step")
    )
    thermal_temps_c: tuple[float, ...] | None = field(
        default=None,
        metadata=param(
            "--thermal-temps", "°C", "plateaus of the thermal step (default its own)", metavar="C"
        ),
    )

    def __post_init__(self) -> None:
        unknown = [s for s in self.steps if s not in ALL_STEPS]
        if unknown:
            raise ValueError(f"unknown steps {unknown}; known: {', '.join(ALL_STEPS)}")
        if not self.steps:
            raise ValueError("no steps to run")
        if not self.zero_rate_s > 0 or not self.rate_dwell_s > 0:
            raise ValueError("zero_rate_s and rate_dwell_s must be > 0")


@dataclass
class CharacterizeOutcome:
    """Per-step records, the summary rows and the index file."""

    index: Path
    steps: list[dict[str, Any]] = field(default_factory=list)
    summary: list[dict[str, Any]] = field(default_factory=list)

    @property
    def failed(self) -> list[str]:
        """Steps that did not complete."""
        return [s["step"] for s in self.steps if s["status"] != "completed"]


def run_characterize(
    station: Station,
    cfg: CharacterizeConfig,
    out_dir: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> CharacterizeOutcome:
    """Run the steps of ``cfg`` on ``cfg.device``; write ``out_dir/index.json``."""
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out}: not empty (use overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    spec = station.device_spec(cfg.device)  # a clear error before anything is touched
    report = progress or (lambda frac, msg: None)
    outcome = CharacterizeOutcome(index=out / "index.json")
    runners = _runners(station, cfg)
    steps = [s for s in cfg.steps if s in runners]
    for s in cfg.steps:
        if s not in runners:
            outcome.steps.append(
                {"step": s, "status": "skipped", "reason": _skip_reason(station, s)}
            )
    for k, step in enumerate(steps):
        path = out / f"{k + 1:02d}-{step}-{cfg.device}.h5"

        def sub(frac: float, msg: str, k: int = k, step: str = step) -> None:
            report((k + frac) / len(steps), f"[{step}] {msg}")

        t0, lab0 = time.perf_counter(), station.clock.now()
        rec: dict[str, Any] = {"step": step, "file": path.name}
        try:
            rec["results"] = runners[step](path, sub)
            rec["status"] = "completed"
        except KeyboardInterrupt:
            rec["status"] = "aborted"
            outcome.steps.append(rec)
            _write_index(outcome, cfg)
            raise
        except Exception as exc:  # recorded; the step's file holds the details
            rec["status"] = "failed"
            rec["message"] = f"{type(exc).__name__}: {exc}"
        rec["lab_time_s"] = station.clock.now() - lab0
        rec["wall_time_s"] = time.perf_counter() - t0
        outcome.steps.append(rec)
        _write_index(outcome, cfg)
    outcome.summary = _summary(spec, outcome.steps)
    _write_index(outcome, cfg)
    report(1.0, f"{len(steps) - len(outcome.failed)} of {len(steps)} steps completed")
    return outcome


#: Instruments beyond the HF2 a step may need, as a skipped step's reason names them.
_INSTRUMENT_NAMES = {"table": "rate table", "plate": "hot plate", "spectrum": "spectrum analyzer"}


def _missing(station: Station, step: str) -> list[str]:
    """The instruments ``step`` needs that the station lacks."""
    return [i for i in sorted(get_procedure(step).instruments) if getattr(station, i, None) is None]


def _skip_reason(station: Station, step: str) -> str:
    missing = _missing(station, step)
    if missing:
        return f"the station has no {_INSTRUMENT_NAMES.get(missing[0], missing[0])}"
    return "not available"


def _settings(station: Station, cfg: CharacterizeConfig, step: str) -> dict[str, Any]:
    """A step's settings that the campaign sets (the rest are the step's defaults)."""
    if step == "zero-rate":
        return {"duration_s": cfg.zero_rate_s}
    if step == "rate-table":
        # both modes tracked when the die's sidewall is wired: the split model gives the
        # angular gain and the operating mismatch
        dual = station.wiring(cfg.device).sense_output is not None
        return {"dwell_s": cfg.rate_dwell_s, "dual": dual}
    if step == "thermal" and cfg.thermal_temps_c is not None:
        return {"temps_c": tuple(cfg.thermal_temps_c)}
    return {}


def _runners(
    station: Station, cfg: CharacterizeConfig
) -> dict[str, Callable[[Path, Progress], dict[str, Any]]]:
    """The steps the station can run, each from its registry entry."""

    def runner(step: str) -> Callable[[Path, Progress], dict[str, Any]]:
        spec = get_procedure(step)

        def run(path: Path, prog: Progress) -> dict[str, Any]:
            c = spec.config_for(cfg.device, **_settings(station, cfg, step))
            return spec.results_of(spec.run(station, c, path, progress=prog), cfg.device)

        return run

    return {s: runner(s) for s in ALL_STEPS if not _missing(station, s)}


def _value(results: dict[str, Any], *keys: str) -> tuple[float | None, float | None]:
    """A result (and its ``_err``) by the first key path found, e.g. ``drive.f0_hz``."""
    for key in keys:
        cur: Any = results
        parts = key.split(".")
        for part in parts[:-1]:
            cur = cur.get(part, {}) if isinstance(cur, dict) else {}
        leaf = parts[-1]
        if isinstance(cur, dict) and isinstance(cur.get(leaf), int | float):
            err = cur.get(_err_key(leaf))
            v = float(cur[leaf])
            return v, float(err) if isinstance(err, int | float) else None
    return None, None


def _err_key(key: str) -> str:
    """The error's key as :func:`procedures.blocks.plain_results` names it."""
    stem = key.removesuffix("_hz").removesuffix("_f")
    return f"{stem}_err{key[len(stem) :]}"


def _summary(spec: Any, steps: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Measured against catalog rows (the thesis's values), where both exist."""
    by = {s["step"]: s.get("results", {}) for s in steps if s.get("status") == "completed"}
    rows: list[dict[str, Any]] = []

    def row(quantity: str, units: str, step: str, keys: tuple[str, ...], ref: float | None) -> None:
        if step not in by:
            return
        v, e = _value(by[step], *keys)
        if v is None:
            return
        dev = None if not ref or not math.isfinite(v) else (v - ref) / ref
        rows.append(
            {
                "quantity": quantity,
                "units": units,
                "step": step,
                "measured": v,
                "error": e,
                "catalog": ref,
                "relative_difference": dev,
            }
        )

    drive, sense = spec.mode("drive"), spec.mode("sense")
    row("f0 drive mode", "Hz", "three-omega", ("drive.f0_hz",), drive.f0_hz)
    row("Q drive mode", "", "three-omega", ("drive.q",), drive.q_initial)
    row("f0 sense mode", "Hz", "three-omega", ("sense.f0_hz",), sense.f0_hz)
    row("Q sense mode", "", "three-omega", ("sense.q",), sense.q_initial)
    row("port capacitance", "F", "three-omega", ("drive.cp_f",), spec.parasitic_capacitance_f)
    row("pull-in voltage", "V", "softening", ("pull_in_estimate_v",), spec.pull_in_v)
    row("Q (ring-down)", "", "ringdown", ("q",), drive.q_initial)
    gain = spec.gyro.get("angular_gain")
    row("angular gain (split model)", "", "rate-table", ("angular_gain",), gain)
    row("operating mode split", "Hz", "rate-table", ("mismatch_hz",), None)
    row(
        "drive-mode scale factor",
        "Hz/(deg/s)",
        "rate-table",
        ("scale_factor_hz_per_dps.drive", "scale_factor_hz_per_dps"),
        None if gain is None else gain / 360.0,
    )
    noise = spec.noise or {}
    row(
        "bias stability (Allan minimum)",
        "deg/h",
        "zero-rate",
        ("bias_stability_sigma_min_deg_per_h",),
        noise.get("bias_instability_deg_per_h"),
    )
    row(
        "bias-stability tau",
        "s",
        "zero-rate",
        ("bias_instability_tau_s",),
        noise.get("bias_instability_tau_s"),
    )
    row("ARW", "deg/sqrt(h)", "zero-rate", ("arw_deg_per_sqrt_h",), None)
    # the noise budget at the operating point (physics; its limiting term in the step's
    # results, budget_limiting_term): what the measured curve is compared with
    ref_sigma = noise.get("bias_instability_deg_per_h")
    row("budget: sigma_min", "deg/h", "zero-rate", ("budget_sigma_min_deg_per_h",), ref_sigma)
    row("budget: tau of the minimum", "s", "zero-rate", ("budget_tau_min_s",),
        noise.get("bias_instability_tau_s"))  # fmt: skip
    for term in ("readout", "thermomechanical", "die_flicker", "die_random_walk"):
        key = f"budget_{term}_at_tau_min_deg_per_h"
        row(f"budget: {term} at tau_min", "deg/h", "zero-rate", (key,), None)
    row("budget: ARW (white total)", "deg/sqrt(h)", "zero-rate",
        ("budget_arw_total_white_deg_per_sqrt_h",), None)  # fmt: skip
    row("measured / budget (median over tau)", "", "zero-rate",
        ("measured_over_budget_median",), 1.0)  # fmt: skip
    return rows


def _write_index(outcome: CharacterizeOutcome, cfg: CharacterizeConfig) -> None:
    data = {
        "device": cfg.device,
        "steps": outcome.steps,
        "summary": outcome.summary,
        "config": {
            "steps": list(cfg.steps),
            "zero_rate_s": cfg.zero_rate_s,
            "rate_dwell_s": cfg.rate_dwell_s,
        },
    }
    tmp = outcome.index.with_suffix(".json.tmp")
    tmp.write_text(dumps_strict(data, indent=2), encoding="utf-8")
    tmp.replace(outcome.index)  # never a half-written index
