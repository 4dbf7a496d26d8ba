"""``labgyro run NAME``: one sub-command per registered procedure, built from the registry.

The options of ``NAME`` are the fields of its config (:func:`procedures.param` metadata),
the common ones (``--sim``/``--station``, ``--seed``, ``--out``, ``--overwrite``,
``--json``, ``--quiet``) and what its :class:`RunHooks` add. The generic command builds the
config, opens the station with the instruments the procedure needs, runs it and prints the
JSON object of :func:`run_result`; the hooks add the simulator's truth and extra figures.
"""

from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.cli._common import (
    EXIT_OK,
    RunHooks,
    check_out,
    common_run_args,
    default_out,
    emit,
    progress,
    run_result,
    sim_truth,
    station_for,
)
from labgyro.cli._params import add_config_args, config_kwargs
from labgyro.cli._rate_table import RATE_TABLE
from labgyro.cli._spectrum import SPECTRUM
from labgyro.cli._thermal import THERMAL
from labgyro.cli._watch import watching
from labgyro.core import StationConfigError
from procedures import ProcedureSpec, get_procedure, registered_procedures

__all__ = [
    "add_procedure_parser",
    "add_run_parser",
    "cmd_run",
    "run_spec",
    "sim_options_for",
]

#: Instrument a procedure needs -> the option of ``sim_backend.simulated_station`` giving it.
_SIM_INSTRUMENTS = {"table": "table", "plate": "hotplate", "spectrum": "spectrum"}


def sim_options_for(instruments: frozenset[str] | set[str]) -> dict[str, Any]:
    """The ``sim_backend.simulated_station`` options of a simulated bench with ``instruments``."""
    return {opt: True for name, opt in _SIM_INSTRUMENTS.items() if name in instruments}


# ----------------------------------------------------------------------------- sim truth
# ``finish(result, outcome, args, station, cfg, out)``: the simulator's truth, read from the
# run file's /entry/sim_truth (None on a real bench), added to the JSON object.
def _sweep_truth(
    result: dict[str, Any], outcome: Any, args: Any, st: Any, cfg: Any, out: Path
) -> None:
    t = sim_truth(args, out, args.device)
    if t is not None:
        result["sim_truth"] = {"f0_hz": t.f0_hz, "q": t.q, "cp_f": t.port_capacitance_f}


def _three_omega_truth(
    result: dict[str, Any], outcome: Any, args: Any, st: Any, cfg: Any, out: Path
) -> None:
    t = sim_truth(args, out, args.device)
    if t is None:
        return
    for mode in cfg.modes:  # under the working drive, after the mode's last 3ω sweep
        at_drive = sim_truth(args, out, args.device, f"{mode}_3w")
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


def _softening_truth(
    result: dict[str, Any], outcome: Any, args: Any, st: Any, cfg: Any, out: Path
) -> None:
    t = sim_truth(args, out, args.device)
    if t is None:
        return
    from sim_backend import read_truth_table

    steps = read_truth_table(out, args.device, "sweeps")  # at each step's sweep
    if steps is not None and len(steps["f0_hz"]):
        result["sim_f0_vs_vdc_hz"] = [float(f) for f in steps["f0_hz"]]
    result["sim_truth"] = {"static_pull_in_v": t.static_pull_in_v}


def _ringdown_truth(
    result: dict[str, Any], outcome: Any, args: Any, st: Any, cfg: Any, out: Path
) -> None:
    t = sim_truth(args, out, args.device)
    if t is not None:
        result["sim_truth"] = {"q": t["q" if args.mode == "drive" else "q_sense"]}


def _track_truth(
    result: dict[str, Any], outcome: Any, args: Any, st: Any, cfg: Any, out: Path
) -> None:
    t = sim_truth(args, out, args.device)
    if t is not None:
        keys = ("f_drive_hz", "f_drive_bent_hz", "f_sense_bent_hz")
        result["sim_truth"] = {k: t[k] for k in keys}


def _zero_rate_allan(result: dict[str, Any], outcome: Any, *_: Any) -> None:
    keys = ("convention", "confidence", "tau_s", "adev", "adev_lower", "adev_upper")
    result["allan"] = {k: outcome.allan[k] for k in keys}
    result["allan"]["adev_units"] = "deg/s"


def _zero_rate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--resume",
        metavar="FILE.h5",
        default=None,
        help="continue a zero-rate recording that did not complete, appending to the same "
        "file, with the settings recorded in it (--device, if given, must match)",
    )
    p.add_argument(
        "--sim-noise",
        choices=("full", "die-only"),
        default="full",
        help="simulated bench: all noise (default) or the dies' own noise only (their "
        "frequency noise and thermomechanical force; no readout noise)",
    )


def _zero_rate_sim(args: argparse.Namespace) -> dict[str, Any]:
    return {"readout_noise": False} if args.sim_noise == "die-only" else {}


def _zero_rate_resumed(path: Path, device: str | None) -> Any:
    """The config of the zero-rate run being resumed, from its file (``--device`` must
    match it if given)."""
    from labgyro.run import Resume
    from procedures import ZeroRateConfig

    previous = Resume.open(path, "zero-rate")
    kw = previous.config_kwargs(ZeroRateConfig)
    for key, value in list(kw.items()):
        if isinstance(value, np.bool_ | bool):
            kw[key] = bool(value)
        elif isinstance(value, np.generic):
            kw[key] = value.item()
    if device is not None:
        previous.check_setting("device", device)
    return previous.make_config(ZeroRateConfig, kw)


