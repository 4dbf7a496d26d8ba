"""PLL tracking on the simulated bench: lock, accuracy, loop bandwidth, loss of lock."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labgyro.analysis import design_pll
from labgyro.run import read_run, results_json
from procedures import TrackConfig, run_track
from sim_backend import mean_frequency_hz, read_truth, simulated_station
from tests.procedures.conftest import on_track_poll


@pytest.mark.parametrize("dev", ["cantilever-1", "crab-leg-2"])
def test_pll_locks_and_tracks_the_true_eigenfrequency(dev: str, tmp_path: Path) -> None:
    st = simulated_station([dev], seed=1)
    out = run_track(st, TrackConfig(dev, duration_s=10.0), tmp_path / "t.h5")
    r, truth = results_json(out.results), read_truth(out.path, dev)
    assert truth is not None
    assert r["locked"] is True and r["unlocked_s"] == 0.0
    # the truth a PLL locked on a driven mode tracks: its natural frequency with the
    # amplitude-dependent spring of its own motion, within 15 mHz (the cantilever's lock
    # point is known to ~7 mHz at 1 mVpp, 1ω)
    assert abs(r["f_drive_hz"] - truth["f_drive_bent_hz"]) < 0.015
    # ... and its own frequency noise over the record: crab-leg-2's flicker and random-walk
    # FM put it 0.04-0.30 mHz from the noise-free value at seeds 1-8 (docs/decisions.md,
    # "The tracked mean's error"), up to 5.7 of the 0.05 mHz its 10 s record knows; against
    # the frequency it had while tracked, the tracked mean is 0.0004-0.013 mHz off
    f_record = mean_frequency_hz(out.path, dev, "track")
    assert math.isfinite(f_record) and abs(f_record - truth["f_drive_bent_hz"]) < 1e-3
    # the stated error is the lock point's (the setpoint phase's error over the phase
    # slope) and the tracked mean's: it covers the record at 3σ by itself
    assert abs(r["f_drive_hz"] - f_record) < 3 * r["f_drive_err_hz"]
    assert r["f_drive_err_hz"] == pytest.approx(
        math.hypot(r["lock_point_drive_err_hz"], r["f_drive_mean_err_hz"])
    )
    assert 0 < r["lock_point_drive_err_hz"] < 1.5 * r["f0_sweep_err_hz"]
    rf = read_run(tmp_path / "t.h5")
    d = rf.data["track"]
    assert rf.units["track"]["frequency"] == "Hz" and rf.units["track"]["time"] == "s"
    assert d["frequency"].size == d["time"].size > 1000
    assert np.all(np.diff(d["time"]) > 0)
    assert st.bench.hf2.nodes.values["plls/0/enable"] == 0  # stopped at the end


@pytest.mark.parametrize(
    ("dev", "harmonic", "step_c"),
    [("crab-leg-2", 3, 8.0), ("cantilever-1", 1, 20.0)],
    ids=["crab-leg-3w", "cantilever-1w"],
)
def test_a_frequency_step_follows_the_designed_bandwidth(
    dev: str, harmonic: int, step_c: float, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The die's temperature toggles by ``step_c`` every 0.3 s, an instant step of its mode
    frequencies (Table 6.4: -0.95 Hz on crab-leg-2 for 8 °C, -1.07 Hz on cantilever-1 for
    20 °C, whose 1ω tracked noise is 60-100 mHz rms); the 20 aligned step responses are
    averaged and their 63 % rise time is compared with the designed loop's. The crab leg is
    tracked at 3ω (pure AC, its operating point), the cantilever at 1ω (DC bias).

    Not a rate step (docs/decisions.md, "The step response of the tracking loop"): at
    crab-leg-2's 12 Hz split the shift a rate step brings builds up with the sense mode's
    transient (a beat at the split, decaying in 55 ms): 1500 °/s gave t63 = 26.6 ms with
    25 % overshoot, and unlocked the PLL (5° phase error) at every step; the same loop
    takes 18.7 ms on this step, or on the rate step with the split moved to 300 Hz."""
    st = simulated_station([dev], seed=3)
    half, poll_s = 0.3, 0.05
    temp0_c = st.bench.dies[dev].temp_c
    state = {"k": -1}

    def during(t: float) -> None:
        # t is a difference of clock readings, ~1e-13 s off the poll grid: int(t / half)
        # put the cantilever's steps one poll (50 ms) late, at 0.35, 0.65, ... s
        k = int(t / half + 1e-6)
        if k != state["k"]:
            state["k"] = k
            st.bench.set_die_temperature(dev, temp0_c + (step_c if k % 2 else 0.0))

    bw = 10.0
    on_track_poll(st, poll_s, during, monkeypatch)
    out = run_track(
        st,
        TrackConfig(dev, duration_s=24 * half, bandwidth_hz=bw, poll_s=poll_s),
        tmp_path / "s.h5",
    )
    r_json = results_json(out.results)
    # every step is in the data: none unlocked the PLL (a suspension leaves out the polls
    # of the transient, and the first sample after it sits at the new frequency)
    assert r_json["locked"] is True and r_json["suspensions"] == 0
    assert read_run(out.path).settings["vdc_v"] == (0.0 if harmonic == 3 else pytest.approx(9.0))
    t, f = out.time_s, out.freq_hz
    dt = float(np.median(np.diff(t)))
    n = int(half / dt)
    resp = []
    steps = []
    for k in range(2, int(t[-1] / half) - 1):
        i0 = int(np.searchsorted(t, k * half))
        if i0 + n > f.size:  # the record ends inside this step
            break
        base = f[i0 - n // 2 : i0].mean()
        end = f[i0 + n // 2 : i0 + n].mean()
        steps.append(end - base)
        resp.append((f[i0 : i0 + n] - base) / (end - base))
    noise = f[: n // 2].std()
    assert np.mean(np.abs(steps)) > 5 * noise / math.sqrt(n / 2)  # real steps
    r = np.mean(resp, axis=0)
    assert abs(r[0]) < 0.1  # aligned: nothing has moved at the step's first sample
    t63 = dt * (1 + np.flatnonzero(r >= 1 - math.exp(-1))[0])
    # the designed loop (crossover 10 Hz, 60° margin, its detector filter and update delay)
    # rises to 63 % in pll_step_t63_s (19 ms, i.e. 1/(2π · 8.3 Hz)); the simulated one must
    # do the same within 20 %
    assert t63 == pytest.approx(r_json["pll_step_t63_s"], rel=0.2), t63
    assert r_json["pll_bandwidth_hz"] == bw


def test_a_lost_lock_suspends_the_track_and_fails_it_when_it_never_comes_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 16: a lost lock during a track fails the run (status failed, the PLL named),
    after the suspension tried to relock it; the polls before and at the loss are kept."""
    from labgyro.run import SuspendTimeout, read_suspensions

    dev = "cantilever-1"
    st = simulated_station([dev], seed=2)
    conn = st.bench.hf2_connection()

    hit: list[float] = []

    def during(t: float) -> None:
        if t > 0.25 and not hit:
            hit.append(t)
            conn.inject_fault("pll_unlock")  # the PLL's signal is gone, for good

    cfg = TrackConfig(dev, duration_s=0.8, agc=False, suspend_timeout_s=3.0)
    on_track_poll(st, cfg.poll_s, during, monkeypatch)
    with pytest.raises(SuspendTimeout) as info:
        run_track(st, cfg, tmp_path / "l.h5")
    msg = str(info.value)
    assert "'PLL 0 lock (drive mode)'" in msg and "timeout 3 s" in msg
    rf = read_run(tmp_path / "l.h5")
    assert rf.status == "failed" and rf.abort_reason == f"SuspendTimeout: {msg}"
    (susp,) = read_suspensions(tmp_path / "l.h5")
    assert susp.outcome == "timeout" and susp.duration_s >= 3.0
    locked = rf.data["track"]["locked"]
    assert locked[0] == 1 and locked[-1] == 0  # locked, then lost: it is in the data
    assert st.bench.hf2.nodes.values["plls/0/enable"] == 0


def test_a_transient_loss_of_lock_suspends_relocks_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from labgyro.run import read_suspensions

    dev = "cantilever-1"
    st = simulated_station([dev], seed=2)
    conn = st.bench.hf2_connection()
    hit: list[float] = []
    sleep = st.clock.sleep

    def during(t: float) -> None:
        if t > 0.25 and not hit:
            hit.append(st.clock.now())
            conn.inject_fault("pll_unlock")

    def sleep_then_clear(duration_s: float) -> None:  # the suspended run waits on these
        sleep(duration_s)
        if hit and len(hit) == 1 and st.clock.now() >= hit[0] + 1.0:
            conn.clear_faults()  # the signal is back after 1 s
            hit.append(st.clock.now())

    monkeypatch.setattr(st.clock, "sleep", sleep_then_clear)
    cfg = TrackConfig(dev, duration_s=0.8, agc=False, poll_s=0.1)  # 8 polls, not 2
    on_track_poll(st, cfg.poll_s, during, monkeypatch)
    out = run_track(st, cfg, tmp_path / "l.h5")
    rf = read_run(tmp_path / "l.h5")
    assert len(hit) == 2, hit  # injected, then cleared
    assert rf.status == "completed"
    assert float(out.results["unlocked_s"].value) > 0.0
    assert out.results["locked"].value is False
    susp = read_suspensions(tmp_path / "l.h5")
    assert len(susp) >= 1 and susp[0].outcome == "resumed"
    good = rf.data["track"]["locked"] == 1
    # the results use the good polls only; the flagged ones are written beside them, and
    # duration_s of good polls are in (the time axis spans the suspension too)
    assert out.time_s.size == int(good.sum()) and (~good).sum() > 0
    assert rf.data["track"]["time"][-1] > cfg.duration_s + susp[0].duration_s - 0.2
    assert np.all(np.abs(out.freq_hz - np.median(out.freq_hz)) < 1.0)  # no unlocked walk
    # the detector is subscribed once before the loss and once after the resume, not once
    # per poll; what it sampled while the run was suspended is not in the data
    polls = [c for c in conn.calls if c[0] == "poll"]
    demod_subs = [c for c in conn.calls if c[0] == "subscribe" and "demods" in str(c[1])]
    assert len(demod_subs) == 2 and len(polls) > 2 * len(demod_subs)
    assert np.diff(rf.data["track"]["time"]).max() >= susp[0].duration_s


def test_without_suspenders_a_loss_of_lock_is_recorded_and_warned(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    dev = "cantilever-1"
    st = simulated_station([dev], seed=2)

    def during(t: float) -> None:
        if t > 0.25:
            st.set_drive(dev, vdc_v=9.0, vac_pk_v=0.0)  # the drive vanishes

    cfg = TrackConfig(dev, duration_s=0.8, suspend=False)
    on_track_poll(st, cfg.poll_s, during, monkeypatch)
    out = run_track(st, cfg, tmp_path / "l.h5")
    assert results_json(out.results)["locked"] is False
    assert results_json(out.results)["unlocked_s"] > 0.2
    rf = read_run(tmp_path / "l.h5")
    assert rf.status == "completed"
    assert rf.data["track"]["locked"][-1] == 0
    assert "lock_lost_s" in rf.logs


def test_loop_design_formula() -> None:
    d = design_pll(40000.0, 2000.0, bandwidth_hz=10.0)
    tau = 2000.0 / (math.pi * 40000.0)
    assert d.tau_s == pytest.approx(tau)
    assert d.i_hz2_per_deg == pytest.approx(2 * math.pi * 10.0 / (360 * tau))
    assert d.p_hz_per_deg == pytest.approx(d.i_hz2_per_deg * tau)
    assert d.phase_margin_deg == pytest.approx(60.0)
    neg = design_pll(40000.0, 2000.0, bandwidth_hz=10.0, plant_gain_deg_per_hz=-3.0)
    assert neg.i_hz2_per_deg < 0  # a reversed phase slope gives reversed gains
    with pytest.raises(ValueError):
        design_pll(40000.0, 2000.0, bandwidth_hz=200.0, update_period_s=5e-3)


def test_dual_tracking_with_agc_records_both_modes(tmp_path: Path) -> None:
    dev = "cantilever-1"
    st = simulated_station([dev], seed=2)
    cfg = TrackConfig(dev, duration_s=2.0, bandwidth_hz=5.0, dual=True)
    out = run_track(st, cfg, tmp_path / "d.h5")
    r, truth = results_json(out.results), read_truth(out.path, dev)
    assert truth is not None and out.freq_sense_hz is not None
    assert r["locked"] is True and r["agc"] is True
    assert abs(r["f_drive_hz"] - truth["f_drive_bent_hz"]) < 0.02
    # the sidewall transduces weakly: the sense lock is noisier and its sweep-fitted lock
    # point less precise (tens of mHz)
    assert (
        abs(r["f_sense_hz"] - truth["f_sense_bent_hz"])
        < 3 * r["f0_sweep_sense_err_hz"] + 4 * r["f_sense_err_hz"]
    )
    assert r["split_hz"] == pytest.approx(r["f_sense_hz"] - r["f_drive_hz"], abs=1e-6)
    rf = read_run(tmp_path / "d.h5")
    d = rf.data["track"]
    assert d["frequency_sense"].size == d["frequency"].size == d["time"].size
    assert rf.units["track"]["frequency_sense"] == "Hz"
    v = st.bench.hf2.nodes.values
    assert v["plls/0/enable"] == 0 and v["plls/1/enable"] == 0
    assert v["pids/0/enable"] == 0 and v["pids/1/enable"] == 0
    # the AGC's range keeps the die voltage within the interlock's limit by construction
    for k, electrode in ((0, "bottom"), (1, "side")):
        sfx = "" if k == 0 else "_sense"
        gain = st.config.drive_gain_v_per_v(k)
        spec = st.device_spec(dev)
        vdc = 0.2 * spec.pull_in_v if k == 0 else 0.75 * st.die_voltage_limit_v(dev, "side")
        top = (r[f"agc_center{sfx}_v"] + r[f"agc_range{sfx}_v"]) * gain + abs(vdc)
        assert top <= st.die_voltage_limit_v(dev, electrode) * (1 + 1e-9)


def test_the_default_poll_sees_a_lost_lock_within_one_poll(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The default poll (0.5 s) is the lock-loss detection latency: the poll after the
    loss is flagged whole, every sample before it stays locked."""
    dev = "cantilever-1"
    st = simulated_station([dev], seed=2)
    conn = st.bench.hf2_connection()
    cfg = TrackConfig(dev, duration_s=2.0, suspend=False)
    assert cfg.poll_s == 0.5
    hit: list[float] = []

    def during(t: float) -> None:
        if t > 0.6 and not hit:  # after the second poll
            hit.append(t)
            conn.inject_fault("pll_unlock")

    on_track_poll(st, cfg.poll_s, during, monkeypatch)
    out = run_track(st, cfg, tmp_path / "p.h5")
    tr = read_run(tmp_path / "p.h5").data["track"]
    t, locked = tr["time"], tr["locked"]
    assert hit and np.all(locked[t < hit[0] - 1e-9] == 1)
    first_lost = float(t[locked == 0][0])
    dt = float(np.median(np.diff(t)))  # the demodulator's sample period
    # the loss happened between two polls: the next poll (ending within poll_s) reports it
    assert hit[0] - dt <= first_lost <= hit[0] + dt
    assert out.results["unlocked_s"].value == pytest.approx(cfg.duration_s - 1.0)
