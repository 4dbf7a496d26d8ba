"""``labgyro run rate-table``: cyclic rate steps on the rate table, scale factor, nonlinearity.

Its options are :class:`procedures.RateTableConfig`'s fields (the registry) plus
:func:`_extra_args`; :data:`RATE_TABLE` hooks them into ``labgyro run``. The simulated bench
gets the simulated ARMS-200 table (``simulated_station(..., table=True)``); a real bench needs
an ``instruments.soloist`` section in its station file.

``--mismatch-hz X`` (simulated bench only) sets the simulated die's sense-mode *mechanical*
(unbiased) frequency so that, under the run's DC biases (bottom electrode ``--vdc``, default
20 % of pull-in; sidewall electrode 75 % of its limit with ``--dual``, else 0 V) and at rest,
the natural frequencies of the two modes satisfy ``f_sense − f_drive = X``. The drive mode,
the Qs and the angular gain keep their catalog values. With the catalog Q (~1850, linewidth
~22 Hz on cantilever-1) a mismatch below a few linewidths leaves the two modes unresolved:
each PLL then tracks the blend the electrode sees, not an eigenfrequency; the JSON's
``sim_truth`` gives what the simulator's eigenfrequencies do, for comparison.

``--resume FILE.h5`` continues a run that did not complete (killed, failed or aborted) from
its first missing step, appending to the same file (``FILE.h5.orig`` is kept until it is done), with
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

from labgyro.cli._common import (
    EXIT_OK,
    RunHooks,
    check_out,
    default_out,
    emit,
    parse_numbers,
    progress,
    run_result,
    station_for,
)
from labgyro.cli._params import config_kwargs
from labgyro.cli._watch import watching
from labgyro.core import StationConfigError

__all__ = ["RATE_TABLE", "cmd_rate_table", "parse_rates"]


def parse_rates(values: list[str] | None) -> tuple[float, ...] | None:
    """``["0", "250,500", "-250"]`` → ``(0.0, 250.0, 500.0, -250.0)``; None stays None."""
    return parse_numbers(values, "--rates", "rate")


def _extra_args(p: argparse.ArgumentParser) -> None:
    """The options of ``labgyro run rate-table`` that are not config fields."""
    p.add_argument(
        "--resume",
        metavar="FILE.h5",
        default=None,
        help="continue a rate-table run that did not complete from its first missing step, "
        "into the same file, with the settings recorded in it (--device/--rates, if given, "
        "must match them)",
    )
    p.add_argument(
        "--max-rate-dps",
        type=float,
        default=None,
        help="build the default cycle up to this rate instead (with --step-dps) [°/s] "
        "(default: the --rates cycle)",
    )
    p.add_argument(
        "--step-dps", type=float, default=250.0, help="step of the built cycle [°/s] (default: 250)"
    )
    p.add_argument(
        "--mismatch-hz",
        type=float,
        default=None,
        metavar="X",
        help="simulated bench only: set the sense mode's mechanical frequency so that "
        "f_sense - f_drive = X at rest under the run's DC biases [Hz] (default: the die's "
        "own mismatch)",
    )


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


def _truth_analysis(outcome: Any, path: Path, device: str) -> dict[str, Any] | None:
    """The same analysis on the simulator's per-step eigenfrequencies (what a PLL tracking
    the eigenfrequency exactly would give), recorded at each step's row in
    ``/entry/sim_truth/<device>/steps``."""
    from labgyro.analysis import analyze_rate_table
    from sim_backend import read_truth_table

    steps = read_truth_table(path, device, "steps")
    if steps is None or len(steps["f_drive_bent_hz"]) != len(outcome.rates_dps):
        return None  # e.g. a resumed run: the earlier session's steps have no truth row
    fd = steps["f_drive_bent_hz"]
    if "f_orbit_plus_bent_hz" in steps and outcome.f_sense_hz is None:
        # what was tracked: the eigenmode (drive/sense, or an orbit) nearest the lock points
        # (a circular drive tracks an orbit, not the lower eigenmode, which is even in rate)
        cands = [fd, steps["f_orbit_plus_bent_hz"], steps["f_orbit_minus_bent_hz"]]
        cands = [c for c in cands if np.all(np.isfinite(c))]
        fd = min(cands, key=lambda c: float(np.sum((c - outcome.f_drive_hz) ** 2)))
    if not np.all(np.isfinite(fd)):
        return None
    fs = steps["f_sense_bent_hz"] if outcome.f_sense_hz is not None else None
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


def _config_and_out(args: argparse.Namespace) -> tuple[Any, Path]:
    """The run's config and file: from ``--resume FILE`` or from the options."""
    from procedures import RateTableConfig

    rates = _rates(args)
    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise StationConfigError(
                "<command line>", "--resume", "resumes into its own file: do not give --out"
            )
        out = Path(args.resume)
        cfg = _resumed_config(out, args.device, rates)  # "no such run file" if missing
        args.device = cfg.device
        return cfg, out
    if args.device is None:
        raise StationConfigError("<command line>", "--device", "required (or --resume)")
    kwargs = config_kwargs(args, RateTableConfig, skip=("rates_dps",))
    if rates is not None:
        kwargs["rates_dps"] = rates
    cfg = RateTableConfig(**kwargs)
    out = check_out(
        Path(args.out) if args.out else default_out("rate-table", args.device), args.overwrite
    )
    return cfg, out


