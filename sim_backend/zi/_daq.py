"""Data Acquisition module (``dataAcquisitionModule``) of the simulated HF2 data server.

It records the subscribed demodulator signals (``/devN/demods/d/sample.{x,y,r,theta,
frequency,phase}``, ``.avg`` averaged over ``grid/repetitions``, ``sample.xiy.fft.abs`` an
FFT of X + iY, ``...fft.abs.filter`` the demodulator filter's response on the same bins) in
segments of ``duration`` seconds on ``grid/cols`` columns (``grid/mode`` 1 nearest, 2 linear,
4 exact: the samples as they come). ``type`` 0 records back-to-back segments; 1 (edge) and
4 (tracking edge) start a segment ``delay`` after the ``triggernode`` signal crosses
``level`` in the ``edge`` direction(s) (``hysteresis`` re-arms; ``holdoff/time`` between
triggers; tracking edge follows a low-pass of the signal with ``bandwidth`` as its level
reference). ``findlevel`` = 1 sets ``level`` and ``hysteresis`` from the trigger signal's
span over the data since ``execute`` and returns to 0. ``read()`` returns the segments
finished since the previous read, each ``{"timestamp": (rows, cols), "value": (rows, cols),
"header": {...}}``. Types 2, 3, 5-8 (digital, pulse, event count, hardware triggers) are
refused. Nothing here is faster than the bench clock: segments complete as simulated time
passes.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from sim_backend.zi._demod import SampleBuffer
from sim_backend.zi._modsave import SAVE_ENUMS, SAVE_NODES, save_results
from sim_backend.zi._modules import SimModule

if TYPE_CHECKING:
    from sim_backend.zi._server import SimHF2Connection

__all__ = ["SimDAQModule", "SimDataStreamingModule"]

CLOCKBASE_HZ = 210e6
_SIGNALS = ("x", "y", "r", "theta", "frequency", "phase", "xiy")

_DAQ_NODES: dict[str, tuple[str, Any, str]] = {
    "/device": ("String", "", "None"),
    "/type": ("Integer", 0, "None"),
    "/triggernode": ("String", "", "None"),
    "/edge": ("Integer", 1, "None"),
    "/level": ("Double", 0.0, "None"),
    "/hysteresis": ("Double", 0.0, "None"),
    "/bandwidth": ("Double", 0.0, "Hz"),
    "/count": ("Integer", 1, "None"),
    "/endless": ("Integer", 0, "None"),
    "/duration": ("Double", 0.1, "s"),
    "/delay": ("Double", 0.0, "s"),
    "/holdoff/time": ("Double", 0.0, "s"),
    "/holdoff/count": ("Integer", 0, "None"),
    "/grid/mode": ("Integer", 4, "None"),
    "/grid/cols": ("Integer", 100, "None"),
    "/grid/rows": ("Integer", 1, "None"),
    "/grid/repetitions": ("Integer", 1, "None"),
    "/grid/direction": ("Integer", 0, "None"),
    "/grid/waterfall": ("Integer", 0, "None"),
    "/grid/overwrite": ("Integer", 0, "None"),
    "/grid/rowrepetition": ("Integer", 0, "None"),
    "/findlevel": ("Integer", 0, "None"),
    "/forcetrigger": ("Integer", 0, "None"),
    "/triggered": ("Integer", 0, "None"),
    "/buffersize": ("Double", 0.2, "s"),
    "/buffercount": ("Integer", 2, "None"),
    "/historylength": ("Integer", 100, "None"),
    "/clearhistory": ("Integer", 0, "None"),
    "/bitmask": ("Integer", 1, "None"),
    "/bits": ("Integer", 1, "None"),
    "/preview": ("Integer", 0, "None"),
    "/refreshrate": ("Double", 5.0, "Hz"),
    "/awgcontrol": ("Integer", 0, "None"),
    "/spectrum/enable": ("Integer", 0, "None"),
    "/spectrum/autobandwidth": ("Integer", 1, "None"),
    "/spectrum/frequencyspan": ("Double", 1000.0, "Hz"),
    "/spectrum/overlapped": ("Integer", 0, "None"),
    "/fft/window": ("Integer", 1, "None"),
    "/fft/absolute": ("Integer", 0, "None"),
    "/pulse/min": ("Double", 0.0, "s"),
    "/pulse/max": ("Double", 0.001, "s"),
    "/eventcount/mode": ("Integer", 1, "None"),
    **SAVE_NODES,
}


def _signal(path: str) -> tuple[int, str, bool, str]:
    """(demodulator, quantity, averaged, fft part) of ``/devN/demods/d/sample.q[...]``."""
    parts = path.lower().strip("/").split("/")
    if len(parts) != 4 or parts[1] != "demods" or not parts[3].startswith("sample"):
        raise RuntimeError(
            f"ZIAPIException: dataAcquisitionModule: {path} is no demodulator signal "
            "(/devN/demods/d/sample.<x|y|r|theta|frequency|phase>)"
        )
    fields = parts[3].split(".")[1:] or ["r"]
    q = fields[0]
    if q not in _SIGNALS:
        raise RuntimeError(f"ZIAPIException: dataAcquisitionModule: no signal {q!r} in {path}")
    fft = ""
    if "fft" in fields:
        fft = "filter" if "filter" in fields else "abs"
    elif q == "xiy":
        raise RuntimeError(f"ZIAPIException: {path}: X+iY is recorded as an FFT (.xiy.fft.abs)")
    return int(parts[2]), q, "avg" in fields, fft


def _values(q: str, d: dict[str, np.ndarray]) -> np.ndarray:
    x, y = d["x"], d["y"]
    table = {
        "x": lambda: x,
        "y": lambda: y,
        "r": lambda: np.hypot(x, y),
        "theta": lambda: np.arctan2(y, x),
        "phase": lambda: np.arctan2(y, x),
        "frequency": lambda: d["frequency"],
        "xiy": lambda: x + 1j * y,
    }
    return np.asarray(table[q]())


class SimDAQModule(SimModule):
    """The Data Acquisition module (see the module doc)."""

    NAME = "dataAcquisitionModule"
    NODES: ClassVar[dict[str, tuple[str, Any, str]]] = _DAQ_NODES
    ENUMS: ClassVar[dict[str, dict[str, int]]] = SAVE_ENUMS

    def __init__(self, server: SimHF2Connection) -> None:
        super().__init__(server)
        self._id = f"daq{id(self)}"
        self._data: dict[int, dict[str, np.ndarray]] = {}
        self._done: dict[str, list[dict[str, Any]]] = {}
        self._history: dict[str, list[dict[str, Any]]] = {}
        self._segments = 0
        #: rows of the grid being filled, per subscribed signal (grid/rows x repetitions)
        self._rows: dict[str, list[tuple[np.ndarray, np.ndarray, float]]] = {}
        self._t_next = 0.0  # start of the next continuous segment / earliest trigger
        self._armed = True
        self._t_exec = 0.0

    def _on_set(self, key: str) -> None:
        if key == "/duration":
            self._values["/buffersize"] = 2.0 * float(self._values["/duration"])
        if key == "/save/save" and int(self._values["/save/save"]) == 1:
            results = {p: segs for p, segs in self._history.items()}
            save_results(self._values, results, "dataAcquisitionModule")
            self._values["/save/save"] = 0
        if key == "/forcetrigger" and int(self._values["/forcetrigger"]) == 1:
            self._force = True

    # ---------------------------------------------------------------- running
    def _demods(self) -> list[int]:
        ds = {_signal(p)[0] for p in self._subs}
        if int(self._values["/type"]) in (1, 4) or int(self._values["/findlevel"]):
            ds.add(_signal(str(self._values["/triggernode"]))[0])
        return sorted(ds)

    def execute(self) -> None:
        """Start acquiring on the bench clock."""
        typ = int(self._values["/type"])
        if typ not in (0, 1, 4):
            raise RuntimeError(
                f"ZIAPIException: dataAcquisitionModule: trigger type {typ} is not simulated "
                "(0 continuous, 1 edge, 4 tracking edge are)"
            )
        hf2 = self._server.hf2
        if str(self._values["/device"]).lower().strip("/") != hf2.serial:
            raise RuntimeError("ZIAPIException: dataAcquisitionModule: set device first")
        for p in self._subs:
            _signal(p)
        hf2.advance()
        self._t_exec = self._t_next = hf2.clock.now()
        self._segments = 0
        self._force = False
        self._data = {}
        self._rows = {}
        for d in self._demods():
            hf2.demods[d].listeners[self._id] = SampleBuffer()
        self._running = True

    def _collect(self) -> None:
        hf2 = self._server.hf2
        hf2.advance()
        for d in self._demods():
            buf = hf2.demods[d].listeners.get(self._id)
            new = buf.take() if buf is not None else None
            if new is None:
                continue
            new = {k: new[k] for k in ("timestamp", "x", "y", "frequency")}
            old = self._data.get(d)
            self._data[d] = (
                new if old is None else {k: np.concatenate([old[k], new[k]]) for k in new}
            )

    def _update(self) -> None:
        if not self._running:
            return
        self._collect()
        if int(self._values["/findlevel"]) == 1:
            self._find_level()
        typ = int(self._values["/type"])
        while self._running:
            t0 = self._t_next if typ == 0 else self._trigger_time()
            if t0 is None:
                break
            t1 = t0 + self._segment_s(t0)
            if not self._covered(t1):
                break
            if self._cut_segment(t0, t1):
                self._segments += 1
            holdoff = float(self._values["/holdoff/time"])
            self._t_next = t1 if typ == 0 else max(t1, t0 - self._delay() + holdoff)
            if self._acquired():
                self._stop()
        self._trim()

    def _segment_s(self, t0: float) -> float:
        """Length of the segment starting at ``t0``: ``duration``."""
        return float(self._values["/duration"])

    def _acquired(self) -> bool:
        """All segments are in: ``count`` of them unless ``endless``."""
        count = max(1, int(self._values["/count"]))
        return not int(self._values["/endless"]) and self._segments >= count

    def _delay(self) -> float:
        return float(self._values["/delay"]) if int(self._values["/type"]) else 0.0

    def _covered(self, t1: float) -> bool:
        return all(
            d in self._data and self._data[d]["timestamp"][-1] / CLOCKBASE_HZ >= t1 - 1e-12
            for d in {_signal(p)[0] for p in self._subs}
        )

    def _trigger_time(self) -> float | None:
        """Start of the next triggered segment (trigger time + delay), or None yet."""
        d, q, _, _ = _signal(str(self._values["/triggernode"]))
        data = self._data.get(d)
        if getattr(self, "_force", False):
            self._force = False
            self._values["/forcetrigger"] = 0
            return self._server.hf2.clock.now() + self._delay()
        if data is None or data["timestamp"].size < 2:
            return None
        t = data["timestamp"] / CLOCKBASE_HZ
        v = np.real(_values(q, data))
        level = float(self._values["/level"])
        if int(self._values["/type"]) == 4:  # tracking edge: level relative to a low-pass
            v = v - _lowpass(v, t, float(self._values["/bandwidth"]))
        hyst = abs(float(self._values["/hysteresis"]))
        edge = int(self._values["/edge"])
        # the vendor's hysteresis: a positive edge fires where the signal crosses the level
        # and re-arms once it has been below level - hysteresis (a negative edge mirrored)
        found: list[int] = []
        if edge & 1:
            found += _edges(v > level, v < level - hyst)
        if edge & 2:
            found += _edges(v < level, v > level + hyst)
        hits = sorted(i for i in found if t[i] >= self._t_next - self._delay())
        if not hits:
            return None
        self._values["/triggered"] = 1
        return float(t[hits[0]]) + self._delay()

    def _find_level(self) -> None:
        d, q, _, _ = _signal(str(self._values["/triggernode"]))
        data = self._data.get(d)
        if data is None or data["timestamp"].size < 10:
            return
        v = np.real(_values(q, data))
        lo, hi = float(np.min(v)), float(np.max(v))
        self._values["/level"] = 0.5 * (lo + hi)
        self._values["/hysteresis"] = 0.1 * (hi - lo)
        self._values["/findlevel"] = 0

    def _cut_segment(self, t0: float, t1: float) -> bool:
        """Cut [t0, t1) as one row of every subscribed signal's grid; True when that row
        completed a grid (``grid/rows`` rows × ``grid/repetitions``, then delivered)."""
        rows = max(1, int(self._values["/grid/rows"]))
        reps = max(1, int(self._values["/grid/repetitions"]))
        for p in self._subs:
            self._rows.setdefault(p, []).append(self._row(p, t0, t1))
        if not self._subs or len(self._rows[self._subs[0]]) < rows * reps:
            return False
        for p in self._subs:
            self._deliver(p, self._rows.pop(p), rows, reps, t0)
        return True

    def _row(self, p: str, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(timestamps in clockbase ticks, values, column spacing) of signal ``p`` over one
        segment, on the grid ``grid/mode`` and ``grid/cols`` say (the FFT's bins for an FFT
        signal)."""
        hf2 = self._server.hf2
        cols = max(1, int(self._values["/grid/cols"]))
        mode = int(self._values["/grid/mode"])
        d, q, _, fft = _signal(p)
        data = self._data[d]
        t = data["timestamp"] / CLOCKBASE_HZ
        sel = (t >= t0 - 1e-12) & (t < t1 - 1e-12)
        ts, vals = t[sel], _values(q, {k: v[sel] for k, v in data.items()})
        rate = float(hf2.nodes.values[f"demods/{d}/rate"])
        if fft:
            grid, value, delta = self._fft(d, vals, rate, fft)
            stamps = np.round(t0 * CLOCKBASE_HZ) + 0 * grid
            return stamps.astype(np.uint64), value, delta
        if mode == 4 or ts.size == 0:
            grid, value, delta = ts, vals, 1.0 / rate
        else:
            grid = t0 + (t1 - t0) * np.arange(cols) / cols
            if mode == 1:
                idx = np.clip(np.searchsorted(ts, grid), 0, ts.size - 1)
                value = vals[idx]
            else:
                value = np.interp(grid, ts, np.real(vals))
            delta = (t1 - t0) / cols
        return np.round(grid * CLOCKBASE_HZ).astype(np.uint64), np.real(value), delta

    def _deliver(
        self,
        p: str,
        parts: list[tuple[np.ndarray, np.ndarray, float]],
        rows: int,
        reps: int,
        t0: float,
    ) -> None:
        """One finished grid of ``p``: ``rows`` rows (``grid/direction`` 1 reverses each row,
        2 every second one), repetitions averaged, ``header/flags`` bit 0 set (finished)."""
        hf2 = self._server.hf2
        n = min(v.size for _, v, _ in parts)  # exact-mode rows may differ by a sample
        stamps = np.array([s[:n] for s, _, _ in parts[-rows:]])
        values = np.mean(np.array([v[:n] for _, v, _ in parts]).reshape(reps, rows, n), axis=0)
        direction = int(self._values["/grid/direction"])
        if direction == 1:
            values = values[:, ::-1]
        elif direction == 2:
            values[1::2] = values[1::2, ::-1]
        seg = {
            "timestamp": stamps,
            "value": values,
            "header": {
                "systemtime": np.array([int(hf2.clock.epoch() * 1e6)]),
                "createdtimestamp": np.array([int(stamps[0, 0]) if n else 0], dtype=np.uint64),
                "changedtimestamp": np.array([round(t0 * CLOCKBASE_HZ)], dtype=np.uint64),
                "flags": np.array([1]),
                "gridcoloffset": np.array([self._delay()]),
                "gridcoldelta": np.array([parts[-1][2]]),
                "gridcols": np.array([n]),
                "gridrows": np.array([rows]),
                "triggernumber": np.array([self._segments]),
            },
        }
        self._done.setdefault(p, []).append(seg)
        self._history.setdefault(p, []).append(seg)
        hist = max(1, int(self._values["/historylength"]))
        del self._history[p][:-hist]

    def _fft(
        self, d: int, vals: np.ndarray, rate: float, part: str
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Spectrum of X + iY over the segment (bins centred on 0), or the demodulator
        filter's amplitude response on the same bins."""
        n = max(1, vals.size)
        freqs = np.fft.fftshift(np.fft.fftfreq(n, 1.0 / rate))
        if part == "filter":
            v = self._server.hf2.nodes.values
            order, tc = int(v[f"demods/{d}/order"]), float(v[f"demods/{d}/timeconstant"])
            value = (1.0 + (2 * math.pi * freqs * tc) ** 2) ** (-order / 2.0)
        else:
            win = np.hanning(n) if int(self._values["/fft/window"]) == 1 else np.ones(n)
            spec = np.fft.fftshift(np.fft.fft(vals * win)) / max(win.sum(), 1e-300)
            value = np.abs(spec)
        return freqs, value, rate / n

    def _trim(self) -> None:
        """Keep the samples later segments or triggers may still need."""
        now = self._server.hf2.clock.now()
        keep_from = min(self._t_next - abs(self._delay()), now - 1.0)
        if int(self._values["/type"]) != 0:  # what is older was searched for a trigger
            span = 1.0 + abs(self._delay()) + float(self._values["/duration"])
            keep_from = max(keep_from, now - span)
        for d, data in list(self._data.items()):
            sel = data["timestamp"] / CLOCKBASE_HZ >= keep_from - 1e-9
            self._data[d] = {k: v[sel] for k, v in data.items()}

    def _stop(self) -> None:
        self._running = False
        for d in range(len(self._server.hf2.demods)):
            self._server.hf2.demods[d].listeners.pop(self._id, None)

    def progress(self) -> np.ndarray:
        """Segments done over ``count``."""
        self._update()
        count = max(1, int(self._values["/count"]))
        return np.array([1.0 if not self._running else min(1.0, self._segments / count)])

    def finish(self) -> None:
        """Stop acquiring (segments done stay readable)."""
        self._update()
        self._stop()

    def clear(self) -> None:
        """End the module."""
        self._stop()

    def read(self, flat: bool = False) -> dict[str, Any]:
        """Segments finished since the last read, per subscribed signal."""
        self._update()
        out = {p: self._done.get(p, []) for p in self._subs if self._done.get(p)}
        self._done = {}
        if int(self._values["/save/saveonread"]) and out:
            save_results(self._values, out, "dataAcquisitionModule")
        return out

    def trigger(self) -> None:
        """Force one trigger now."""
        self._force = True


def _ffill(state: np.ndarray) -> np.ndarray:
    """``state`` (+1 above, -1 below, 0 inside the hysteresis) with the zeros holding the
    last side the signal was on."""
    idx = np.where(state != 0, np.arange(state.size), 0)
    np.maximum.accumulate(idx, out=idx)
    return np.asarray(state[idx])


def _edges(fire: np.ndarray, arm: np.ndarray) -> list[int]:
    """Indices where ``fire`` starts after ``arm`` held (state ±1, carried forward)."""
    state = _ffill(fire.astype(int) - (arm & ~fire).astype(int))
    change = np.flatnonzero(state[1:] != state[:-1]) + 1
    return [int(i) for i in change if state[i - 1] == -1 and state[i] == 1]


def _lowpass(v: np.ndarray, t: np.ndarray, bandwidth_hz: float) -> np.ndarray:
    """First-order low-pass of ``v`` (the tracking edge's moving level)."""
    if bandwidth_hz <= 0 or v.size < 2:
        return np.full_like(v, float(np.mean(v)))
    out = np.empty_like(v)
    out[0] = v[0]
    dt = float(np.median(np.diff(t)))
    a = 1.0 - math.exp(-2 * math.pi * bandwidth_hz * dt)
    for i in range(1, v.size):
        out[i] = out[i - 1] + a * (v[i] - out[i - 1])
    return out


#: block length of the data streaming module (what one read can lag behind the stream)
STREAM_BLOCK_S = 0.1


class SimDataStreamingModule(SimDAQModule):
    """``dataStreamingModule``: continuous acquisition of the subscribed signals (the Data
    Acquisition module with ``type`` 0 and ``endless`` 1 on the same nodes)."""

    NAME = "dataStreamingModule"
    #: the DAQ module's nodes and ``save/saveonly`` (record to file, nothing kept to read)
    NODES: ClassVar[dict[str, tuple[str, Any, str]]] = {
        **_DAQ_NODES,
        "/save/saveonly": ("Integer", 0, "None"),
    }

    def __init__(self, server: SimHF2Connection) -> None:
        super().__init__(server)
        self._values["/type"] = 0
        self._values["/endless"] = 1
        self._values["/duration"] = 0.0  # endless until a duration is set

    def _segment_s(self, t0: float) -> float:
        """Blocks of :data:`STREAM_BLOCK_S`, the last one cut at ``duration`` (0: endless),
        so that a read while streaming returns what has come in."""
        total = float(self._values["/duration"])
        if total <= 0.0:
            return STREAM_BLOCK_S
        return max(1e-6, min(STREAM_BLOCK_S, self._t_exec + total - t0))

    def _acquired(self) -> bool:
        """``duration`` streamed (never with duration 0)."""
        total = float(self._values["/duration"])
        return total > 0.0 and self._t_next >= self._t_exec + total - 1e-9

    def progress(self) -> np.ndarray:
        """Time streamed over ``duration`` (0 while endless)."""
        self._update()
        total = float(self._values["/duration"])
        if not self._running:
            return np.array([1.0])
        return np.array([0.0 if total <= 0 else min(1.0, (self._t_next - self._t_exec) / total)])

    def execute(self) -> None:
        """Start streaming; without ``device`` set, the device of the subscribed signals
        (the streaming module needs no ``device``: its example never sets it)."""
        if not str(self._values["/device"]).strip("/") and self._subs:
            self._values["/device"] = str(next(iter(self._subs))).strip("/").split("/")[0]
        super().execute()

    def read(self, flat: bool = False) -> dict[str, Any]:
        """Samples since the last read on one grid per device, as the real module returns
        them: ``/<dev>/timestamp`` (the grid of the fastest signal, clockbase ticks) and one
        1-D array per subscribed signal, linearly interpolated onto it."""
        segs = super().read(flat)
        series: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for p, parts in segs.items():
            ts = np.concatenate([np.ravel(s["timestamp"]) for s in parts]).astype(np.uint64)
            vals = np.concatenate([np.ravel(s["value"]) for s in parts])
            series[p] = (ts, vals)
        out: dict[str, Any] = {}
        for dev in sorted({p.strip("/").split("/")[0] for p in series}):
            mine = {p: sv for p, sv in series.items() if p.strip("/").split("/")[0] == dev}
            grid = max((sv[0] for sv in mine.values()), key=lambda a: a.size)
            out[f"/{dev}/timestamp"] = grid
            for p, (ts, vals) in mine.items():
                same = ts.size == grid.size and bool(np.all(ts == grid))
                out[p] = vals if same else np.interp(grid.astype(float), ts.astype(float), vals)
        return out

    def finish(self) -> None:
        """Stop streaming; with ``save/saveonly`` the acquired samples go to the file."""
        super().finish()
        if int(self._values["/save/saveonly"]):
            done, self._done = self._done, {}
            if done:
                save_results(self._values, done, "dataStreamingModule")
