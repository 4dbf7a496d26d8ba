"""``labgyro characterize``: the thesis sequence on one or more dies (procedures.run_characterize).

``--device`` once per die: one sequence per die (each on its own simulated bench with ``--sim``),
the thermal step once with every die on the plate, one summary across them.

Its options are :class:`procedures.CharacterizeConfig`'s fields (the registry's
:func:`procedures.param` metadata) plus the common ones.
"""

from __future__ import annotations

import argparse
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from labgyro.cli._common import (
    EXIT_FAILED,
    EXIT_OK,
    emit,
    fmt,
    progress,
    station_for,
    where_args,
)
from labgyro.cli._params import add_config_args, config_kwargs
from labgyro.core import StationConfigError

__all__ = ["add_characterize_parser", "cmd_characterize"]


def add_characterize_parser(sub: Any) -> None:
    """Add ``labgyro characterize`` to the top-level sub-parsers."""
    from procedures import CharacterizeConfig

    ch = sub.add_parser(
        "characterize",
        help="the thesis sequence on one or more dies: one run file per step, index.json, summary",
    )
    where_args(ch)
    ch.add_argument(
        "--seed", type=int, default=0, help="seed of the simulated bench [integer] (default: 0)"
    )
    add_config_args(ch, CharacterizeConfig)
    ch.add_argument("--out", metavar="DIR", help="output directory (default runs/characterize-…)")
    ch.add_argument("--overwrite", action="store_true", help="reuse a non-empty --out directory")
    ch.add_argument(
        "--resume",
        metavar="DIR",
        default=None,
        help="go on with the campaign of DIR (its index.json): completed steps kept, the "
        "others resumed in their files or run again (earlier files kept aside)",
    )
    ch.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ch.add_argument("--quiet", action="store_true", help="no progress on stderr")
    ch.set_defaults(func=cmd_characterize)


class _WallClock:
    """The progress clock of a campaign whose sequences have their own stations' clocks."""

    def now(self) -> float:
        return time.monotonic()


def _print_table(devices: Any, out: Path, outcome: Any) -> None:
    print(f"characterize {', '.join(devices)}: {out}")
    for st in outcome.steps:
        extra = st.get("message") or st.get("reason") or st.get("file", "")
        print(f"  {st['step']:<12} {st.get('device', ''):<14} {st['status']:<10} {extra}")
    head = f"  {'device':<14} {'quantity':<30} {'measured':>22} {'thesis':>14} {'diff':>8}"
    print(head + "  units  kind")
    notes: list[str] = []
    for r in outcome.summary:
        meas = fmt(r["measured"]) + (f" ± {r['error']:.2g}" if r["error"] else "")
        cat = "" if r["catalog"] is None else fmt(r["catalog"])
        rel = r["relative_difference"]
        diff = "" if rel is None else f"{100 * rel:+.1f} %"
        mark = ""
        if r.get("note"):
            if r["note"] not in notes:
                notes.append(r["note"])
            mark = f" [{notes.index(r['note']) + 1}]"
        print(
            f"  {r.get('device', ''):<14} {r['quantity']:<30} {meas:>22} {cat:>14} {diff:>8}"
            f"  {r['units']}  {r.get('kind', '')}{mark}"
        )
    for k, note in enumerate(notes, 1):
        print(f"  [{k}] {note}")
    conditions = dict.fromkeys(r["conditions"] for r in outcome.summary if r.get("conditions"))
    if conditions:
        print("  thesis conditions:")
        for c in conditions:
            print(f"    {c}")


def _station_factory(args: argparse.Namespace) -> Any:
    """Stations of the sequences: a simulated bench per sequence with the instruments its
    steps need (the dies in the state a step's config asks for), or the real bench's file."""
    from labgyro.cli._run import sim_options_for

    def factory(devices: tuple[str, ...], instruments: frozenset[str], step_cfg: Any) -> Any:
        sim = sim_options_for(instruments)
        q_state = getattr(step_cfg, "q_state", None)
        if args.sim and isinstance(q_state, str):
            sim["q_state"] = q_state
        if args.sim:
            # the HF2 MF option: the rate-table step's circular drive (both electrodes on
            # one oscillator); a real bench without it gets the linear drive
            sim["hf2_options"] = ("PLL", "PID", "MF")
        return station_for(args, list(devices), **sim)

    return factory


def _config_and_out(args: argparse.Namespace) -> tuple[Any, Path]:
    """The campaign's config and directory: from ``--resume DIR``'s index, or the options."""
    from procedures import CharacterizeConfig, read_characterize_index

    if args.resume is not None:
        out = Path(args.resume)
        if args.out is not None and Path(args.out) != out:
            raise StationConfigError(
                "<command line>", "--resume", "goes on in its own directory: do not give --out"
            )
        cfg, _ = read_characterize_index(out)
        if args.device and tuple(args.device) != cfg.devices:
            raise StationConfigError(
                str(out), "--resume", f"its dies are {list(cfg.devices)}, not {args.device}"
            )
        return cfg, out
    if not args.device:
        raise StationConfigError("<command line>", "--device", "required (or --resume DIR)")
    cfg = CharacterizeConfig(**config_kwargs(args, CharacterizeConfig))
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    name = "+".join(cfg.devices)
    out = Path(args.out) if args.out else Path("runs") / f"characterize-{name}-{stamp}"
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise StationConfigError(str(out), "--out", "directory not empty (use --overwrite)")
    return cfg, out


def cmd_characterize(args: argparse.Namespace) -> int:
    """Run the sequence(s); print the steps and the summary against the thesis."""
    from procedures import run_characterize

    cfg, out = _config_and_out(args)
    from labgyro.catalog import device

    for d in cfg.devices:
        device(d)  # an unknown die is refused (exit 3) before anything is built
    t0 = time.perf_counter()
    outcome = run_characterize(
        _station_factory(args),
        cfg,
        out,
        progress=progress(_WallClock(), args.quiet),
        overwrite=args.overwrite,
        resume=args.resume is not None,
    )
    result = {
        "devices": list(cfg.devices),
        "procedure": "characterize",
        "directory": str(out),
        "index": str(outcome.index),
        "status": "failed" if outcome.failed else "completed",
        "steps": [{k: v for k, v in s.items() if k != "results"} for s in outcome.steps],
        "summary": outcome.summary,
        "lab_time_s": float(sum(s.get("lab_time_s", 0.0) for s in outcome.steps)),
        "wall_time_s": time.perf_counter() - t0,
    }
    if args.json:
        emit(result, True)
    else:
        _print_table(cfg.devices, out, outcome)
    return EXIT_FAILED if outcome.failed else EXIT_OK
