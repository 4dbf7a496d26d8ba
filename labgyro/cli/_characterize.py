"""``labgyro characterize``: the thesis sequence on one die (procedures.run_characterize).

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
        help="the thesis sequence on one die: one run file per step, index.json, summary",
    )
    where_args(ch)
    ch.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    add_config_args(ch, CharacterizeConfig)
    ch.add_argument("--out", metavar="DIR", help="output directory (default runs/characterize-…)")
    ch.add_argument("--overwrite", action="store_true", help="reuse a non-empty --out directory")
    ch.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ch.add_argument("--quiet", action="store_true", help="no progress on stderr")
    ch.set_defaults(func=cmd_characterize)


def _print_table(device: str, out: Path, outcome: Any) -> None:
    print(f"characterize {device}: {out}")
    for st in outcome.steps:
        extra = st.get("message") or st.get("reason") or st.get("file", "")
        print(f"  {st['step']:<12} {st['status']:<10} {extra}")
    print(f"  {'quantity':<32} {'measured':>22} {'catalog':>14} {'diff':>8}")
    for r in outcome.summary:
        meas = fmt(r["measured"]) + (f" ± {r['error']:.2g}" if r["error"] else "")
        cat = "" if r["catalog"] is None else fmt(r["catalog"])
        rel = r["relative_difference"]
        diff = "" if rel is None else f"{100 * rel:+.1f} %"
        print(f"  {r['quantity']:<32} {meas:>22} {cat:>14} {diff:>8}  {r['units']}")


def cmd_characterize(args: argparse.Namespace) -> int:
    """Run the sequence; print the steps and the summary against the catalog."""
    from procedures import CharacterizeConfig, get_procedure, run_characterize

    cfg = CharacterizeConfig(**config_kwargs(args, CharacterizeConfig))
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"characterize-{args.device}-{stamp}"
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise StationConfigError(str(out), "--out", "directory not empty (use --overwrite)")
    # the simulated bench gets the rate table when a step needs it (the hot plate it never
    # had here: a thermal step is skipped on the simulated bench of characterize)
    table = any("table" in get_procedure(s).instruments for s in cfg.steps)
    station = station_for(args, [args.device], table=table)
    t0, lab0 = time.perf_counter(), station.clock.now()
    outcome = run_characterize(
        station, cfg, out, progress=progress(station.clock, args.quiet), overwrite=args.overwrite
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
        emit(result, True)
    else:
        _print_table(args.device, out, outcome)
    return EXIT_FAILED if outcome.failed else EXIT_OK
