"""The open-loop path's compiled pieces and shortcuts give what the numpy/scipy code gave.

Issue 19 item 2 moved the open-loop (stepwise) path's hot spots — the demodulator's filter
cascade, one tone's envelope over a block, the per-tone eigen set-up, the grid cut of an
advance, the frequency-noise skips of an axis at rest — to compiled loops or fewer calls.
Each is checked here against the formula it replaced, written out in numpy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from sim_backend import SimBench
from sim_backend._gyro import ElectrodeDrive
from sim_backend._gyrodie import _NoiseBuffer
from sim_backend._stepping import evolve_tone, rc_cascade


@pytest.mark.parametrize("order", [1, 4, 8])
def test_rc_cascade_is_the_lfilter_cascade(order: int) -> None:
    rng = np.random.default_rng(1)
    z = rng.standard_normal(300) + 1j * rng.standard_normal(300)
    a = math.exp(-0.55e-3 / 2e-3)
    stages = rng.standard_normal(8) + 1j * rng.standard_normal(8)
    ref_stages = stages.copy()
    y = z
    for s in range(order):  # the code it replaced (DemodEngine.run before issue 19)
        y, _ = lfilter([1.0 - a], [1.0, -a], y, zi=[a * ref_stages[s]])
        ref_stages[s] = y[-1]
    out = rc_cascade(z, a, stages, order)
    np.testing.assert_allclose(out, y, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(stages, ref_stages, rtol=1e-12, atol=1e-14)


def _evolve_tone_numpy(
    x0: np.ndarray,
    xss: np.ndarray,
    lam: np.ndarray,
    vec: np.ndarray,
    vinv: np.ndarray,
    dt_s: float,
    n: int,
    ys: np.ndarray,
    w_axes: np.ndarray,
    kicks: np.ndarray,
    kick_sd: np.ndarray,
) -> np.ndarray:
    """GyroDie._evolve's tone step as it was written in numpy before issue 19."""
    t = dt_s * np.arange(1, n + 1)
    y0 = vinv @ (x0 - xss)
    det = xss[:, None] + vec @ (y0[:, None] * np.exp(lam[:, None] * t[None, :]))
    decay = np.exp(lam * dt_s)
    drive_in = np.zeros((2, n), dtype=complex)
    stoch = vinv @ (1j * (w_axes[:, None] * ys) * det)
    gain = np.where(lam != 0, (decay - 1.0) / np.where(lam != 0, lam, 1.0), dt_s)
    drive_in[:, 1:] += gain[:, None] * stoch[:, :-1]
    for q in range(kicks.shape[0]):
        drive_in += kick_sd[q][:, None] * kicks[q]
    w = np.zeros((2, n), dtype=complex)
    acc = np.zeros(2, dtype=complex)
    for k in range(n):
        acc = decay * acc + drive_in[:, k]
        w[:, k] = acc
    return np.asarray(det + vec @ w)


def test_evolve_tone_is_the_numpy_tone_step() -> None:
    rng = np.random.default_rng(7)
    lam = np.array([-85.0 + 30.0j, -90.0 - 2000.0j])
    vec = np.array([[1.0, 0.2 + 0.1j], [0.05j, 1.0]])
    vinv = np.linalg.inv(vec)
    xss = np.array([3e-9 + 1e-9j, 2e-11j])
    x0 = np.array([1e-10, -4e-11 + 1e-11j])
    n, dt = 250, 0.55e-3
    ys = 1e-7 * rng.standard_normal((2, n))
    w_axes = np.array([2 * math.pi * 40e3, 2 * math.pi * 41e3])
    kicks = rng.standard_normal((1, 2, n)) + 1j * rng.standard_normal((1, 2, n))
    kick_sd = np.array([[2e-12, 1e-13]])
    ref = _evolve_tone_numpy(x0, xss, lam, vec, vinv, dt, n, ys, w_axes, kicks, kick_sd)
    out = evolve_tone(x0, xss, lam, vec, vinv, dt, n, ys, w_axes, kicks, kick_sd)
    np.testing.assert_allclose(out, ref, rtol=1e-9, atol=1e-9 * float(np.abs(ref).max()))
    # no frequency noise and no kicks: the exact relaxation alone
    none_ys, none_k, none_sd = np.zeros((0, 0)), np.zeros((0, 2, 0), complex), np.zeros((0, 2))
    det = evolve_tone(x0, xss, lam, vec, vinv, dt, n, none_ys, w_axes, none_k, none_sd)
    t = dt * np.arange(1, n + 1)
    exact = xss[:, None] + vec @ ((vinv @ (x0 - xss))[:, None] * np.exp(lam[:, None] * t))
    np.testing.assert_allclose(det, exact, rtol=1e-12, atol=1e-24)


