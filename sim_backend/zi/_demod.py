"""Demodulator engine of the simulated HF2LI: mixer, n-th order low-pass, sampling.

A demodulator sees the complex baseband of its input at ``harmonic × f_osc``; its filter is
``order`` cascaded first-order low-passes of time constant ``tc`` (as the HF2's is), run on an
internal grid fine enough for the filter (``dt <= tc/8``) and sampled at the demodulator rate.
Input noise is white with one-sided density ``S_v`` (V²/Hz) per quadrature, so the output noise
of each quadrature has variance ``S_v × ENBW(order, tc)``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import gamma as gamma_fn

from sim_backend._stepping import rc_cascade, sample_block

__all__ = ["DemodEngine", "SampleBuffer", "enbw_hz", "tc_for_enbw_s"]


#: The fields of every sample chunk (a listener wanting others gets them added).
_BASE_FIELDS = frozenset(("timestamp", "x", "y", "frequency"))


@functools.lru_cache(maxsize=256)
def enbw_hz(order: int, tc_s: float) -> float:
    """Noise-equivalent bandwidth (one-sided) of ``order`` cascaded RC low-passes.

    ENBW = Γ(n − ½) / (4 √π Γ(n) tc); n = 1 gives 1/(4 tc). Cached (the sweeper and the
    PLL ask at every point and step).
    """
    n = int(order)
    return float(gamma_fn(n - 0.5) / (4.0 * math.sqrt(math.pi) * gamma_fn(n) * tc_s))


def tc_for_enbw_s(order: int, bandwidth_hz: float) -> float:
    """Time constant giving noise-equivalent bandwidth ``bandwidth_hz``."""
    return enbw_hz(order, 1.0) / bandwidth_hz


@dataclass
class SampleBuffer:
    """Demodulator samples collected for one listener (a subscription or the sweeper).

    ``fields``: the sample fields this listener reads (None: all of a sample's); a chunk
    keeps only those (the sweeper's record uses four of nine).
    """

    chunks: list[dict[str, np.ndarray]] = field(default_factory=list)
    fields: tuple[str, ...] | None = None

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        """Append a chunk (all arrays the same length)."""
        if chunk["timestamp"].size:
            self.chunks.append(chunk)

    def take(self) -> dict[str, np.ndarray] | None:
        """Concatenate and clear; None when empty."""
        if not self.chunks:
            return None
        if len(self.chunks) == 1:  # (a sweep point's one block) its arrays, not a copy
            out = dict(self.chunks[0])
        else:
            keys = self.chunks[0].keys()
            out = {k: np.concatenate([c[k] for c in self.chunks]) for k in keys}
        self.chunks.clear()
        return out


class DemodEngine:
    """State of one demodulator between calls."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.stages = np.zeros(8, dtype=complex)  # up to order 8
        self.next_sample_t = 0.0
        self.last: dict[str, float] = {"t": 0.0, "x": 0.0, "y": 0.0, "freq": 0.0}
        self.listeners: dict[str, SampleBuffer] = {}

    def reset_filter(self, value: complex) -> None:
        """Put every filter stage at ``value`` (settled)."""
        self.stages[:] = value

    def run(
        self,
        t0_s: float,
        dt_s: float,
        z_in: np.ndarray,
        order: int,
        tc_s: float,
        rate_hz: float,
        freq_hz: float,
        clockbase_hz: float,
        emit: bool,
    ) -> None:
        """Filter ``z_in`` (baseband at grid times ``t0 + (k+1) dt``) and emit samples.

        Parameters
        ----------
        z_in : ndarray of complex
            Input baseband (Vrms, noise included) on the grid.
        emit : bool
            Whether any listener wants samples (otherwise only the state advances).
        """
        n_ord = max(1, min(int(order), 8))
        a = math.exp(-dt_s / tc_s)
        # the cascade in one compiled pass (it was one lfilter call per stage)
        y = rc_cascade(np.ascontiguousarray(z_in, dtype=np.complex128), a, self.stages, n_ord)
        if not y.size:
            return
        self.emit(t0_s, dt_s, y, freq_hz, rate_hz=rate_hz, clockbase_hz=clockbase_hz, emit=emit)

    def emit(
        self,
        t0_s: float,
        dt_s: float,
        y: np.ndarray,
        freq_hz: float | np.ndarray,
        *,
        rate_hz: float,
        clockbase_hz: float,
        emit: bool,
    ) -> None:
        """Sample the filter output ``y`` (grid times ``t0 + (k+1) dt``) at the demod rate.

        ``freq_hz`` is the reference frequency, one value or one per grid step (a PLL moves
        it); the filter state is the caller's.
        """
        if not y.size:
            return
        t_end = t0_s + dt_s * y.size
        if emit and self.listeners and rate_hz > 0:
            period = 1.0 / rate_hz
            # the samples stay on their lattice across blocks: a sample due between the
            # block's start and its first grid time holds the previous block's last output
            # (it was moved to the first grid time, stretching one interval per block by up
            # to dt and shifting every later sample: 14 samples fewer per minute at 0.5 s
            # polls); a stream that starts at the block or fell behind it restarts at its
            # first grid time (samples are in (t0, t_end], as before)
            first = self.next_sample_t
            if first <= t0_s + 1e-12 or abs(self.last["t"] - t0_s) > 1e-9:
                first = max(first, t0_s + dt_s)
            n_s = math.floor((t_end - first) / period + 1e-9) + 1 if first <= t_end else 0
            if n_s > 0:
                ys_grid, t0_grid = y, t0_s
                if first < t0_s + dt_s:  # hold the output at t0 (the previous block's last)
                    held = complex(self.last["x"], self.last["y"])
                    ys_grid = np.concatenate((np.array([held]), y))
                    t0_grid = t0_s - dt_s
                f_arr = np.asarray(freq_hz, dtype=float)
                if f_arr.ndim:  # a moving reference (a PLL): the samples' own frequencies
                    ts = first + period * np.arange(n_s)
                    idx = np.floor((ts - t0_s) / dt_s + 1e-9).astype(int) - 1
                    freqs = f_arr[np.minimum(np.maximum(idx, 0), y.size - 1)]  # (np.clip's checks)
                else:
                    freqs = np.full(n_s, float(f_arr))
                # times, grid indices and timestamps in one compiled pass
                ticks, xs, ys, last_t = sample_block(
                    ys_grid, t0_grid, dt_s, first, period, n_s, clockbase_hz
                )
                chunk = {"timestamp": ticks, "x": xs, "y": ys, "frequency": freqs}
                bufs = list(self.listeners.values())
                if any(b.fields is None or not _BASE_FIELDS.issuperset(b.fields) for b in bufs):
                    chunk["phase"] = np.arctan2(ys, xs)
                    chunk["dio"] = np.zeros(n_s, dtype=np.uint32)
                    chunk["trigger"] = np.zeros(n_s, dtype=np.uint32)
                    chunk["auxin0"] = np.zeros(n_s)
                    chunk["auxin1"] = np.zeros(n_s)
                # the first listener takes the fresh chunk, any other its own copy (a copy per
                # listener was a tenth of a sweep point's cost); each keeps its fields
                for i, buf in enumerate(bufs):
                    keys = chunk.keys() if buf.fields is None else buf.fields
                    if i == 0 and (buf.fields is None or tuple(chunk) == buf.fields):
                        # (every field in the chunk's order, as the sweeper's: the chunk)
                        buf.add(chunk)
                    else:
                        buf.add({k: chunk[k] if i == 0 else chunk[k].copy() for k in keys})
                self.next_sample_t = float(last_t + period)
        elif rate_hz > 0 and self.next_sample_t < t_end:
            period = 1.0 / rate_hz
            self.next_sample_t += period * math.ceil((t_end - self.next_sample_t) / period)
        if isinstance(freq_hz, float):  # (a fixed reference: no array round trip)
            f_last = freq_hz
        else:
            f_last = float(np.asarray(freq_hz).reshape(-1)[-1])
        self.last = {"t": t_end, "x": float(y[-1].real), "y": float(y[-1].imag), "freq": f_last}
