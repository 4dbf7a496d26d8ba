"""``labgyro run rate-table``: cyclic rate steps on the rate table, scale factor, nonlinearity.

Hooked into ``labgyro run`` by :func:`add_rate_table_parser` (``rsub`` is the ``run``
sub-parsers object). The simulated bench gets the simulated ARMS-200 table
(``Station.simulated(..., table=True)``); a real bench needs an ``instruments.soloist``
section in its station file.

``--mismatch-hz X`` (simulated bench only) sets the simulated die's sense-mode *mechanical*
(unbiased) frequency so that, under the run's DC biases (bottom electrode ``--vdc``, default
20 % of pull-in; sidewall electrode 75 % of its limit with ``--dual``, else 0 V) and at rest,
the natural frequencies of the two modes satisfy ``f_sense − f_drive = X``. The drive mode,
the Qs and the angular gain keep their catalog values. With the catalog Q (~1850, linewidth
~22 Hz on cantilever-1) a mismatch below a few linewidths leaves the two modes unresolved:
each PLL then tracks the blend the electrode sees, not an eigenfrequency; the JSON's
``sim_truth`` gives what the simulator's eigenfrequencies do, for comparison.

``--resume FILE.h5`` continues a run that did not complete (killed, failed or aborted) from
its first missing step, into the same file (``FILE.h5.orig`` is kept until it is done), with
the settings recorded in it: ``--device`` and ``--rates``, if given, must match them; the
other run settings given are ignored. On the simulated bench give the same ``--seed`` (and
``--mismatch-hz``) as the first session: the bench is built anew.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.cli import (
    EXIT_OK,
    _check_out,
    _default_out,
    _emit,
    _Progress,
    _result,
    _station,
    _where_args,
    parse_numbers,
)
from labgyro.core import StationConfigError

__all__ = ["add_rate_table_parser", "cmd_rate_table", "parse_rates"]


def parse_rates(values: list[str] | None) -> tuple[float, ...] | None:
    """``["0", "250,500", "-250"]`` → ``(0.0, 250.0, 500.0, -250.0)``; None stays None."""
    return parse_numbers(values, "--rates", "rate")


def add_rate_table_parser(rsub: Any) -> None:
    """Add ``rate-table`` to the ``labgyro run`` sub-parsers."""
    p = rsub.add_parser(
        "rate-table",
        help="cyclic rate steps on the rate table: scale factor, nonlinearity, split model",
        description=(
            "Lock the PLL(s) at rest, step the rate table through the rate list (default "
            "0 → +1500 → 0 → −1500 → 0 °/s in 250 °/s steps), record the tracked "
            "frequencies for a dwell per step, fit scale factor, nonlinearity, asymmetry, "
            "hysteresis and (with --dual) the split model."
        ),
    )
    _where_args(p)
    p.add_argument(
        "--device",
        default=None,
        help="catalog device id (see 'labgyro devices'); required unless --resume",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    p.add_argument("--out", metavar="FILE.h5", help="run file (default runs/PROC-ID-TIME.h5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument(
        "--resume",
        metavar="FILE.h5",
        default=None,
        help="continue a rate-table run that did not complete from its first missing step, "
        "into the same file, with the settings recorded in it (--device/--rates, if given, "
        "must match them)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--rates",
        nargs="+",
        metavar="DPS",
        default=None,
        help="the steps in °/s, in order (space or comma separated; default the cycle)",
    )
    p.add_argument(
        "--max-rate-dps",
        type=float,
        default=None,
        help="build the default cycle up to this rate instead (with --step-dps)",
    )
    p.add_argument("--step-dps", type=float, default=250.0, help="step of the built cycle")
    p.add_argument("--dwell-s", type=float, default=2.0, help="recording time per step (lab s)")
    p.add_argument("--bandwidth-hz", type=float, default=10.0, help="designed PLL bandwidth")
    p.add_argument(
        "--dual", action="store_true", help="track the sense mode too (split, split model)"
    )
    p.add_argument(
        "--accel-dps2",
        type=float,
        default=None,
        help="table ramp rate (default the station's accel_dps2)",
    )
    p.add_argument(
        "--vdc",
        type=float,
        default=None,
        metavar="V",
        help="DC bias at the die (default 20 %% of pull-in)",
    )
    p.add_argument(
        "--drive-vpp",
        type=float,
        default=0.01,
        metavar="V",
        help="linear drive: AC at the die (V peak-to-peak; default 10 mVpp)",
    )
    p.add_argument("--no-agc", action="store_true", help="do not hold the amplitude with a PID")
    p.add_argument(
        "--drive",
        choices=("linear", "circular"),
        default="linear",
        help="linear: DC bias + AC, 1ω (default); circular: pure AC at f0/2 on both "
        "electrodes 45° apart from one oscillator (HF2 MF option), 3ω detection, one "
        "circular mode tracked (matched modes)",
    )
    p.add_argument(
        "--orbit", choices=("ccw", "cw"), default="ccw", help="circular drive: orbit sense"
    )
    p.add_argument(
        "--circular-vpk",
        type=float,
        default=0.8,
        metavar="V",
        help="circular drive: AC amplitude on the bottom electrode (V peak at the die)",
    )
    p.add_argument(
        "--mismatch-hz",
        type=float,
        default=None,
        metavar="X",
        help="simulated bench only: set the sense mode's mechanical frequency so that "
        "f_sense - f_drive = X at rest under the run's DC biases",
    )
    p.set_defaults(func=cmd_rate_table)


def _rates(args: argparse.Namespace) -> tuple[float, ...] | None:
    rates = parse_rates(args.rates)
    if args.max_rate_dps is None:
        return rates
    if rates is not None:
        raise StationConfigError("<command line>", "--max-rate-dps", "give --rates or it")
    top, step = float(args.max_rate_dps), float(args.step_dps)
    if not (math.isfinite(top) and math.isfinite(step) and 0 < step <= top):
        raise StationConfigError(
            "<command line>", "--step-dps", f"need 0 < step ({step:g}) <= max rate ({top:g})"
        )
    from procedures import cyclic_rates

    return cyclic_rates(step, top)


def _truth_analysis(outcome: Any) -> dict[str, Any] | None:
    """The same analysis on the simulator's per-step eigenfrequencies (what a PLL tracking
    the eigenfrequency exactly would give)."""
    from labgyro.analysis import analyze_rate_table

    fd = outcome.sim_f_drive_hz
    if fd is None or not np.all(np.isfinite(fd)):
        return None
    fs = outcome.sim_f_sense_hz if outcome.f_sense_hz is not None else None
    if fs is not None and not np.all(np.isfinite(fs)):
        fs = None
    res = analyze_rate_table(outcome.rates_dps, fd, fs).to_dict()
    out: dict[str, Any] = {
        "scale_factor_hz_per_dps": res["scale_factor_hz_per_dps"]["drive"],
        "shift_at_max_rate_hz": res["shift_at_max_rate_hz"]["drive"],
        "nonlinearity_ppm_fs": res["nonlinearity_ppm_fs"]["drive"],
        "f_drive_at_max_rate_minus_rest_hz": float(
            np.mean(fd[np.abs(outcome.rates_dps) == np.max(np.abs(outcome.rates_dps))])
            - np.mean(fd[outcome.rates_dps == 0.0])
        )
        if np.any(outcome.rates_dps == 0.0)
        else None,
    }
    if fs is not None:
        out["angular_gain"] = res["angular_gain"]
        out["mismatch_hz"] = res["mismatch_hz"]
        out["split_shift_at_max_rate_hz"] = (res["split_model"] or {}).get("shift_at_max_rate_hz")
    return out


def _resumed_config(path: Path, device: str | None, rates: tuple[float, ...] | None) -> Any:
    """The settings of the run being resumed (from its file); given ones must match."""
    from labgyro.run import Resume
    from procedures import RateTableConfig

    previous = Resume.open(path, "rate-table")
    kw = previous.config_kwargs(RateTableConfig)
    if "device" not in kw or "rates_dps" not in kw:
        raise previous.refuse("no device or rate list in its settings")
    kw["device"] = str(kw["device"])
    kw["rates_dps"] = tuple(float(r) for r in np.atleast_1d(kw["rates_dps"]))
    for key in ("dual", "agc", "suspend"):
        if key in kw:
            kw[key] = bool(kw[key])
    for key in ("drive", "orbit"):
        if key in kw:
            v = kw[key]
            kw[key] = v.decode() if isinstance(v, bytes) else str(v)
    if not kw.get("dual"):
        kw["sense_vdc_v"] = None  # the file records the 0 V of a single-mode run
    if device is not None:
        previous.check_setting("device", device)
    if rates is not None:
        previous.check_setting("rates_dps", list(rates), label="rates")
    return previous.make_config(RateTableConfig, kw)


def cmd_rate_table(args: argparse.Namespace) -> int:
    """Run the rate-table procedure and print its results."""
    from procedures import RateTableConfig, operating_biases, run_rate_table

    if args.mismatch_hz is not None and not args.sim:
        raise StationConfigError(
            "<command line>", "--mismatch-hz", "only on the simulated bench (--sim)"
        )
    rates = _rates(args)
    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise StationConfigError(
                "<command line>", "--resume", "resumes into its own file: do not give --out"
            )
        out = Path(args.resume)
        cfg = _resumed_config(out, args.device, rates)  # "no such run file" if missing
        args.device = cfg.device
    else:
        if args.device is None:
            raise StationConfigError("<command line>", "--device", "required (or --resume)")
        kwargs: dict[str, Any] = {} if rates is None else {"rates_dps": rates}
        cfg = RateTableConfig(
            device=args.device,
            dwell_s=args.dwell_s,
            bandwidth_hz=args.bandwidth_hz,
            dual=args.dual,
            accel_dps2=args.accel_dps2,
            vdc_v=args.vdc,
            drive_vpp=args.drive_vpp,
            agc=not args.no_agc,
            drive=args.drive,
            orbit=args.orbit,
            circular_vpk=args.circular_vpk,
            **kwargs,
        )
        out = _check_out(
            Path(args.out) if args.out else _default_out("rate-table", args.device),
            args.overwrite,
        )
    circular = cfg.drive == "circular"
    # the simulated HF2 gets the MF option a circular drive needs (a real one: the station
    # file's instruments.hf2.options)
    sim_options: dict[str, Any] = {"hf2_options": ("PLL", "PID", "MF")} if circular else {}
    station = _station(args, [args.device], table=True, **sim_options)
    try:
        mismatch: dict[str, Any] | None = None
        if args.mismatch_hz is not None:
            sim = station.simulation
            if circular:
                info = sim.set_circular_mismatch(
                    args.device, args.mismatch_hz, bottom_vpk=cfg.circular_vpk
                )
            else:
                vdc, vdc_s = operating_biases(station, cfg)
                info = {
                    "bottom_vdc_v": vdc,
                    "side_vdc_v": vdc_s,
                    **sim.set_operating_mismatch(
                        args.device, args.mismatch_hz, bottom_vdc_v=vdc, side_vdc_v=vdc_s
                    ),
                }
            mismatch = {"requested_hz": args.mismatch_hz, **info}
            spec = station.device_spec(args.device)
            lw = spec.mode("drive").f0_hz / spec.mode("drive").q_initial
            if not circular and abs(args.mismatch_hz) < lw and not args.quiet:
                print(
                    f"note: modes {args.mismatch_hz:g} Hz apart, within a linewidth "
                    f"({lw:.3g} Hz): a single-electrode PLL follows neither circular mode, "
                    "its frequency does not move linearly with the rate; --drive circular "
                    "tracks one (k·Ω/360)",
                    file=sys.stderr,
                )
        t0, lab0 = time.perf_counter(), station.clock.now()
        outcome = run_rate_table(
            station,
            cfg,
            out,
            progress=_Progress(station.clock, args.quiet),
            overwrite=args.overwrite,
            resume=args.resume is not None,
        )
        result = _result(args, "rate-table", out, station, t0, lab0, outcome.results)
        result["rates_dps"] = list(cfg.rates_dps)
        if station.is_simulated:
            truth = _truth_analysis(outcome) or {}
            if mismatch is not None:
                truth["mismatch_set"] = mismatch
            result["sim_truth"] = truth
        _emit(result, args.json)
        return EXIT_OK
    finally:
        if station.is_simulated:
            station.simulation.close()