def test_the_stacked_plan_is_each_tones_own_eigensystem() -> None:
    bench = SimBench(["cantilever-1"], seed=3)
    die = bench.dies["cantilever-1"]
    model = die.model
    drives = {
        "bottom": ElectrodeDrive(vdc_v=2.0, vac_pk_v=0.05, freq_hz=40170.0, osc=0),
        "side": ElectrodeDrive(vdc_v=1.0, vac_pk_v=0.02, freq_hz=20500.0, osc=1),
    }
    u, _ = model.static_state(drives)
    plan, _ = die._plan(drives, u)
    assert len(plan) == 4  # both electrodes, harmonics 1 and 2
    K, C, G = model.matrices(drives, u, die.rate_dps)
    for ti, w, lam, vec, vinv, xss, _thermal in plan:
        tone = die.tones[ti]
        flow = model.slow_flow(w, K, C, G)  # the per-tone set-up it replaced
        np.testing.assert_allclose(vec @ np.diag(lam) @ vinv, flow, rtol=1e-10, atol=1e-9)
        ref = np.linalg.solve(model.dynamic_matrix(w, K, C, G), model.tone_force(tone, drives, u))
        np.testing.assert_allclose(xss, ref, rtol=1e-12, atol=1e-30)


def test_an_advance_is_one_grid_of_equal_steps(monkeypatch: pytest.MonkeyPatch) -> None:
    bench = SimBench(["cantilever-1"], seed=0)
    hf2 = bench.hf2
    hf2.set("demods/0/enable", 1)
    hf2.set("demods/0/rate", 1800.0)
    grids: list[tuple[float, int]] = []
    run_grid = type(hf2)._run_grid

    def counted(self: object, active: list[int], t0: float, dt: float, n: int) -> None:
        grids.append((dt, n))
        run_grid(hf2, active, t0, dt, n)

    monkeypatch.setattr(type(hf2), "_run_grid", counted)
    t0 = hf2.t_s
    bench.clock.sleep(0.1234567)  # not a whole number of demodulator periods
    hf2.advance()
    assert len(grids) == 1
    dt, n = grids[0]
    assert dt <= 1.0 / 1800.0 and n == math.ceil(0.1234567 * 1800.0 - 1e-9)
    assert hf2.t_s == pytest.approx(t0 + 0.1234567, abs=1e-15)


class _Gen:
    def __init__(self) -> None:
        self.skips: list[float] = []
        self.samples = 0

    def sample(self, n: int, dt_s: float) -> np.ndarray:
        self.samples += n
        return np.zeros(n)

    def skip(self, duration_s: float) -> None:
        self.skips.append(duration_s)


def test_skips_of_an_axis_at_rest_are_gathered_until_it_samples() -> None:
    gen = _Gen()
    buf = _NoiseBuffer(gen, step_s=1e-3, chunk=16)
    for _ in range(50):  # an axis at rest: fifty blocks of 0.1 s
        buf.advance(0.1)
    assert gen.skips == []  # nothing drawn yet
    buf.values(np.array([1e-3, 2e-3]))
    assert len(gen.skips) == 1  # one skip of the whole gap before the first sample
    assert gen.skips[0] == pytest.approx(5.0 - 1e-3, abs=2e-3)
    assert buf.t_s == pytest.approx(5.002)
