"""Campaign throughput (dies per minute) against the LocalCluster's workers, and the batch
analysis rate (run files per second), on this machine.

The campaign is the e2e test's: cantilever-1 dies drawn from a small spread, one centred
31-point resonance sweep each (the cheapest step). Two rates per worker count: over the whole
call (cluster start included) and steady (between the first and the last finished die).
The batch figure re-analyses the run files of those campaigns with ``labgyro analyze``'s
per-file function through :func:`labgyro.campaign.map_files`, in this process (1) and on a
LocalCluster of 2 workers (cluster start included).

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

SETTINGS = {"sweep": {"points": 31, "center_hz": 40174.0, "span_linewidths": 14}}
TOLERANCES = {
    "tolerances": {"beam_width_m": 0.02e-6, "thickness_m": 0.005e-6, "gap_m": 0.02e-6},
    "clip_sigma": 3.0,
    "source": "benchmark",
}


def campaign_throughput(out: Path, workers: int, dies: int = 4) -> dict[str, float]:
    """Dies per minute of a ``dies``-die campaign on a LocalCluster of ``workers``."""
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
        cfg, out, workers=workers, on_die=lambda rec: done.append(time.perf_counter())
    )
    wall = time.perf_counter() - t0
    steady = (
        (len(done) - 1) / (done[-1] - done[0]) * 60
        if len(done) > 1 and done[-1] > done[0]
        else float("nan")
    )
    return {
        "workers": workers,
        "dies": dies,
        "failed": len(outcome.failed),
        "wall_s": wall,
        "dies_per_min": dies / wall * 60,
        "steady_dies_per_min": steady,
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


def campaign_rows() -> list[tuple[str, str, str, str, str]]:
    """(figure, value, anchor, ratio, notes) rows of the campaign section."""
    rows: list[tuple[str, str, str, str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        figs: dict[int, dict[str, Any]] = {}
        for w in (1, 2):
            figs[w] = campaign_throughput(Path(tmp) / f"w{w}", w)
        one, two = figs[1], figs[2]
        rows.append(
            (
                "campaign throughput, 4 cantilever-1 dies, one 31-point centred sweep each",
                f"2 workers: {two['dies_per_min']:.2f} dies/min ({two['wall_s']:.0f} s), steady "
                f"{two['steady_dies_per_min']:.2f}",
                f"1 worker: {one['dies_per_min']:.2f} dies/min ({one['wall_s']:.0f} s), steady "
                f"{one['steady_dies_per_min']:.2f}",
                f"{two['dies_per_min'] / one['dies_per_min']:.2f}",
                f"LocalCluster start included; failed dies {one['failed']}/{two['failed']}",
            )
        )
        files = expand_paths([tmp])
        seq, par = batch_rate(files, 1), batch_rate(files, 2)
        rows.append(
            (
                f"batch re-analysis ({len(files)} sweep run files)",
                f"2 workers: {par['files_per_s']:.2f} files/s ({par['wall_s']:.1f} s)",
                f"in process: {seq['files_per_s']:.2f} files/s ({seq['wall_s']:.1f} s)",
                f"{par['files_per_s'] / seq['files_per_s']:.2f}",
                "LocalCluster start included: worth it from tens of files on",
            )
        )
    return rows


def add_rows(add: Callable[[Any], None], row: Callable[..., Any]) -> None:
    """Add the rows to a suite: ``add(row(section, figure, value, anchor, ratio, notes))``."""
    for r in campaign_rows():
        add(row("6. Campaigns", *r))


if __name__ == "__main__":
    for r in campaign_rows():
        print(" | ".join(r), flush=True)
