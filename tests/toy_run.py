"""A run of a toy procedure on an empty station, for the writer's and the tables' tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from labgyro.core import SimClock
from labgyro.run import Run


class ToyStation:
    """A station with nothing to snapshot and nothing to make safe."""

    def snapshot(self) -> dict[str, Any]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        return {}


def toy_run(path: Path) -> Run:
    """A ``toy`` run to ``path`` on :class:`ToyStation`, its clock at a fixed epoch."""
    return Run(
        path,
        procedure="toy",
        station=ToyStation(),
        clock=SimClock(start_epoch=1_700_000_000.0),
        sample={"name": "G7"},
        settings={},
        program_version="0.1.0",
    )
