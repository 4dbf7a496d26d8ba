"""Campaign throughput (dies per minute) against the LocalCluster's workers, and the batch
analysis rate (run files per second), on this machine.

The campaign is the e2e test's: cantilever-1 dies drawn from a small spread, one centred
21-point resonance sweep each (the cheapest step). For 1 and then 2 worker processes, in the
same run: a LocalCluster is started (its start is stated, not counted), every worker is
warmed by one throw-away die of its own (imports, compiled kernels: the first die of a cold
worker costs several seconds more) and this process by a one-die campaign (the client's and
the Parquet writer's imports), then the timed campaign runs. Two kinds of figure:

* **wall**: dies per minute over the :func:`labgyro.campaign.run_campaign` call; the ratio
  2 workers / 1 worker is the scaling, which a loaded machine hides (the load average is
  stated with each row);
* **CPU**: CPU seconds per die in the workers and in this process (the client, the
  LocalCluster's scheduler with its dashboard, and the table rewrites), read from
  ``time.process_time`` of each process before and after; fair on a loaded machine, and a
  2-worker CPU per die equal to the 1-worker one means no parallel overhead.

The batch figure re-analyses the campaign's run files with each procedure's registered
analysis through :func:`labgyro.campaign.map_files`, in this process and on the warm
2-worker cluster (files per second, wall and per CPU second).

``python -m benchmarks._campaign`` prints the rows; ``python -m benchmarks`` includes them.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from labgyro.campaign import CampaignConfig, expand_paths, map_files, run_campaign

__all__ = [
    "add_rows",
    "analyze_run_file",
    "batch_rate",
    "campaign_rows",
    "campaign_throughput",
    "warm_worker",
]

SETTINGS = {"sweep": {"points": 21, "center_hz": 40174.0, "span_linewidths": 14}}
TOLERANCES = {
    "tolerances": {"beam_width_m": 0.02e-6, "thickness_m": 0.005e-6, "gap_m": 0.02e-6},
    "clip_sigma": 3.0,
    "source": "benchmark",
}
#: Dies of the timed campaign (4 per worker with 2 workers).
DIES = 8


def _config(dies: int) -> CampaignConfig:
    return CampaignConfig(
        design="cantilever-1",
        dies=dies,
        steps=("sweep",),
        seed=1,
        tolerances=TOLERANCES,
        settings=SETTINGS,
    )


def warm_worker(base: str) -> float:
    """Run one throw-away die in this worker (its own folder); the CPU seconds it took."""
    from labgyro.campaign import run_die

    t0 = time.process_time()
    cfg = _config(1)
    task = cfg.task(0, Path(base) / f"warm-{os.getpid()}")
    run_die(dataclasses.replace(task, index=10_000))
    return time.process_time() - t0


def _cpu_s(client: Any) -> float:
    """CPU seconds used so far by every worker process of ``client``'s cluster."""
    return float(sum(client.run(time.process_time).values()))


