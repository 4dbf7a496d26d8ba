"""Closed loops on the simulated HF2LI: the compiled modal stepper against the open-loop path.

Both paths integrate the same die; the modal one (``fast_loops=True``) re-plans only per
poll, the open-loop one re-solves the die every loop step. They must agree on everything a
loop can show: where it locks, its noise, its dynamics, the PID's amplitude. Locks here use
the bench's own truth for the setpoint (the phase at the true natural frequency), so the
tracked frequency is compared with the true one without any fitting in between.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from labgyro.analysis import design_pll
from sim_backend import DieTruth, SimBench
from tests.sim_backend.conftest import circular_drive


def _bias_drive(bench: SimBench, out: int, vdc_die: float, vac_die: float, f_hz: float) -> None:
    h = bench.hf2
    g = bench.tabor.gain_v_per_v
    h.set(f"sigouts/{out}/on", 1)
    h.set(f"sigouts/{out}/range", 1.0)
    h.set(f"sigouts/{out}/offset", vdc_die / g)
    h.set(f"sigouts/{out}/enables/{6 + out}", 1)
    h.set(f"sigouts/{out}/amplitudes/{6 + out}", vac_die / g)
    h.set(f"oscs/{out}/freq", f_hz)


def _demod(bench: SimBench, d: int, osc: int, tc_s: float, rate_hz: float = 1800.0) -> None:
    h = bench.hf2
    h.set(f"demods/{d}/adcselect", 0)
    h.set(f"demods/{d}/oscselect", osc)
    h.set(f"demods/{d}/harmonic", 1)
    h.set(f"demods/{d}/order", 4)
    h.set(f"demods/{d}/timeconstant", tc_s)
    h.set(f"demods/{d}/rate", rate_hz)
    h.set(f"demods/{d}/enable", 1)


def _mean_z(bench: SimBench, d: int, dur_s: float = 0.5, n: int = 50) -> complex:
    zs = []
    for _ in range(n):
        bench.clock.sleep(dur_s / n)
        s = bench.hf2.sample_now(d)
        zs.append(complex(s["x"][0], s["y"][0]))
    return complex(np.mean(zs))


def _lock(
    bench: SimBench, pll: int, d: int, f0: float, q: float, bw_hz: float, range_hz: float
) -> float:
    """Measure the detected phase's slope at ``f0`` (a feedthrough may turn it over), settle
    at ``f0``, start PLL ``pll`` with the phase there as setpoint; returns its tc."""
    design = design_pll(f0, q, bandwidth_hz=bw_hz)
    _demod(bench, d, pll, design.tc_s)
    h = bench.hf2
    df = 0.05 * f0 / q
    ph = []
    for f in (f0 - df, f0 + df, f0):
        h.set(f"oscs/{pll}/freq", f)
        bench.clock.sleep(10 * design.tau_s + 20 * design.tc_s)
        ph.append(_mean_z(bench, d))
    slope = math.degrees(float(np.angle(ph[1] / ph[0]))) / (2 * df)
    design = design_pll(f0, q, bandwidth_hz=bw_hz, plant_gain_deg_per_hz=-slope)
    z0 = ph[2]
    h.set(f"plls/{pll}/adcselect", 0)
    h.set(f"plls/{pll}/harmonic", 1)
    h.set(f"plls/{pll}/order", design.order)
    h.set(f"plls/{pll}/timeconstant", design.tc_s)
    h.set(f"plls/{pll}/setpoint", math.degrees(math.atan2(z0.imag, z0.real)))
    h.set(f"plls/{pll}/freqcenter", f0)
    h.set(f"plls/{pll}/freqrange", range_hz)
    h.set(f"plls/{pll}/p", design.p_hz_per_deg)
    h.set(f"plls/{pll}/i", design.i_hz2_per_deg)
    h.set(f"plls/{pll}/enable", 1)
    return design.tc_s


def _track(bench: SimBench, pll: int, dur_s: float, poll_s: float = 0.05) -> np.ndarray:
    f = []
    t_end = bench.clock.now() + dur_s
    while bench.clock.now() < t_end - 1e-12:
        bench.clock.sleep(poll_s)
        bench.hf2.advance()
        f.append(float(bench.hf2.nodes.values[f"oscs/{pll}/freq"]))
    return np.array(f)


def _cantilever(fast: bool, seed: int = 4) -> tuple[SimBench, DieTruth]:
    bench = SimBench(["cantilever-1"], seed=seed)
    bench.hf2.fast_loops = fast
    spec_vpi = bench.dies["cantilever-1"].params.static_pull_in_v("bottom")
    truth0 = bench.truth("cantilever-1")
    _bias_drive(bench, 0, 0.2 * spec_vpi, 0.5e-3, truth0["f_drive_hz"])
    bench.hf2.set("zctrls/0/tamp/0/currentgain", 1e6)
    return bench, bench.truth("cantilever-1")


@pytest.mark.parametrize("fast", [True, False])
def test_pll_tracks_the_true_natural_frequency(fast: bool) -> None:
    bench, truth = _cantilever(fast)
    f0, q = truth["f_drive_hz"], truth["q"]
    _lock(bench, 0, 0, f0, q, bw_hz=10.0, range_hz=20 * f0 / q)
    _track(bench, 0, 0.5)
    assert bench.hf2.nodes.values["plls/0/locked"] == 1
    f = _track(bench, 0, 4.0)
    truth = bench.truth("cantilever-1")
    # the loop correlates samples over 1/(2π BW): about π BW T independent ones
    sem = f.std() / math.sqrt(math.pi * 10.0 * 4.0)
    assert abs(f.mean() - truth["f_drive_bent_hz"]) < max(4 * sem, 1e-3)
    assert bench.hf2.nodes.values["plls/0/locked"] == 1
    if fast:
        assert bench.hf2.fastloop.last_decline == ""


def test_both_paths_agree_on_noise_and_step_response() -> None:
    stats = {}
    for fast in (True, False):
        bench, truth = _cantilever(fast, seed=11)
        f0, q = truth["f_drive_hz"], truth["q"]
        _lock(bench, 0, 0, f0, q, bw_hz=5.0, range_hz=20 * f0 / q)
        _track(bench, 0, 0.6)
        before = _track(bench, 0, 1.5, poll_s=0.01)
        bench.set_die_temperature(None, 32.0)  # a frequency step of about -0.6 Hz
        f_expect = bench.truth("cantilever-1")["f_drive_bent_hz"]
        after = _track(bench, 0, 1.0, poll_s=0.01)
        frac = (after - before.mean()) / (f_expect - before.mean())
        t = 0.01 * np.arange(1, after.size + 1)
        smooth = np.convolve(frac, np.ones(5) / 5, mode="same")
        t63 = t[np.flatnonzero(smooth >= 1 - math.exp(-1))[0]]
        stats[fast] = (before.std(), t63, after[-40:].mean() - f_expect)
    (std_f, t63_f, off_f), (std_s, t63_s, off_s) = stats[True], stats[False]
    assert 0.7 < std_f / std_s < 1.4
    # a first-order closed loop rises to 63 % in 1/(2π BW) = 32 ms at 5 Hz
    for t63 in (t63_f, t63_s):
        assert 0.6 / (2 * math.pi * 5.0) < t63 < 1.6 / (2 * math.pi * 5.0)
    assert abs(t63_f - t63_s) < 0.02
    assert abs(off_f) < 5 * std_f / math.sqrt(math.pi * 5 * 0.4)
    assert abs(off_s) < 5 * std_s / math.sqrt(math.pi * 5 * 0.4)


@pytest.mark.parametrize("fast", [True, False])
def test_pid_holds_the_amplitude(fast: bool) -> None:
    bench, truth = _cantilever(fast, seed=5)
    f0, q = truth["f_drive_hz"], truth["q"]
    _lock(bench, 0, 0, f0, q, bw_hz=10.0, range_hz=20 * f0 / q)
    _track(bench, 0, 0.3)
    r0 = abs(_mean_z(bench, 0, 0.3))
    h = bench.hf2
    amp_hf2 = float(h.nodes.values["sigouts/0/amplitudes/6"])  # fraction of the 1 V range
    # AGC: R of demod 0 -> output 0 amplitude; target 1.5x the present R
    tau = q / (math.pi * f0)
    k_i = 1.0 / (tau * r0 / amp_hf2) / 4.0  # integral gain for a loop ~4 tau slow
    h.set("pids/0/input", 2)
    h.set("pids/0/inputchannel", 0)
    h.set("pids/0/output", 0)
    h.set("pids/0/setpoint", 1.5 * r0)
    h.set("pids/0/center", amp_hf2)
    h.set("pids/0/range", 2.0 * amp_hf2)
    h.set("pids/0/p", 0.0)
    h.set("pids/0/i", k_i)
    h.set("pids/0/enable", 1)
    _track(bench, 0, 40 * tau)
    r1 = abs(_mean_z(bench, 0, 0.5))
    amp1 = float(h.nodes.values["sigouts/0/amplitudes/6"])
    assert r1 == pytest.approx(1.5 * r0, rel=0.01)
    # R is linear in the drive amplitude (the motional part dominates): about 1.5x
    assert amp1 / amp_hf2 == pytest.approx(1.5, rel=0.05)
    assert abs(float(h.nodes.values["pids/0/error"])) < 0.02 * r0
    assert h.nodes.values["plls/0/locked"] == 1


def test_pid_on_an_unsimulated_output_is_refused() -> None:
    bench, _ = _cantilever(True)
    bench.hf2.set("pids/1/output", 2)  # oscillator frequency
    with pytest.raises(RuntimeError, match="nothing was enabled"):
        bench.hf2.set("pids/1/enable", 1)
    assert bench.hf2.nodes.values["pids/1/enable"] == 0


@pytest.mark.parametrize("fast", [True, False])
def test_lock_is_lost_when_the_resonance_leaves_the_range(fast: bool) -> None:
    bench, truth = _cantilever(fast, seed=6)
    f0, q = truth["f_drive_hz"], truth["q"]
    range_hz = 0.1 * f0 / q  # 2.2 Hz
    _lock(bench, 0, 0, f0, q, bw_hz=10.0, range_hz=range_hz)
    _track(bench, 0, 0.3)
    assert bench.hf2.nodes.values["plls/0/locked"] == 1
    bench.set_die_temperature(None, 90.0)  # about -4.2 Hz: out of the range
    f = _track(bench, 0, 0.5)
    assert bench.hf2.nodes.values["plls/0/locked"] == 0
    assert f[-1] == pytest.approx(f0 - range_hz, abs=1e-6)  # held at the range's edge


@pytest.mark.parametrize("fast", [True, False])
def test_lock_is_lost_when_the_drive_goes_off(fast: bool) -> None:
    bench, truth = _cantilever(fast, seed=8)
    f0, q = truth["f_drive_hz"], truth["q"]
    _lock(bench, 0, 0, f0, q, bw_hz=10.0, range_hz=2 * f0 / q)
    _track(bench, 0, 0.3)
    assert bench.hf2.nodes.values["plls/0/locked"] == 1
    bench.hf2.set("sigouts/0/enables/6", 0)
    _track(bench, 0, 0.5)
    assert bench.hf2.nodes.values["plls/0/locked"] == 0


def test_dual_mode_tracking_follows_the_split() -> None:
    bench = SimBench(["cantilever-1"], seed=7)
    truth = bench.truth("cantilever-1")
    p = bench.dies["cantilever-1"].params
    _bias_drive(bench, 0, 0.2 * p.static_pull_in_v("bottom"), 0.5e-3, truth["f_drive_hz"])
    # the sidewall electrode transduces weakly: at 50 % of its pull-in the motional current
    # is comparable to the feedthrough (at 20 % the phase moves by only 10° through the
    # resonance), and the bias softens the sense mode far from the drive mode
    _bias_drive(bench, 1, 0.5 * p.static_pull_in_v("side"), 0.5e-3, truth["f_sense_hz"])
    bench.hf2.set("zctrls/0/tamp/0/currentgain", 1e6)
    truth = bench.truth("cantilever-1")
    fd, fs = truth["f_drive_hz"], truth["f_sense_hz"]
    assert abs(fd - fs) > 10 * fd / truth["q"]  # resolved modes
    _lock(bench, 0, 0, fd, truth["q"], bw_hz=2.0, range_hz=5 * fd / truth["q"])
    _lock(bench, 1, 3, fs, truth["q_sense"], bw_hz=2.0, range_hz=5 * fs / truth["q_sense"])
    _track(bench, 0, 0.5)
    offsets: dict[float, tuple[float, float]] = {}
    for rate in (0.0, 1500.0, -1500.0):
        bench.set_rate(None, rate)
        _track(bench, 0, 1.0)
        f: dict[int, list[float]] = {0: [], 1: []}
        for _ in range(80):
            bench.clock.sleep(0.05)
            bench.hf2.advance()
            for k in (0, 1):
                f[k].append(float(bench.hf2.nodes.values[f"oscs/{k}/freq"]))
        t = bench.truth("cantilever-1")
        assert bench.hf2.nodes.values["plls/0/locked"] == 1
        assert bench.hf2.nodes.values["plls/1/locked"] == 1
        offsets[rate] = (
            float(np.mean(f[0]) - t["f_drive_bent_hz"]),
            float(np.mean(f[1]) - t["f_sense_bent_hz"]),
        )
    assert abs(offsets[0.0][0]) < 0.015 and abs(offsets[0.0][1]) < 0.015
    # Under rotation the Coriolis force moves each mode's tone along the other axis too, and
    # single-port detection adds that current (through the other biased electrode) at ±90°:
    # a rate-odd phase shift of the lock point (tens of mHz here). It cancels between +Ω
    # and −Ω, which is why the rate protocol runs both signs.
    for k in (0, 1):
        assert abs(offsets[1500.0][k]) < 0.08 and abs(offsets[-1500.0][k]) < 0.08
        assert abs(offsets[1500.0][k] + offsets[-1500.0][k]) / 2 < 0.015
    assert bench.hf2.fastloop.last_decline == ""


@pytest.fixture(scope="module")
def dual_locked() -> SimBench:
    """Both modes of the cantilever PLL-tracked (as in the test above), at rest."""
    bench = SimBench(["cantilever-1"], seed=9)
    truth = bench.truth("cantilever-1")
    p = bench.dies["cantilever-1"].params
    _bias_drive(bench, 0, 0.2 * p.static_pull_in_v("bottom"), 0.5e-3, truth["f_drive_hz"])
    _bias_drive(bench, 1, 0.5 * p.static_pull_in_v("side"), 0.5e-3, truth["f_sense_hz"])
    bench.hf2.set("zctrls/0/tamp/0/currentgain", 1e6)
    truth = bench.truth("cantilever-1")
    fd, fs = truth["f_drive_hz"], truth["f_sense_hz"]
    _lock(bench, 0, 0, fd, truth["q"], bw_hz=2.0, range_hz=5 * fd / truth["q"])
    _lock(bench, 1, 3, fs, truth["q_sense"], bw_hz=2.0, range_hz=5 * fs / truth["q_sense"])
    _track(bench, 0, 0.5)
    return bench


def test_a_rippled_table_rate_is_followed_at_every_step_without_replanning(
    dual_locked: SimBench, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A table ramp with a 10 Hz ripple: the compiled loops take the rate at every step
    (the plan holds ``δΩ ∂Λ/∂Ω``), track both modes where a held rate puts them, and
    re-plan only per poll or every RATE_REPLAN_DPS of ramp, not per 10 ms rate piece."""
    from sim_backend.zi import _fastloop

    bench = dual_locked
    h = bench.hf2
    t_start = bench.clock.now()
    ramp_s, top_dps = 0.5, 1500.0

    def rate(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float) - t_start
        base = top_dps * np.clip(t / ramp_s, 0.0, 1.0)
        return base + 0.5 * np.sin(2 * math.pi * 10.0 * t)

    plans: list[float] = []
    real_plan = _fastloop.FastLoop._plan

    def counted_plan(self: _fastloop.FastLoop, *a: Any) -> Any:
        plans.append(h.t_s)
        return real_plan(self, *a)

    monkeypatch.setattr(_fastloop.FastLoop, "_plan", counted_plan)
    h.rate_source = rate
    try:
        _track(bench, 0, ramp_s + 1.0, poll_s=0.1)
        n_plans = len(plans)
        f: dict[int, list[float]] = {k: [] for k in (0, 1)}
        for _ in range(40):
            bench.clock.sleep(0.05)
            h.advance()
            for k in (0, 1):
                f[k].append(float(h.nodes.values[f"oscs/{k}/freq"]))
        die_rate = bench.dies["cantilever-1"].rate_dps
    finally:
        h.rate_source = None
    assert h.fastloop.last_decline == ""
    assert die_rate == pytest.approx(float(rate(np.array([h.t_s]))[0]), abs=0.02)
    # one plan per poll (15) and per RATE_REPLAN_DPS of the ramp (75); the ripple adds none
    # (the rate pieces of the open-loop path would be 150 over the 1.5 s)
    assert n_plans <= 15 + top_dps / _fastloop.RATE_REPLAN_DPS + 5
    tracked = {k: float(np.mean(f[k])) for k in (0, 1)}
    # the same die at the rate held (no ripple, the plan at the rate): where the loops sit
    bench.set_rate(None, top_dps)
    _track(bench, 0, 1.0)
    held: dict[int, list[float]] = {k: [] for k in (0, 1)}
    for _ in range(40):
        bench.clock.sleep(0.05)
        h.advance()
        for k in (0, 1):
            held[k].append(float(h.nodes.values[f"oscs/{k}/freq"]))
    for k in (0, 1):
        sem = np.std(held[k]) / math.sqrt(math.pi * 2.0 * 2.0)
        assert abs(tracked[k] - np.mean(held[k])) < max(5 * sem, 2e-3)
    assert h.nodes.values["plls/0/locked"] == 1 and h.nodes.values["plls/1/locked"] == 1


