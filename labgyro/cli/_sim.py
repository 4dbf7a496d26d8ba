"""``labgyro sim serve``: the simulated socket/serial instruments in real time on loopback.

The simulated rate table (Soloist ASCII over TCP), hot plate (NAMUR over TCP and a
pseudo-terminal) and spectrum analyzer (SCPI over TCP) run on the wall clock, on a bench
whose dies they drive, and a station file for them is printed (or written with
``--station-out``). A scientist can point the real drivers — or ``Station.from_file`` on
the bench's own HF2 data server — at them before booking the lab. The HF2LI itself is not
served over the network (its simulation is an in-process ``ziDAQServer``; use ``--sim``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import yaml

__all__ = ["add_sim_parser", "cmd_sim_serve"]


def add_sim_parser(sub: Any) -> None:
    """Register ``labgyro sim serve`` on the top-level subparsers."""
    sim = sub.add_parser("sim", help="the simulated bench's instruments")
    ssub = sim.add_subparsers(dest="sim_command", required=True)
    sv = ssub.add_parser(
        "serve",
        help="serve the simulated rate table, hot plate and spectrum analyzer on loopback",
    )
    sv.add_argument(
        "--device", action="append", default=None, help="die(s) on the bench (default 1)"
    )
    sv.add_argument(
        "--seed", type=int, default=0, help="seed of the simulated bench [integer] (default: 0)"
    )
    sv.add_argument("--station-out", metavar="FILE.yaml", help="also write the station file")
    sv.add_argument(
        "--overwrite", action="store_true", help="replace an existing --station-out file"
    )
    sv.add_argument(
        "--duration-s", type=float, default=None, help="stop after this long [s] (default: Ctrl-C)"
    )
    sv.set_defaults(func=cmd_sim_serve)


def cmd_sim_serve(args: argparse.Namespace) -> int:
    """Start the servers, print the station file, serve until Ctrl-C or ``--duration-s``.

    An existing ``--station-out`` file is refused (exit 3, before any server starts) unless
    ``--overwrite`` is given.
    """
    from labgyro.cli._common import check_out, ensure_numba_cache

    if args.station_out:
        check_out(Path(args.station_out), args.overwrite)
    ensure_numba_cache()
    from sim_backend import SimBench

    devices = args.device or ["cantilever-1"]
    bench = SimBench(
        devices, seed=args.seed, realtime=True, table=True, hotplate=True, spectrum=True
    )
    try:
        cfg: dict[str, Any] = bench.station_config()
        cfg["name"] = "simulated-bench (labgyro sim serve)"
        text = (
            "# station file of `labgyro sim serve` (loopback, real time)\n"
            "# instruments.hf2li: the HF2LI is simulated in-process only (labgyro run ... "
            "--sim);\n# the rate table, hot plate and spectrum analyzer below answer on "
            "loopback while this runs.\n" + yaml.safe_dump(cfg, sort_keys=False)
        )
        if args.station_out:
            Path(args.station_out).write_text(text, encoding="utf-8")
        print(text, flush=True)
        print("serving; Ctrl-C to stop", file=sys.stderr, flush=True)
        t_end = None if args.duration_s is None else time.monotonic() + args.duration_s
        try:
            while t_end is None or time.monotonic() < t_end:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    finally:
        bench.close()
    return 0