def _set_mismatch(args: argparse.Namespace, station: Any, cfg: Any) -> dict[str, Any]:
    """Set the simulated die's mode mismatch (``--mismatch-hz``); what was set."""
    from procedures import operating_biases

    sim = station.bench
    if cfg.drive == "circular":
        info = sim.set_circular_mismatch(args.device, args.mismatch_hz, bottom_vpk=cfg.circular_vpk)
    else:
        vdc, vdc_s = operating_biases(station, cfg)
        info = {
            "bottom_vdc_v": vdc,
            "side_vdc_v": vdc_s,
            **sim.set_operating_mismatch(
                args.device, args.mismatch_hz, bottom_vdc_v=vdc, side_vdc_v=vdc_s
            ),
        }
    spec = station.device_spec(args.device)
    lw = spec.mode("drive").f0_hz / spec.mode("drive").q_initial
    if cfg.drive != "circular" and abs(args.mismatch_hz) < lw and not args.quiet:
        print(
            f"note: modes {args.mismatch_hz:g} Hz apart, within a linewidth "
            f"({lw:.3g} Hz): a single-electrode PLL follows neither circular mode, "
            "its frequency does not move linearly with the rate; --drive circular "
            "tracks one (k·Ω/360)",
            file=sys.stderr,
        )
    return {"requested_hz": args.mismatch_hz, **info}


def cmd_rate_table(args: argparse.Namespace, spec: Any = None) -> int:
    """Run the rate-table procedure and print its results."""
    from procedures import get_procedure as spec_of
    from procedures import run_rate_table

    if args.mismatch_hz is not None and not args.sim:
        raise StationConfigError(
            "<command line>", "--mismatch-hz", "only on the simulated bench (--sim)"
        )
    cfg, out = _config_and_out(args)
    # the simulated HF2 gets the MF option a circular drive needs (a real one: the station
    # file's instruments.hf2.options)
    circular = cfg.drive == "circular"
    sim_options: dict[str, Any] = {"hf2_options": ("PLL", "PID", "MF")} if circular else {}
    station = station_for(args, [args.device], table=True, **sim_options)
    try:
        mismatch = None if args.mismatch_hz is None else _set_mismatch(args, station, cfg)
        started = time.perf_counter(), station.clock.now()
        with watching(args, out):
            outcome = run_rate_table(
                station,
                cfg,
                out,
                progress=progress(station.clock, args.quiet),
                overwrite=args.overwrite,
                resume=args.resume is not None,
            )
        plain = spec_of("rate-table").plain_results(outcome, args.device)
        result = run_result(args, "rate-table", out, station, started, plain)
        result["rates_dps"] = list(cfg.rates_dps)
        if args.sim:
            truth = _truth_analysis(outcome, out, args.device) or {}
            if mismatch is not None:
                truth["mismatch_set"] = mismatch
            result["sim_truth"] = truth
        emit(result, args.json)
        return EXIT_OK
    finally:
        station.close()


#: ``labgyro run rate-table``: its extra options and command.
RATE_TABLE = RunHooks(extra_args=_extra_args, command=cmd_rate_table)
