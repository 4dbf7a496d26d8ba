"""The compiled closed loop's plan reuse: a plan run away from the frequency or the table
rate it was taken at, at the edge of its window, against the model's exact steady state.

No noise anywhere (die, HF2TA, input), the PLL without gain (its frequency is its centre):
the stepper's state after forty decay times is its steady state, which
:meth:`GyroModel.steady_state` gives exactly for the settings and the rate the loop runs at.
A fresh plan reaches it to ~1e-12; a plan reused within its window to the window's stated
error; a plan whose reuse ignored what moved (a stale one) would sit far away.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from sim_backend import HF2Noise, SimBench
from sim_backend.zi import _fastloop
from tests.sim_backend.conftest import circular_drive


def _quiet_bench(options: tuple[str, ...] = ("PLL", "PID")) -> SimBench:
    return SimBench(
        ["cantilever-1"],
        seed=0,
        hf2_options=options,
        thermomechanical=False,
        frequency_noise=False,
        noise=HF2Noise(0.0, 0.0),
    )


def _pll_without_gain(bench: SimBench, harmonic: int, f_osc_hz: float) -> None:
    """Demodulator 0 and PLL 0 on oscillator 0, P = I = 0: the oscillator sits at its centre."""
    h = bench.hf2
    for node, val in (("adcselect", 0), ("oscselect", 0), ("harmonic", harmonic), ("order", 4),
                      ("timeconstant", 1e-3), ("rate", 1800.0), ("enable", 1)):  # fmt: skip
        h.set(f"demods/0/{node}", val)
    for node, val in (("adcselect", 0), ("harmonic", harmonic), ("order", 4),
                      ("timeconstant", 1e-3), ("setpoint", 0.0), ("freqcenter", f_osc_hz),
                      ("freqrange", 1.0), ("p", 0.0), ("i", 0.0), ("enable", 1)):  # fmt: skip
        h.set(f"plls/0/{node}", val)


def _linear_drive(bench: SimBench) -> float:
    """The 1ω scheme on the bottom electrode (20 % of pull-in, 0.5 mV AC) at the drive
    mode's frequency; returns that frequency."""
    h = bench.hf2
    die = bench.dies["cantilever-1"]
    g = bench.tabor.gain_v_per_v
    f0 = float(bench.truth("cantilever-1")["f_drive_hz"])
    for node, val in (("on", 1), ("range", 1.0), ("enables/6", 1), ("amplitudes/6", 0.5e-3 / g),
                      ("offset", 0.2 * die.params.static_pull_in_v("bottom") / g)):  # fmt: skip
        h.set(f"sigouts/0/{node}", val)
    h.set("zctrls/0/tamp/0/currentgain", 1e6)
    h.set("oscs/0/freq", f0)
    return f0


def _settle(bench: SimBench, f_hz: float, decays: int = 40) -> None:
    tau_s = bench.dies["cantilever-1"].params.drive.q / (math.pi * f_hz)
    for _ in range(decays):
        bench.clock.sleep(tau_s)
        bench.hf2.advance()


def _steady_state_error(bench: SimBench, rate_dps: float) -> float:
    """The die's state against the model's steady state at the present settings, relative."""
    die = bench.dies["cantilever-1"]
    drives = bench.hf2.die_drives(bench.hf2.attachments[0])
    ss = die.model.steady_state(drives, rate_dps).x
    return float(np.abs(die.x - ss).max() / np.abs(ss).max())


