"""The open-loop path's compiled pieces and shortcuts give what the numpy/scipy code gave.

Issue 19 item 2 moved the open-loop (stepwise) path's hot spots — the demodulator's filter
cascade, one tone's envelope over a block, the per-tone eigen set-up, the grid cut of an
advance, the frequency-noise skips of an axis at rest — to compiled loops or fewer calls.
Each is checked here against the formula it replaced, written out in numpy.
"""

from __future__ import annotations

import math
from typing import Any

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


class _RampGen:
    """A generator whose values are their own sample index (every gather is checkable)."""

    def __init__(self) -> None:
        self.n = 0

    def sample(self, n: int, dt_s: float) -> np.ndarray:
        out = np.arange(self.n, self.n + n, dtype=float)
        self.n += n
        return out

    def skip(self, duration_s: float) -> None:
        self.n += 1_000_000  # a skip shows as a jump


def test_the_compiled_noise_fill_is_the_numpy_gather() -> None:
    """``_NoiseBuffer.fill`` (one compiled gather) against ``values`` (the numpy gather it
    replaced in ``GyroDie._advance_noise``): equal values and the same buffer state after
    blocks of awkward steps, a block of one step, a long single step (the skip), and a
    block across the buffer's chunk boundary."""
    a, b = _NoiseBuffer(_RampGen(), step_s=1e-3, chunk=16), _NoiseBuffer(_RampGen(), 1e-3, 16)
    blocks = [(3.7e-4, 93), (1e-3 / 3.0, 7), (2.5e-3, 11), (4e-3, 1), (0.5, 1), (1e-4, 400)]
    for dt, n in blocks * 3:
        ref = a.values(dt * np.arange(1, n + 1))
        out = np.full(n, np.nan)
        b.fill(dt, out)
        np.testing.assert_array_equal(out, ref)
        assert (b.t_s, b.t0_s, b.skip_pending_s) == (a.t_s, a.t0_s, a.skip_pending_s)
        np.testing.assert_array_equal(b.buf, a.buf)


def test_the_matrices_parts_are_the_one_piece_matrices() -> None:
    """``GyroModel.matrix_parts`` + ``stiffness_matrix`` (a bent resonance's pieces change
    only the spring) give ``K`` bit for bit as the one-piece formula, written out here as it
    was, with voltages, a rate, quadrature coupling and amplitude springs."""
    from dataclasses import replace

    from sim_backend._gyro import DEG_TO_RAD, GyroModel

    bench = SimBench(["cantilever-1"], seed=0)
    p = replace(bench.dies["cantilever-1"].model.params, quadrature_coupling=3e-4)
    model = GyroModel(p)
    for vdc, rate, dk in (
        (3.0, 0.0, (0.0, 0.0)),
        (10.0, 55.5, (-1e-3, 2.5e-4)),
        (0.0, -7.0, (1e-6, -3e-7)),
    ):
        drives = {"bottom": ElectrodeDrive(vdc_v=vdc, vac_pk_v=0.3, freq_hz=4e4)}
        u, _ = model.static_state(drives)
        omega = rate * DEG_TO_RAD
        w = np.array([p.drive.omega0_rad_s, p.sense.omega0_rad_s])
        k = model.m * w**2 - model.electrostatic_springs(drives, u)
        k = k + np.asarray(dk)
        k = k - p.centrifugal_factor * model.m * omega**2
        kq = p.quadrature_coupling * math.sqrt(max(k[0], 0.0) * max(k[1], 0.0))
        K_ref = np.array([[k[0], kq], [kq, k[1]]], dtype=float)
        K, C, G = model.matrices(drives, u, rate, amplitude_springs=dk)
        np.testing.assert_array_equal(K, K_ref)
        assert kq != 0.0
        np.testing.assert_array_equal(C, np.diag(model.m * w / np.array([p.drive.q, p.sense.q])))
        g = 2.0 * p.angular_gain * model.m * omega
        np.testing.assert_array_equal(G, np.array([[0.0, -g], [g, 0.0]]))


