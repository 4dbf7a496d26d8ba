"""Run events: what a :class:`~labgyro.run.Run` tells its subscribers.

A subscriber (:data:`RunSubscriber`) is a callable taking one :class:`RunEvent`. It is
attached with :meth:`~labgyro.run.Run.subscribe` and receives, in order:

* ``"open"`` once the run's metadata are written (at subscription if the run is already
  open);
* ``"append"`` after each :meth:`~labgyro.run.DataStream.append` that wrote rows (``name`` is
  the data group, ``data`` the appended columns as 1-D arrays);
* ``"results"`` after each :meth:`~labgyro.run.Run.write_results` (``data``: name ->
  :class:`~labgyro.run.Result`);
* ``"close"`` once, however the run ends, after the station was made safe and while the file
  is still open (a subscriber may still :meth:`~labgyro.run.Run.write_table`); ``status`` is
  the run's final status.

A subscriber that raises an :class:`Exception` is logged and detached: it never breaks the
run.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:
    from labgyro.run._run import Run

__all__ = ["EventKind", "RunEvent", "RunSubscriber", "Subscribers"]

_log = logging.getLogger(__name__)

EventKind = Literal["open", "append", "results", "close"]


@dataclass(frozen=True)
class RunEvent:
    """One event of a run, delivered to its subscribers.

    Attributes
    ----------
    kind : {"open", "append", "results", "close"}
        What happened.
    run : Run
        The run.
    name : str or None
        The data group appended to (``"append"`` only).
    data : Mapping
        The appended columns (``"append"``) or the results written (``"results"``).
    status : str or None
        The run's final status (``"close"`` only).
    """

    kind: EventKind
    run: Run
    name: str | None = None
    data: Mapping[str, Any] = field(default_factory=dict)
    status: str | None = None


#: A run subscriber: called with every :class:`RunEvent` of the runs it is attached to.
RunSubscriber = Callable[[RunEvent], None]


class Subscribers:
    """The subscribers of one run; delivers events and detaches those that raise."""

    def __init__(self) -> None:
        self._fns: list[RunSubscriber] = []

    def __len__(self) -> int:
        return len(self._fns)

    def add(self, fn: RunSubscriber) -> None:
        """Attach ``fn`` (TypeError unless callable)."""
        if not callable(fn):
            raise TypeError(f"a run subscriber must be callable, got {fn!r}")
        self._fns.append(fn)

    def deliver(self, event: RunEvent, only: RunSubscriber | None = None) -> None:
        """Call every subscriber (or just ``only``) with ``event``; detach those that raise."""
        for fn in [only] if only is not None else list(self._fns):
            try:
                fn(event)
            except Exception:
                _log.error(
                    "run %s: subscriber %r raised on the %r event; detached",
                    event.run.path,
                    fn,
                    event.kind,
                    exc_info=True,
                )
                if fn in self._fns:
                    self._fns.remove(fn)
