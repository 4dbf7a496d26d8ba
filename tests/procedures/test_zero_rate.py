"""Zero-rate recording on the simulated bench: file layout, Allan analysis, noise budget.

The bias-instability features the thesis quotes (σ_min 30 °/h at 100 s for the cantilever,
69 °/h at 27 s for the crab leg) are those of the whole chain at the catalog's operating point
(pure AC at f0/2, 3ω detection): the die's own frequency noise is calibrated so that, with
the readout and thermomechanical noise there, the total is the thesis's (docs/physics.md,
noise budget). The recording mechanics are tested on the (faster) 1w scheme; the budget is
checked against the recorded curve on the default 3w scheme.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labgyro.catalog import device
from labgyro.run import read_run, results_json
from labgyro.station import Station
from procedures import ZeroRateConfig, run_zero_rate
from sim_backend import read_truth_table, simulated_station


def _quiet_readout_station(dev: str, seed: int) -> Station:
    """A simulated station whose detection chain adds no noise (only the dies' own)."""
    return simulated_station([dev], seed=seed, readout_noise=False)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("dev", "duration_s", "drive_vpp"),
    [
        ("crab-leg-2", 1800.0, 0.016),  # ~30 s of CPU
        pytest.param(
            "cantilever-1",
            4000.0,
            0.08,
            marks=pytest.mark.skip(
                reason="~60 s of CPU, left out of the suite; measured (issue 16, defaults "
                "session): sigma_min 24.9 deg/h at 39.9 s against the budget's 24.7 at 37.1 s"
            ),
        ),
    ],
)
def test_the_die_only_curve_is_the_die_and_thermomechanical_budget(
    dev: str, duration_s: float, drive_vpp: float, tmp_path: Path
) -> None:
    """Readout noise off (``die-only``), 1w drive at ~0.1 gap, amplitude held by the AGC:
    the recorded curve is the budget's die + thermomechanical terms (the readout term left
    out), through the whole chain (lock, AGC, record, block means, read-offs). With the
    amplitude open loop (before the compiled AGC) crab-leg-2 gave 113 deg/h against 64: the
    motion's amplitude noise reached the tracked frequency through the DC softening, a term
    the budget does not carry; with the AGC (compiled since issue 19) 60.7 at 29.8 s against
    63.8 at 19.3 s."""
    st = _quiet_readout_station(dev, seed=1)
    cfg = ZeroRateConfig(dev, duration_s=duration_s, scheme="1w", drive_vpp=drive_vpp, agc=True)
    out = run_zero_rate(st, cfg, tmp_path / "z.h5")
    r = results_json(out.results)
    assert r["locked"] is True
    rf = read_run(tmp_path / "z.h5")
    b = rf.data["noise_budget"]
    terms = [k for k in b if k.startswith("die_") or k == "thermomechanical"]
    expect = np.sqrt(sum(np.asarray(b[k]) ** 2 for k in terms))
    i = int(np.argmin(expect))
    want, tau = float(expect[i]), float(b["tau"][i])
    assert r["bias_stability_sigma_min_deg_per_h"] == pytest.approx(want, rel=0.3)
    assert tau / 2 <= r["bias_instability_tau_s"] <= tau * 2
    # IEEE 952 B is the same floor in the 0.664 convention
    assert r["bias_instability_deg_per_h"] == pytest.approx(
        r["bias_stability_sigma_min_deg_per_h"] / 0.6643, rel=1e-3
    )


def test_recording_layout_and_rate_conversion(tmp_path: Path) -> None:
    dev = "crab-leg-2"
    st = simulated_station([dev], seed=4)
    cfg = ZeroRateConfig(dev, duration_s=30.0, rate_hz=1800.0, poll_s=0.5, scheme="1w")
    out = run_zero_rate(st, cfg, tmp_path / "z.h5")
    r = results_json(out.results)
    rf = read_run(tmp_path / "z.h5")
    assert rf.status == "completed"
    d = rf.data["zero_rate"]
    n = d["time"].size
    assert n == r["n_samples"]
    assert abs(n - cfg.duration_s * cfg.rate_hz) <= 2 * cfg.rate_hz * cfg.poll_s
    assert d["frequency"].size == d["rate"].size == d["amplitude"].size == n
    assert np.all(np.diff(d["time"]) > 0)
    assert rf.units["zero_rate"]["rate"] == "deg/s" and rf.units["zero_rate"]["frequency"] == "Hz"
    sf = r["scale_factor_hz_per_dps"]
    gain = device(dev).gyro["angular_gain"]
    assert sf == pytest.approx(gain / 360.0)
    # rate = (f - f_ref) / SF: the conversion is exact and the stored series agree
    df = np.diff(d["frequency"][:1000])
    assert np.allclose(np.diff(d["rate"][:1000]), df / sf)
    # block means are the means of the raw samples
    blocks = rf.data["blocks"]
    k = round(out.block_s * cfg.rate_hz)
    assert blocks["frequency"][0] == pytest.approx(d["frequency"][:k].mean(), rel=1e-12)
    a = rf.data["allan"]
    assert np.all(a["adev_lower"] <= a["adev"]) and np.all(a["adev"] <= a["adev_upper"])
    assert a["tau"][0] >= 1.0 / r["pll_bandwidth_hz"] - 1e-12
    assert math.isfinite(r["arw_deg_per_sqrt_h"]) and r["arw_deg_per_sqrt_h"] > 0
    v = st.bench.hf2.nodes.values
    assert v["plls/0/enable"] == 0 and v["pids/0/enable"] == 0
    # the polls' rows are appended a few at a time (HeldRows: up to 4 lab s, or 0.05 s of
    # wall time, on the simulated bench), so the record's truth rows (one per append) are
    # at most 4 s apart and fewer than its 60 polls; the data rows contiguous as above
    table = read_truth_table(tmp_path / "z.h5", dev, "zero_rate")
    assert table is not None
    t_truth = table["time_s"]
    gaps = np.diff(t_truth)
    assert 8 <= t_truth.size < 30 and np.all((gaps > 0.0) & (gaps <= 4.0 + 1e-9))


