"""``labgyro run thermal``: resonance of one or two dies on the hot plate, plateau by plateau.

Hooked into ``labgyro run`` by :func:`add_thermal_parser` (``rsub`` is the ``run``
sub-parsers object). The simulated bench gets the simulated hot plate
(``Station.simulated(..., hotplate=True)``, the dies in the aged state of thesis Table 6.4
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

from labgyro.cli import EXIT_OK, _check_out, _emit, _Progress, _station, _where_args, parse_numbers
from labgyro.core import StationConfigError

__all__ = ["add_thermal_parser", "cmd_thermal", "parse_temps"]

_DEFAULT_DEVICES = ("cantilever-1", "crab-leg-2")


def parse_temps(values: list[str] | None) -> tuple[float, ...] | None:
    """``["22", "30,40", "50"]`` → ``(22.0, 30.0, 40.0, 50.0)``; None stays None."""
    return parse_numbers(values, "--temps", "temperature")


def add_thermal_parser(rsub: Any) -> None:
    """Add ``thermal`` to the ``labgyro run`` sub-parsers."""
    p = rsub.add_parser(
        "thermal",
        help="temperature plateaus on the hot plate: f0, Q and TCF of one or two dies",
        description=(
            "Heat the plate through the plateaus (default 22, 30, 40, ..., 110 °C), dwell at "
            "each (default 25 min, or less with --settle), sweep and fit each die, then fit "
            "f(T) and Q(T): TCF in ppm/°C with its error. The heater is switched off on "
            "every exit path."
        ),
    )
    _where_args(p)
    p.add_argument(
        "--device",
        action="append",
        default=None,
        help="catalog device id, once or twice (default: cantilever-1 and crab-leg-2)",
    )
    p.add_argument(
        "--temps",
        nargs="+",
        metavar="C",
        default=None,
        help="plateau setpoints in °C, whole degrees, in order (space or comma separated)",
    )
    p.add_argument(
        "--dwell-min", type=float, default=25.0, metavar="M", help="dwell per plateau (min)"
    )
    p.add_argument(
        "--settle",
        action="store_true",
        help="end each dwell early once the dies' frequencies stop drifting",
    )
    p.add_argument(
        "--settle-drift-ppm-per-min",
        type=float,
        default=0.2,
        help="drift threshold of --settle (ppm/min)",
    )
    p.add_argument(
        "--q-state",
        default="aged",
        choices=["aged", "initial"],
        help="catalog Q the drive starts from (and the simulated dies' state; default aged, "
        "the state of thesis Table 6.4)",
    )
    p.add_argument(
        "--temperature-source",
        default="plate",
        choices=["plate", "probe", "setpoint"],
        help="temperature of a plateau for the analysis (default the plate sensor)",
    )
    p.add_argument(
        "--reach-timeout-min",
        type=float,
        default=30.0,
        help="fail when a plateau is not reached in this time (min)",
    )
    p.add_argument(
        "--watchdog-s",
        type=int,
        default=600,
        help="plate watchdog (heater off without a command for this long; 0: off)",
    )
    p.add_argument(
        "--no-cool-down", action="store_true", help="do not wait for the plate to cool at the end"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    p.add_argument("--out", metavar="FILE.h5", help="run file (default runs/thermal-IDS-TIME.h5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument(
        "--resume",
        metavar="FILE.h5",
        default=None,
        help="continue an interrupted thermal run after its last completed plateau, into "
        "the same file, with the settings recorded in it (--device/--temps, if given, must "
        "match them)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_thermal)


def _out_path(args: argparse.Namespace, devices: tuple[str, ...]) -> Path:
    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise StationConfigError(
                "<command line>", "--resume", "resumes into its own file: do not give --out"
            )
        return Path(args.resume)  # Resume.open says "no such run file"
    if args.out:
        out = Path(args.out)
    else:
        from labgyro.cli import _default_out

        out = _default_out("thermal", "+".join(devices))
    return _check_out(out, args.overwrite)


def _resumed_config(path: Path, devices: tuple[str, ...] | None, temps: Any) -> Any:
    """The settings of the run being resumed (from its file); given lists must match."""
    from labgyro.run import Resume
    from procedures import ThermalConfig

    previous = Resume.open(path, "thermal")
    kw = previous.config_kwargs(ThermalConfig)
    kw["devices"] = tuple(str(d) for d in np.atleast_1d(kw.get("devices", ())))
    kw["temps_c"] = tuple(float(t) for t in np.atleast_1d(kw.get("temps_c", ())))
    for key in ("watchdog_s", "current_gain_v_per_a"):
        if not kw.get(key):
            kw[key] = None
    if kw.get("watchdog_s") is not None:
        kw["watchdog_s"] = int(kw["watchdog_s"])
    if devices is not None:
        previous.check_setting("devices", list(devices))
    if temps is not None:
        previous.check_setting("temps_c", [float(t) for t in temps])
    return previous.make_config(ThermalConfig, kw)


def cmd_thermal(args: argparse.Namespace) -> int:
    """Run the thermal procedure and print its results."""
    from procedures import ThermalConfig

    temps = parse_temps(args.temps)
    if args.resume is not None:
        out = _out_path(args, ())
        cfg = _resumed_config(out, tuple(args.device) if args.device else None, temps)
        return _run(args, cfg, out)
    devices = tuple(args.device) if args.device else _DEFAULT_DEVICES
    if not (math.isfinite(args.dwell_min) and args.dwell_min >= 0):
        raise StationConfigError("<command line>", "--dwell-min", "must be >= 0")
    if not (math.isfinite(args.reach_timeout_min) and args.reach_timeout_min > 0):
        raise StationConfigError("<command line>", "--reach-timeout-min", "must be > 0")
    kwargs: dict[str, Any] = {} if temps is None else {"temps_c": temps}
    cfg = ThermalConfig(
        devices=devices,
        dwell_s=60.0 * args.dwell_min,
        settle=args.settle,
        settle_drift_ppm_per_min=args.settle_drift_ppm_per_min,
        q_state=args.q_state,
        temperature_source=args.temperature_source,
        reach_timeout_s=60.0 * args.reach_timeout_min,
        watchdog_s=args.watchdog_s or None,
        cool_down=not args.no_cool_down,
        **kwargs,
    )
    out = _out_path(args, devices)
    return _run(args, cfg, out)


def _run(args: argparse.Namespace, cfg: Any, out: Path) -> int:
    from procedures import run_thermal

    devices = tuple(cfg.devices)
    station = _station(args, list(devices), q_state=cfg.q_state, hotplate=True)
    try:
        t0, lab0 = time.perf_counter(), station.clock.now()
        outcome = run_thermal(
            station,
            cfg,
            out,
            progress=_Progress(station.clock, args.quiet),
            overwrite=args.overwrite,
            resume=args.resume is not None,
        )
        per_device: dict[str, dict[str, Any]] = {}
        truth: dict[str, dict[str, Any]] = {}
        for dev, entry in outcome.devices.items():
            per_device[dev] = {k: v for k, v in entry.items() if not k.startswith("sim_")}
            if "sim_f0_hz" in entry:
                spec = station.device_spec(dev)
                truth[dev] = {
                    "f0_hz": entry["sim_f0_hz"],
                    "q": entry["sim_q"],
                    "temp_c": entry["sim_temp_c"],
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
        if truth:
            result["sim_truth"] = truth
        _emit(result, args.json)
        return EXIT_OK
    finally:
        if station.is_simulated:
            station.simulation.close()