def test_plan_tones_is_the_stacked_lapack_plan() -> None:
    """The compiled 2x2 set-up against the stacked solve/eig/inv it replaced (issue 19,
    engineer pointkernel): same eigenvalue order and eigenvector normalisation (so the thermal
    kicks keep their modal coordinates and draws), on both dies, with rate, two electrodes,
    both harmonics and matched circular drives."""
    from sim_backend._stepping import plan_tones

    rng = np.random.default_rng(0)
    bench = SimBench(["cantilever-1", "crab-leg-2"], seed=3)
    checked = 0
    for dev in ("cantilever-1", "crab-leg-2"):
        die = bench.dies[dev]
        model = die.model
        f0 = model.params.drive.f0_hz
        for _ in range(40):
            rate = float(rng.choice([0.0, 100.0, -1500.0]))
            vac = float(rng.choice([0.01, 0.5, 2.0]))
            f = f0 * (0.5 if rng.random() < 0.3 else 1.0) * (1 + 0.02 * rng.standard_normal())
            drives = {"bottom": ElectrodeDrive(vdc_v=float(rng.choice([0.0, 3.0])), vac_pk_v=vac,
                                               freq_hz=f, osc=0)}  # fmt: skip
            if rng.random() < 0.5:
                drives["side"] = ElectrodeDrive(
                    vdc_v=1.0, vac_pk_v=vac, freq_hz=f, osc=0, phase_rad=math.pi / 2
                )
            u, _ = model.static_state(drives)
            K, C, G = model.matrices(drives, u, rate)
            tones = [t for t in die.tones if t.electrode in drives]
            w_all = np.array(
                [2 * math.pi * t.harmonic * drives[t.electrode].freq_hz for t in tones]
            )
            force = np.array([model.tone_force(t, drives, u) for t in tones])
            dyn = (
                K[None] - (w_all**2 * model.m)[:, None, None] * np.eye(2)[None]
                + 1j * w_all[:, None, None] * (C + G)[None]
            )  # fmt: skip
            xss_ref = np.linalg.solve(dyn, force[:, :, None])[:, :, 0]
            lam_ref, vec_ref = np.linalg.eig(-dyn / (2j * w_all * model.m)[:, None, None])
            vinv_ref = np.linalg.inv(vec_ref)
            lam, vec, vinv, xss = plan_tones(K, C + G, model.m, w_all, force)
            for k in range(w_all.size):
                scale = float(np.abs(lam_ref[k]).max())
                np.testing.assert_allclose(lam[k], lam_ref[k], rtol=1e-9, atol=1e-9 * scale)
                np.testing.assert_allclose(vec[k], vec_ref[k], rtol=1e-8, atol=1e-8)
                np.testing.assert_allclose(vinv[k], vinv_ref[k], rtol=1e-8, atol=1e-8)
                np.testing.assert_allclose(
                    xss[k], xss_ref[k], rtol=1e-10, atol=1e-12 * float(np.abs(xss_ref[k]).max())
                )
                checked += 1
    assert checked > 100


