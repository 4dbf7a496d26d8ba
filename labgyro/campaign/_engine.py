"""A campaign: every die of a virtual wafer as one task on Dask distributed.

The scheduler, the transport and the reruns are Dask's: with no address a
:class:`distributed.LocalCluster` of single-threaded worker processes is started (nothing to
set up), with ``scheduler="tcp://HOST:8786"`` the tasks go to that cluster. A worker that
dies loses only the task it was running; the scheduler reruns it elsewhere (Dask's
``distributed.scheduler.allowed-failures``, default 3, bounds the reruns of one task). A die
that fails is a record, not an exception (:func:`labgyro.campaign.run_die`).

Files: ``campaign.json`` (the campaign's definition, written first: ``--resume`` reads it),
``dies/<die id>/`` (the die's run files and ``die.json``), ``campaign.parquet`` (the table,
rewritten as dies finish) and ``campaign.html`` (the report, at the end).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labgyro.campaign._die import DieTask, check_steps, read_record, run_die
from labgyro.campaign._table import write_table
from labgyro.core import dumps_strict

__all__ = [
    "CAMPAIGN_FILE",
    "CampaignConfig",
    "CampaignOutcome",
    "ProgressLine",
    "load_campaign",
    "run_campaign",
]

CAMPAIGN_FILE = "campaign.json"


@dataclass(frozen=True)
class CampaignConfig:
    """The definition of a campaign (what ``campaign.json`` holds).

    Attributes
    ----------
    design : str
        Catalog design id.
    dies : int
        Number of dies on the virtual wafer (1 ... 100 000).
    steps : tuple of str
        Registered procedures run on every die, in order.
    seed : int
        Campaign seed; die ``i`` draws from ``SeedSequence(seed, spawn_key=(i,))``.
    tolerances : Mapping[str, Any]
        The validated tolerance spec (:meth:`sim_backend.ToleranceSpec.to_dict`).
    settings : Mapping[str, Mapping[str, Any]]
        Per step, config fields differing from the procedure's defaults.
    """

    design: str
    dies: int
    steps: tuple[str, ...]
    seed: int = 0
    tolerances: Mapping[str, Any] = field(default_factory=dict)
    settings: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    q_state: str = "initial"

    def __post_init__(self) -> None:
        if not (isinstance(self.dies, int) and 1 <= self.dies <= 100_000):
            raise ValueError(f"--dies must be an integer in [1, 100000], got {self.dies!r}")
        if not (isinstance(self.seed, int) and 0 <= self.seed < 2**63):
            raise ValueError(f"--seed must be a non-negative integer, got {self.seed!r}")
        check_steps(self.steps, self.settings)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``campaign.json``)."""
        return {
            "design": self.design,
            "dies": self.dies,
            "steps": list(self.steps),
            "seed": self.seed,
            "tolerances": dict(self.tolerances),
            "settings": {k: dict(v) for k, v in self.settings.items()},
            "q_state": self.q_state,
        }

    def task(self, index: int, out_dir: Path) -> DieTask:
        """The task of die ``index``."""
        return DieTask(
            design=self.design,
            index=index,
            campaign_seed=self.seed,
            tolerances=dict(self.tolerances),
            steps=tuple(self.steps),
            settings={k: dict(v) for k, v in self.settings.items()},
            out_dir=str(out_dir),
            q_state=self.q_state,
        )


def load_campaign(out_dir: str | Path) -> CampaignConfig:
    """The campaign of a directory (its ``campaign.json``), for ``--resume``."""
    path = Path(out_dir) / CAMPAIGN_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: not a campaign directory (no {CAMPAIGN_FILE})") from None
    except ValueError as exc:
        raise ValueError(f"{path}: unreadable ({exc})") from None
    return CampaignConfig(
        design=data["design"],
        dies=int(data["dies"]),
        steps=tuple(data["steps"]),
        seed=int(data["seed"]),
        tolerances=data["tolerances"],
        settings=data.get("settings", {}),
        q_state=data.get("q_state", "initial"),
    )