def _large_drive(fast: bool, agc_target: float | None = None) -> tuple[float, float, float, str]:
    """Cantilever at a 0.1 V drive (two-factor current lines above 1e-4 of the signal, a
    resonance bent by the amplitude spring), PLL locked; with ``agc_target`` a PID then
    holds R at that multiple of the locked R on the same output. Returns (mean PLL
    frequency, its standard error, drive amplitude over the locked one, last decline)."""
    bench = SimBench(["cantilever-1"], seed=12)
    h = bench.hf2
    h.fast_loops = fast
    vpi = bench.dies["cantilever-1"].params.static_pull_in_v("bottom")
    truth = bench.truth("cantilever-1")
    _bias_drive(bench, 0, 0.2 * vpi, 0.1, truth["f_drive_hz"])
    h.set("zctrls/0/tamp/0/currentgain", 1e4)
    truth = bench.truth("cantilever-1")
    f0, q = truth["f_drive_bent_hz"], truth["q"]
    _lock(bench, 0, 0, f0, q, bw_hz=10.0, range_hz=20 * f0 / q)
    _track(bench, 0, 0.6)
    amp0 = float(h.nodes.values["sigouts/0/amplitudes/6"])
    if agc_target is not None:
        r0 = abs(_mean_z(bench, 0, 0.3))
        tau = q / (math.pi * f0)
        settings = {"input": 2, "inputchannel": 0, "output": 0, "setpoint": agc_target * r0,
                    "center": amp0, "range": 0.5 * amp0, "p": 0.0,
                    "i": 1.0 / (tau * r0 / amp0) / 4.0, "enable": 1}  # fmt: skip
        for key, val in settings.items():
            h.set(f"pids/0/{key}", val)
        _track(bench, 0, 40 * tau)
    f = _track(bench, 0, 0.5, poll_s=0.01)
    assert h.nodes.values["plls/0/locked"] == 1
    sem = float(f.std()) / math.sqrt(math.pi * 10.0 * 0.5)
    amp = float(h.nodes.values["sigouts/0/amplitudes/6"]) / amp0
    return float(f.mean()), sem, amp, h.fastloop.last_decline