def _baseband_by_selection(
    model: object, drives: dict, u: dict, ref: tuple, w_osc: tuple, phase0: np.ndarray,
    tc: float, dt: float, x: np.ndarray, t_rel: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """SimHF2LI._baseband's sum as it was (select_lines + evaluate + rotation), per die."""
    sel = model.select_lines(drives, u, ref, w_osc, tc, dt, 2)  # type: ignore[attr-defined]
    if sel is None:
        return np.zeros(t_rel.size, dtype=complex)
    vals = sel.evaluate(x)
    total = vals[sel.static].sum(axis=0)
    if sel.rotating.size:
        rot = np.exp(1j * ((sel.dvec @ phase0)[:, None] + sel.dw[:, None] * t_rel[None, :]))
        total = total + (vals[sel.rotating] * rot).sum(axis=0)
    return np.asarray(total)


@pytest.mark.parametrize("dev", ["cantilever-1", "crab-leg-2"])
def test_baseband_lines_is_the_line_selection(dev: str) -> None:
    """The compiled per-demodulator line sum against select_lines + LineSelection.evaluate:
    1w and 3w references, two electrodes on one or two oscillators, lines near the
    reference that rotate, random envelopes."""
    from sim_backend._stepping import baseband_lines

    rng = np.random.default_rng(5)
    model = SimBench([dev], seed=1).dies[dev].model
    f0 = model.params.drive.f0_hz
    cases = [
        ({"bottom": ElectrodeDrive(vdc_v=3.0, vac_pk_v=0.1, freq_hz=f0, osc=0)}, (1, 0)),
        ({"bottom": ElectrodeDrive(vac_pk_v=2.0, freq_hz=f0 / 2, osc=0)}, (3, 0)),
        ({"bottom": ElectrodeDrive(vac_pk_v=2.0, freq_hz=f0 / 2, osc=0),
          "side": ElectrodeDrive(vac_pk_v=2.0, freq_hz=f0 / 2, osc=0, phase_rad=math.pi / 4)},
         (3, 0)),
        ({"bottom": ElectrodeDrive(vdc_v=2.0, vac_pk_v=0.1, freq_hz=f0, osc=0),
          "side": ElectrodeDrive(vdc_v=1.0, vac_pk_v=0.1, freq_hz=f0 + 3.0, osc=1)}, (1, 0)),
    ]  # fmt: skip
    n, dt, tc = 200, 0.5e-3, 2e-3
    t_rel = dt * np.arange(1, n + 1)
    for drives, ref in cases:
        u, _ = model.static_state(drives)
        w_osc = (
            2 * math.pi * f0 * 0.5 if ref[0] == 3 else 2 * math.pi * f0,
            2 * math.pi * (f0 + 3.0),
        )
        phase0 = np.array([0.3, 1.7])
        x = 1e-8 * (rng.standard_normal((4, 2, n)) + 1j * rng.standard_normal((4, 2, n)))
        ref_out = _baseband_by_selection(model, drives, u, ref, w_osc, phase0, tc, dt, x, t_rel)
        gains = model.line_gains(drives, u, 2)
        assert gains is not None
        out = baseband_lines(
            *gains, model.osc_freqs(drives, 2), np.array(ref), np.array(w_osc), phase0, tc, dt,
            x, t_rel,
        )  # fmt: skip
        assert np.abs(ref_out).max() > 0
        np.testing.assert_allclose(out, ref_out, rtol=1e-10, atol=1e-12 * np.abs(ref_out).max())


PHASORS = np.exp(1j * np.arange(16)[:, None] * np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False))


def _waveform_peak_numpy(vectors: np.ndarray, coefs: np.ndarray) -> float:
    """Peak of the port current ``Σ 2 Re(c_k e^{j p_k·θ})`` (``vectors`` (L, n_osc) the
    lines' phase vectors): on one oscillator the waveform is periodic in its phase and its
    peak is read off 720 phases of a period (the lines' phases matter: feedthrough at f and
    the 3ω line do not peak together); lines on two oscillators drift through every relative
    phase, so the peak is the sum of the magnitudes."""
    coefs = np.asarray(coefs, dtype=complex).reshape(-1)
    if coefs.size == 0:
        return 0.0
    used = np.flatnonzero(np.any(vectors != 0, axis=0))
    if used.size > 1:
        return 2.0 * float(np.sum(np.abs(coefs)))
    harm = vectors[:, used[0]].astype(np.int64) if used.size else np.zeros(coefs.size, np.int64)
    # lines at one harmonic add before the waveform is formed (a handful of harmonics)
    h_max = int(np.abs(harm).max(initial=0))
    if h_max >= PHASORS.shape[0]:
        phase = np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False)
        wave = 2.0 * np.real(coefs[:, None] * np.exp(1j * harm[:, None] * phase[None, :]))
        return float(np.max(np.abs(wave.sum(axis=0))))
    per_h = np.bincount(harm + h_max, coefs.real, 2 * h_max + 1) + 1j * np.bincount(
        harm + h_max, coefs.imag, 2 * h_max + 1
    )
    hs = np.arange(-h_max, h_max + 1)
    rows = PHASORS[np.abs(hs)]
    # Re(c e^{jhφ}) for h < 0 is Re(c conj(e^{j|h|φ})); summed without BLAS (a 13 x 720
    # complex matmul went to a threaded BLAS call, milliseconds on a loaded machine)
    sign = np.where(hs >= 0, 1.0, -1.0)[:, None]
    wave = 2.0 * (per_h.real[:, None] * rows.real - per_h.imag[:, None] * rows.imag * sign)
    wave = wave.sum(axis=0)
    return float(np.max(np.abs(wave)))