def test_bad_settings_are_refused_before_anything_is_touched(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="duration_s"):
        ZeroRateConfig("cantilever-1", duration_s=0.0)
    with pytest.raises(ValueError, match="scale_factor"):
        ZeroRateConfig("cantilever-1", scale_factor_hz_per_dps=-1.0)
    with pytest.raises(ValueError, match="pure AC"):
        ZeroRateConfig("cantilever-1", scheme="3w", vdc_v=5.0)
    with pytest.raises(ValueError, match="drive_vpk"):
        ZeroRateConfig("cantilever-1", drive_vpk=-1.0)
    # the default is the thesis's scheme; a DC bias selects the 1w scheme
    assert ZeroRateConfig("cantilever-1").scheme == "3w"
    assert ZeroRateConfig("cantilever-1", vdc_v=5.0).scheme == "1w"
    st = simulated_station(["cantilever-1"], seed=0)
    conn = st.bench.hf2_connection()
    before = len(conn.calls)
    from labgyro.core import InterlockError

    with pytest.raises(InterlockError, match="nothing was sent"):
        run_zero_rate(st, ZeroRateConfig("cantilever-1", vdc_v=100.0), tmp_path / "z.h5")
    assert not any(c[0] == "set" for c in conn.calls[before:])
    assert not (tmp_path / "z.h5").exists()


def test_default_3w_run_reports_a_budget_that_matches_its_white_level(tmp_path: Path) -> None:
    """Every noise source on, the thesis's scheme at the catalog operating point: the
    measured Allan curve (here its white part, 15 s) lies on the budget within the
    estimator's spread; the budget names its terms, the motion and the limiting term."""
    dev = "crab-leg-2"
    st = simulated_station([dev], seed=3)
    cfg = ZeroRateConfig(dev, duration_s=15.0, agc=False)
    out = run_zero_rate(st, cfg, tmp_path / "z.h5")
    r = results_json(out.results)
    assert r["locked"] is True
    # the thesis's 10 Vpp on the comb drive: X = Q (dC/dx) A²/(4k) = 6.14 µm, 3.07 gaps'
    # worth, inside the comb's 15 µm travel
    assert r["budget_motion_gap_fraction"] == pytest.approx(3.07, rel=0.02)
    assert r["budget_limiting_term"] == "die_flicker"
    assert r["budget_sigma_min_deg_per_h"] == pytest.approx(69.0, rel=0.05)
    assert 0.7 < r["measured_over_budget_median"] < 1.5
    arw = r["budget_arw_total_white_deg_per_sqrt_h"]
    assert r["arw_deg_per_sqrt_h"] == pytest.approx(arw, rel=0.4)
    rf = read_run(tmp_path / "z.h5")
    b = rf.data["noise_budget"]
    assert {"readout", "thermomechanical", "die_flicker", "total"} <= set(b)
    # the mode's frequency, not the 3ω detector's: f0, not 1.5 f0
    assert rf.data["blocks"]["frequency"][0] == pytest.approx(
        device(dev).mode("drive").f0_hz, rel=1e-3
    )


# ---------------------------------------------------------------------------------- suspenders
class _Faults:
    """Inject an HF2 fault once the recording is ``at`` done; clear it ``clear_after_s`` of
    clock time later (None: never), from the station clock's sleeps (the suspended run
    waits on them)."""

    def __init__(
        self,
        st: Station,
        monkeypatch: pytest.MonkeyPatch,
        kind: str,
        *,
        at: float = 0.3,
        clear_after_s: float | None = None,
    ) -> None:
        self.conn = st.bench.hf2_connection()
        self.clock = st.clock
        self.kind, self.at, self.clear_after_s = kind, at, clear_after_s
        self.injected_at: float | None = None
        self.cleared_at: float | None = None
        sleep = st.clock.sleep

        def sleep_then_clear(duration_s: float) -> None:
            sleep(duration_s)
            t = self.injected_at
            if (
                t is not None
                and self.cleared_at is None
                and self.clear_after_s is not None
                and self.clock.now() >= t + self.clear_after_s
            ):
                self.conn.clear_faults()
                self.cleared_at = self.clock.now()

        monkeypatch.setattr(st.clock, "sleep", sleep_then_clear)

    def progress(self, frac: float, msg: str) -> None:
        if self.injected_at is None and msg.startswith("recording") and frac >= self.at:
            self.conn.inject_fault(self.kind)
            self.injected_at = self.clock.now()


