"""``labgyro campaign``: a virtual wafer characterized die by die on Dask distributed.

``labgyro campaign --sim --design cantilever-1 --dies 200 --steps three-omega softening
--out DIR [--tolerances tol.yaml] [--seed N] [--settings steps.yaml] [--yield-spec spec.yaml]
[--scheduler tcp://HOST:8786] [--workers N] [--json]`` draws the dies, runs the steps on
each die's own simulated bench (one Dask task per die; a LocalCluster unless
``--scheduler``), writes ``DIR/campaign.parquet`` and ``DIR/campaign.html`` and prints a
summary (one JSON object with ``--json``: ``dies`` lists per die ``id``, ``parameters``,
``status``, ``results``). ``labgyro campaign --resume DIR`` runs the dies of ``DIR`` that
have not completed.

Exit codes: 0 every die completed; 4 some die failed (each is in the table with its
reason); 3 refused before anything ran (bad design, steps, settings, tolerance or yield
file, non-empty ``--out`` without ``--resume``/``--overwrite``); 2 bad command line.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from labgyro.cli._common import EXIT_FAILED, EXIT_OK, emit
from labgyro.core import StationConfigError

__all__ = ["add_campaign_parser", "cmd_campaign"]


def add_campaign_parser(sub: Any) -> None:
    """Add ``labgyro campaign`` to the top-level sub-parsers."""
    c = sub.add_parser(
        "campaign",
        help="a virtual wafer: drawn dies characterized as Dask tasks, table and report",
    )
    c.add_argument("--sim", action="store_true", help="the simulated bench (required)")
    c.add_argument("--design", help="catalog design id (see 'labgyro devices')")
    c.add_argument("--dies", type=int, help="number of dies on the wafer [count] (required)")
    c.add_argument("--steps", nargs="+", metavar="STEP", help="procedures run on every die")
    c.add_argument(
        "--tolerances",
        metavar="FILE",
        help="tolerance spec (YAML; default: the design family's process, docs/physics.md)",
    )
    c.add_argument("--settings", metavar="FILE", help="per-step settings (YAML: step: {field: v})")
    c.add_argument("--yield-spec", metavar="FILE", help="limits for the report's yield (YAML)")
    c.add_argument("--seed", type=int, default=0, help="campaign seed [integer] (default 0)")
    c.add_argument("--out", metavar="DIR", help="campaign directory")
    c.add_argument("--resume", metavar="DIR", help="run the dies of DIR that did not complete")
    c.add_argument("--overwrite", action="store_true", help="reuse a non-empty --out")
    c.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler (tcp://HOST:8786)")
    c.add_argument(
        "--workers", type=int, help="LocalCluster worker processes [count] (default: cores)"
    )
    c.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    c.add_argument("--quiet", action="store_true", help="no progress on stderr")
    c.set_defaults(func=cmd_campaign)


def _yaml(path: str, what: str) -> Any:
    import yaml

    try:
        return yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StationConfigError(path, what, "file not found") from None
    except yaml.YAMLError as exc:
        raise StationConfigError(path, what, f"not valid YAML ({exc})") from None


def _settings(path: str | None) -> dict[str, dict[str, Any]]:
    if path is None:
        return {}
    data = _yaml(path, "--settings")
    if not isinstance(data, Mapping) or not all(isinstance(v, Mapping) for v in data.values()):
        raise StationConfigError(path, "--settings", "a mapping of step: {field: value}")
    return {
        str(s): {str(k): tuple(v) if isinstance(v, list) else v for k, v in vals.items()}
        for s, vals in data.items()
    }


def _new_config(args: argparse.Namespace) -> Any:
    """The campaign of the command line, validated (nothing runs before)."""
    from labgyro.campaign import CampaignConfig
    from labgyro.catalog import device
    from sim_backend import ToleranceSpec

    missing = [
        o
        for o, v in (
            ("--design", args.design),
            ("--dies", args.dies),
            ("--steps", args.steps),
            ("--out", args.out),
        )
        if v is None
    ]
    if not args.sim or missing:
        raise StationConfigError(
            "<command line>",
            "campaign",
            "needs --sim, "
            + ", ".join(missing or ["--design"])
            + " (or --resume DIR); campaigns run on the simulated bench",
        )
    spec = device(args.design)
    tol = (
        ToleranceSpec.from_yaml(args.tolerances)
        if args.tolerances
        else ToleranceSpec.default_for(spec)
    )
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise StationConfigError(str(out), "--out", "not empty (use --resume DIR or --overwrite)")
    return CampaignConfig(
        design=args.design,
        dies=args.dies,
        steps=tuple(args.steps),
        seed=args.seed,
        tolerances=tol.to_dict(),
        settings=_settings(args.settings),
    )


def _summary(outcome: Any, cfg: Any, report: Path, figures: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "procedure": "campaign",
        "directory": str(outcome.directory),
        "table": str(outcome.table),
        "report": str(report),
        "campaign": cfg.to_dict(),
        "counts": {
            "dies": len(outcome.records),
            "completed": len(outcome.records) - len(outcome.failed),
            "failed": len(outcome.failed),
            "skipped_as_completed": outcome.skipped,
        },
        "dashboard": outcome.dashboard,
        "wall_time_s": outcome.wall_time_s,
        "figures": dict(figures),
        "dies": [
            {
                "id": r["id"],
                "parameters": r["parameters"],
                "status": r["status"],
                "results": r.get("results", {}),
                **({"reason": r["reason"]} if r.get("reason") else {}),
            }
            for r in outcome.records
        ],
    }


def cmd_campaign(args: argparse.Namespace) -> int:
    """Validate, run the campaign, write the report, print the summary."""
    from labgyro.campaign import ProgressLine, YieldSpec, campaign_report, load_campaign
    from labgyro.campaign import run_campaign as run

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    ys = YieldSpec.from_yaml(args.yield_spec) if args.yield_spec else None
    if args.resume:
        if args.design or args.dies or args.steps or args.tolerances or args.settings:
            raise StationConfigError(args.resume, "--resume", "takes the campaign of DIR as it is")
        cfg, out = load_campaign(args.resume), Path(args.resume)
    else:
        cfg = _new_config(args)
        out = Path(args.out)
    bar = ProgressLine(cfg.dies, quiet=args.quiet)

    def dashboard(link: str | None) -> None:
        if not args.quiet:
            where = args.scheduler or "the LocalCluster"
            text = (
                f"Dask dashboard {link}"
                if link
                else f"no Dask dashboard answers on {where} (it needs bokeh >= 3.1 there)"
            )
            print(f"campaign: {text}", file=sys.stderr, flush=True)

    outcome = run(
        cfg,
        out,
        scheduler=args.scheduler,
        workers=args.workers,
        resume=bool(args.resume),
        on_die=bar,
        on_dashboard=dashboard,
        on_resume=bar.resume,
    )
    report, figures = campaign_report(outcome.directory, yield_spec=ys)
    result = _summary(outcome, cfg, report, figures)
    if args.json:
        emit(result, True)
    else:
        c = result["counts"]
        print(
            f"campaign {cfg.design}: {c['completed']}/{c['dies']} dies completed, "
            f"{c['failed']} failed ({c['skipped_as_completed']} already done)"
        )
        print(f"  table   {outcome.table}\n  report  {report}")
        if "yield" in figures:
            y = figures["yield"]
            print(f"  yield   {100 * y['yield']:.1f} % ± {100 * y['yield_err']:.1f} %")
    return EXIT_FAILED if outcome.failed else EXIT_OK