@pytest.mark.parametrize("dev", ["cantilever-1", "crab-leg-2"])
def test_port_peak_is_line_values_and_the_numpy_waveform_peak(dev: str) -> None:
    """The compiled input peak against GyroModel.line_values + the numpy waveform peak it
    replaced (SimHF2LI's `_waveform_peak` before issue 19's pointkernel): one oscillator
    (1w and 3w drives, two electrodes), two oscillators (sum of magnitudes)."""
    from sim_backend._stepping import port_peak

    rng = np.random.default_rng(9)
    model = SimBench([dev], seed=1).dies[dev].model
    f0 = model.params.drive.f0_hz
    cases = [
        {"bottom": ElectrodeDrive(vdc_v=3.0, vac_pk_v=0.1, freq_hz=f0, osc=0)},
        {"bottom": ElectrodeDrive(vac_pk_v=2.0, freq_hz=f0 / 2, osc=0)},
        {"bottom": ElectrodeDrive(vac_pk_v=2.0, freq_hz=f0 / 2, osc=0),
         "side": ElectrodeDrive(vdc_v=1.0, vac_pk_v=2.0, freq_hz=f0 / 2, osc=0, phase_rad=0.7)},
        {"bottom": ElectrodeDrive(vdc_v=2.0, vac_pk_v=0.1, freq_hz=f0, osc=0),
         "side": ElectrodeDrive(vdc_v=1.0, vac_pk_v=0.1, freq_hz=f0 + 3.0, osc=1)},
    ]  # fmt: skip
    for drives in cases:
        u, _ = model.static_state(drives)
        for scale in (0.0, 1e-9, 1e-7):
            x = scale * (rng.standard_normal((4, 2)) + 1j * rng.standard_normal((4, 2)))
            ref = _waveform_peak_numpy(*model.line_values(drives, u, x, 2))
            gains = model.line_gains(drives, u, 2)
            assert gains is not None
            pv, base, fa, fb = gains
            out = port_peak(pv, base, fa, fb, model.osc_freqs(drives, 2), x, PHASORS)
            assert ref > 0
            assert out == pytest.approx(ref, rel=1e-12)


