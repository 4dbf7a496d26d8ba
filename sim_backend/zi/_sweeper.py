"""The sweeper module of the simulated HF2 data server (``ziDAQServer.sweep()``).

It follows the clock lazily: every call processes the sweep points whose time has come. Each
point writes the grid node, waits the settling time — the longest of ``settling/time``,
``settling/tc`` time constants and the time an ``order``-th order filter needs to settle to
``settling/inaccuracy`` — then averages demodulator samples over the longest of
``averaging/sample`` samples, ``averaging/tc`` time constants and ``averaging/time``.
"""

from __future__ import annotations

import functools
import json
import math
import operator
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.special import gammainccinv

from sim_backend._stepping import point_stats
from sim_backend.zi._demod import SampleBuffer, enbw_hz, tc_for_enbw_s
from sim_backend.zi._modsave import SAVE_ENUMS, SAVE_NODES, save_results
from sim_backend.zi._sweepbatch import run_batch

if TYPE_CHECKING:
    from sim_backend.zi._server import SimHF2Connection

__all__ = ["SimSweeperModule", "settling_tcs"]

#: The sample fields a sweep point's record is made of (its buffers keep only these).
SWEEP_FIELDS = ("timestamp", "x", "y", "frequency")
# a loop's record: one row per point (:meth:`SimSweeperModule._record_point`), these columns
RECORD_FIELDS = (
    "grid",
    "frequency",
    "x",
    "y",
    "r",
    "phase",
    "xstddev",
    "ystddev",
    "rstddev",
    "phasestddev",
    "frequencystddev",
    "count",
    "settling",
    "tc",
    "bandwidth",
    "timestamp",
)

_NODES: dict[str, tuple[str, Any, str]] = {
    # path: (type, default, unit)
    "/device": ("String", "", "None"),
    "/gridnode": ("String", "oscs/0/freq", "None"),
    "/start": ("Double", 1e3, "None"),
    "/stop": ("Double", 1e6, "None"),
    "/samplecount": ("Integer", 100, "None"),
    "/endless": ("Integer", 0, "None"),
    "/loopcount": ("Integer", 1, "None"),
    "/xmapping": ("Integer", 0, "None"),
    "/scan": ("Integer", 0, "None"),
    "/bandwidthcontrol": ("Integer", 0, "None"),
    "/bandwidth": ("Double", 1000.0, "Hz"),
    "/maxbandwidth": ("Double", 1.25e6, "Hz"),
    "/bandwidthoverlap": ("Integer", 0, "None"),
    "/order": ("Integer", 4, "None"),
    "/omegasuppression": ("Double", 40.0, "dB"),
    "/phaseunwrap": ("Integer", 0, "None"),
    "/sincfilter": ("Integer", 0, "None"),
    "/historylength": ("Integer", 100, "None"),
    "/clearhistory": ("Integer", 0, "None"),
    "/settling/inaccuracy": ("Double", 1e-4, "None"),
    "/settling/time": ("Double", 0.0, "s"),
    "/settling/tc": ("Double", 0.0, "None"),
    "/averaging/sample": ("Integer", 1, "None"),
    "/averaging/tc": ("Double", 0.0, "None"),
    "/averaging/time": ("Double", 0.0, "s"),
    "/awgcontrol": ("Integer", 0, "None"),
    **SAVE_NODES,
}


#: The module's nodes a point's timing reads (:meth:`SimSweeperModule._timing`).
_TIMING_NODES = operator.itemgetter(
    "/bandwidthcontrol", "/order", "/bandwidth", "/settling/time", "/settling/tc",
    "/settling/inaccuracy", "/averaging/sample", "/averaging/tc", "/averaging/time",
    "/maxbandwidth", "/omegasuppression", "/bandwidthoverlap",
)  # fmt: skip


@functools.lru_cache(maxsize=64)
def settling_tcs(order: int, inaccuracy: float) -> float:
    """Time constants after which an ``order``-th order RC cascade's step error is ``inaccuracy``.

    The step response error of n cascaded RC stages is the regularized upper incomplete gamma
    function Q(n, t/tc), so t/tc = Q⁻¹(n, inaccuracy). Cached: the sweeper asks at every point.
    """
    return float(gammainccinv(int(order), float(inaccuracy)))


