"""Campaign throughput (dies per minute) against the LocalCluster's workers, and the batch
analysis rate (run files per second), on this machine.

The campaign is the e2e test's: cantilever-1 dies drawn from a small spread, one centred
21-point resonance sweep each (the cheapest step), on a LocalCluster of 1 and then 2 worker
processes started beforehand (their start is stated, not counted). Two rates: over the
campaign call, and steady (between the first and the last finished die: the first die of a
worker pays its imports). The batch figure re-analyses the campaign's run files with each
procedure's registered analysis through :func:`labgyro.campaign.map_files`, in this process
and on the warm 2-worker cluster.

``python -m benchmarks._campaign`` prints the rows; ``python -m benchmarks`` includes them.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from labgyro.campaign import CampaignConfig, expand_paths, map_files, run_campaign

__all__ = ["add_rows", "analyze_run_file", "batch_rate", "campaign_rows", "campaign_throughput"]

SETTINGS = {"sweep": {"points": 21, "center_hz": 40174.0, "span_linewidths": 14}}
TOLERANCES = {
    "tolerances": {"beam_width_m": 0.02e-6, "thickness_m": 0.005e-6, "gap_m": 0.02e-6},
    "clip_sigma": 3.0,
    "source": "benchmark",
}


def campaign_throughput(
    out: Path, workers: int, dies: int = 6, scheduler: str | None = None
) -> dict[str, float]:
    """Dies per minute of a ``dies``-die campaign (on ``scheduler``, or a new LocalCluster)."""
    cfg = CampaignConfig(
        design="cantilever-1",
        dies=dies,
        steps=("sweep",),
        seed=1,
        tolerances=TOLERANCES,
        settings=SETTINGS,
    )
    done: list[float] = []
    t0 = time.perf_counter()
    outcome = run_campaign(
        cfg,
        out,
        workers=workers,
        scheduler=scheduler,
        on_die=lambda rec: done.append(time.perf_counter()),
    )
    wall = time.perf_counter() - t0
    span = done[-1] - done[0] if len(done) > 1 else 0.0
    return {
        "workers": workers,
        "dies": dies,
        "failed": len(outcome.failed),
        "wall_s": wall,
        "dies_per_min": dies / wall * 60,
        "steady_dies_per_min": (len(done) - 1) / span * 60 if span > 0 else float("nan"),
    }


def analyze_run_file(path: str) -> dict[str, Any]:
    """What ``labgyro analyze FILE`` computes: the procedure's registered re-analysis."""
    from labgyro.run import read_run
    from procedures import get_procedure

    rf = read_run(path)
    fn = get_procedure(rf.procedure).analyze
    if fn is None:
        raise ValueError(f"{path}: no analysis for {rf.procedure!r}")
    out: dict[str, Any] = fn(rf)
    return out


def batch_rate(files: list[str], workers: int) -> dict[str, float]:
    """Files per second of the per-file re-analysis over ``files``."""
    t0 = time.perf_counter()
    res = map_files(analyze_run_file, files, workers=workers)
    wall = time.perf_counter() - t0
    return {
        "files": len(files),
        "failed": sum(not r.ok for r in res),
        "wall_s": wall,
        "files_per_s": len(files) / wall,
    }


def _on_cluster(tmp: Path, workers: int) -> dict[str, Any]:
    """Start a LocalCluster of ``workers``; a campaign, then a batch, on it."""
    from distributed import LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        start_s = time.perf_counter() - t0
        camp = campaign_throughput(
            tmp / f"w{workers}", workers, scheduler=cluster.scheduler_address
        )
        files = expand_paths([str(tmp / f"w{workers}")])
        batch = batch_rate(files, workers) if workers == 1 else None
        if workers > 1:
            t1 = time.perf_counter()
            res = map_files(analyze_run_file, files, scheduler=cluster.scheduler_address)
            wall = time.perf_counter() - t1
            batch = {
                "files": len(files),
                "failed": sum(not r.ok for r in res),
                "wall_s": wall,
                "files_per_s": len(files) / wall,
            }
    return {"start_s": start_s, "campaign": camp, "batch": batch}


def campaign_rows() -> list[tuple[str, str, str, str, str]]:
    """(figure, value, anchor, ratio, notes) rows of the campaign section."""
    with tempfile.TemporaryDirectory() as tmp:
        one, two = _on_cluster(Path(tmp), 1), _on_cluster(Path(tmp), 2)
    c1, c2 = one["campaign"], two["campaign"]
    b1, b2 = one["batch"], two["batch"]
    return [
        (
            f"campaign throughput, {c1['dies']} cantilever-1 dies, one 21-point centred sweep each",
            f"2 workers: {c2['steady_dies_per_min']:.1f} dies/min steady, "
            f"{c2['dies_per_min']:.1f} over the call ({c2['wall_s']:.0f} s)",
            f"1 worker: {c1['steady_dies_per_min']:.1f} dies/min steady, "
            f"{c1['dies_per_min']:.1f} over the call ({c1['wall_s']:.0f} s)",
            f"{c2['steady_dies_per_min'] / c1['steady_dies_per_min']:.2f}",
            f"LocalCluster start {one['start_s']:.0f} s / {two['start_s']:.0f} s (not included); "
            f"steady = between the first and the last die; failed {c1['failed']}/{c2['failed']}",
        ),
        (
            f"batch re-analysis ({b1['files']} sweep run files, procedure's analyze per file)",
            f"2 workers (warm cluster): {b2['files_per_s']:.2f} files/s ({b2['wall_s']:.1f} s)",
            f"in process: {b1['files_per_s']:.2f} files/s ({b1['wall_s']:.1f} s)",
            f"{b2['files_per_s'] / b1['files_per_s']:.2f}",
            "map_files; a new LocalCluster adds its start (above) to a batch",
        ),
    ]


def add_rows(add: Callable[[Any], None], row: Callable[..., Any]) -> None:
    """Add the rows to a suite: ``add(row(section, figure, value, anchor, ratio, notes))``."""
    for r in campaign_rows():
        add(row("6. Campaigns", *r))


if __name__ == "__main__":
    for r in campaign_rows():
        print(" | ".join(r), flush=True)