def _evolve_numpy(
    die: Any, dt_s: float, n: int, drives: dict, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GyroDie._evolve's tone loop as it was before evolve_block (issue 19, pointkernel)."""
    from sim_backend._gyro import AXES
    from sim_backend._gyro_params import BOLTZMANN_J_PER_K
    from sim_backend._gyrodie import NEGLIGIBLE, PEAK_CHECK_POINTS

    self = die
    model = self.model
    u, _ = model.static_state(drives)
    traj: np.ndarray = np.zeros((len(self.tones), 2, n), dtype=complex)
    plan, c_diag = self._plan(drives, u)
    fine_peak = np.zeros((len(self.tones), 2))
    kt = BOLTZMANN_J_PER_K * (self.temp_c + 273.15)
    xss_abs = np.abs(np.array([pl[5] for pl in plan])) if plan else np.zeros((0, 2))
    x_abs = np.abs(self.x)
    forced = np.asarray((xss_abs > 0.0).any(axis=0))
    x_peak = x_abs.max(axis=0, initial=0.0)
    moving = tuple(
        bool(forced[ai])
        or float(x_peak[ai]) > 100.0 * math.sqrt(kt / model.params.stiffness_n_per_m(AXES[ai]))
        for ai in range(2)
    )
    ys = self._advance_noise(n, dt_s, (moving[0], moving[1]))
    m = model.m
    t_end = dt_s * n
    ys_in = np.zeros((0, 0)) if ys is None else np.ascontiguousarray(ys)
    p = model.params
    w_axes = np.array([p.drive.omega0_rad_s, p.sense.omega0_rad_s])
    scale = max(float(xss_abs.max(initial=0.0)), float(x_peak.max(initial=0.0)))
    xss_tone = xss_abs.max(axis=1, initial=0.0)
    x_tone = x_abs.max(axis=1, initial=0.0)
    for k, (ti, w, lam, vec, vinv, xss, thermal_axes) in enumerate(plan):
        if (
            not thermal_axes
            and float(xss_tone[k]) <= NEGLIGIBLE * scale
            and float(x_tone[ti]) <= NEGLIGIBLE * scale
        ):
            self.x[ti] = xss
            traj[ti] = xss[:, None]
            continue
        kicks, kick_sd = np.zeros((0, 2, 0), dtype=complex), np.zeros((0, 2))
        if thermal_axes:
            gam = np.maximum(-lam.real, 1e-12)
            sds, draws = [], []
            for ai in thermal_axes:
                intensity = kt * c_diag[ai] / (2 * w * w * m * m)
                weight = np.abs(vinv[:, ai]) ** 2
                var = weight * intensity * (1 - np.exp(-2 * gam * dt_s)) / (2 * gam)
                sds.append(np.sqrt(var / 2))
                draws.append(rng.standard_normal((2, n, 2)).view(np.complex128)[..., 0])
            kicks, kick_sd = np.array(draws), np.array(sds)
        x0 = self.x[ti]
        traj[ti] = evolve_tone(x0, xss, lam, vec, vinv, dt_s, n, ys_in, w_axes, kicks, kick_sd)
        if n < PEAK_CHECK_POINTS:
            y0 = vinv @ (x0 - xss)
            t_fine = np.linspace(0.0, t_end, PEAK_CHECK_POINTS)
            fine = xss[:, None] + vec @ (y0[:, None] * np.exp(lam[:, None] * t_fine[None, :]))
            fine_peak[ti] = np.abs(fine).max(axis=1)
        self.x[ti] = traj[ti, :, -1]
    amps = (2.0 * np.abs(traj[:, :, ::4]).sum(axis=0)).max(axis=1)
    return traj, fine_peak, amps


@pytest.mark.parametrize("dev", ["cantilever-1", "crab-leg-2"])
def test_evolve_block_is_the_numpy_tone_loop(dev: str) -> None:
    """A die's blocks through evolve_block against the numpy loop it replaced, same seeds:
    ring-up from rest, thermal kicks on the tone nearest each resonance, frequency noise,
    an unforced tone (set to its steady state), short blocks with their between-grid peaks;
    the same draws in the same order, so the trajectories agree to rounding."""
    from sim_backend._gyrodie import _stacked
    from sim_backend._stepping import evolve_block

    new = SimBench([dev], seed=11)
    old = SimBench([dev], seed=11)
    die_new, die_old = new.dies[dev], old.dies[dev]
    f0 = die_new.model.params.drive.f0_hz
    rng_new, rng_old = np.random.default_rng(4), np.random.default_rng(4)
    blocks = [
        ({"bottom": ElectrodeDrive(vdc_v=3.0, vac_pk_v=0.05, freq_hz=f0 * 1.0002, osc=0)}, 300),
        ({"bottom": ElectrodeDrive(vdc_v=3.0, vac_pk_v=0.05, freq_hz=f0 * 1.0002, osc=0)}, 20),
        ({"bottom": ElectrodeDrive(vac_pk_v=1.0, freq_hz=f0 / 2, osc=0),
          "side": ElectrodeDrive(vac_pk_v=1.0, freq_hz=f0 / 2, osc=0, phase_rad=0.5)}, 200),
        ({"bottom": ElectrodeDrive(vac_pk_v=1.0, freq_hz=f0 / 2, osc=0)}, 40),
    ]  # fmt: skip
    dt = 0.5e-3
    for drives, n in blocks:
        ref_traj, ref_fine, ref_amps = _evolve_numpy(die_old, dt, n, drives, rng_old)
        u, _ = die_new.model.static_state(drives)
        plan, c_diag = die_new._plan(drives, u)
        st = _stacked(plan)
        kt = 1.380649e-23 * (die_new.temp_c + 273.15)
        x_peak = np.abs(die_new.x).max(axis=0)
        moving = tuple(
            bool(st.forced[ai])
            or float(x_peak[ai])
            > 100.0 * math.sqrt(kt / die_new.model.params.stiffness_n_per_m(("z", "x")[ai]))
            for ai in range(2)
        )
        ys = die_new._advance_noise(n, dt, (moving[0], moving[1]))
        ys_in = np.zeros((0, 0)) if ys is None else np.ascontiguousarray(ys)
        kicks = rng_new.standard_normal((st.n_thermal, 2, n, 2)).view(np.complex128)[..., 0]
        p = die_new.model.params
        traj, fine, amps = evolve_block(
            die_new.x, st.tone_idx, st.w_tone, st.lam, st.vec, st.vinv, st.xss, st.thermal,
            dt, n, ys_in, np.array([p.drive.omega0_rad_s, p.sense.omega0_rad_s]),
            np.ascontiguousarray(kicks), c_diag, kt, die_new.model.m, 1e-6, 64,
        )  # fmt: skip
        assert st.n_thermal >= 1
        scale = float(np.abs(ref_traj).max())
        assert scale > 0
        np.testing.assert_allclose(traj, ref_traj, rtol=1e-9, atol=1e-12 * scale)
        np.testing.assert_allclose(fine, ref_fine, rtol=1e-9, atol=1e-12 * scale)
        np.testing.assert_allclose(amps, ref_amps, rtol=1e-9)
        np.testing.assert_allclose(die_new.x, die_old.x, rtol=1e-9, atol=1e-12 * scale)


def test_sample_block_and_point_stats_are_the_numpy_sampling_and_record() -> None:
    """The demodulator's sampling (times, grid indices, timestamps) and the sweeper's
    per-point means and deviations against the numpy code they replaced."""
    from sim_backend._stepping import point_stats, sample_block

    rng = np.random.default_rng(2)
    y = rng.standard_normal(400) + 1j * rng.standard_normal(400)
    t0, dt, period, cb = 12.345678, 0.5e-3 * 0.9999, 1.0 / 1800.0, 210e6
    first = t0 + 0.7 * dt
    n_s = math.floor((t0 + dt * y.size - first) / period + 1e-9) + 1
    ts = first + period * np.arange(n_s)
    idx = np.clip(np.floor((ts - t0) / dt + 1e-9).astype(int) - 1, 0, y.size - 1)
    ticks, xs, ys, last = sample_block(y, t0, dt, first, period, n_s, cb)
    np.testing.assert_array_equal(ticks, np.round(ts * cb).astype(np.uint64))
    np.testing.assert_array_equal(xs, y[idx].real)
    np.testing.assert_array_equal(ys, y[idx].imag)
    assert last == ts[-1]
    x, yy, f = xs[:57], ys[:57], 40e3 + 1e-3 * rng.standard_normal(57)
    stack = np.stack((x, yy, np.hypot(x, yy), np.arctan2(yy, x), f))
    mean = stack.mean(axis=1)
    std = np.sqrt(np.mean(np.abs(stack - mean[:, None]) ** 2, axis=1))
    out = point_stats(x, yy, f)
    np.testing.assert_allclose(out[:5], mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out[5:], std, rtol=1e-9)


def test_the_frequency_free_caches_follow_voltages_and_settings() -> None:
    """What the open-loop path now caches per voltage (statics, stiffness, forces, line
    gains) and per grid (the drives) gives what a fresh computation gives, also after the
    voltages change between calls, and a set between advances is seen."""
    bench = SimBench(["cantilever-1"], seed=2)
    die = bench.dies["cantilever-1"]
    model = die.model
    f0 = model.params.drive.f0_hz
    for vdc, f in ((3.0, f0), (1.0, f0 * 1.001), (3.0, f0 * 0.999), (0.0, f0 / 2)):
        drives = {"bottom": ElectrodeDrive(vdc_v=vdc, vac_pk_v=0.5, freq_hz=f, osc=0)}
        u, stuck = model.static_state(drives)
        assert (u, stuck) == model._static_state((drives["bottom"].mean_square_v2, 0.0), False)
        u["bottom"] = -1.0  # a caller's copy: the cache is not touched
        u, _ = model.static_state(drives)
        assert u["bottom"] > 0.0
        plan, _ = die._plan(drives, u)
        K, C, G = model.matrices(drives, u, die.rate_dps)
        for ti, w, _lam, _vec, _vinv, xss, _th in plan:
            tone = die.tones[ti]
            ref = np.linalg.solve(
                model.dynamic_matrix(w, K, C, G), model.tone_force(tone, drives, u)
            )
            np.testing.assert_allclose(xss, ref, rtol=1e-12, atol=1e-30)
    hf2 = bench.hf2
    att = hf2.attachments[0]
    o = att.electrodes["bottom"]
    hf2.set(f"sigouts/{o}/on", 1)
    hf2.set(f"sigouts/{o}/enables/{hf2.mixer_channel(o)}", 1)
    hf2.set(f"sigouts/{o}/amplitudes/{hf2.mixer_channel(o)}", 0.01)
    hf2.set("demods/0/enable", 1)
    bench.clock.sleep(0.05)
    hf2.advance()
    before = hf2.die_drives(att)["bottom"].vac_pk_v
    hf2.set(f"sigouts/{o}/amplitudes/{hf2.mixer_channel(o)}", 0.02)
    # the drives are cached per settings (compared by value): the write is seen at once
    assert hf2.die_drives(att)["bottom"].vac_pk_v == pytest.approx(2 * before, rel=1e-12)


def _bent_die_and_drive() -> tuple[Any, Any, dict[str, ElectrodeDrive], float]:
    """cantilever-1 at Q = 300 on a 20 V bias, 0.3 V pk at its bent resonance: an amplitude
    spring of ~0.47 of the damping (the resonance bent by half a linewidth)."""
    from dataclasses import replace

    from labgyro.catalog import device
    from sim_backend._gyro import GyroModel
    from sim_backend._gyro_params import GyroParams

    p = GyroParams.from_catalog(device("cantilever-1"))
    p = replace(p, drive=replace(p.drive, q=300.0), sense=replace(p.sense, q=300.0))
    f = GyroModel(p).mode_frequencies_hz({"bottom": ElectrodeDrive(20.0, 0.3, p.drive.f0_hz)})[0]
    return p, GyroModel(p), {"bottom": ElectrodeDrive(20.0, 0.3, f)}, f


def _evolve_piecewise(
    die: Any, dt: float, n: int, drives: dict[str, ElectrodeDrive], rng: Any = None
) -> Any:
    """GyroDie.evolve's bent-resonance path before the settled blocks (issue 19, engineer
    openstream): always pieces of a quarter decay time, each planned from its own start."""
    tau = die._consts()[0]
    piece = max(1, int(0.25 * tau / dt))
    parts = [die._evolve(dt, min(piece, n - i), drives, rng) for i in range(0, n, piece)]
    return np.concatenate([pt[0] for pt in parts], axis=2)


def _count_blocks(die: Any, monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Count the compiled blocks (``_evolve`` calls) ``die`` runs from now on."""
    calls = [0]
    inner = die._evolve

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        return inner(*args, **kwargs)

    monkeypatch.setattr(die, "_evolve", counted)
    return calls


def test_a_settled_bent_resonance_is_one_block_and_a_transient_is_pieces(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The settled-block shortcut against the quarter-decay-time pieces it replaces, on a
    resonance bent by half a linewidth (noise off: the two paths are deterministic).

    Steady state: ~10 blocks instead of 89 pieces, the envelope within 1e-5 of the piecewise
    path's (both round the spring to 1e-5 of the damping; the pieces dither between two
    quanta there). A drive step (0.6x the drive, +0.3 linewidth): the transient is pieces
    (the criterion bounds the spring's move from the modal offsets), within 1e-5 of the
    piecewise path; the same step in one block — what the shortcut would do if it were
    taken in the transient — misses the piecewise envelope by ~24 %.
    """
    from sim_backend._gyrodie import GyroDie

    p, model, d1, f = _bent_die_and_drive()
    new, ref, one = (GyroDie(p, thermomechanical=False) for _ in range(3))
    tau = 2 * p.drive.q / p.drive.omega0_rad_s
    dt = tau / 40  # a piece is 9 steps
    for die in (new, ref, one):
        _evolve_piecewise(die, dt, 2000, d1)  # 50 decay times: settled
    u, _ = model.static_state(d1)
    damping = new._consts()[1]
    a = 2 * abs(complex(new.x[0, 0]))
    assert abs(model.amplitude_springs(d1, u, (a, 0.0))[0]) > 0.4 * damping  # bent
    calls = _count_blocks(new, monkeypatch)
    traj_new, _ = new.evolve(dt, 800, d1, None)
    traj_ref = _evolve_piecewise(ref, dt, 800, d1)
    scale = float(np.abs(traj_ref).max())
    assert calls[0] <= 12  # 89 pieces before
    np.testing.assert_allclose(traj_new, traj_ref, rtol=0, atol=1e-5 * scale)

    d2 = {"bottom": ElectrodeDrive(20.0, 0.18, f * (1 + 0.3 / p.drive.q))}
    calls[0] = 0
    traj_new, _ = new.evolve(dt, 800, d2, None)
    traj_ref = _evolve_piecewise(ref, dt, 800, d2)
    traj_one, _ = one._evolve(dt, 800, d2, None)
    scale = float(np.abs(traj_ref).max())
    # the transient's first 5 decay times are quarter-decay-time pieces
    assert calls[0] >= 20
    np.testing.assert_allclose(traj_new, traj_ref, rtol=0, atol=1e-5 * scale)
    assert float(np.abs(traj_one - traj_ref).max()) > 0.1 * scale


def test_settled_blocks_with_every_noise_source_keep_the_orbits_motion(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """cantilever-1 at its catalog Q, pure AC at f0/2 on the bottom electrode at 1.5 V pk
    (a 3ω probe; the amplitude spring ~1e-2 of the damping), thermal kicks and frequency
    noise on: the settled motion is one block per 10 decay times (the noise moves the
    spring by ~0.06-0.09 of the plan's quantum, under the half quantum the shortcut
    allows), and its mean envelope is the piecewise path's within 1e-5 of it — the
    amplitude step of one spring quantum (1e-5 of the damping), which both paths round to —
    plus 3 sigma of the thermal scatter of two means (the draws are taken in another order:
    the realisations differ, the law does not)."""
    bench_new = SimBench(["cantilever-1"], seed=5)
    bench_ref = SimBench(["cantilever-1"], seed=5)
    die_new, die_ref = bench_new.dies["cantilever-1"], bench_ref.dies["cantilever-1"]
    p = die_new.model.params
    drives = {"bottom": ElectrodeDrive(vac_pk_v=1.5, freq_hz=p.drive.f0_hz / 2, osc=0)}
    tau = die_new._consts()[0]
    dt = tau / 24
    rng_new, rng_ref = np.random.default_rng(1), np.random.default_rng(1)
    for die, rng in ((die_new, rng_new), (die_ref, rng_ref)):
        die.evolve(dt, 24 * 30, drives, rng)  # 30 decay times: settled
    u, _ = die_new.model.static_state(drives)
    a = 2 * float(np.abs(die_new.x[:, 0]).max())
    dk = die_new.model.amplitude_springs(drives, u, (a, 0.0))[0]
    assert abs(dk) > 1e-3 * die_new._consts()[1]  # the spring matters: the split path
    calls = _count_blocks(die_new, monkeypatch)
    n = 24 * 40  # 40 decay times: 160 pieces
    traj_new, _ = die_new.evolve(dt, n, drives, rng_new)
    assert calls[0] <= 5

    traj_ref = _evolve_piecewise(die_ref, dt, n, drives, rng_ref)
    ti = int(np.abs(traj_ref[:, 0, -1]).argmax())
    amp_new, amp_ref = np.abs(traj_new[ti, 0]), np.abs(traj_ref[ti, 0])
    rel_sd = float(np.std(amp_ref) / amp_ref.mean())  # thermal: ~1.6e-5
    assert rel_sd > 0  # the kicks are on
    # two independent 40-decay-time means (~20 independent values each): 3 sigma of their
    # difference, plus the quantum's 1e-5
    tol = 1e-5 + 3.0 * math.sqrt(2.0 / 20.0) * rel_sd
    assert abs(float(amp_new.mean()) / float(amp_ref.mean()) - 1.0) < tol