def _zero_rate_command(args: argparse.Namespace, spec: ProcedureSpec) -> int:
    """``labgyro run zero-rate``: the generic command, or ``--resume FILE.h5``."""
    if args.resume is None:
        if args.device is None:
            raise StationConfigError("<command line>", "--device", "required (or --resume)")
        return run_spec(spec, args, HOOKS["zero-rate"])
    if args.out is not None and Path(args.out) != Path(args.resume):
        raise StationConfigError(
            "<command line>", "--resume", "resumes into its own file: do not give --out"
        )
    out = Path(args.resume)
    cfg = _zero_rate_resumed(out, args.device)
    args.device = cfg.device
    return run_spec(spec, args, HOOKS["zero-rate"], cfg=cfg, out=out, resume=True)


def _match_modes_sim(args: Any) -> dict[str, Any]:
    """The simulated HF2 with the MF option: match-modes' phase matching drives both
    electrodes from one oscillator, as the circular orbit does (a real bench without it
    matches on the fits and says so)."""
    return {"hf2_options": ("PLL", "PID", "MF")}


#: What ``labgyro run`` adds to each procedure's registry entry.
HOOKS: dict[str, RunHooks] = {
    "sweep": RunHooks(finish=_sweep_truth),
    "three-omega": RunHooks(finish=_three_omega_truth),
    "softening": RunHooks(finish=_softening_truth),
    "ringdown": RunHooks(finish=_ringdown_truth),
    "track": RunHooks(finish=_track_truth),
    "zero-rate": RunHooks(
        extra_args=_zero_rate_args,
        command=_zero_rate_command,
        sim_options=_zero_rate_sim,
        finish=_zero_rate_allan,
    ),
    "rate-table": RATE_TABLE,
    "thermal": THERMAL,
    "spectrum": SPECTRUM,
    "match-modes": RunHooks(sim_options=_match_modes_sim),
}


# ----------------------------------------------------------------------------- command
def cmd_run(spec: ProcedureSpec, args: argparse.Namespace) -> int:
    """Run ``spec`` with the parsed options; print its JSON object (or table)."""
    hooks = HOOKS.get(spec.name, RunHooks())
    if hooks.command is not None:
        return hooks.command(args, spec)
    return run_spec(spec, args, hooks)


def run_spec(
    spec: ProcedureSpec,
    args: argparse.Namespace,
    hooks: RunHooks,
    *,
    cfg: Any = None,
    out: Path | None = None,
    resume: bool = False,
) -> int:
    """The generic run command: the config from the options (unless ``cfg``), the run file
    checked (unless ``out``: a resumed one), the station, the run, the JSON object."""
    if cfg is None:
        cfg = spec.config(**config_kwargs(args, spec.config))
    if out is None:
        out = check_out(
            Path(args.out) if args.out else default_out(spec.name, args.device), args.overwrite
        )
    sim = sim_options_for(spec.instruments)
    if hooks.sim_options is not None:
        sim.update(hooks.sim_options(args))
    station = station_for(args, [args.device], **sim)
    try:
        started = time.perf_counter(), station.clock.now()
        extra = {"resume": True} if resume else {}
        with watching(args, out):
            outcome = spec.run(
                station,
                cfg,
                out,
                progress=progress(station.clock, args.quiet),
                overwrite=args.overwrite,
                **extra,
            )
        result = run_result(
            args, spec.name, out, station, started, spec.plain_results(outcome, args.device)
        )
        if hooks.finish is not None:
            hooks.finish(result, outcome, args, station, cfg, out)
        emit(result, args.json)
        return EXIT_OK
    finally:
        station.close()


# ----------------------------------------------------------------------------- parser
def _epilog(spec: ProcedureSpec) -> str | None:
    if not spec.summary:
        return None
    keys = ", ".join(f"{k} [{u}]" if u else k for k, u in spec.summary.items())
    return f"results (JSON keys): {keys}"


def add_procedure_parser(rsub: Any, name: str) -> argparse.ArgumentParser:
    """Add the registered procedure ``name`` to the ``labgyro run`` sub-parsers."""
    spec = get_procedure(name)
    hooks = HOOKS.get(name, RunHooks())
    p: argparse.ArgumentParser = rsub.add_parser(
        name, help=spec.help, description=spec.description or spec.help, epilog=_epilog(spec)
    )
    common_run_args(p, device=False)
    add_config_args(p, spec.config)
    if hooks.extra_args is not None:
        hooks.extra_args(p)
    p.set_defaults(func=functools.partial(cmd_run, spec))
    return p


def add_run_parser(sub: Any) -> None:
    """Add ``labgyro run`` with one sub-command per registered procedure."""
    from labgyro.cli import selected_subcommand

    r = sub.add_parser("run", help="run a procedure")
    rsub = r.add_subparsers(dest="procedure", required=True)
    names = [spec.name for spec in registered_procedures()]
    chosen = selected_subcommand()
    # ``labgyro run NAME ...`` builds NAME's parser only (argparse parses no other); without
    # a registered NAME (``run --help``, a typo) every one, for the help and the error
    for name in [chosen] if chosen in names else names:
        add_procedure_parser(rsub, name)
