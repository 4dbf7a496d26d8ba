"""``labgyro`` command line: device catalog, procedure runs, re-analysis of run files.

Results go to stdout (one JSON object with ``--json``); progress and logs go to stderr.
Exit codes: 0 success, 2 bad command line, 3 invalid station/interlock/catalog request (nothing
was touched), 4 instrument or run failure, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM);
in every failing case the instruments were put in their safe state and the file says why.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from labgyro import __version__
from labgyro.catalog import CatalogError, load_catalog
from labgyro.core import (
    InstrumentError,
    InterlockError,
    LabgyroError,
    ProgressReporter,
    StationConfigError,
    dumps_strict,
)
from labgyro.run import RunAborted

__all__ = ["main"]

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_REFUSED = 3
EXIT_FAILED = 4
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class _Progress(ProgressReporter):
    """Progress on stderr (bar in a terminal, lines otherwise); ``--quiet`` silences it."""

    def __init__(self, clock: Any, quiet: bool) -> None:
        super().__init__(clock, quiet)


def _err_key(key: str) -> str:
    stem = key.removesuffix("_hz").removesuffix("_f").removesuffix("_s").removesuffix("_v")
    return f"{stem}_err{key[len(stem) :]}"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.10g}" if abs(v) >= 1e3 else f"{v:.6g}"
    return str(v)


def _emit_table(obj: dict[str, Any], indent: str = "") -> None:
    errs = {_err_key(k) for k in obj if _err_key(k) in obj and _err_key(k) != k}
    for k, v in obj.items():
        if k in errs:
            continue
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            _emit_table(v, indent + "  ")
        elif isinstance(v, list):
            print(f"{indent}{k:<26} [{', '.join(_fmt(x) for x in v)}]")
        elif _err_key(k) in obj and _err_key(k) != k:
            print(f"{indent}{k:<26} {_fmt(v)} ± {obj[_err_key(k)]:.2g}")
        else:
            print(f"{indent}{k:<26} {_fmt(v)}")


def parse_numbers(values: list[str] | None, option: str, what: str) -> tuple[float, ...] | None:
    """``["0", "250,500", "-250"]`` → ``(0.0, 250.0, 500.0, -250.0)``; None stays None.

    Raises StationConfigError (exit 3) naming ``option`` for a non-number, a non-finite
    value or an empty list.
    """
    if values is None:
        return None
    out: list[float] = []
    for v in values:
        for part in v.replace(",", " ").split():
            try:
                x = float(part)
            except ValueError:
                raise StationConfigError(
                    "<command line>", option, f"not a number: {part!r}"
                ) from None
            if not math.isfinite(x):
                raise StationConfigError("<command line>", option, f"not finite: {part!r}")
            out.append(x)
    if not out:
        raise StationConfigError("<command line>", option, f"no {what} given")
    return tuple(out)


def _emit(obj: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(dumps_strict(obj))
    else:
        _emit_table(obj)


# ----------------------------------------------------------------------------- commands
def _cmd_devices(args: argparse.Namespace) -> int:
    cat = load_catalog()
    if args.json:
        print(json.dumps({"devices": [d.summary() for d in cat.values()]}))
        return EXIT_OK
    print(
        f"{'id':<14} {'thesis':>6} {'family':<10} {'drive f0':>11} {'sense f0':>11} "
        f"{'Q init':>7} {'Cp':>7} {'pull-in':>8}"
    )
    for d in cat.values():
        drive, sense = d.modes.get("drive"), d.modes.get("sense")
        print(
            f"{d.id:<14} {d.thesis_device:>6} {d.family:<10} "
            f"{(drive.f0_hz if drive else math.nan):>9.0f}Hz "
            f"{(sense.f0_hz if sense else math.nan):>9.0f}Hz "
            f"{(drive.q_initial if drive else math.nan):>7.0f} "
            f"{d.parasitic_capacitance_f * 1e12:>5.1f}pF {d.pull_in_v:>7.1f}V"
        )
    return EXIT_OK


def _station(args: argparse.Namespace, devices: list[str], **sim_options: Any) -> Any:
    """The station of ``--sim`` (with ``sim_options`` for
    :func:`sim_backend.simulated_station`: table, hotplate, spectrum, q_state,
    readout_noise) or of ``--station FILE``."""
    from labgyro.station import Station

    if args.sim:
        from sim_backend import simulated_station

        return simulated_station(devices, seed=args.seed, **sim_options)
    return Station.from_file(args.station)


def _sim_truth(args: argparse.Namespace, out: Path, device: str, name: str = "results") -> Any:
    """What the simulated bench recorded beside the run in ``/entry/sim_truth`` (the last
    row of ``<device>/<name>``: ``results`` when the run wrote its results, else a data
    group's); None on a real bench."""
    if not args.sim:
        return None
    from sim_backend import read_truth

    return read_truth(out, device, name)


def _check_out(out: Path, overwrite: bool) -> Path:
    """Refuse (exit 3, nothing touched) to replace an existing run file without --overwrite."""
    if out.exists() and not overwrite:
        raise StationConfigError(str(out), "--out", "file exists (use --overwrite)")
    return out


def _where_args(p: argparse.ArgumentParser) -> None:
    """``--sim`` or ``--station FILE`` (exactly one)."""
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--sim", action="store_true", help="run on the simulated bench")
    where.add_argument("--station", metavar="FILE", help="station file of the real bench")


def _default_out(procedure: str, device: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{procedure}-{device}-{stamp}.h5"


def _cmd_run_sweep(args: argparse.Namespace) -> int:
    from procedures import SweepConfig, run_sweep

    cfg = SweepConfig(
        device=args.device,
        mode=args.mode,
        vdc_v=args.vdc,
        drive_vpp=args.drive_vpp,
        points=args.points,
        span_linewidths=args.span_linewidths,
        center_hz=args.center_hz,
        q_guess=args.q_guess,
        current_gain_v_per_a=args.current_gain,
    )
    out, station, t0, lab0 = _run_common(args, "sweep")
    outcome = run_sweep(
        station, cfg, out, progress=_Progress(station.clock, args.quiet), overwrite=args.overwrite
    )
    result = _result(args, "sweep", out, station, t0, lab0, outcome.results)
    truth = _sim_truth(args, out, args.device)
    if truth is not None:
        result["sim_truth"] = {
            "f0_hz": truth.f0_hz,
            "q": truth.q,
            "cp_f": truth.port_capacitance_f,
        }
    _emit(result, args.json)
    return EXIT_OK


def _run_common(
    args: argparse.Namespace, procedure: str, **sim_options: Any
) -> tuple[Path, Any, float, float]:
    out = _check_out(
        Path(args.out) if args.out else _default_out(procedure, args.device), args.overwrite
    )
    station = _station(args, [args.device], **sim_options)
    return out, station, time.perf_counter(), station.clock.now()


def _result(
    args: argparse.Namespace,
    procedure: str,
    out: Path,
    station: Any,
    t0: float,
    lab0: float,
    results: dict[str, Any],
) -> dict[str, Any]:
    """The JSON object of a completed run: identity, results, lab and wall time."""
    return {
        "device": args.device,
        "procedure": procedure,
        "file": str(out),
        "status": "completed",
        **results,
        "lab_time_s": station.clock.now() - lab0,
        "wall_time_s": time.perf_counter() - t0,
    }


def _cmd_run_three_omega(args: argparse.Namespace) -> int:
    from procedures import ThreeOmegaConfig, run_three_omega

    cfg = ThreeOmegaConfig(
        device=args.device,
        drive_vpp=args.drive_vpp,
        modes=tuple(args.modes),
        points=args.points,
        target_gap_fraction=args.target_gap_fraction,
        q_guess=args.q_guess,
        current_gain_v_per_a=args.current_gain,
    )
    out, station, t0, lab0 = _run_common(args, "three-omega")
    outcome = run_three_omega(
        station, cfg, out, progress=_Progress(station.clock, args.quiet), overwrite=args.overwrite
    )
    result = _result(args, "three-omega", out, station, t0, lab0, outcome.results)
    t = _sim_truth(args, out, args.device)
    if t is not None:
        for mode in cfg.modes:  # under the working drive, after the mode's last 3ω sweep
            at_drive = _sim_truth(args, out, args.device, f"{mode}_3w")
            key = "f_drive_hz" if mode == "drive" else "f_sense_hz"
            if at_drive is not None and mode in result:
                result[mode]["sim_f_at_drive_hz"] = at_drive[key]
        result["sim_truth"] = {
            "drive": {"f0_hz": t["f_drive_hz"], "q": t["q"], "cp_f": t["port_capacitance_f"]},
            "sense": {
                "f0_hz": t["f_sense_hz"],
                "q": t["q_sense"],
                "cp_f": t["port_capacitance_side_f"],
            },
        }
    _emit(result, args.json)
    return EXIT_OK


def _cmd_run_softening(args: argparse.Namespace) -> int:
    from procedures import SofteningConfig, run_softening

    cfg = SofteningConfig(
        device=args.device,
        max_fraction=args.max_fraction,
        steps=args.steps,
        drive_vpp=args.drive_vpp,
        min_vdc_v=args.vdc_min,
    )
    out, station, t0, lab0 = _run_common(args, "softening")
    outcome = run_softening(
        station, cfg, out, progress=_Progress(station.clock, args.quiet), overwrite=args.overwrite
    )
    result = _result(args, "softening", out, station, t0, lab0, outcome.results)
    truth = _sim_truth(args, out, args.device)
    if truth is not None:
        from sim_backend import read_truth_table

        steps = read_truth_table(out, args.device, "sweeps")  # at each step's sweep
        if steps is not None and len(steps["f0_hz"]):
            result["sim_f0_vs_vdc_hz"] = [float(f) for f in steps["f0_hz"]]
        result["sim_truth"] = {"static_pull_in_v": truth.static_pull_in_v}
    _emit(result, args.json)
    return EXIT_OK


def _cmd_run_ringdown(args: argparse.Namespace) -> int:
    from procedures import RingdownConfig, run_ringdown

    cfg = RingdownConfig(
        device=args.device,
        mode=args.mode,
        vdc_v=args.vdc,
        drive_vpp=args.drive_vpp,
        repeats=args.repeats,
        record_taus=args.record_taus,
    )
    out, station, t0, lab0 = _run_common(args, "ringdown")
    outcome = run_ringdown(
        station, cfg, out, progress=_Progress(station.clock, args.quiet), overwrite=args.overwrite
    )
    result = _result(args, "ringdown", out, station, t0, lab0, outcome.results)
    truth = _sim_truth(args, out, args.device)
    if truth is not None:
        key = "q" if args.mode == "drive" else "q_sense"
        result["sim_truth"] = {"q": truth[key]}
    _emit(result, args.json)
    return EXIT_OK


def _cmd_run_track(args: argparse.Namespace) -> int:
    from procedures import TrackConfig, run_track

    cfg = TrackConfig(
        device=args.device,
        duration_s=args.duration_s,
        bandwidth_hz=args.bandwidth_hz,
        vdc_v=args.vdc,
        drive_vpp=args.drive_vpp,
        agc=not args.no_agc,
        dual=args.dual,
    )
    out, station, t0, lab0 = _run_common(args, "track")
    outcome = run_track(
        station, cfg, out, progress=_Progress(station.clock, args.quiet), overwrite=args.overwrite
    )
    result = _result(args, "track", out, station, t0, lab0, outcome.results)
    truth = _sim_truth(args, out, args.device)
    if truth is not None:
        result["sim_truth"] = {
            k: truth[k] for k in ("f_drive_hz", "f_drive_bent_hz", "f_sense_bent_hz")
        }
    _emit(result, args.json)
    return EXIT_OK


def _cmd_run_zero_rate(args: argparse.Namespace) -> int:
    from procedures import ZeroRateConfig, run_zero_rate

    cfg = ZeroRateConfig(
        device=args.device,
        duration_s=args.duration_s,
        rate_hz=args.rate_hz,
        bandwidth_hz=args.bandwidth_hz,
        drive_vpp=args.drive_vpp,
        scale_factor_hz_per_dps=args.scale_factor,
    )
    quiet = {"readout_noise": False} if args.sim_noise == "die-only" else {}
    out, station, t0, lab0 = _run_common(args, "zero-rate", **quiet)
    outcome = run_zero_rate(
        station, cfg, out, progress=_Progress(station.clock, args.quiet), overwrite=args.overwrite
    )
    result = _result(args, "zero-rate", out, station, t0, lab0, outcome.results)
    result["allan"] = {
        k: outcome.allan[k]
        for k in ("convention", "confidence", "tau_s", "adev", "adev_lower", "adev_upper")
    }
    result["allan"]["adev_units"] = "deg/s"
    _emit(result, args.json)
    return EXIT_OK


def _cmd_characterize(args: argparse.Namespace) -> int:
    from procedures import CharacterizeConfig, run_characterize

    cfg = CharacterizeConfig(
        device=args.device,
        steps=tuple(args.steps),
        zero_rate_s=args.zero_rate_s,
        rate_dwell_s=args.rate_dwell_s,
    )
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"characterize-{args.device}-{stamp}"
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise StationConfigError(str(out), "--out", "directory not empty (use --overwrite)")
    station = _station(args, [args.device], table="rate-table" in cfg.steps)
    t0, lab0 = time.perf_counter(), station.clock.now()
    outcome = run_characterize(
        station, cfg, out, progress=_Progress(station.clock, args.quiet), overwrite=args.overwrite
    )
    result = {
        "device": args.device,
        "procedure": "characterize",
        "directory": str(out),
        "index": str(outcome.index),
        "status": "failed" if outcome.failed else "completed",
        "steps": [{k: v for k, v in s.items() if k != "results"} for s in outcome.steps],
        "summary": outcome.summary,
        "lab_time_s": station.clock.now() - lab0,
        "wall_time_s": time.perf_counter() - t0,
    }
    if args.json:
        _emit(result, True)
    else:
        print(f"characterize {args.device}: {out}")
        for st in outcome.steps:
            extra = st.get("message") or st.get("reason") or st.get("file", "")
            print(f"  {st['step']:<12} {st['status']:<10} {extra}")
        print(f"  {'quantity':<32} {'measured':>22} {'catalog':>14} {'diff':>8}")
        for r in outcome.summary:
            meas = _fmt(r["measured"]) + (f" ± {r['error']:.2g}" if r["error"] else "")
            cat = "" if r["catalog"] is None else _fmt(r["catalog"])
            diff = (
                ""
                if r["relative_difference"] is None
                else f"{100 * r['relative_difference']:+.1f} %"
            )
            print(f"  {r['quantity']:<32} {meas:>22} {cat:>14} {diff:>8}  {r['units']}")
    return EXIT_FAILED if outcome.failed else EXIT_OK


def _analyze_rate_table_file(rf: Any) -> dict[str, Any]:
    """Re-fit a rate-table file from its per-step means (the ``steps`` group)."""
    from labgyro.analysis import analyze_rate_table

    st = rf.data.get("steps")
    if not st or len(st.get("rate", [])) < 3:
        raise ValueError(f"{rf.path}: fewer than 3 completed rate steps in the file")
    res = analyze_rate_table(
        st["rate"],
        st["frequency"],
        st.get("frequency_sense"),
        f_drive_err_hz=st.get("frequency_err"),
        f_sense_err_hz=st.get("frequency_sense_err"),
        direction=st.get("direction"),
    )
    out: dict[str, Any] = res.to_dict()
    return out


def _cmd_analyze(args: argparse.Namespace) -> int:
    from labgyro.run import read_run
    from procedures import (
        analyze_ringdown,
        analyze_softening,
        analyze_spectrum,
        analyze_sweep,
        analyze_thermal_run,
        analyze_three_omega,
    )

    try:
        rf = read_run(args.file)
    except (FileNotFoundError, ValueError, OSError) as exc:
        raise StationConfigError(str(args.file), "FILE", str(exc)) from None
    status = "interrupted" if rf.interrupted else rf.status
    out: dict[str, Any] = {
        "file": str(rf.path),
        "procedure": rf.procedure,
        "status": status,
        "device": rf.sample.get("name", ""),
    }
    if rf.abort_reason:
        out["abort_reason"] = rf.abort_reason
    analyses = {
        "sweep": analyze_sweep,
        "three-omega": analyze_three_omega,
        "softening": analyze_softening,
        "ringdown": analyze_ringdown,
        "thermal": analyze_thermal_run,
        "spectrum": analyze_spectrum,
        "rate-table": _analyze_rate_table_file,
    }
    fn = analyses.get(rf.procedure)
    if fn is None:
        out["analysis_error"] = f"no analysis for procedure {rf.procedure!r}"
    else:
        try:
            out.update(fn(rf))
        except (ValueError, KeyError) as exc:
            out["analysis_error"] = f"{type(exc).__name__}: {exc}"
    _emit(out, args.json)
    return EXIT_OK if "analysis_error" not in out else EXIT_FAILED


# ----------------------------------------------------------------------------- parser
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="labgyro",
        description="Characterize FM MEMS gyroscopes on a real or simulated bench.",
    )
    p.add_argument("--version", action="version", version=f"labgyro {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("devices", help="list the device catalog")
    d.add_argument("--json", action="store_true", help="print one JSON object")
    d.set_defaults(func=_cmd_devices)

    r = sub.add_parser("run", help="run a procedure")
    rsub = r.add_subparsers(dest="procedure", required=True)
    s = rsub.add_parser("sweep", help="resonance sweep: f0, Q, Cp")
    _where_args(s)
    s.add_argument("--device", required=True, help="catalog device id (see 'labgyro devices')")
    s.add_argument("--mode", default="drive", choices=["drive", "sense"])
    s.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    s.add_argument("--out", metavar="FILE.h5", help="run file (default runs/sweep-ID-TIME.h5)")
    s.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    s.add_argument(
        "--vdc",
        type=float,
        default=None,
        metavar="V",
        help="DC bias at the die (default 5 %% of pull-in)",
    )
    s.add_argument(
        "--drive-vpp",
        type=float,
        default=0.02,
        metavar="V",
        help="AC drive at the die, peak-to-peak (default 0.02)",
    )
    s.add_argument("--points", type=int, default=201, help="points of the fine sweep")
    s.add_argument(
        "--span-linewidths", type=float, default=10.0, help="fine sweep span in linewidths"
    )
    s.add_argument(
        "--center-hz",
        type=float,
        default=None,
        help="skip the coarse search and centre the fine sweep here",
    )
    s.add_argument(
        "--q-guess",
        type=float,
        default=None,
        help="expected Q (default: the catalog's initial Q; give it for aged dies)",
    )
    s.add_argument(
        "--current-gain",
        type=float,
        default=1e6,
        metavar="V/A",
        help="HF2TA current gain (a decade, default 1e6)",
    )
    s.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=_cmd_run_sweep)

    t = rsub.add_parser("three-omega", help="single-port 3ω: f0, Q, Cp of drive and sense")
    _common_run_args(t)
    t.add_argument(
        "--drive-vpp",
        type=float,
        default=None,
        metavar="V",
        help="largest AC drive at the die, peak-to-peak (default: catalog test "
        "voltage); the procedure lowers it to keep the motion small",
    )
    t.add_argument("--modes", nargs="+", default=["drive", "sense"], choices=["drive", "sense"])
    t.add_argument("--points", type=int, default=201)
    t.add_argument(
        "--target-gap-fraction",
        type=float,
        default=0.03,
        help="motion amplitude to aim at, as a fraction of the gap",
    )
    t.add_argument("--q-guess", type=float, default=None)
    t.add_argument("--current-gain", type=float, default=1e6, metavar="V/A")
    t.set_defaults(func=_cmd_run_three_omega)

    so = rsub.add_parser("softening", help="resonance vs DC bias, pull-in estimate")
    _common_run_args(so)
    so.add_argument(
        "--max-fraction",
        type=float,
        default=0.6,
        help="largest bias as a fraction of the catalog pull-in (default 0.6)",
    )
    so.add_argument("--vdc-min", type=float, default=None, metavar="V")
    so.add_argument("--steps", type=int, default=6)
    so.add_argument("--drive-vpp", type=float, default=0.02, metavar="V")
    so.set_defaults(func=_cmd_run_softening)

    rd = rsub.add_parser("ringdown", help="free-decay Q and f0")
    _common_run_args(rd)
    rd.add_argument("--mode", default="drive", choices=["drive", "sense"])
    rd.add_argument(
        "--vdc",
        type=float,
        default=None,
        metavar="V",
        help="DC bias at the die (default 5 %% of pull-in)",
    )
    rd.add_argument(
        "--drive-vpp",
        type=float,
        default=0.02,
        metavar="V",
        help="AC drive of the locating sweep, peak-to-peak",
    )
    rd.add_argument("--repeats", type=int, default=3, help="ring-downs averaged")
    rd.add_argument("--record-taus", type=float, default=5.0, help="decay times recorded")
    rd.set_defaults(func=_cmd_run_ringdown)

    tr = rsub.add_parser("track", help="lock the PLL on the drive mode and record its frequency")
    _common_run_args(tr)
    tr.add_argument("--duration-s", type=float, default=2.0, help="tracking time (lab s)")
    tr.add_argument("--bandwidth-hz", type=float, default=10.0, help="designed PLL bandwidth")
    tr.add_argument(
        "--vdc",
        type=float,
        default=None,
        metavar="V",
        help="DC bias at the die (default 20 %% of pull-in)",
    )
    tr.add_argument(
        "--drive-vpp",
        type=float,
        default=0.001,
        metavar="V",
        help="AC drive at the die, peak-to-peak",
    )
    tr.add_argument(
        "--dual", action="store_true", help="track the sense mode too (PLL 1, sidewall electrode)"
    )
    tr.add_argument("--no-agc", action="store_true", help="do not hold the amplitude with a PID")
    tr.set_defaults(func=_cmd_run_track)

    from labgyro._cli_rate_table import add_rate_table_parser

    add_rate_table_parser(rsub)

    from labgyro._cli_thermal import add_thermal_parser

    add_thermal_parser(rsub)

    from labgyro._cli_spectrum import add_spectrum_parser

    add_spectrum_parser(rsub)

    zr = rsub.add_parser(
        "zero-rate", help="PLL-track at rest for a long time, stream to HDF5, Allan analysis"
    )
    _common_run_args(zr)
    zr.add_argument("--duration-s", type=float, default=3 * 3600.0, help="record (lab s)")
    zr.add_argument("--rate-hz", type=float, default=1800.0, help="detector sample rate")
    zr.add_argument("--bandwidth-hz", type=float, default=10.0, help="designed PLL bandwidth")
    zr.add_argument(
        "--drive-vpp", type=float, default=0.001, metavar="V", help="AC drive at the die, pk-pk"
    )
    zr.add_argument(
        "--scale-factor",
        type=float,
        default=None,
        metavar="HZ_PER_DPS",
        help="Hz per deg/s for the rate conversion (default: catalog angular gain / 360)",
    )
    zr.add_argument(
        "--sim-noise",
        choices=("full", "die-only"),
        default="full",
        help="simulated bench: all noise (default) or the dies' own frequency noise only "
        "(no readout noise: what the dies' noise model gives)",
    )
    zr.set_defaults(func=_cmd_run_zero_rate)

    ch = sub.add_parser(
        "characterize",
        help="the thesis sequence on one die: one run file per step, index.json, summary",
    )
    _where_args(ch)
    ch.add_argument("--device", required=True, help="catalog device id")
    ch.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    from procedures._characterize import ALL_STEPS, DEFAULT_STEPS

    ch.add_argument(
        "--steps",
        nargs="+",
        choices=ALL_STEPS,
        default=list(DEFAULT_STEPS),
        help="steps to run, in order (default: all but thermal)",
    )
    ch.add_argument("--zero-rate-s", type=float, default=600.0, help="zero-rate record (lab s)")
    ch.add_argument("--rate-dwell-s", type=float, default=2.0, help="dwell per rate step")
    ch.add_argument("--out", metavar="DIR", help="output directory (default runs/characterize-…)")
    ch.add_argument("--overwrite", action="store_true", help="reuse a non-empty --out directory")
    ch.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ch.add_argument("--quiet", action="store_true", help="no progress on stderr")
    ch.set_defaults(func=_cmd_characterize)

    from labgyro._cli_allan import add_allan_parser

    add_allan_parser(sub)

    from labgyro._cli_sim import add_sim_parser

    add_sim_parser(sub)

    from labgyro._cli_report import add_report_parser

    add_report_parser(sub)

    a = sub.add_parser("analyze", help="re-analyze a run file")
    a.add_argument("file", metavar="FILE.h5")
    a.add_argument("--json", action="store_true", help="print one JSON object")
    a.set_defaults(func=_cmd_analyze)
    return p


def _common_run_args(p: argparse.ArgumentParser) -> None:
    _where_args(p)
    p.add_argument("--device", required=True, help="catalog device id (see 'labgyro devices')")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    p.add_argument("--out", metavar="FILE.h5", help="run file (default runs/PROC-ID-TIME.h5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


class Terminated(RunAborted):
    """SIGTERM arrived: stop the run like Ctrl-C (safe state, status aborted)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated(f"terminated by signal {signum}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``labgyro`` command.

    SIGTERM (a batch system, ``kill``) is turned into an abort of the run in progress: the
    run's ``finally`` puts every instrument in its safe state and the file says ``aborted``.
    """
    args = _parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        rc: int = args.func(args)
        return rc
    except Terminated as exc:
        print(f"labgyro: {exc}; instruments were put in their safe state", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("labgyro: interrupted; instruments were put in their safe state", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (StationConfigError, InterlockError, CatalogError, ValueError) as exc:
        print(f"labgyro: refused: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except (InstrumentError, LabgyroError, RuntimeError, OSError) as exc:
        print(f"labgyro: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