@dataclass
class CampaignOutcome:
    """Records of every die (sorted by index) and where the table and the report are."""

    directory: Path
    records: list[dict[str, Any]]
    table: Path
    skipped: int = 0
    dashboard: str | None = None
    wall_time_s: float = 0.0

    @property
    def failed(self) -> list[str]:
        """Ids of the dies that did not complete."""
        return [r["id"] for r in self.records if r["status"] != "completed"]


class ProgressLine:
    """Dies done / failed and the ETA, one line on stderr per finished die.

    The ETA is the dies left over the rate of this call: the first finished die's pace
    (cluster start and the workers' imports included) until a second die finishes, then
    the pace since the first one (the steady rate, every worker warm). Dies completed
    before a ``--resume`` count as done (:meth:`resume`) but not in the rate.

    Parameters
    ----------
    total : int
        Dies of the campaign.
    quiet : bool
        Count without printing.
    stream : file, optional
        Where the lines go (default ``sys.stderr``).
    clock : callable, optional
        Seconds, monotonic (default :func:`time.perf_counter`).
    """

    def __init__(
        self,
        total: int,
        *,
        quiet: bool = False,
        stream: Any = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.total, self.quiet = total, quiet
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.done = self.failed = self.ran = 0
        self.t0 = clock()
        self._first_s: float | None = None

    def _print(self, text: str) -> None:
        if not self.quiet:
            print(f"campaign: {text}", file=self.stream, flush=True)

    def resume(self, completed: int) -> None:
        """Count the ``completed`` dies a resumed campaign skips (done before this call)."""
        self.done += completed
        if completed:
            self._print(
                f"{completed}/{self.total} dies already completed, {self.total - completed} to run"
            )

    def eta_s(self) -> float | None:
        """Seconds until the last die, from this call's rate (None before a die finished)."""
        left = self.total - self.done
        if left <= 0:
            return 0.0
        now = self.clock()
        if self.ran >= 2 and self._first_s is not None and now > self._first_s:
            return left * (now - self._first_s) / (self.ran - 1)
        if self.ran == 1:
            return left * (now - self.t0)
        return None

    def __call__(self, record: Mapping[str, Any]) -> None:
        """Count one finished die and print the line."""
        self.done += 1
        self.ran += 1
        self.failed += record.get("status") != "completed"
        if self._first_s is None:
            self._first_s = self.clock()
        eta = self.eta_s()
        when = "finished" if self.done >= self.total else f"ETA {eta:.0f} s"
        self._print(
            f"{self.done}/{self.total} dies done, {self.failed} failed, "
            f"{self.clock() - self.t0:.0f} s elapsed, {when} "
            f"({record.get('id')}: {record.get('status')})"
        )


def _lost_record(cfg: CampaignConfig, index: int, exc: BaseException) -> dict[str, Any]:
    """The record of a die whose task Dask gave up on (no ``die.json``: resume reruns it)."""
    from sim_backend import ToleranceSpec, draw_die

    die = draw_die(
        cfg.design,
        index,
        campaign_seed=cfg.seed,
        tolerances=ToleranceSpec.from_mapping(dict(cfg.tolerances)),
        q_state=cfg.q_state,
    )
    reason = f"task lost: {type(exc).__name__}: {exc}"
    return {
        "id": die.die_id,
        "index": index,
        "design": cfg.design,
        "bench_seed": die.bench_seed,
        "parameters": dict(die.parameters),
        "steps": [{"step": "task", "status": "failed", "reason": reason}],
        "status": "failed",
        "reason": reason,
        "results": {},
    }


def _collect(
    client: Any,
    cfg: CampaignConfig,
    todo: list[DieTask],
    records: dict[int, dict[str, Any]],
    table: Path,
    on_die: Callable[[Mapping[str, Any]], None] | None,
) -> None:
    """Submit one task per die; as each finishes, its record into ``records`` and the table."""
    from dask.base import tokenize
    from distributed import as_completed

    # the key names the die and hashes its whole task (two campaigns never share one)
    futures = [client.submit(run_die, t, key=f"die-{t.index:04d}-{tokenize(t)}") for t in todo]
    index = {f.key: t.index for f, t in zip(futures, todo, strict=True)}
    for fut in as_completed(futures):
        try:
            rec = fut.result()
        except Exception as exc:  # e.g. KilledWorker: the task killed its workers
            rec = _lost_record(cfg, index[fut.key], exc)
        records[int(rec["index"])] = rec
        if on_die is not None:  # the progress first: the table's rewrite takes a while
            on_die(rec)
        write_table(sorted(records.values(), key=lambda r: r["index"]), table)


def _client(scheduler: str | None, workers: int | None, n_tasks: int) -> Any:
    """A Dask client on ``scheduler`` or on a new LocalCluster of worker processes (the
    process's default client while it lives: the campaign's futures are waited on through
    it, ``as_completed`` included)."""
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="20s")
    n = workers or min(os.cpu_count() or 1, max(n_tasks, 1))
    cluster = LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    return Client(cluster)


