"""One die of a campaign: draw it, run the steps on its own simulated bench, record it.

:func:`run_die` is what a Dask worker runs. It is a pure function of its :class:`DieTask`
(the die is drawn from the campaign seed and its index; the bench seed is spawned from the
same), so a task Dask reruns after a worker died gives the same record. Every exception of
a step is caught and recorded: a failing die is a record with ``status = "failed"`` and its
reason, never a lost task. The record is written to ``die.json`` last (atomically), so a die
with a ``die.json`` is finished and ``--resume`` skips it when it completed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labgyro.core import dumps_strict

__all__ = ["RECORD_FILE", "DieTask", "check_steps", "read_record", "run_die"]

RECORD_FILE = "die.json"

#: Instrument a procedure needs -> the ``sim_backend.simulated_station`` option giving it.
_SIM_INSTRUMENTS = {"table": "table", "plate": "hotplate", "spectrum": "spectrum"}


@dataclass(frozen=True)
class DieTask:
    """Everything a worker needs for one die (plain data: it travels to the worker).

    Attributes
    ----------
    design : str
        Catalog design id.
    index : int
        Die index on the wafer (the spawn key of its seeds).
    campaign_seed : int
        The campaign's seed.
    tolerances : Mapping[str, Any]
        :meth:`sim_backend.ToleranceSpec.to_dict` of the campaign.
    steps : tuple of str
        Registered procedures to run, in order.
    settings : Mapping[str, Mapping[str, Any]]
        Per step, config fields that differ from the procedure's defaults.
    out_dir : str
        The campaign directory; the die writes into ``out_dir/dies/<die id>/``.
    """

    design: str
    index: int
    campaign_seed: int
    tolerances: Mapping[str, Any]
    steps: tuple[str, ...]
    settings: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    out_dir: str = "."
    q_state: str = "initial"


def check_steps(steps: tuple[str, ...], settings: Mapping[str, Mapping[str, Any]]) -> None:
    """Refuse unknown steps and settings before anything runs (ValueError naming them)."""
    from procedures import get_procedure, registered_procedures

    known = [s.name for s in registered_procedures()]
    if not steps:
        raise ValueError("no steps to run")
    for s in steps:
        if s not in known:
            raise ValueError(f"unknown step {s!r}; known: {', '.join(known)}")
    for s, values in settings.items():
        if s not in steps:
            raise ValueError(f"settings for {s!r}, which is not among the steps {list(steps)}")
        spec = get_procedure(s)
        names = {f.name for f in dataclasses.fields(spec.config)} - {"device", "devices"}
        bad = sorted(set(values) - names)
        if bad:
            raise ValueError(f"{s}: unknown settings {bad}; known: {', '.join(sorted(names))}")


def _plain(obj: Any) -> Any:
    """Results as JSON-ready plain data (non-finite floats become None)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int | float):
        return float(obj) if math.isfinite(float(obj)) else None
    try:
        return float(obj)
    except (TypeError, ValueError):
        return str(obj)


def _station_options(steps: tuple[str, ...]) -> dict[str, Any]:
    from procedures import get_procedure

    needed: set[str] = set().union(*(get_procedure(s).instruments for s in steps))
    return {opt: True for name, opt in _SIM_INSTRUMENTS.items() if name in needed}


def _run_steps(task: DieTask, die: Any, die_dir: Path, record: dict[str, Any]) -> None:
    """The steps on the die's own simulated bench; each step's record into ``record``."""
    from procedures import get_procedure
    from sim_backend import simulated_station

    station = simulated_station(
        [task.design],
        seed=die.bench_seed,
        q_state=task.q_state,
        die_params={task.design: die.params},
        **_station_options(task.steps),
    )
    try:
        for k, step in enumerate(task.steps):
            spec = get_procedure(step)
            path = die_dir / f"{k + 1:02d}-{step}.h5"
            rec: dict[str, Any] = {"step": step, "file": str(path.relative_to(task.out_dir))}
            lab0 = station.clock.now()
            try:
                settings = dict(task.settings.get(step, {}))
                if step == "rate-table" and "dual" not in settings:
                    settings["dual"] = station.wiring(task.design).sense_output is not None
                cfg = spec.config_for(task.design, **settings)
                outcome = spec.run(station, cfg, path, overwrite=True)
                rec["results"] = _plain(spec.plain_results(outcome, task.design))
                rec["status"] = "completed"
            except Exception as exc:  # recorded: the die fails, the campaign goes on
                rec["status"] = "failed"
                rec["reason"] = f"{type(exc).__name__}: {exc}"
            rec["lab_time_s"] = station.clock.now() - lab0
            record["steps"].append(rec)
    finally:
        station.close()


def run_die(task: DieTask) -> dict[str, Any]:
    """Draw die ``task.index``, run its steps, write and return its record.

    The record: ``id``, ``index``, ``design``, ``bench_seed``, ``parameters`` (drawn values
    and what the die model makes of them), ``steps`` (per step: file, status, results or
    reason), ``results`` (per completed step), ``status`` (``completed`` when every step
    completed, else ``failed`` with ``reason``), ``wall_time_s`` and ``cpu_time_s`` (CPU
    seconds of the worker process while the die ran: its steps, the simulated instruments'
    threads, the worker's own bookkeeping). Neither time goes into the campaign table.
    """
    from sim_backend import ToleranceSpec, draw_die, wafer_die_id

    t0, c0 = time.perf_counter(), time.process_time()
    die_dir = Path(task.out_dir) / "dies" / wafer_die_id(task.design, task.index)
    die_dir.mkdir(parents=True, exist_ok=True)
    record: dict[str, Any] = {
        "id": die_dir.name,
        "index": task.index,
        "design": task.design,
        "bench_seed": 0,
        "parameters": {},
        "steps": [],
    }
    try:
        tol = ToleranceSpec.from_mapping(dict(task.tolerances), source="campaign")
        die = draw_die(
            task.design,
            task.index,
            campaign_seed=task.campaign_seed,
            tolerances=tol,
            q_state=task.q_state,
        )
        record["bench_seed"] = die.bench_seed
        record["parameters"] = _plain(die.parameters)
        _run_steps(task, die, die_dir, record)
    except Exception as exc:  # the die could not be drawn or its bench not built
        record["steps"].append(
            {"step": "die", "status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
        )
    failed = [s for s in record["steps"] if s["status"] != "completed"]
    record["status"] = "failed" if failed else "completed"
    if failed:
        record["reason"] = "; ".join(f"{s['step']}: {s.get('reason', '')}" for s in failed)
    record["results"] = {s["step"]: s["results"] for s in record["steps"] if "results" in s}
    record["wall_time_s"] = time.perf_counter() - t0
    record["cpu_time_s"] = time.process_time() - c0
    tmp = die_dir / f".{RECORD_FILE}.{os.getpid()}"
    tmp.write_text(dumps_strict(record), encoding="utf-8")
    os.replace(tmp, die_dir / RECORD_FILE)
    return record


def read_record(die_dir: Path) -> dict[str, Any] | None:
    """A die's record, or None when it has none (not run, or killed before the end)."""
    path = die_dir / RECORD_FILE
    if not path.is_file():
        return None
    try:
        rec: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return rec