def _counting_plans(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    plans: list[float] = []
    real = _fastloop.FastLoop._plan

    def counted(self: _fastloop.FastLoop, demods: list[int], dt: float) -> object:
        plans.append(self.hf2.t_s)
        return real(self, demods, dt)

    monkeypatch.setattr(_fastloop.FastLoop, "_plan", counted)
    return plans


def test_the_frame_shift_error_is_the_slow_flows_own() -> None:
    """The bound's error term is exact: a mode's eigenvalue of ``Λ(ω+δ)`` against the plan's
    shifted one, ``λ(ω) − jδ``, for the resonant and the off-resonant mode, from 0.1 to 10 Hz
    of shift (first order in the eigenvectors' change, 1e-3 of the error here)."""
    bench = _quiet_bench()
    try:
        f0 = _linear_drive(bench)
        die = bench.dies["cantilever-1"]
        drives = bench.hf2.die_drives(bench.hf2.attachments[0])
        u, _ = die.model.static_state(drives)
        kcg = die.model.matrices(drives, u, 0.0)
        w = 2 * math.pi * f0
        lam, vec = np.linalg.eig(die.model.slow_flow(w, *kcg))
        kappa = np.diag(np.linalg.inv(vec) @ kcg[0] @ vec) / die.model.m
        for df_hz in (0.1, 1.0, 10.0):
            d_w = 2 * math.pi * df_hz
            lam_new = np.linalg.eigvals(die.model.slow_flow(w + d_w, *kcg))
            exact = np.array([lam_new[np.argmin(np.abs(lam_new - (lm - 1j * d_w)))] for lm in lam])
            exact = exact - (lam - 1j * d_w)
            est = _fastloop._frame_shift_error_rad_s(kappa, np.full(2, w), np.full(2, d_w))
            assert np.abs(est - exact).max() <= 1e-3 * np.abs(exact).max()
            assert np.abs(exact).max() > 0.0
    finally:
        bench.close()


def _edge_df_hz(plan: _fastloop._Plan, f1_hz: float) -> float:
    """The largest shift of oscillator 0 that :func:`_frame_shift_ok` lets ``plan`` take."""
    lo, hi = 0.0, 10.0 * _fastloop.REUSE_FREQ_REL * plan.f_osc[0]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        ok = _fastloop._frame_shift_ok(plan, (plan.f_osc[0] + mid, f1_hz))
        lo, hi = (mid, hi) if ok else (lo, mid)
    return lo


@pytest.mark.parametrize(
    ("scheme", "rate_dps", "measured"), [("1w", 0.0, 1e-6), ("circular", 1500.0, 1.5e-5)]
)
def test_a_plan_at_the_frequency_windows_edge_is_the_fresh_plans_state(
    monkeypatch: pytest.MonkeyPatch, scheme: str, rate_dps: float, measured: float
) -> None:
    """A plan taken at the oscillator's frequency and reused at the edge of its window (the
    oscillator moved by the largest shift the window allows, ~0.4 Hz at 40 kHz): the die's
    steady state is the model's within the window's stated error — the forcing off by
    REUSE_FREQ_REL, a mode's eigenvalue by REUSE_TOL_HZ plus REUSE_FREQ_REL of its distance
    from its undisturbed frequency (the orbit's: its Coriolis shift, 4.2 Hz at 1500 °/s) —
    and a shift 1.5 times the edge is re-planned. The 1ω drive at rest and the circular
    orbit at 1500 °/s (the PLL on its 3ω current)."""
    bench = _quiet_bench(("PLL", "PID", "MF"))
    try:
        bench.dies["cantilever-1"].rate_dps = rate_dps
        if scheme == "1w":
            f_osc = _linear_drive(bench)
            _pll_without_gain(bench, 1, f_osc)
        else:
            f_osc = circular_drive(bench, rate_dps)
            _pll_without_gain(bench, 3, f_osc)
        _settle(bench, f_osc)
        assert _steady_state_error(bench, rate_dps) < 1e-9  # a fresh plan
        assert bench.hf2.fastloop._kept is not None
        plan = bench.hf2.fastloop._kept[1]
        df = _edge_df_hz(plan, float(bench.hf2.nodes.values["oscs/1/freq"]))
        assert df > 2e-6 * f_osc  # wider than the former fixed 80 mHz at 40 kHz
        plans = _counting_plans(monkeypatch)
        bench.hf2.set("plls/0/freqcenter", f_osc + 0.999 * df)
        _settle(bench, f_osc)
        assert plans == []  # reused all along
        gamma = math.pi * f_osc / bench.dies["cantilever-1"].params.drive.q
        tol = 2 * _fastloop.REUSE_FREQ_REL + 2 * math.pi * _fastloop.REUSE_TOL_HZ / gamma
        err = _steady_state_error(bench, rate_dps)
        assert 1e-8 < err <= tol  # reused (a fresh plan: 1e-12), within the stated bound
        # measured, linear in the shift: 1ω 4.5e-7 at its 0.40 Hz edge (a window four times
        # as wide, 1.6e-6 at its 1.47 Hz edge, fails this); the orbit 9.8e-6 at its 0.20 Hz
        # edge (of the oscillator at f0/2), the forcing's F/(2jωm) held at the plan's ω
        assert err <= measured
        bench.hf2.set("plls/0/freqcenter", f_osc + 1.5 * df)
        _settle(bench, f_osc, decays=2)
        assert len(plans) == 1
    finally:
        bench.close()


@pytest.mark.parametrize("scheme", ["1w", "circular"])
def test_a_plan_at_the_rate_windows_edge_is_the_fresh_plans_state(scheme: str) -> None:
    """At 1500 °/s, every plan taken RATE_REPLAN_DPS below the rate the table turns at (the
    kernel holds the departure as ``δΩ ∂Λ/∂Ω``): the steady state is the model's at the
    true rate within 1e-6 (measured 1.6e-8 for the 1ω drive, 6.8e-8 for the orbit, whose
    Coriolis shift at 100 °/s is 0.28 Hz: a plan that held the rate it was taken at would
    sit ~1e-1 away)."""
    rate = 1500.0
    bench = _quiet_bench(("PLL", "PID", "MF"))
    try:
        bench.dies["cantilever-1"].rate_dps = rate
        if scheme == "1w":
            f_osc = _linear_drive(bench)
            _pll_without_gain(bench, 1, f_osc)
        else:
            f_osc = circular_drive(bench, rate)
            _pll_without_gain(bench, 3, f_osc)
        edge = rate - _fastloop.RATE_REPLAN_DPS

        def table(t: np.ndarray) -> np.ndarray:
            # a poll's first sample (the plan's rate) at the edge, every step at the rate
            t = np.asarray(t, dtype=float)
            return np.full(t.shape, edge if t.size == 1 else rate)

        source: Callable[[np.ndarray], np.ndarray] = table
        bench.hf2.rate_source = source
        _settle(bench, f_osc)
        assert bench.hf2.fastloop._kept is not None
        assert bench.hf2.fastloop._kept[1].rate_dps == edge
        assert _steady_state_error(bench, rate) <= 1e-6
    finally:
        bench.hf2.rate_source = None
        bench.close()


def test_a_cycle_recalls_the_plans_of_its_first_pass(monkeypatch: pytest.MonkeyPatch) -> None:
    """A table cycle 0 → 300 → 0 °/s at 1000 °/s², twice: the second pass makes no plan (it
    recalls those kept from the first, each within RECALL_RATE_DPS of the sampled rate), the
    die at 300 °/s on a recalled plan is the model's steady state within the rate window's
    1e-6 (as a reused plan), and a changed drive setting (not a window) makes a new plan."""
    bench = _quiet_bench()
    try:
        f_osc = _linear_drive(bench)
        _pll_without_gain(bench, 1, f_osc)
        top, ramp_s, hold_s = 300.0, 0.3, 0.5
        t_start = bench.hf2.t_s

        def table(t: np.ndarray) -> np.ndarray:
            tc = np.mod(np.asarray(t, dtype=float) - t_start, 2 * (ramp_s + hold_s))
            up = np.clip(tc / ramp_s, 0.0, 1.0)
            down = np.clip((tc - ramp_s - hold_s) / ramp_s, 0.0, 1.0)
            return top * (up - down)

        bench.hf2.rate_source = table
        period = 2 * (ramp_s + hold_s)
        built0 = bench.hf2.fastloop.plans_built
        for _ in range(round(period / 0.05)):  # the first pass, polls of 50 ms
            bench.clock.sleep(0.05)
            bench.hf2.advance()
        first = bench.hf2.fastloop.plans_built - built0
        assert first >= 3  # at 0, ~100, ~200 °/s on the way up (the way down recalls them)
        plans = _counting_plans(monkeypatch)
        recalled: list[tuple[float, float]] = []
        real = _fastloop.FastLoop._recall

        def watched(self: _fastloop.FastLoop, key: tuple[object, ...]) -> object:
            plan = real(self, key)
            if plan is not None:
                recalled.append((plan.rate_dps, self.hf2.attachments[0].die.rate_dps))
            return plan

        monkeypatch.setattr(_fastloop.FastLoop, "_recall", watched)
        for _ in range(round((period + ramp_s) / 0.05)):  # the second pass, then up again
            bench.clock.sleep(0.05)
            bench.hf2.advance()
        assert plans == []
        assert len(recalled) >= first  # each kept plan recalled at least once
        assert all(abs(kept - now) <= _fastloop.RECALL_RATE_DPS for kept, now in recalled)
        bench.hf2.rate_source = lambda t: np.full(np.shape(t), top)
        _settle(bench, f_osc)
        assert plans == []
        assert _steady_state_error(bench, top) <= 1e-6
        bench.hf2.set("sigouts/0/amplitudes/6", 0.9 * bench.hf2.get("sigouts/0/amplitudes/6"))
        bench.clock.sleep(0.05)
        bench.hf2.advance()
        assert len(plans) == 1  # a drive setting is in the key: a new plan
    finally:
        bench.hf2.rate_source = None
        bench.close()
