"""``labgyro run thermal``: resonance of one or two dies on the hot plate, plateau by plateau.

Its options are :class:`procedures.ThermalConfig`'s fields (the registry) plus ``--resume``;
:data:`THERMAL` hooks them into ``labgyro run``. The simulated bench gets the simulated hot plate
(``simulated_station(..., hotplate=True)``, the dies in the aged state of thesis Table 6.4
unless ``--q-state initial``); a real bench needs an ``instruments.hotplate`` section in
its station file. ``--json`` prints one object: ``devices`` maps each device to its
per-plateau ``temp_c``, ``f0_hz``, ``f0_err_hz``, ``q``, ``q_err`` and its ``tcf_ppm_per_c``,
``tcf_err_ppm_per_c`` (and the chord, quadratic and Q coefficients); ``lab_time_s``,
``wall_time_s`` and ``time_saved_s`` are for the whole run; on the simulated bench
``sim_truth`` gives, per device, the simulator's f0 and Q at each sweep and the catalog TCF.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.cli._common import (
    EXIT_OK,
    RunHooks,
    check_out,
    default_out,
    emit,
    parse_numbers,
    progress,
    station_for,
)
from labgyro.cli._params import config_kwargs
from labgyro.cli._watch import watching
from labgyro.core import StationConfigError

__all__ = ["THERMAL", "cmd_thermal", "parse_temps"]


def parse_temps(values: list[str] | None) -> tuple[float, ...] | None:
    """``["22", "30,40", "50"]`` → ``(22.0, 30.0, 40.0, 50.0)``; None stays None."""
    return parse_numbers(values, "--temps", "temperature")


def _extra_args(p: argparse.ArgumentParser) -> None:
    """The options of ``labgyro run thermal`` that are not config fields."""
    p.add_argument(
        "--resume",
        metavar="FILE.h5",
        default=None,
        help="continue an interrupted thermal run after its last completed plateau, into "
        "the same file, with the settings recorded in it (--device/--temps, if given, must "
        "match them)",
    )


def _out_path(args: argparse.Namespace, devices: tuple[str, ...]) -> Path:
    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise StationConfigError(
                "<command line>", "--resume", "resumes into its own file: do not give --out"
            )
        return Path(args.resume)  # Resume.open says "no such run file"
    out = Path(args.out) if args.out else default_out("thermal", "+".join(devices))
    return check_out(out, args.overwrite)


def _resumed_config(path: Path, devices: tuple[str, ...] | None, temps: Any) -> Any:
    """The settings of the run being resumed (from its file); given lists must match."""
    from labgyro.run import Resume
    from procedures import ThermalConfig

    previous = Resume.open(path, "thermal")
    kw = previous.config_kwargs(ThermalConfig)
    kw["devices"] = tuple(str(d) for d in np.atleast_1d(kw.get("devices", ())))
    kw["temps_c"] = tuple(float(t) for t in np.atleast_1d(kw.get("temps_c", ())))
    for key in ("watchdog_s", "current_gain_v_per_a", "drive_vpk"):
        if not kw.get(key):
            kw[key] = None
    if kw.get("watchdog_s") is not None:
        kw["watchdog_s"] = int(kw["watchdog_s"])
    if devices is not None:
        previous.check_setting("devices", list(devices))
    if temps is not None:
        previous.check_setting("temps_c", [float(t) for t in temps])
    return previous.make_config(ThermalConfig, kw)


def cmd_thermal(args: argparse.Namespace, spec: Any = None) -> int:
    """Run the thermal procedure and print its results."""
    from procedures import ThermalConfig

    temps = parse_temps(args.temps)
    if args.resume is not None:
        out = _out_path(args, ())
        cfg = _resumed_config(out, tuple(args.device) if args.device else None, temps)
        return _run(args, cfg, out)
    if not (math.isfinite(args.dwell_min) and args.dwell_min >= 0):
        raise StationConfigError("<command line>", "--dwell-min", "must be >= 0")
    if not (math.isfinite(args.reach_timeout_min) and args.reach_timeout_min > 0):
        raise StationConfigError("<command line>", "--reach-timeout-min", "must be > 0")
    cfg = ThermalConfig(**config_kwargs(args, ThermalConfig))
    out = _out_path(args, tuple(cfg.devices))
    return _run(args, cfg, out)


def _run(args: argparse.Namespace, cfg: Any, out: Path) -> int:
    from procedures import annotate_warnings, run_thermal, thermal_warnings

    devices = tuple(cfg.devices)
    station = station_for(args, list(devices), q_state=cfg.q_state, hotplate=True)
    try:
        t0, lab0 = time.perf_counter(), station.clock.now()
        with watching(args, out):
            outcome = run_thermal(
                station,
                cfg,
                out,
                progress=progress(station.clock, args.quiet),
                overwrite=args.overwrite,
                resume=args.resume is not None,
            )
        per_device: dict[str, dict[str, Any]] = {}
        truth: dict[str, dict[str, Any]] = {}
        for dev, entry in outcome.devices.items():
            per_device[dev] = {k: v for k, v in entry.items() if k != "time_s"}
            t = _plateau_truth(args, out, dev, entry["time_s"])
            if t is not None:
                spec = station.device_spec(dev)
                truth[dev] = {
                    **t,
                    "catalog_tcf_ppm_per_c": (
                        spec.thermal.tcf_ppm_per_c if spec.thermal is not None else None
                    ),
                }
        result: dict[str, Any] = {
            "procedure": "thermal",
            "device": list(devices),
            "file": str(out),
            "status": "completed",
            "plateaus_c": list(cfg.temps_c),
            "resumed_from_plateau": outcome.resumed_from,
            "devices": per_device,
            "time_saved_s": outcome.time_saved_s,
            "lab_time_s": station.clock.now() - lab0,
            "wall_time_s": time.perf_counter() - t0,
        }
        result["warnings"] = thermal_warnings(per_device)
        annotate_warnings(out, result["warnings"])
        if truth:
            result["sim_truth"] = truth
        emit(result, args.json)
        return EXIT_OK
    finally:
        station.close()


#: ``labgyro run thermal``: its extra options and command.
THERMAL = RunHooks(extra_args=_extra_args, command=cmd_thermal)


def _plateau_truth(
    args: argparse.Namespace, out: Path, device: str, times_s: list[float]
) -> dict[str, list[float]] | None:
    """The simulator's f0, Q and die temperature at the end of each of a die's sweeps, from
    the run file's /entry/sim_truth (None on a real bench)."""
    if not getattr(args, "sim", False):
        return None
    from sim_backend import truth_at

    t = truth_at(out, device, f"sweep_{device}", times_s)
    if t is None:
        return None
    return {"f0_hz": t["f0_hz"].tolist(), "q": t["q"].tolist(), "temp_c": t["temp_c"].tolist()}