def _dashboard_link(client: Any, timeout_s: float = 15.0) -> str | None:
    """The address of the Dask dashboard of ``client``'s scheduler, if it answers there.

    A scheduler started without the dashboard, or without bokeh installed, still lists an
    HTTP service but answers 404 on ``/status``: that is no dashboard to print. The first
    request renders bokeh's page, which took over 3 s on a loaded 2-core machine: the wait is
    15 s (a 404 or a refusal answers at once, so only a slow dashboard waits).
    """
    import urllib.request

    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None
    link = str(client.dashboard_link)
    try:
        with urllib.request.urlopen(link, timeout=timeout_s) as reply:
            return link if reply.status == 200 else None
    except (OSError, ValueError):  # HTTPError 404, refused, timed out, a bad address
        return None


def _close(client: Any, scheduler: str | None) -> None:
    cluster = None if scheduler else client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


def run_campaign(
    cfg: CampaignConfig,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    on_die: Callable[[Mapping[str, Any]], None] | None = None,
    on_dashboard: Callable[[str | None], None] | None = None,
    on_resume: Callable[[int], None] | None = None,
) -> CampaignOutcome:
    """Run every die of ``cfg`` as a Dask task; write the table as dies finish.

    Parameters
    ----------
    cfg : CampaignConfig
    out_dir : path
        The campaign directory (created; with ``resume`` an existing one).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler; default a new LocalCluster.
    workers : int, optional
        Worker processes of the LocalCluster (default: the CPU count, at most the dies).
    resume : bool
        Skip the dies whose ``die.json`` says completed (failed dies are run again).
    on_die, on_dashboard : callable, optional
        Called with each finished die's record, and once with the dashboard address (None:
        no dashboard answers, see :func:`_dashboard_link`).
    on_resume : callable, optional
        Called once, before any task, with the number of dies skipped as completed.
    """
    from sim_backend import wafer_die_id

    t0 = time.perf_counter()
    out = Path(out_dir).resolve()
    (out / "dies").mkdir(parents=True, exist_ok=True)
    (out / CAMPAIGN_FILE).write_text(dumps_strict(cfg.to_dict()), encoding="utf-8")
    records: dict[int, dict[str, Any]] = {}
    todo = []
    for i in range(cfg.dies):
        task = cfg.task(i, out)
        rec = read_record(out / "dies" / wafer_die_id(cfg.design, i)) if resume else None
        if rec is not None and rec.get("status") == "completed":
            records[i] = rec
        else:
            todo.append(task)
    table = out / "campaign.parquet"
    if on_resume is not None:
        on_resume(len(records))
    dashboard = None
    if todo:
        client = _client(scheduler, workers, len(todo))
        try:
            dashboard = _dashboard_link(client)
            if on_dashboard is not None:
                on_dashboard(dashboard)
            _collect(client, cfg, todo, records, table, on_die)
        finally:
            _close(client, scheduler)
    ordered = [records[i] for i in sorted(records)]
    write_table(ordered, table)
    return CampaignOutcome(
        directory=out,
        records=ordered,
        table=table,
        skipped=cfg.dies - len(todo),
        dashboard=dashboard,
        wall_time_s=time.perf_counter() - t0,
    )
