"""Characterize dies: the thesis sequence per die, one run file per step, an index, a summary.

Steps, in order (each optional): ``three-omega`` (f0, Q and port capacitance of both modes
by single-port 3ω detection), ``softening`` (resonance against DC bias in the safe range,
pull-in estimate), ``ringdown`` (Q from the free decay), ``match-modes`` (the higher mode
softened onto the lower by a measured DC tuning bias on its own electrode), ``rate-table``
(scale factor, nonlinearity; when the station has a table: with the circular drive on the
modes ``match-modes`` matched, holding its tuning bias — the bench-realizable protocol that
gives the thesis's linear k·Ω/360, docs/physics.md — else the linear drive with dual
tracking and the split model), ``zero-rate`` (Allan deviation), ``thermal``
(f(T), Q(T), 22–110 °C; long; skipped without a hot plate). Each step writes its own NeXus
file into ``out_dir``; ``index.json`` lists them with their status and results, and the
summary compares the measured values with the catalog (the thesis's tables).

Several dies (``devices``): the per-die steps run as one sequence per die, die after die; the
``thermal`` step runs once, with every die on the plate at once (thesis §5.4: both dies swept
at each plateau); one summary lists every die's rows (each row names its ``device``). The
stations come from a :data:`StationFactory` (a simulated bench per sequence, or the one real
bench), or one :class:`~labgyro.station.Station` for everything.

Every summary row says what kind of figure it is (``kind``: ``calibrated input`` — the
simulator's die is built from the catalog value, so agreement checks the measurement chain,
not the physics — or ``prediction``), the thesis's value and its conditions beside the measured
one, and a ``note`` whenever the figure needs one (a step's warnings, a bound, a different
operating point).

A step that fails is recorded (its file says why) and the sequence goes on with the next:
one bad fit must not cost the scientist the rest of the day. The instruments are made safe
at the end of every step by the step's own run.

Resume (``resume=True``, ``labgyro characterize --resume DIR``): the campaign of ``DIR``
(its ``index.json``: dies, steps, settings) goes on where it stopped. A step recorded
``completed`` or ``skipped`` is kept as it is (its file untouched). A step that did not
complete (failed, aborted, killed: no record or an unfinished one) is resumed in its own
file when its procedure resumes (rate-table, zero-rate, thermal: appending, every earlier
byte kept); otherwise, or when its file cannot be resumed (damaged, nothing left to resume),
the old file is moved aside to ``NAME.attempt-N.h5`` (kept, never overwritten) and the step
runs again into ``NAME.h5``. Each such record says so (``resumed``, ``earlier_attempt``).
"""

from __future__ import annotations

import contextlib
import inspect
import json
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labgyro.core import StationConfigError, dumps_strict
from labgyro.run import Resume, json_error_key
from labgyro.station import Station
from procedures._registry import get_procedure, param
from procedures._shared_options import shared
from procedures.blocks import Progress, warnings_list

__all__ = [
    "ALL_STEPS",
    "DEFAULT_STEPS",
    "CharacterizeConfig",
    "CharacterizeOutcome",
    "StationFactory",
    "read_characterize_index",
    "run_characterize",
]

#: ``factory(devices, instruments, step_config) -> Station``: a station with ``devices`` wired
#: and the ``instruments`` (beyond the HF2) a step needs; closed by the caller of the step.
StationFactory = Callable[[tuple[str, ...], frozenset[str], Any], Station]

#: Steps that run once with every die (the others run once per die).
_ALL_DIES_STEPS = ("thermal",)

ALL_STEPS = (
    "three-omega",
    "softening",
    "ringdown",
    "match-modes",
    "rate-table",
    "zero-rate",
    "thermal",
)
#: the thesis's sequence (thermal: 6 h 20 min of lab plateaus, ~30 s of CPU for two dies on
#: the simulated bench); a step whose instrument the station lacks (table, plate) is skipped
DEFAULT_STEPS = ALL_STEPS