def _hf2_safe(st: Station) -> bool:
    v = st.bench.hf2.nodes.values
    return (
        all(int(v[f"sigouts/{o}/on"]) == 0 for o in (0, 1))
        and all(int(v[f"plls/{p}/enable"]) == 0 for p in (0, 1))
        and all(int(v[f"pids/{q}/enable"]) == 0 for q in range(4))
    )


def test_pll_unlock_that_never_recovers_fails_with_suspend_timeout(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from labgyro.run import SuspendTimeout, read_suspensions

    dev = "cantilever-1"
    st = simulated_station([dev], seed=1)
    faults = _Faults(st, monkeypatch, "pll_unlock")
    cfg = ZeroRateConfig(dev, duration_s=3.0, poll_s=0.25, suspend_timeout_s=10.0, scheme="1w")
    path = tmp_path / "z.h5"
    with pytest.raises(SuspendTimeout) as info:
        run_zero_rate(st, cfg, path, progress=faults.progress)
    msg = str(info.value)
    assert "'PLL 0 lock (drive mode)'" in msg and "timeout 10 s" in msg
    assert "hf2li: PLL 0 (cantilever-1 drive mode) unlocked" in msg
    assert "relock attempt" in msg and "did not lock" in msg
    rf = read_run(path)
    assert rf.status == "failed" and rf.abort_reason == f"SuspendTimeout: {msg}"
    (susp,) = read_suspensions(path)
    assert susp.name == "PLL 0 lock (drive mode)" and susp.outcome == "timeout"
    assert susp.duration_s >= 10.0 and susp.value == 0.0
    assert faults.injected_at is not None and susp.start_s > 0
    d = rf.data["zero_rate"]
    assert d["locked"][0] == 1 and d["locked"][-1] == 0  # the flagged poll was written
    assert _hf2_safe(st) and rf.all_safe is True


@pytest.mark.parametrize(
    ("kind", "name"), [("pll_unlock", "PLL 0 lock (drive mode)"), ("input_overload", None)]
)
def test_transient_fault_suspends_the_recording_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str, name: str | None
) -> None:
    from labgyro.run import read_suspensions

    dev = "cantilever-1"
    st = simulated_station([dev], seed=1)
    faults = _Faults(st, monkeypatch, kind, clear_after_s=3.0)
    cfg = ZeroRateConfig(dev, duration_s=4.0, poll_s=0.25, scheme="1w")
    path = tmp_path / "z.h5"
    out = run_zero_rate(st, cfg, path, progress=faults.progress)
    assert faults.cleared_at is not None
    r = results_json(out.results)
    rf = read_run(path)
    assert rf.status == "completed"
    (susp,) = read_suspensions(path)
    assert susp.name == (name or "HF2 input overload") and susp.outcome == "resumed"
    assert faults.injected_at is not None
    # suspended from the poll that saw it until back in band for the loops' settling time
    assert susp.start_s <= faults.injected_at + cfg.poll_s + 1e-9
    assert susp.end_s >= faults.cleared_at - faults.injected_at + susp.start_s - cfg.poll_s
    assert r["suspensions"] == 1 and r["suspended_s"] == pytest.approx(susp.duration_s)
    assert r["segments"] == 2 and r["flagged_s"] == pytest.approx(cfg.poll_s)
    if kind == "pll_unlock":
        assert r["relocks"] >= 1 and r["locked"] is False and r["unlocked_s"] > 0
        assert "relock" in susp.message or "unlocked" in susp.message
    else:
        assert r["relocks"] == 0 and r["locked"] is True
        assert "input overload (status/flags/adcclip/0 = 1)" in susp.message
    d = rf.data["zero_rate"]
    flag = d["locked"] == 0 if kind == "pll_unlock" else d["overload"] == 1
    assert 0 < flag.sum() <= cfg.poll_s * cfg.rate_hz + 2  # one poll, written and flagged
    good = ~flag
    # duration_s of good data, the gap in the time axis, the blocks from good data only
    assert good.sum() == pytest.approx(cfg.duration_s * cfg.rate_hz, abs=4)
    gap = np.max(np.diff(d["time"]))
    assert gap >= susp.duration_s - 1e-6
    blocks = rf.data["blocks"]["frequency"]
    assert np.all(np.abs(blocks - np.median(blocks)) < 1.0)  # no walk of an unlocked loop
    assert r["f_drive_std_hz"] < 0.5
    assert _hf2_safe(st)