def test_two_factor_lines_run_compiled_and_agree_with_the_open_loop_path() -> None:
    """At a large drive the lines with two displacement factors are evaluated exactly at
    every step and the amplitude spring follows the motion at every step: the compiled
    path and the open-loop path lock at the same frequency (the setpoint is the phase at
    the linear resonance, not the bent peak) with the same noise. (With the spring held
    per poll the compiled noise was 4.8x the open-loop path's: the spring's delay in the
    amplitude-to-frequency path of a PLL on a bent resonance.)"""
    f_fast, sem_fast, _, why = _large_drive(True)
    f_open, sem_open, _, _ = _large_drive(False)
    assert why == ""
    assert abs(f_fast - f_open) < 4 * math.hypot(sem_fast, sem_open)
    assert 0.5 < sem_fast / sem_open < 2.0


def test_an_agc_on_two_factor_lines_runs_compiled_and_agrees_with_the_open_loop_path() -> None:
    """The AGC raises R by 20 % on the bent resonance: the drive, hence the amplitude spring
    and the electrostatic spring of ⟨V²⟩, move; the PLL follows the resonance down by about
    5 Hz. Both paths agree on the amplitude the PID settles at, the tracked frequency and
    its noise; the compiled path does not decline."""
    f_fast, sem_fast, amp_fast, why = _large_drive(True, agc_target=1.2)
    f_open, sem_open, amp_open, _ = _large_drive(False, agc_target=1.2)
    f_lock, _, _, _ = _large_drive(True)
    assert why == ""
    assert f_lock - f_fast > 2.0  # the resonance moved with the amplitude
    assert abs(f_fast - f_open) < 4 * math.hypot(sem_fast, sem_open)
    assert 0.5 < sem_fast / sem_open < 2.0
    assert amp_fast == pytest.approx(amp_open, rel=2e-3)


