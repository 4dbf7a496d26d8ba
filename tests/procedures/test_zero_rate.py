"""Zero-rate recording on the simulated bench: file layout, Allan analysis, noise model.

The bias-instability features the thesis quotes (σ_min 30 °/h at 100 s for the cantilever,
69 °/h at 27 s for the crab leg) are properties of the dies' frequency noise, which the
simulator generates from the catalog; the single-port readout adds white frequency noise
(thermomechanical, HF2TA and input noise at a 1 mVpp drive) far above those floors. With the
readout's noise switched off, the whole chain — locate, lock, AGC, record, block means,
Allan read-offs — must give the dies' features back from their noise model alone.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labgyro.catalog import device
from labgyro.run import read_run
from labgyro.station import Station
from procedures import ZeroRateConfig, run_zero_rate


def _quiet_readout_station(dev: str, seed: int) -> Station:
    """A simulated station whose detection chain adds no noise (only the dies' own)."""
    return Station.simulated([dev], seed=seed, readout_noise=False)


@pytest.mark.slow
@pytest.mark.parametrize(("dev", "duration_s"), [("crab-leg-2", 1800.0), ("cantilever-1", 4000.0)])
def test_bias_instability_features_come_from_the_noise_model(
    dev: str, duration_s: float, tmp_path: Path
) -> None:
    st = _quiet_readout_station(dev, seed=1)
    out = run_zero_rate(st, ZeroRateConfig(dev, duration_s=duration_s), tmp_path / "z.h5")
    r = out.results
    noise = device(dev).noise
    assert noise is not None
    want, tau = noise["bias_instability_deg_per_h"], noise["bias_instability_tau_s"]
    assert r["locked"] is True
    assert r["bias_stability_sigma_min_deg_per_h"] == pytest.approx(want, rel=0.3)
    assert tau / 2 <= r["bias_instability_tau_s"] <= tau * 2
    # IEEE 952 B is the same floor in the 0.664 convention
    assert r["bias_instability_deg_per_h"] == pytest.approx(
        r["bias_stability_sigma_min_deg_per_h"] / 0.6643, rel=1e-3
    )


def test_recording_layout_and_rate_conversion(tmp_path: Path) -> None:
    dev = "crab-leg-2"
    st = Station.simulated([dev], seed=4)
    cfg = ZeroRateConfig(dev, duration_s=30.0, rate_hz=1800.0, poll_s=0.5)
    out = run_zero_rate(st, cfg, tmp_path / "z.h5")
    r = out.results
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
    v = st.simulation.hf2.nodes.values
    assert v["plls/0/enable"] == 0 and v["pids/0/enable"] == 0


def test_bad_settings_are_refused_before_anything_is_touched(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="duration_s"):
        ZeroRateConfig("cantilever-1", duration_s=0.0)
    with pytest.raises(ValueError, match="scale_factor"):
        ZeroRateConfig("cantilever-1", scale_factor_hz_per_dps=-1.0)
    st = Station.simulated(["cantilever-1"], seed=0)
    conn = st.simulation.hf2_connection()
    before = len(conn.calls)
    from labgyro._errors import InterlockError

    with pytest.raises(InterlockError, match="nothing was sent"):
        run_zero_rate(st, ZeroRateConfig("cantilever-1", vdc_v=100.0), tmp_path / "z.h5")
    assert not any(c[0] == "set" for c in conn.calls[before:])
    assert not (tmp_path / "z.h5").exists()
