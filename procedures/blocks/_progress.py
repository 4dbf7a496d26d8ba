"""Progress blocks: a silent default and a sub-range of a run's progress."""

from __future__ import annotations

from collections.abc import Callable

from procedures.blocks._recording import Progress

__all__ = [
    "progress_or_silent",
    "scaled_progress",
]


def _silent(frac: float, msg: str) -> None:
    del frac, msg


def progress_or_silent(progress: Progress | None) -> Progress:
    """``progress``, or a callback that ignores every report."""
    return _silent if progress is None else progress


def scaled_progress(
    report: Progress, offset: float, width: float, msg: str
) -> Callable[[float], None]:
    """A sweep's own 0..1 progress mapped into ``[offset, offset + width]`` of the run."""

    def cb(frac: float) -> None:
        report(offset + width * frac, msg)

    return cb