def campaign_throughput(
    out: Path, workers: int, dies: int = DIES, scheduler: str | None = None
) -> dict[str, float]:
    """Dies per minute (wall) and CPU per die of a ``dies``-die campaign.

    On ``scheduler`` (the workers' CPU is read through it), or on a new LocalCluster.
    """
    client = None
    if scheduler:
        from distributed import Client

        client = Client(scheduler, timeout="20s")
    try:
        w0 = _cpu_s(client) if client is not None else float("nan")
        c0, t0 = time.process_time(), time.perf_counter()
        outcome = run_campaign(_config(dies), out, workers=workers, scheduler=scheduler)
        wall = time.perf_counter() - t0
        here = time.process_time() - c0
        worker_cpu = _cpu_s(client) - w0 if client is not None else float("nan")
    finally:
        if client is not None:
            client.close()
    return {
        "workers": workers,
        "dies": dies,
        "failed": len(outcome.failed),
        "wall_s": wall,
        "dies_per_min": dies / wall * 60,
        "worker_cpu_per_die_s": worker_cpu / dies,
        "die_cpu_s": sum(float(r.get("cpu_time_s", "nan")) for r in outcome.records) / dies,
        "client_cpu_per_die_s": here / dies,
        "dies_per_cpu_min": dies / (worker_cpu + here) * 60,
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


def batch_rate(files: list[str], scheduler: str | None = None) -> dict[str, float]:
    """Files per second (wall and per CPU second) of the re-analysis of ``files``.

    In this process without ``scheduler``; else on that cluster (its workers' CPU counted).
    """
    client = None
    if scheduler:
        from distributed import Client

        client = Client(scheduler, timeout="20s")
    try:
        w0 = _cpu_s(client) if client is not None else 0.0
        c0, t0 = time.process_time(), time.perf_counter()
        if scheduler:
            res = map_files(analyze_run_file, files, scheduler=scheduler)
        else:
            res = map_files(analyze_run_file, files, workers=1)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - c0 + (_cpu_s(client) - w0 if client is not None else 0.0)
    finally:
        if client is not None:
            client.close()
    return {
        "files": len(files),
        "failed": sum(not r.ok for r in res),
        "wall_s": wall,
        "files_per_s": len(files) / wall,
        "files_per_cpu_s": len(files) / cpu,
    }


def _on_cluster(tmp: Path, workers: int) -> dict[str, Any]:
    """Start a LocalCluster of ``workers``, warm them; a campaign, then a batch, on it."""
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        start_s = time.perf_counter() - t0
        with Client(cluster.scheduler_address) as c:
            warm = c.run(warm_worker, str(tmp / "warm"))
        # this process's side warm too (Dask's client, the Parquet writer's imports)
        run_campaign(
            _config(1), tmp / f"warm-client-{workers}", scheduler=cluster.scheduler_address
        )
        load = os.getloadavg()[0]
        camp = campaign_throughput(
            tmp / f"w{workers}", workers, scheduler=cluster.scheduler_address
        )
        files = expand_paths([str(tmp / f"w{workers}" / "dies")])
        batch = batch_rate(files, cluster.scheduler_address if workers > 1 else None)
        load = max(load, os.getloadavg()[0])
    return {
        "start_s": start_s,
        "warm_cpu_s": max(warm.values()),
        "campaign": camp,
        "batch": batch,
        "load": load,
    }


def campaign_rows() -> list[tuple[str, str, str, str, str]]:
    """(figure, value, anchor, ratio, notes) rows of the campaign section."""
    with tempfile.TemporaryDirectory() as tmp:
        one, two = _on_cluster(Path(tmp), 1), _on_cluster(Path(tmp), 2)
    c1, c2 = one["campaign"], two["campaign"]
    b1, b2 = one["batch"], two["batch"]
    cores, load = os.cpu_count(), max(one["load"], two["load"])
    busy = f"load average up to {load:.1f} on {cores} cores during the runs"
    return [
        (
            f"campaign throughput, {c1['dies']} cantilever-1 dies, one 21-point centred sweep "
            "each, warm workers (wall)",
            f"2 workers: {c2['dies_per_min']:.1f} dies/min ({c2['wall_s']:.1f} s)",
            f"1 worker: {c1['dies_per_min']:.1f} dies/min ({c1['wall_s']:.1f} s)",
            f"{c2['dies_per_min'] / c1['dies_per_min']:.2f}",
            f"{busy}; LocalCluster start {one['start_s']:.0f} s / {two['start_s']:.0f} s and "
            f"one warm-up die per worker ({one['warm_cpu_s']:.1f} s / {two['warm_cpu_s']:.1f} s "
            f"CPU, cold) not included; failed {c1['failed']}/{c2['failed']}",
        ),
        (
            f"campaign CPU per die ({c1['dies']} dies as above: workers + this process's "
            "client, scheduler with its bokeh dashboard, and table rewrites)",
            f"2 workers: {c2['worker_cpu_per_die_s']:.2f} + {c2['client_cpu_per_die_s']:.2f} s "
            f"= {c2['dies_per_cpu_min']:.1f} dies per CPU-minute",
            f"1 worker: {c1['worker_cpu_per_die_s']:.2f} + {c1['client_cpu_per_die_s']:.2f} s "
            f"= {c1['dies_per_cpu_min']:.1f} dies per CPU-minute",
            f"{c2['dies_per_cpu_min'] / c1['dies_per_cpu_min']:.2f}",
            "time.process_time of every process before and after the campaign; a ratio near 1: "
            f"no parallel overhead; of the workers' share, run_die itself (die.json cpu_time_s) "
            f"{c2['die_cpu_s']:.2f} s / {c1['die_cpu_s']:.2f} s; on a quiet {cores}-core "
            f"machine 2 workers could reach at most "
            f"{min(cores or 1, 2) * c2['dies_per_cpu_min']:.0f} dies/min wall",
        ),
        (
            f"batch re-analysis ({b1['files']} sweep run files, the procedure's analyze per file)",
            f"2 workers (warm cluster): {b2['files_per_s']:.2f} files/s ({b2['wall_s']:.1f} s), "
            f"{b2['files_per_cpu_s']:.2f} per CPU s",
            f"in process: {b1['files_per_s']:.2f} files/s ({b1['wall_s']:.1f} s), "
            f"{b1['files_per_cpu_s']:.2f} per CPU s",
            f"{b2['files_per_s'] / b1['files_per_s']:.2f}",
            f"{busy}; map_files; a new LocalCluster adds its start (above) to a batch; "
            f"failed {b1['failed']}/{b2['failed']}",
        ),
    ]


def add_rows(add: Callable[[Any], None], row: Callable[..., Any]) -> None:
    """Add the rows to a suite: ``add(row(section, figure, value, anchor, ratio, notes))``."""
    for r in campaign_rows():
        add(row("6. Campaigns", *r))


if __name__ == "__main__":
    for r in campaign_rows():
        print(" | ".join(r), flush=True)
