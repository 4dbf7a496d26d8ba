"""A demodulator subscription held over many polls: subscribe once, poll repeatedly.

:meth:`HF2LI.record <drivers.zurich.HF2LI.record>` subscribes, syncs, polls and
unsubscribes for every window it records: four server round trips (and the toolkit's node
look-ups) around each poll. A tracking loop that records in 0.1 s windows pays them ten
times a second. :class:`DemodSubscription` is the way the LabOne API is meant to stream:
``subscribe`` the sample nodes once, ``sync`` once (samples from before are dropped), then
``poll`` window after window, and ``unsubscribe`` at the end. Each :meth:`poll` returns the
samples of its window as :class:`~drivers.zurich.DemodStream` and makes the same input
overload check as a :meth:`record` (``status/flags/adcclip/<i>`` of the demodulators'
inputs, latched by the HF2, while :attr:`HF2LI.check_overload` is on).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from types import TracebackType
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from drivers.zurich._types import DemodStream

if TYPE_CHECKING:
    from drivers.zurich._hf2li import HF2LI

__all__ = ["DemodSubscription", "server_call", "streams_from_chunks"]

_log = logging.getLogger(__name__)


def server_call(call: Callable[[], None]) -> None:
    """``call()``, with the data server's RuntimeError restored where zhinst-toolkit turns it
    into a ``KeyError(path)`` (node ``subscribe``/``unsubscribe``)."""
    try:
        call()
    except KeyError as exc:
        if isinstance(exc.__cause__, RuntimeError):
            raise exc.__cause__ from None
        raise


def streams_from_chunks(
    chunks: dict[int, list[dict[str, np.ndarray]]], clockbase_hz: float
) -> dict[int, DemodStream]:
    """Polled sample chunks (``timestamp``, ``x``, ``y``, ``frequency``) joined into one
    :class:`DemodStream` per demodulator (empty arrays for one that sent nothing)."""
    out: dict[int, DemodStream] = {}
    for d, parts in chunks.items():
        if parts:
            ts = np.concatenate([p["timestamp"] for p in parts]).astype(float)
            out[d] = DemodStream(
                demod=d,
                time_s=ts / clockbase_hz,
                x_v=np.concatenate([p["x"] for p in parts]),
                y_v=np.concatenate([p["y"] for p in parts]),
                freq_hz=np.concatenate([p["frequency"] for p in parts]),
            )
        else:
            empty = np.zeros(0)
            out[d] = DemodStream(d, empty, empty, empty, empty)
    return out


class DemodSubscription:
    """The sample nodes of ``demods`` subscribed from :meth:`open` to :meth:`close`.

    Use it as a context manager (``with hf2.stream([0, 1]) as sub: sub.poll(0.1)``); it is
    opened on entry and closed on every exit. A failed :meth:`poll` closes it (quietly: the
    poll's error is the one reported), as a failed :meth:`HF2LI.record` unsubscribes.

    Streaming is not retried (a poll consumes the server's buffer); errors are
    :class:`~labgyro.core.InstrumentError` on ``demods/<d,...>/sample stream``.
    """

    def __init__(self, hf2: HF2LI, demods: Sequence[int]) -> None:
        if not demods:
            raise ValueError("a subscription needs at least one demodulator")
        self.hf2 = hf2
        self.demods = list(demods)
        self.what = f"demods/{','.join(str(d) for d in self.demods)}/sample stream"
        self._nodes: list[Any] = []
        #: each node's path as the poll's result keys it (``str(node)``): a toolkit node's
        #: ``str`` resolves its node info (a search of the node tree) at every call, twice
        #: per demodulator and poll in ``n in data`` / ``data[n]``
        self._keys: list[str] = []
        self._subscribed: list[Any] = []
        self._inputs: list[int] | None = None  # read on the first overload check

    @property
    def is_open(self) -> bool:
        """Whether the nodes are subscribed."""
        return bool(self._subscribed)

    def open(self) -> DemodSubscription:
        """Subscribe every sample node, then ``sync`` (older samples are dropped)."""
        if self.is_open:
            return self
        hf2 = self.hf2
        self._nodes = [hf2.device.demods[d].sample for d in self.demods]
        self._keys = [str(n) for n in self._nodes]
        try:
            with hf2._errors(self.what):
                for n in self._nodes:
                    server_call(n.subscribe)
                    self._subscribed.append(n)
                hf2.session.sync()
        except BaseException:
            self._unsubscribe(quiet=True)
            raise
        return self

    def poll(self, duration_s: float, *, poll_s: float | None = None) -> dict[int, DemodStream]:
        """The samples of the next ``duration_s`` of station-clock time (server polls of at
        most ``poll_s``, default the whole window), then the input overload check.

        Raises ``ValueError`` for a duration that is not > 0, ``RuntimeError`` when the
        subscription is not open, :class:`~labgyro.core.InstrumentError` when the link
        fails or an input the demodulators read clipped during the window.
        """
        if duration_s <= 0:
            raise ValueError(f"duration must be > 0, got {duration_s}")
        if not self.is_open:
            raise RuntimeError(f"{self.hf2.name}: {self.what} is not subscribed")
        hf2, step = self.hf2, duration_s if poll_s is None else poll_s
        chunks: dict[int, list[dict[str, np.ndarray]]] = {d: [] for d in self.demods}
        try:
            with hf2._errors(self.what):
                t_end = hf2.clock.now() + duration_s
                while hf2.clock.now() < t_end - 1e-12:
                    # a NodeDict: the server's flat result, keyed by the nodes' path strings
                    # (toolkit annotates it as keyed by Node, which it looks up by str())
                    data = cast(
                        "dict[str, Any]", hf2.session.poll(min(step, t_end - hf2.clock.now()))
                    )
                    for d, key in zip(self.demods, self._keys, strict=True):
                        sample = data.get(key)
                        if sample is not None:
                            chunks[d].append(sample)
            if hf2.check_overload:
                if self._inputs is None:
                    self._inputs = hf2._demod_inputs(self.demods)
                hf2._check_overload(self._inputs, f"while recording demodulator(s) {self.demods}")
        except BaseException:
            self._unsubscribe(quiet=True)
            raise
        return streams_from_chunks(chunks, hf2.clockbase_hz)

    def close(self) -> None:
        """Unsubscribe (an error is raised as :class:`~labgyro.core.InstrumentError`)."""
        self._unsubscribe(quiet=False)

    def _unsubscribe(self, *, quiet: bool) -> None:
        nodes, self._subscribed = self._subscribed, []
        if quiet:
            for n in nodes:
                try:
                    server_call(n.unsubscribe)
                except RuntimeError as exc:  # the link is likely down: report the first error
                    _log.debug("%s: unsubscribe %s failed: %s", self.hf2.name, n, exc)
            return
        with self.hf2._errors(f"{self.what} (unsubscribe)"):
            for n in nodes:
                server_call(n.unsubscribe)

    def __enter__(self) -> DemodSubscription:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._unsubscribe(quiet=exc_type is not None)
