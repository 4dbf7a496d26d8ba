"""The simulated demodulator's sampling: samples on one lattice across blocks and polls."""

from __future__ import annotations

import numpy as np

from sim_backend.zi._demod import DemodEngine, SampleBuffer

CLOCK_HZ = 210e6  # the HF2's clockbase


def _stream(block_sizes: list[int], dt_s: float, rate_hz: float) -> dict[str, np.ndarray]:
    """Emit blocks of a ramp y(t) = t + 0j (grid times t0 + (k+1) dt) back to back."""
    eng = DemodEngine(0)
    buf = SampleBuffer()
    eng.listeners["s"] = buf
    t0 = 0.0
    for n in block_sizes:
        t = t0 + dt_s * np.arange(1, n + 1)
        eng.emit(
            t0, dt_s, t.astype(complex), 40e3, rate_hz=rate_hz, clockbase_hz=CLOCK_HZ, emit=True
        )
        t0 = t0 + dt_s * n
    return buf.take()


def test_samples_stay_on_their_lattice_across_blocks() -> None:
    """Blocks that do not end on a sample time (a poll's, a PLL update's) do not stretch
    the next interval: before the fix every block boundary pushed its first sample to the
    block's first grid time, one interval in 1.1–1.2 periods long and every later sample
    shifted (14 samples fewer per minute at 0.5 s polls on a 2 kSa/s stream)."""
    dt_s, rate_hz = 0.55e-3, 2.03e3
    blocks = [181, 17, 903, 5, 250, 1, 640]
    s = _stream(blocks, dt_s, rate_hz)
    t = s["timestamp"].astype(float) / CLOCK_HZ
    period = 1.0 / rate_hz
    dev = np.diff(t) / period - 1.0
    assert np.max(np.abs(dev)) < 1e-5  # timestamps rounded to the 210 MHz clock
    span = dt_s * sum(blocks)
    assert s["timestamp"].size == int((span - t[0]) / period + 1e-9) + 1
    # each sample holds the output at or before its time (grid times t0 + (k+1) dt; the
    # ramp's value is the grid time itself): never ahead of it, at most one dt behind
    lag = t - s["x"]
    assert np.all(lag >= -1e-9) and np.all(lag <= dt_s + 1e-9)


def test_a_stream_that_fell_behind_restarts_at_the_block() -> None:
    """A demodulator not sampled for a while (its next sample time behind the block, e.g.
    a subscription after a gap) restarts at the block's first grid time, never before it."""
    eng = DemodEngine(0)
    buf = SampleBuffer()
    eng.listeners["s"] = buf
    dt_s = 0.5e-3
    t0 = 1.0
    y = (t0 + dt_s * np.arange(1, 101)).astype(complex)
    eng.emit(t0, dt_s, y, 40e3, rate_hz=1e3, clockbase_hz=CLOCK_HZ, emit=True)
    t = buf.take()["timestamp"].astype(float) / CLOCK_HZ
    assert t[0] == np.float64(np.rint((t0 + dt_s) * CLOCK_HZ)) / CLOCK_HZ