def test_an_over_range_input_clips_alike_on_both_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """A locked PLL, then the input range dropped to a third of the input's peak: both paths
    see the clipped sine's fundamental (the same factor of the unclipped R), latch
    ``status/flags/adcclip/0`` and keep tracking (clipping keeps the phase); the compiled
    path does it in the kernel (no fallback to the open-loop steps)."""
    from sim_backend.zi._fastloop import FastLoop

    runs: list[int] = []
    original = FastLoop._run

    def counted(self: FastLoop, *args: Any) -> None:
        runs.append(1)
        original(self, *args)

    monkeypatch.setattr(FastLoop, "_run", counted)
    out: dict[bool, tuple[float, float, float]] = {}
    for fast in (True, False):
        bench, truth = _cantilever(fast, seed=5)
        f0, q = truth["f_drive_hz"], truth["q"]
        _lock(bench, 0, 0, f0, q, bw_hz=10.0, range_hz=20 * f0 / q)
        _track(bench, 0, 0.5)
        r_free = abs(_mean_z(bench, 0, 0.3, 30))
        assert bench.hf2.get("status/flags/adcclip/0") == 0
        peak = bench.hf2.input_peak_v(0)
        bench.hf2.set("sigins/0/range", peak / 3.0)
        runs.clear()
        f = _track(bench, 0, 0.5)
        r_clip = abs(_mean_z(bench, 0, 0.3, 30))
        if fast:
            assert runs, "the compiled stepper did not run while the input clipped"
            assert bench.hf2.fastloop.last_decline == ""
        r = 1.0 / 3.0
        expect = (2.0 / math.pi) * (math.asin(r) + r * math.sqrt(1.0 - r * r))
        assert r_clip / r_free == pytest.approx(expect, rel=0.03)
        assert bench.hf2.get("status/flags/adcclip/0") == 1  # latched ...
        assert bench.hf2.nodes.values["plls/0/locked"] == 1
        tail = f[f.size // 2 :]  # the last 0.25 s: about pi BW T = 8 independent samples
        out[fast] = (tail.mean(), r_clip / r_free, tail.std() / math.sqrt(math.pi * 10.0 * 0.25))
    # same lock point within the two means' noise (a 26 mrad phase error would move it by
    # 0.28 Hz = 4 sigma here); the clipped fundamental within 2 %
    assert abs(out[True][0] - out[False][0]) < 4 * math.hypot(out[True][2], out[False][2])
    assert out[True][1] == pytest.approx(out[False][1], rel=0.02)


def test_the_clip_watch_counts_the_motions_share_of_the_peak_not_the_feedthrough() -> None:
    """An input is *near* its range (short chunks, the clip factor re-read every
    CLIP_WATCH_S) when the motion ``1/NEAR_RANGE`` times larger would reach it: a motional
    signal from NEAR_RANGE of the range on (as before), a steady feedthrough at 90 % of the
    range only when the motion's share leaves less than that margin."""
    from sim_backend.zi._fastloop import NEAR_RANGE

    bench, truth = _cantilever(True, seed=5)
    h = bench.hf2
    f0, q = truth["f_drive_hz"], truth["q"]
    _lock(bench, 0, 0, f0, q, bw_hz=10.0, range_hz=20 * f0 / q)
    _track(bench, 0, 0.2)
    die = bench.dies["cantilever-1"]
    peak = h.input_peak_v(0)
    x = die.x.copy()
    die.x[:] = 0.0
    static = h.input_peak_v(0)  # the feedthrough alone
    die.x[:] = x / NEAR_RANGE
    scaled = h.input_peak_v(0)  # the motion 1/NEAR_RANGE times larger
    die.x[:] = x
    assert h.input_peak_v(0, motion_scale=1.0 / NEAR_RANGE) == pytest.approx(scaled, rel=1e-12)
    assert h.input_peak_v(0, motion_scale=1.0) == peak
    assert static < peak < scaled
    d_input = np.array([0])
    # a range just above the scaled peak: not near, although the peak is over NEAR_RANGE
    h.set("sigins/0/range", scaled * 1.01)
    h._last_peak_v[0] = peak
    factor, near = h.fastloop._clip_state(d_input)
    assert peak > NEAR_RANGE * scaled * 1.01 and not near and factor[0] == 1.0
    # just below: the doubled motion would clip, so near
    h.set("sigins/0/range", scaled * 0.99)
    factor, near = h.fastloop._clip_state(d_input)
    assert near and factor[0] == 1.0
    # a clipping input is always near
    h.set("sigins/0/range", peak * 0.5)
    factor, near = h.fastloop._clip_state(d_input)
    assert near and factor[0] < 1.0


def test_an_orbits_amplitude_spring_is_its_motion_on_the_compiled_path_too() -> None:
    """Issue 16: a circular orbit at 1500 deg/s (both electrodes on oscillator 0, 45 deg
    apart, the sidewall's 3.5 V tuning DC making its amplitude spring large), the frequency
    held by a PLL without gain, no noise. The compiled stepper settles on the model's
    steady state, whose spring takes each axis's amplitude from the phasor sum of its two
    same-frequency tones; had the kernel kept the largest tone (85 % of the motion here)
    its orbit would sit 5.6e-4 (relative) away and its frequency 4 mHz higher."""
    from sim_backend import HF2Noise, dominant_amplitudes

    rate = 1500.0
    bench = SimBench(
        ["cantilever-1"],
        seed=0,
        hf2_options=("PLL", "PID", "MF"),
        thermomechanical=False,
        frequency_noise=False,
        noise=HF2Noise(0.0, 0.0),
    )
    try:
        die = bench.dies["cantilever-1"]
        f_orbit = 2.0 * circular_drive(bench, rate)  # matched under the drive's mean squares
        h = bench.hf2
        die.rate_dps = rate
        _demod(bench, 0, 0, 1e-3)
        h.set("demods/0/harmonic", 3)
        for node, val in (("adcselect", 0), ("harmonic", 3), ("order", 4), ("timeconstant", 1e-3),
                          ("setpoint", 0.0), ("freqcenter", f_orbit / 2), ("freqrange", 1.0),
                          ("p", 0.0), ("i", 0.0), ("enable", 1)):  # fmt: skip
            h.set(f"plls/0/{node}", val)
        tau_s = die.params.drive.q / (math.pi * f_orbit)
        for _ in range(40):
            bench.clock.sleep(tau_s)
            h.advance()
        assert h.fastloop.last_decline == ""
        drives = h.die_drives(h.attachments[0])
        frames = die.model.phasor_frames(drives)
        ss = die.model.steady_state(drives, rate)
        assert np.abs(die.x - ss.x).max() <= 1e-8 * np.abs(ss.x).max()
        coherent = np.array(dominant_amplitudes(die.x, frames))
        assert np.all(np.array(dominant_amplitudes(die.x)) < 0.9 * coherent)
    finally:
        bench.close()