@dataclass(frozen=True)
class CharacterizeConfig:
    """Which steps, and the few settings a campaign needs (the rest are each step's defaults).

    ``zero_rate_s`` defaults to the thesis's 3 h record (§5.5, 10800 s); ``rate_dwell_s`` is
    the dwell per rate-table step, 120 s: the steps' own 3ω readout noise then bends the
    circular line by ~270 ppm FS (σ·sqrt(2 ln 25), 0.44 mHz per step), about half of the
    thesis's 500 ppm FS, where 30 s gave ~535 by itself (decisions.md, "matching on the
    orbit"). The nonlinearity carries a warning whenever it is above 0.05 % FS.
    """

    devices: tuple[str, ...] = shared(
        "--device",
        help="catalog device id, once per die (one sequence per die); required unless --resume",
        append=True,
        optional=True,
    )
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
        default=10800.0,
        metadata=param("--zero-rate-s", "s", "zero-rate record (lab s; the thesis's 3 h)"),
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
        object.__setattr__(self, "devices", tuple(self.devices))
        if not self.devices:
            raise ValueError("no device given")
        if len(set(self.devices)) != len(self.devices):
            raise ValueError(f"a device is listed twice: {list(self.devices)}")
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
    specs: dict[str, Any] = field(default_factory=dict)  # device -> its catalog record

    @property
    def failed(self) -> list[str]:
        """Steps that did not complete."""
        return [s["step"] for s in self.steps if s["status"] != "completed"]


