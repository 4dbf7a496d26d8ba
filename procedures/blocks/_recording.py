"""Recording blocks: open a procedure's run file, plain results, the progress callback type."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from labgyro import __version__
from labgyro.run import Result, Run, results_json
from labgyro.station import Station

__all__ = [
    "Progress",
    "open_run",
    "plain_results",
]


Progress = Callable[[float, str], None]


def plain_results(results: dict[str, Result]) -> dict[str, object]:
    """Results as a JSON-able dict: ``name`` and ``<stem>_err<unit>`` for errors (the one
    conversion, :func:`labgyro.run.results_json`)."""
    return results_json(results)


def open_run(
    station: Station,
    procedure: str,
    device_id: str,
    settings: dict[str, object],
    out_path: str | Path,
    overwrite: bool,
    append: bool = False,
) -> Run:
    """The :class:`~labgyro.run.Run` of a resonance procedure: sample = the catalog entry,
    the station's run subscribers attached; ``append`` resumes ``out_path`` in place."""
    spec = station.device_spec(device_id)
    run = Run(
        out_path,
        procedure=procedure,
        station=station,
        clock=station.clock,
        sample={"name": spec.id, **spec.summary()},
        settings=settings,
        program_version=__version__,
        overwrite=overwrite and not append,
        append=append,
    )
    for subscriber in station.run_subscribers:
        run.subscribe(subscriber)
    return run