class SimSweeperModule:
    """Duck-typed ``zhinst.core.SweeperModule`` over the simulated HF2LI."""

    def __init__(self, server: SimHF2Connection) -> None:
        self._server = server
        self._values: dict[str, Any] = {k: v[1] for k, v in _NODES.items()}
        self._subs: list[str] = []
        self._running = False
        self._records: dict[str, list[dict[str, Any]]] = {}
        self._plan: list[float] = []
        self._loops_done = 0
        self._point = 0
        self._t_next = 0.0
        self._current: dict[str, list[tuple[Any, ...]]] = {}
        self._id = f"sweeper{id(self)}"
        #: the point under way: (grid value, settle, tc, order, n_avg, t_start, t_end)
        self._pending: tuple[float, float, float, int, int, float, float] | None = None
        #: a fault of the points met in another call's advance, raised at the next own call
        self._error: Exception | None = None
        #: the first point a batch may start at, and the back-off after one that did none
        #: (:func:`sim_backend.zi._sweepbatch.run_batch`)
        self._batch_from = 0
        self._batch_backoff = 1
        self._gridnode = ""
        #: the batch's die and demodulator constants (sim_backend.zi._sweepbatch)
        self._batch_consts: dict[str, tuple[Any, Any, tuple[Any, ...]]] = {}
        #: :meth:`_sub_demods`' and :meth:`_timing`'s last (key, value)
        self._sub_cache: tuple[tuple[str, ...], list[int], tuple[str, str, str]] | None = None
        self._timing_cache: (
            tuple[tuple[Any, ...], tuple[int, float, float, int, float, int]] | None
        ) = None

    # ---------------------------------------------------------------- node API
    def listNodesJSON(self, path: str = "*", *args: Any, **kwargs: Any) -> str:
        """Module nodes in the JSON shape zhinst-toolkit parses."""
        out = {
            p: {
                "Node": p.upper(),
                "Description": f"Sweeper module node {p}",
                "Properties": "Read, Write",
                "Type": t,
                "Unit": u,
            }
            for p, (t, _, u) in _NODES.items()
        }
        return json.dumps(out)

    def listNodes(self, path: str = "*", *args: Any, **kwargs: Any) -> list[str]:
        """Module node paths."""
        return list(_NODES)

    def _key(self, path: str) -> str:
        key = "/" + path.strip("/").lower()
        key = key.removeprefix("/sweep")
        if key not in _NODES:
            raise RuntimeError(f"ZIAPINotFoundException: sweeper has no node {path}")
        return key

    def set(self, path: Any, value: Any = None) -> None:
        """Set one node, or a list of (path, value) pairs."""
        if isinstance(path, list | tuple) and value is None:
            for p, v in path:
                self.set(p, v)
            return
        key = self._key(str(path))
        typ = _NODES[key][0]
        if typ == "Integer" and isinstance(value, str):
            enum = SAVE_ENUMS.get(key, {})
            if value.lower() not in enum:
                raise RuntimeError(f"ZIAPIException: sweep{key}: no value {value!r}")
            self._values[key] = enum[value.lower()]
        elif typ == "Integer":
            self._values[key] = int(value)
        elif typ == "Double":
            self._values[key] = float(value)
        else:
            self._values[key] = str(value)
        if key == "/save/save" and int(self._values[key]) == 1:
            save_results(self._values, self._flat_results(), "sweep")
            self._values[key] = 0

    def _flat_results(self) -> dict[str, Any]:
        self._update()
        return {p: [[r] for r in recs] for p, recs in self._records.items()}

    def get(self, path: str, flat: bool = False, **kwargs: Any) -> dict[str, Any]:
        """Value(s) in the ``{path: {"timestamp": [...], "value": [...]}}`` shape."""
        key = self._key(path)
        out = {key: {"timestamp": np.array([0], dtype=np.uint64), "value": [self._values[key]]}}
        return out

    def getInt(self, path: str) -> int:
        """Integer value."""
        return int(self._values[self._key(path)])

    def getDouble(self, path: str) -> float:
        """Float value."""
        return float(self._values[self._key(path)])

    def getString(self, path: str) -> str:
        """String value."""
        return str(self._values[self._key(path)])

    def subscribe(self, path: str) -> None:
        """Record this streaming node (a demodulator sample) during the sweep."""
        p = path.lower()
        rel = self._server.relative(p)
        if not (rel.startswith("demods/") and rel.endswith("/sample")):
            raise RuntimeError(f"sweeper: cannot subscribe {path} (demodulator samples only)")
        if p not in self._subs:
            self._subs.append(p)

    def unsubscribe(self, path: str) -> None:
        """Stop recording a node."""
        p = path.lower()
        if p in self._subs:
            self._subs.remove(p)

    # ---------------------------------------------------------------- execution
    def _grid(self) -> list[float]:
        v = self._values
        n = int(v["/samplecount"])
        if n < 1:
            raise RuntimeError("sweeper: samplecount must be >= 1")
        lo, hi = float(v["/start"]), float(v["/stop"])
        if int(v["/xmapping"]) == 1:
            if lo <= 0 or hi <= 0:
                raise RuntimeError("sweeper: logarithmic sweep needs start and stop > 0")
            grid = list(np.geomspace(lo, hi, n))
        else:
            grid = list(np.linspace(lo, hi, n))
        scan = int(v["/scan"])
        if scan == 1:  # binary: coarse to fine
            order = _binary_order(n)
            grid = [grid[i] for i in order]
        elif scan == 2:
            grid = grid + grid[::-1]
        elif scan == 3:
            grid = grid[::-1]
        return grid

    def execute(self) -> None:
        """Start the sweep now (on the bench clock)."""
        hf2 = self._server.hf2
        if not self._subs:
            raise RuntimeError("sweeper: no demodulator subscribed")
        gridnode = self._server.relative(str(self._values["/gridnode"]))
        hf2.nodes.spec(gridnode)
        self._gridnode = gridnode
        self._plan = self._grid()
        self._records = {p: [] for p in self._subs}
        self._loops_done = 0
        self._point = 0
        self._pending = None
        self._batch_from = 0
        self._batch_backoff = 1
        self._new_loop()
        hf2.advance()
        self._t_next = hf2.clock.now()
        for p in self._subs:
            d = int(self._server.relative(p).split("/")[1])
            hf2.demods[d].listeners[self._id] = SampleBuffer(fields=SWEEP_FIELDS)
        self._running = True
        self._error = None
        if self._hook not in hf2.advance_hooks:
            hf2.advance_hooks.append(self._hook)

    def _new_loop(self) -> None:
        self._current = {p: [] for p in self._subs}

    def _update(self) -> None:
        """Process every sweep point whose end lies at or before ``clock.now()``; a fault
        the points met (also while another call moved the instrument on) is raised here,
        in the sweeper's own call."""
        if self._running:
            hf2 = self._server.hf2
            hf2.run_advance_hooks(hf2.clock.now())
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def _hook(self, t1: float) -> None:
        """The advance hook: :meth:`_step`, its fault kept for the sweeper's own next call.
        A hook runs inside whichever client call advances the HF2 — a node write of a
        run's safe state among them — and the real sweeper's fault never fails another
        client's call: it is the sweeper module's to report (a safe state's ``sigouts/0/on``
        = 0 once failed with "sweeper: no samples" when a SIGTERM stopped a run mid-sweep)."""
        try:
            self._step(t1)
        except Exception as exc:  # any fault of the points: the sweeper's to report
            if self._error is None:
                self._error = exc

    def _step(self, t1: float) -> None:
        """The HF2's advance hook (:meth:`SimHF2LI.run_advance_hooks`): every point whose
        start lies at or before ``t1`` has its grid value written at its start, every point
        whose end does is recorded. So a point is the same whether the client waits on the
        sweeper or another call (a node read, a poll) moves the instrument on first: the
        real sweeper writes its grid node at the point's start, whoever asks."""
        hf2 = self._server.hf2
        # the subscriptions cannot change inside this call (the client is waiting on it)
        demod_ids, (k_order, k_tc, k_rate) = self._sub_demods()
        while self._running:
            timing = self._timing(k_order, k_tc, k_rate)
            if timing[5] == 0 and run_batch(self, t1, timing):  # (the points done)
                if self._point >= len(self._plan):
                    self._end_loop()
                continue
            if self._pending is None:
                order, tc, settle, n_avg, _, bwc = timing
                t_start = self._t_next
                t_end = t_start + settle + timing[4]
                if t1 < t_start:
                    return  # the point starts (its grid value written) once time reaches it
                value = self._plan[self._point]
                if bwc in (1, 2):
                    for d in demod_ids:
                        hf2.set(f"demods/{d}/order", order, at_s=t_start)
                        hf2.set(f"demods/{d}/timeconstant", tc, at_s=t_start)
                hf2.set(self._gridnode, value, at_s=t_start)
                self._pending = (value, settle, tc, order, n_avg, t_start, t_end)
            value, settle, tc, order, n_avg, t_start, t_end = self._pending
            if t1 < t_end:
                return
            hf2.advance(t_end)  # one run over settling + averaging; keep the averaged part
            self._pending = None
            # the first sample at or after the averaging's start (timestamps are sorted):
            # its tick >= t_avg_tick - 0.5, as the float comparison of every tick was
            first_tick = max(0, math.ceil((t_start + settle) * 210e6 - 0.5))
            for p, d in zip(self._subs, demod_ids, strict=True):
                data = hf2.demods[d].listeners[self._id].take()
                if data is not None:  # the averaged part of what the point's record uses
                    ts = data["timestamp"]
                    i0 = int(ts.searchsorted(np.uint64(first_tick), side="left"))  # (no wrapper)
                    data = {k: data[k][i0:] for k in SWEEP_FIELDS}
                self._record_point(p, value, data, settle, tc, order, n_avg, t_end)
            self._t_next = t_end
            self._point += 1
            if self._point >= len(self._plan):
                self._end_loop()

    def _sub_demods(self) -> tuple[list[int], tuple[str, str, str]]:
        """The subscribed demodulators and the first one's order, time-constant and rate
        nodes (kept while the subscriptions are those)."""
        subs = tuple(self._subs)
        hit = self._sub_cache
        if hit is None or hit[0] != subs:
            ids = [int(self._server.relative(p).split("/")[1]) for p in subs]
            keys = (
                f"demods/{ids[0]}/order",
                f"demods/{ids[0]}/timeconstant",
                f"demods/{ids[0]}/rate",
            )
            hit = self._sub_cache = (subs, ids, keys)
        return list(hit[1]), hit[2]

    def _timing(
        self, k_order: str, k_tc: str, k_rate: str
    ) -> tuple[int, float, float, int, float, int]:
        """The present point's (order, tc, settling time, samples averaged, averaging
        window, bandwidth control) from the module's and the demodulator's nodes (the last
        one's kept while those nodes hold their values and the control is not the auto
        bandwidth, which depends on the point)."""
        v = self._values
        nodes = self._server.hf2.nodes.values
        key = (nodes[k_order], nodes[k_tc], nodes[k_rate], *_TIMING_NODES(v))
        hit = self._timing_cache
        if hit is not None and hit[0] == key:
            return hit[1]
        out = self._timing_of(k_order, k_tc, k_rate)
        if out[5] != 2:
            self._timing_cache = (key, out)
        return out

    def _timing_of(
        self, k_order: str, k_tc: str, k_rate: str
    ) -> tuple[int, float, float, int, float, int]:
        """:meth:`_timing` computed."""
        v = self._values
        nodes = self._server.hf2.nodes.values
        order = int(nodes[k_order])
        bwc = int(v["/bandwidthcontrol"])
        if bwc == 1:
            order = int(v["/order"])
            tc = tc_for_enbw_s(order, float(v["/bandwidth"]))
        elif bwc == 2:
            order = int(v["/order"])
            tc = self._auto_tc(order, self._point)
        else:
            tc = float(nodes[k_tc])
        settle = max(
            float(v["/settling/time"]),
            float(v["/settling/tc"]) * tc,
            settling_tcs(order, float(v["/settling/inaccuracy"])) * tc,
        )
        rate = float(nodes[k_rate])
        n_avg = max(1, int(v["/averaging/sample"]))
        window = max(n_avg / rate, float(v["/averaging/tc"]) * tc, float(v["/averaging/time"]))
        return order, tc, settle, n_avg, window, bwc

    def _end_loop(self) -> None:
        """A loop's last point is recorded: its records made, the next loop or the end."""
        v = self._values
        for p in self._subs:
            cols = list(zip(*self._current[p], strict=True)) or [()] * len(RECORD_FIELDS)
            rec = {k: np.asarray(col) for k, col in zip(RECORD_FIELDS, cols, strict=True)}
            rec["timestamp"] = rec["timestamp"].astype(np.uint64)
            rec["count"] = rec["count"].astype(np.int64)
            rec["samplecount"] = np.array([len(self._plan)])
            self._records[p].append(rec)
        self._loops_done += 1
        self._point = 0
        self._batch_from = 0
        self._new_loop()
        endless = int(v["/endless"]) == 1
        if not endless and self._loops_done >= max(1, int(v["/loopcount"])):
            self._stop()

    def _auto_tc(self, order: int, point: int) -> float:
        """Time constant of the auto bandwidth (``bandwidthcontrol`` 2) at sweep point
        ``point``: the widest bandwidth up to ``maxbandwidth`` that still suppresses the
        2ω mixer product by ``omegasuppression`` dB and, without ``bandwidthoverlap``, stays
        within the distance to the neighbouring grid points (frequency sweeps only)."""
        v = self._values
        tc = tc_for_enbw_s(order, float(v["/maxbandwidth"]))
        if not self._gridnode.endswith("freq"):
            return tc
        f = abs(float(self._plan[point]))
        att = 10.0 ** (float(v["/omegasuppression"]) / (10.0 * order)) - 1.0
        if f > 0:
            tc = max(tc, math.sqrt(max(att, 0.0)) / (4.0 * math.pi * f))
        if not int(v["/bandwidthoverlap"]) and len(self._plan) > 1:
            grid = sorted(set(self._plan))
            k = grid.index(self._plan[point])
            gaps = [abs(grid[j] - grid[k]) for j in (k - 1, k + 1) if 0 <= j < len(grid)]
            tc = max(tc, tc_for_enbw_s(order, min(gaps)))
        return float(min(tc, 500.0))

    def _record_point(
        self,
        path: str,
        grid_value: float,
        data: dict[str, np.ndarray] | None,
        settle: float,
        tc: float,
        order: int,
        n_avg: int,
        t_end: float,
    ) -> None:
        if data is None or data["x"].size == 0:
            raise RuntimeError(f"sweeper: no samples from {path}; is the demodulator enabled?")
        x = data["x"]
        # the five series' means and deviations in one compiled pass (np.stack, mean and
        # std of each were a tenth of a sweep point's cost); one row of RECORD_FIELDS
        st = point_stats(x, data["y"], np.ascontiguousarray(data["frequency"], dtype=float))
        s = st.tolist()
        self._current[path].append(
            (
                grid_value,
                s[4],
                s[0],
                s[1],
                s[2],
                math.atan2(s[1], s[0]),
                s[5],
                s[6],
                s[7],
                s[8],
                s[9],
                int(x.size),
                settle,
                tc,
                enbw_hz(order, tc),
                round(t_end * 210e6),
            )
        )

    def _stop(self) -> None:
        self._running = False
        self._pending = None
        hooks = self._server.hf2.advance_hooks
        if self._hook in hooks:
            hooks.remove(self._hook)
        for p in self._subs:
            d = int(self._server.relative(p).split("/")[1])
            self._server.hf2.demods[d].listeners.pop(self._id, None)

    def finished(self) -> bool:
        """True once every loop is done (or after :meth:`finish`)."""
        self._update()
        return not self._running

    def progress(self) -> np.ndarray:
        """Fraction done, as a one-element array (as zhinst.core returns it)."""
        self._update()
        total = max(1, int(self._values["/loopcount"])) * max(1, len(self._plan))
        done = self._loops_done * len(self._plan) + self._point
        frac = 1.0 if not self._running and self._plan else done / total
        return np.array([min(1.0, frac)])

    def finish(self) -> None:
        """Stop the sweep."""
        self._update()
        self._stop()

    def clear(self) -> None:
        """End the module's thread (nothing to do in the simulation)."""
        self._stop()

    def read(self, flat: bool = False) -> dict[str, Any]:
        """Results so far: ``{path: [[record_loop0], [record_loop1], ...]}``."""
        self._update()
        out: dict[str, Any] = {}
        for p, recs in self._records.items():
            out[p] = [[r] for r in recs]
        return out

    def trigger(self) -> None:
        """Not used by the HF2 sweeper."""


def _binary_order(n: int) -> list[int]:
    """Indices in coarse-to-fine (bisection) order."""
    order: list[int] = []
    seen: set[int] = set()
    step = 1 << max(0, (n - 1).bit_length())
    while step >= 1:
        for i in range(0, n, step):
            if i not in seen:
                seen.add(i)
                order.append(i)
        step //= 2
    return order