def run_characterize(
    station: Station | StationFactory,
    cfg: CharacterizeConfig,
    out_dir: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
    resume: bool = False,
) -> CharacterizeOutcome:
    """Run the steps of ``cfg`` on every die of ``cfg.devices``; write ``out_dir/index.json``.

    Parameters
    ----------
    station : Station or StationFactory
        One station for every step (not closed here), or a factory giving each sequence its
        own station (closed after it): one per die for the per-die steps, one with every
        die for ``thermal``.
    cfg : CharacterizeConfig
        The dies and the steps.
    out_dir : str or Path
        Directory of the run files and ``index.json`` (must be empty unless ``overwrite``).
    progress : callable, optional
        ``progress(fraction, message)``.
    overwrite : bool
        Reuse a non-empty ``out_dir``.
    resume : bool
        Go on with the campaign of ``out_dir`` (module docs): its ``index.json`` must have
        been written for ``cfg`` (:func:`read_characterize_index`).

    Returns
    -------
    CharacterizeOutcome
        The step records (each with its ``device``) and one summary across the dies.
    """
    out = Path(out_dir)
    prior = _prior_steps(out, cfg) if resume else []
    if not resume and out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out}: not empty (use overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    report = progress or (lambda frac, msg: None)
    outcome = CharacterizeOutcome(index=out / "index.json")
    plan = _plan(cfg)
    total = max(1, sum(len(steps) for _, steps in plan))
    done = 0
    for devices, steps in plan:
        with _station_for(station, devices, steps, cfg) as (st, available):
            specs = {d: st.device_spec(d) for d in devices}  # a clear error before any step
            for step in steps:
                kept = _kept(prior, len(outcome.steps), step, devices)
                if kept:
                    outcome.steps.extend(kept)
                    done += 1
                    continue
                if step not in available:
                    outcome.steps.append(
                        {
                            "step": step,
                            "device": _label(devices),
                            "status": "skipped",
                            "reason": _skip_reason(st, step),
                        }
                    )
                    done += 1
                    continue
                k = len(outcome.steps) + 1
                path = out / f"{k:02d}-{step}-{_label(devices)}.h5"

                def sub(
                    frac: float,
                    msg: str,
                    k: int = done,
                    step: str = step,
                    who: str = _label(devices),
                ) -> None:
                    report((k + frac) / total, f"[{step} {who}] {msg}")

                again = _again(path, step) if resume else {}
                outcome.steps.extend(
                    _run_step(st, cfg, step, devices, path, sub, outcome, again=again)
                )
                done += 1
                _write_index(outcome, cfg)
            for d in devices:
                outcome.specs.setdefault(d, specs[d])
    outcome.summary = _summary_all(outcome)
    _write_index(outcome, cfg)
    n_run = len([s for s in outcome.steps if s["status"] != "skipped"])
    report(1.0, f"{n_run - len(outcome.failed)} of {n_run} steps completed")
    return outcome


def _label(devices: Sequence[str]) -> str:
    """A step's die(s) as file names and records give them (``a+b`` for several)."""
    return "+".join(devices)


def _plan(cfg: CharacterizeConfig) -> list[tuple[tuple[str, ...], list[str]]]:
    """(dies, steps) of each sequence: per die, then the all-dies steps once."""
    per_die = [s for s in cfg.steps if s not in _ALL_DIES_STEPS]
    together = [s for s in cfg.steps if s in _ALL_DIES_STEPS]
    plan: list[tuple[tuple[str, ...], list[str]]] = [((d,), per_die) for d in cfg.devices]
    if together:
        plan.append((tuple(cfg.devices), together))
    return [(d, s) for d, s in plan if s]


@contextlib.contextmanager
def _station_for(
    station: Station | StationFactory,
    devices: tuple[str, ...],
    steps: Sequence[str],
    cfg: CharacterizeConfig,
) -> Iterator[tuple[Station, set[str]]]:
    """The station of one sequence and the steps it can run (a factory's is closed after)."""
    if isinstance(station, Station):
        yield station, {s for s in steps if not _missing(station, s)}
        return
    instruments: frozenset[str] = frozenset().union(*(get_procedure(s).instruments for s in steps))
    first = get_procedure(steps[0]).config_for(devices[0], **_settings(None, cfg, steps[0]))
    st = station(devices, instruments, first)
    try:
        yield st, {s for s in steps if not _missing(st, s)}
    finally:
        st.close()


def _run_step(
    station: Station,
    cfg: CharacterizeConfig,
    step: str,
    devices: tuple[str, ...],
    path: Path,
    prog: Progress,
    outcome: CharacterizeOutcome,
    *,
    again: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Run one step; one record per die (the step's failure recorded, not raised).

    ``again`` (a resumed campaign, :func:`_again`): ``{"resumed": True}`` resumes the step in
    its file; ``{"earlier_attempt": NAME}`` says where its earlier file went.
    """
    spec = get_procedure(step)
    t0, lab0, cpu0 = time.perf_counter(), station.clock.now(), time.process_time()
    again = dict(again or {})
    base: dict[str, Any] = {"step": step, "file": path.name, **again}
    recs = [{**base, "device": d} for d in devices]
    try:
        settings = _settings(station, cfg, step, devices[0], outcome)
        if len(devices) > 1:
            c = spec.config(devices=devices, **settings)
        else:
            c = spec.config_for(devices[0], **settings)
        extra = {"resume": True} if again.get("resumed") else {}
        result = spec.run(station, c, path, progress=prog, **extra)
        for rec in recs:
            rec["results"] = spec.plain_results(result, rec["device"])
            rec["status"] = "completed"
    except KeyboardInterrupt:
        for rec in recs:
            rec["status"] = "aborted"
        outcome.steps.extend(recs)
        _write_index(outcome, cfg)
        raise
    except Exception as exc:  # recorded; the step's file holds the details
        for rec in recs:
            rec["status"] = "failed"
            rec["message"] = f"{type(exc).__name__}: {exc}"
    for rec in recs:
        rec["lab_time_s"] = station.clock.now() - lab0
        rec["wall_time_s"] = time.perf_counter() - t0
        rec["cpu_time_s"] = time.process_time() - cpu0  # this process's, the fair figure
    return recs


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


def _settings(
    station: Station | None,
    cfg: CharacterizeConfig,
    step: str,
    device: str | None = None,
    outcome: CharacterizeOutcome | None = None,
) -> dict[str, Any]:
    """A step's settings that the campaign sets (the rest are the step's defaults).

    ``station`` None: the settings that do not depend on the wiring (to build a station).
    """
    if step == "zero-rate":
        out: dict[str, Any] = {"duration_s": cfg.zero_rate_s}
        sf = None if outcome is None or device is None else _measured_sf(outcome, device)
        if sf is not None:
            out["scale_factor_hz_per_dps"], out["scale_factor_source"] = sf
        return out
    if step == "rate-table":
        return _rate_table_settings(station, cfg, device, outcome)
    if step == "thermal" and cfg.thermal_temps_c is not None:
        return {"temps_c": tuple(cfg.thermal_temps_c)}
    return {}


def _matched(outcome: CharacterizeOutcome | None, device: str | None) -> dict[str, Any] | None:
    """The results of the die's completed and converged match-modes step, else None."""
    if outcome is None or device is None:
        return None
    for rec in outcome.steps:
        if rec["step"] == "match-modes" and rec.get("device") == device:
            res = rec.get("results") or {}
            if rec.get("status") == "completed" and res.get("converged") is True:
                return dict(res)
    return None


def _rate_table_settings(
    station: Station | None,
    cfg: CharacterizeConfig,
    device: str | None,
    outcome: CharacterizeOutcome | None,
) -> dict[str, Any]:
    """The rate-table step's drive: circular on the modes match-modes matched (its tuning
    bias held on the tuned electrode) when the HF2 has the MF option; else the linear drive,
    with both modes tracked when the sidewall is wired (split model: angular gain and the
    operating mismatch)."""
    out: dict[str, Any] = {"dwell_s": cfg.rate_dwell_s}
    mm = _matched(outcome, device)
    has_mf = station is not None and bool(getattr(station.hf2, "has_mf", False))
    if mm is not None and has_mf:
        key = "vdc_v" if mm.get("tuned_electrode") == "bottom" else "sense_vdc_v"
        out = {**out, "drive": "circular", key: float(mm["tune_vdc_v"])}
        if mm.get("probe_vpk") is not None:
            # the orbit runs at the amplitude the modes were matched at (each electrode's
            # AC softens its mode too; match-modes lowers it for a die it moves too far)
            out["circular_vpk"] = float(mm["probe_vpk"])
        return out
    dual = False
    if station is not None and device is not None:
        dual = station.wiring(device).sense_output is not None
        spec = station.device_spec(device)
        if spec.electrode("bottom").is_comb and spec.electrode("side").is_comb:
            # no bias moves a comb's mode: the two stay as close as measured (crab-leg-2:
            # 12 Hz, 2 linewidths) and each mode's current beats in the other's PLL
            dual = False
    return {**out, "dual": dual}


def _measured_sf(outcome: CharacterizeOutcome, device: str) -> tuple[float, str] | None:
    """The die's scale factor from its completed rate-table step, when that step reports it
    without a warning (a valid linear response), and its source sentence; else None (the
    zero-rate step then uses and names its default)."""
    for rec in outcome.steps:
        if rec["step"] != "rate-table" or rec.get("device") != device:
            continue
        res = rec.get("results") or {}
        if rec.get("status") != "completed" or res.get("warnings"):
            return None
        v, _ = _value(res, "scale_factor_hz_per_dps.drive", "scale_factor_hz_per_dps")
        if v is None or not math.isfinite(v) or v == 0.0:
            return None
        drive = res.get("drive", "linear")
        return abs(v), f"measured by the rate-table step ({rec['file']}, {drive} drive)"
    return None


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
            if err is None and "_" in leaf:  # tcf_ppm_per_c -> tcf_err_ppm_per_c
                head, tail = leaf.split("_", 1)
                err = cur.get(f"{head}_err_{tail}")
            v = float(cur[leaf])
            return v, float(err) if isinstance(err, int | float) else None
    return None, None


def _err_key(key: str) -> str:
    """The error's key as the JSON form of results names it (:func:`labgyro.run.results_json`)."""
    return json_error_key(key)


#: Summary kinds: the simulator builds its die from the catalog value (agreement checks the
#: measurement chain), or computes the figure from its physics (agreement checks the physics).
CALIBRATED = "calibrated input"
PREDICTION = "prediction"

#: The thesis's conditions of each catalog value the summary compares with.
_CONDITIONS = {
    "three-omega": "Table 5.2: frequency sweep 38-42 kHz at the thesis's drive, new die",
    "softening": "Table 5.2: pull-in measured by DC bias",
    "ringdown": "Table 5.2: Q from the resonance (~1850 / ~1800), new die",
    "match-modes": "§5.2: the modes as measured, 9 Hz (cantilever) / 12 Hz (crab leg) apart",
    "rate-table": "§5.3: pure AC drive, PLL + PID, 4.2 Hz at 1500 deg/s, < 0.05 % FS",
    "zero-rate": "§5.5: 3 h zero-rate record, Allan minimum sigma_min (not B)",
    "thermal": "Table 6.4: open loop 10 V peak, 25 min plateaus 22-110 degC, aged die",
}


def _summary_all(outcome: CharacterizeOutcome) -> list[dict[str, Any]]:
    """One summary across the dies: each die's rows (see :func:`_summary`)."""
    rows: list[dict[str, Any]] = []
    for device, spec in outcome.specs.items():
        steps = [s for s in outcome.steps if s.get("device") == device]
        for r in _summary(spec, steps):
            rows.append({"device": device, **r})
    return rows


def _row_notes(quantity: str, step: str, results: dict[str, Any], kind: str) -> list[str]:
    """The notes a summary row needs: what its agreement means, its step's warnings."""
    notes: list[str] = []
    if step == "rate-table" and results.get("drive") == "circular":
        notes.append(_CIRCULAR_NOTE)
    if step == "rate-table" and quantity == "nonlinearity":
        notes.extend(_nonlinearity_budget(results))
    if kind == CALIBRATED:
        notes.append("simulator input: agreement checks the measurement, not the physics")
    if step == "zero-rate" and quantity.startswith("sigma_min"):
        if results.get("bias_instability_at_edge"):
            notes.append("minimum at the record's last tau: an upper bound (record longer)")
        src = results.get("scale_factor_source")
        said = " ".join(warnings_list(results))
        if isinstance(src, str) and src and src not in said:  # a warning may already name it
            notes.append(f"deg/h through the scale factor: {src}")
    if step == "thermal" and quantity.startswith("f(T)"):
        notes.append(_thermal_f_note(results))
    if step == "thermal" and quantity == "TCF (LS slope)":  # a line that may not fit
        notes.extend(warnings_list(results))
    if kind == PREDICTION:  # a stored string is one warning per line, never its letters
        notes.extend(warnings_list(results))
    return notes


def _nonlinearity_budget(results: Mapping[str, Any]) -> list[str]:
    """The nonlinearity's budget from the run itself: the part the steps' own noise gives
    at the dwell used, and whether the line fits the steps (else the rest is systematic)."""
    noise, chi2 = results.get("nonlinearity_noise_ppm_fs"), results.get("line_chi2_reduced")
    if not isinstance(noise, int | float) or not math.isfinite(noise):
        return []
    dwell = results.get("dwell_s")
    text = f"budget: the steps' noise alone gives ~{noise:.0f} ppm FS"
    if isinstance(dwell, int | float):
        text += f" at {dwell:g} s dwells (it falls as 1/sqrt(dwell))"
    if isinstance(chi2, int | float) and math.isfinite(chi2):
        if results.get("line_lack_of_fit"):
            text += (
                f"; the line does not fit the steps (chi2/dof {chi2:.3g}): the rest is a "
                "systematic bend, not noise (docs/physics.md, the circular rate table's "
                "nonlinearity)"
            )
        else:
            text += f"; the line fits the steps within their noise (chi2/dof {chi2:.3g})"
    return [text]


def _split_note(rate: Mapping[str, Any], match: Mapping[str, Any] | None) -> list[str]:
    """What bends a tuned circular orbit's line that does not fit: the split match-modes
    left (docs/physics.md, "the circular rate table's nonlinearity")."""
    split, err = _value(dict(match or {}), "split_hz")
    if rate.get("drive") != "circular" or not rate.get("line_lack_of_fit") or split is None:
        return []
    text = f"the mode split match-modes left ({split * 1e3:+.1f}"
    text += f" ± {err * 1e3:.1f} mHz" if err is not None else " mHz"
    how = {"phases": "the two modes' 3w phases at the orbit's frequency", "fits": "the fits"}
    crit = (match or {}).get("split_criterion")
    text += f", measured on {how[crit]})" if crit in how else ")"
    if (match or {}).get("orbit_matched") is True:
        # matched within a few mHz: what is left is the scheme's own forced response
        return [
            text + " is within the phase matching's tolerance: what bends the line is the "
            "orbit's own forced response (the lock sits off the peak and the counter-rotating "
            "mode pulls it: a few hundred ppm FS, docs/physics.md), seen once the dwells' "
            "noise is below it"
        ]
    return [text + " bends a tuned orbit's line: a closer match is what would straighten it"]


#: What the rate-table rows of the default (circular) protocol are, and why it is not the
#: thesis's own description (docs/physics.md, "the rate-table protocol").
_CIRCULAR_NOTE = (
    "protocol: modes matched by a measured DC tuning bias (match-modes), then the circular "
    "drive (pure AC at f0/2 on both electrodes 45 deg apart, 3w detection, one circular mode "
    "tracked): the bench-realizable protocol nearest the thesis that gives its linear "
    "k*rate/360; the thesis's single-electrode drive on modes 9 Hz apart cannot (its response "
    "is the split model's, even in the rate)"
)


#: Why the absolute f(T) is not Table 6.4's (docs/decisions.md, the thermal drive).
_THERMAL_F_NOTE = (
    "Table 6.4 is a calibrated input (the simulated die's mechanical f(T): the catalog f0 "
    "times Table 6.4's ratios), measured by the thesis at 10 V pk pure AC"
)


def _thermal_f_note(results: Mapping[str, Any]) -> str:
    """Why the absolute f(T) is not Table 6.4's, with the run's own drive and the offsets
    the drive block predicts (``drive_*`` of the thermal step's results)."""
    scheme, vac = results.get("drive_scheme"), results.get("drive_vac_pk_v")
    soft = results.get("drive_predicted_softening_hz")
    bias = results.get("drive_predicted_detection_bias_hz")
    tail = "; the TCF chord is the figure to compare"
    if scheme == "3w" and isinstance(vac, int | float):
        text = f"{_THERMAL_F_NOTE}; this run: {vac:g} V pk pure AC at f0/2, 3w detection"
        if isinstance(soft, int | float) and isinstance(bias, int | float):
            text += (
                f", predicted offset from the die's mechanical f {soft:+.1f} Hz (<V^2> "
                f"softening) {bias:+.1f} Hz (the 3w peak's bias, a plate's x^2 capacitance "
                "term; both 0 on a comb)"
            )
        return text + tail
    if scheme == "1w":
        vdc = results.get("drive_vdc_v")
        bias_v = f" at {vdc:g} V" if isinstance(vdc, int | float) else ""
        return (
            f"{_THERMAL_F_NOTE}; this run: 1w DC bias{bias_v}, whose softening is the offset{tail}"
        )
    return _THERMAL_F_NOTE + tail


def _fallback_note(rate: Mapping[str, Any], match: Mapping[str, Any] | None) -> list[str]:
    """Why a rate-table step ran the linear drive although the sequence matched the modes
    (match-modes did not converge): the rows then describe the split model's response."""
    if rate.get("drive") == "circular" or not match or match.get("converged") is not False:
        return []
    split, lw = match.get("split_hz"), match.get("split_linewidths")
    if not isinstance(split, int | float) or not isinstance(lw, int | float):
        return []
    how = "with dual tracking" if rate.get("dual") else "tracking the drive mode alone"
    return [
        f"match-modes did not converge (modes {split:+.3g} Hz = {lw:+.2g} linewidth apart "
        f"after {match.get('iterations')} iterations): the linear drive {how} ran "
        "instead of the circular drive, so the thesis's linear k*rate/360 is not measured here"
    ]


def _budget_rows(row: Callable[..., None], noise: Mapping[str, Any]) -> None:
    """The noise budget at the operating point (physics; its limiting term in the step's
    results, ``budget_limiting_term``): what the measured curve is compared with."""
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


#: The rate table's rows that a straight line through the steps defines: where its results
#: say the response is not linear (``linear_response`` false: the split model's even one),
#: they keep the measured value and its note but get no difference to the thesis's figure.
_LINEAR_ROWS = frozenset(
    {"rate shift at the full-scale rate", "drive-mode scale factor", "nonlinearity"}
)


def _summary(spec: Any, steps: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Measured against catalog rows (the thesis's values and conditions), where both exist.

    Each row: ``quantity``, ``units``, ``step``, ``measured``, ``error``, ``catalog`` (the
    thesis's value), ``conditions`` (the thesis's), ``relative_difference``, ``kind``
    (:data:`CALIBRATED` or :data:`PREDICTION`) and ``note`` (None or the sentences it needs).
    """
    by = {s["step"]: s.get("results", {}) for s in steps if s.get("status") == "completed"}
    rows: list[dict[str, Any]] = []

    def row(
        quantity: str,
        units: str,
        step: str,
        keys: tuple[str, ...],
        ref: float | None,
        kind: str = PREDICTION,
    ) -> None:
        if step not in by:
            return
        v, e = _value(by[step], *keys)
        if v is None or (not math.isfinite(v) and ref is None):
            return  # not defined at this operating point (NaN) and nothing to compare it with
        dev = None if not ref or not math.isfinite(v) else (v - ref) / ref
        linear = by[step].get("linear_response")
        if step == "rate-table" and quantity in _LINEAR_ROWS and linear is False:
            dev = None  # the line does not describe the steps: not a like-with-like figure
        notes = _row_notes(quantity, step, by[step], kind)
        if step == "rate-table":
            notes[:0] = _fallback_note(by[step], by.get("match-modes"))
            if quantity == "nonlinearity":
                notes.extend(_split_note(by[step], by.get("match-modes")))
        rows.append(
            {
                "quantity": quantity,
                "units": units,
                "step": step,
                "measured": v,
                "error": e,
                "catalog": ref,
                "conditions": _CONDITIONS.get(step),
                "relative_difference": dev,
                "kind": kind,
                "note": "; ".join(notes) if notes else None,
            }
        )

    drive, sense = spec.mode("drive"), spec.mode("sense")
    cal = CALIBRATED
    row("f0 drive mode", "Hz", "three-omega", ("drive.f0_hz",), drive.f0_hz, cal)
    row("Q drive mode", "", "three-omega", ("drive.q",), drive.q_initial, cal)
    row("f0 sense mode", "Hz", "three-omega", ("sense.f0_hz",), sense.f0_hz, cal)
    row("Q sense mode", "", "three-omega", ("sense.q",), sense.q_initial, cal)
    row("port capacitance", "F", "three-omega", ("drive.cp_f",), spec.parasitic_capacitance_f, cal)
    row("pull-in voltage (softening)", "V", "softening", ("pull_in_estimate_v",), spec.pull_in_v)
    row("Q (ring-down)", "", "ringdown", ("q",), drive.q_initial, cal)
    row("mode split before matching", "Hz", "match-modes", ("initial_split_hz",),
        sense.f0_hz - drive.f0_hz)  # fmt: skip
    row("tuning bias (match-modes)", "V", "match-modes", ("tune_vdc_v",), None)
    row("mode split after matching", "Hz", "match-modes", ("split_hz",), None)
    gain = spec.gyro.get("angular_gain")
    # the split model's k (linear dual drive) or 360·|K| of the one circular mode tracked
    row("angular gain", "", "rate-table", ("angular_gain",), gain)
    row("rate shift at the full-scale rate", "Hz", "rate-table",
        ("shift_at_max_rate_hz.drive", "shift_at_max_rate_hz"),
        None if gain is None else gain * 1500.0 / 360.0)  # fmt: skip
    row("operating mode split", "Hz", "rate-table", ("mismatch_hz",), None)
    row(
        "drive-mode scale factor",
        "Hz/(deg/s)",
        "rate-table",
        ("scale_factor_hz_per_dps.drive", "scale_factor_hz_per_dps"),
        None if gain is None else gain / 360.0,
    )
    row(
        "nonlinearity",
        "ppm FS",
        "rate-table",
        ("nonlinearity_ppm_fs.drive", "nonlinearity_ppm_fs"),
        500.0,  # the thesis's bound: < 0.05 % FS
    )
    noise = spec.noise or {}
    row(
        "sigma_min (Allan minimum)",
        "deg/h",
        "zero-rate",
        ("bias_stability_sigma_min_deg_per_h",),
        noise.get("bias_instability_deg_per_h"),
    )
    row(
        "tau of sigma_min",
        "s",
        "zero-rate",
        ("bias_instability_tau_s",),
        noise.get("bias_instability_tau_s"),
    )
    row("ARW", "deg/sqrt(h)", "zero-rate", ("arw_deg_per_sqrt_h",), None)
    _budget_rows(row, noise)
    thermal = getattr(spec, "thermal", None)
    tcf_ref = None if thermal is None else _chord_ppm_per_c(thermal)
    row("TCF (chord)", "ppm/degC", "thermal", ("tcf_chord_ppm_per_c",), tcf_ref, cal)
    row("TCF (LS slope)", "ppm/degC", "thermal", ("tcf_ppm_per_c",), None, cal)
    f_cat = None if thermal is None or not list(thermal.f_hz) else float(thermal.f_hz[0])
    row("f(T) at the first plateau (absolute)", "Hz", "thermal", ("f_ref_hz",), f_cat, cal)
    q_cat = None if thermal is None or not list(thermal.q) else float(thermal.q[0])
    row("Q at the first plateau", "", "thermal", ("q_ref",), q_cat, cal)
    return rows


def _chord_ppm_per_c(thermal: Any) -> float | None:
    """The catalog's chord TCF (the thesis's "about -1.55 / -6.6 ppm/degC")."""
    t, f = list(thermal.temp_c), list(thermal.f_hz)
    if len(t) < 2 or t[-1] == t[0]:
        return None
    return float(1e6 * (f[-1] - f[0]) / (f[0] * (t[-1] - t[0])))


def _write_index(outcome: CharacterizeOutcome, cfg: CharacterizeConfig) -> None:
    data = {
        "devices": list(cfg.devices),
        "steps": outcome.steps,
        "summary": outcome.summary,
        "config": {
            "steps": list(cfg.steps),
            "zero_rate_s": cfg.zero_rate_s,
            "rate_dwell_s": cfg.rate_dwell_s,
            "thermal_temps_c": (None if cfg.thermal_temps_c is None else list(cfg.thermal_temps_c)),
        },
    }
    tmp = outcome.index.with_suffix(".json.tmp")
    tmp.write_text(dumps_strict(data, indent=2), encoding="utf-8")
    tmp.replace(outcome.index)  # never a half-written index


# ---------------------------------------------------------------------------------- resume
def read_characterize_index(out_dir: str | Path) -> tuple[CharacterizeConfig, dict[str, Any]]:
    """The configuration of the campaign in ``out_dir`` (from its ``index.json``) and the
    index itself.

    Raises
    ------
    StationConfigError
        No ``index.json``, not a strict-JSON object, or one without a valid configuration
        (key ``--resume``); nothing is written.
    """
    index = Path(out_dir) / "index.json"

    def refuse(reason: str) -> StationConfigError:
        return StationConfigError(str(index), "--resume", reason)

    if not index.is_file():
        raise refuse("no such file: not a characterize directory")
    if index.stat().st_size > 16 << 20:
        raise refuse("larger than 16 MiB: not a characterize index")
    try:
        data = json.loads(index.read_text(encoding="utf-8"))
        conf = data["config"]
        temps = conf.get("thermal_temps_c")
        cfg = CharacterizeConfig(
            devices=tuple(str(d) for d in data["devices"]),
            steps=tuple(str(s) for s in conf["steps"]),
            zero_rate_s=float(conf["zero_rate_s"]),
            rate_dwell_s=float(conf["rate_dwell_s"]),
            thermal_temps_c=None if temps is None else tuple(float(t) for t in temps),
        )
        if not isinstance(data["steps"], list) or not all(
            isinstance(r, dict) for r in data["steps"]
        ):
            raise TypeError("its steps are not a list of records")
    except (ValueError, TypeError, KeyError, UnicodeDecodeError) as exc:
        raise refuse(f"cannot read it: {type(exc).__name__}: {exc}") from None
    return cfg, data


def _prior_steps(out: Path, cfg: CharacterizeConfig) -> list[dict[str, Any]]:
    """The step records of the campaign being resumed (its index must be ``cfg``'s)."""
    prior_cfg, data = read_characterize_index(out)
    if prior_cfg != cfg:
        raise StationConfigError(
            str(out / "index.json"), "--resume", f"written for {prior_cfg}, not {cfg}"
        )
    return list(data["steps"])


def _kept(
    prior: Sequence[dict[str, Any]], at: int, step: str, devices: Sequence[str]
) -> list[dict[str, Any]]:
    """The earlier records of ``step`` at position ``at`` when they are final (completed
    or skipped, one per die): kept as they are; else nothing (the step runs)."""
    recs = list(prior[at : at + len(devices)])
    if len(recs) != len(devices) or any(
        r.get("step") != step or r.get("device") not in (d, _label(devices))
        for r, d in zip(recs, devices, strict=True)
    ):
        return []
    statuses = {r.get("status") for r in recs}
    if statuses == {"completed"} or statuses == {"skipped"}:
        return [dict(r, kept=True) for r in recs]
    return []


def _resumable(path: Path, step: str) -> bool:
    """Whether the unfinished run file of ``step`` can be resumed in place."""
    spec = get_procedure(step)
    if "resume" not in inspect.signature(spec.run).parameters:
        return False
    try:
        Resume.open(path, step, unfinished=True)
    except StationConfigError:
        return False
    return True


def _again(path: Path, step: str) -> dict[str, Any]:
    """How a step of a resumed campaign runs again: resumed in its file, or into a fresh
    file with the earlier one moved aside to ``NAME.attempt-N.h5`` (never overwritten)."""
    if not path.exists():
        return {}
    if _resumable(path, step):
        return {"resumed": True}
    k = 1
    while (aside := path.with_name(f"{path.stem}.attempt-{k}{path.suffix}")).exists():
        k += 1
    path.rename(aside)
    return {"earlier_attempt": aside.name}
