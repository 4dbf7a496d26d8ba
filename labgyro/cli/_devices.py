"""``labgyro devices``: the device catalog."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from labgyro.catalog import load_catalog
from labgyro.cli._common import EXIT_OK

__all__ = ["add_devices_parser", "cmd_devices"]


def add_devices_parser(sub: Any) -> None:
    """Add ``labgyro devices`` to the top-level sub-parsers."""
    d = sub.add_parser("devices", help="list the device catalog")
    d.add_argument("--json", action="store_true", help="print one JSON object")
    d.set_defaults(func=cmd_devices)


def cmd_devices(args: argparse.Namespace) -> int:
    """Print the catalog (one JSON object with ``--json``, else a table)."""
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
