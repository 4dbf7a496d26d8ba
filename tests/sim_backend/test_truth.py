"""The truth recorder of the simulated station: typed truth beside the data, on the run's
time axis, read back by the time of a measurement."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from labgyro.run import Field
from procedures.blocks import open_run
from sim_backend import mean_frequency_hz, read_truth_table, simulated_station, truth_at


def test_truth_rows_carry_the_run_time_and_are_found_by_it(tmp_path: Path) -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    out = tmp_path / "t.h5"
    with open_run(st, "sweep", "cantilever-1", {}, out, False) as run:
        data = run.create_data(
            "probe", [Field("time", "s"), Field("vdc", "V")], signal="vdc", axes=["time"]
        )
        times = []
        for vdc in (0.0, 6.0):  # the bias softens the drive mode: the truth follows it
            st.set_drive("cantilever-1", vdc_v=vdc, vac_pk_v=0.0)
            st.clock.sleep(1.0)
            times.append(run.elapsed_s())
            data.append(time=np.array([times[-1]]), vdc=np.array([vdc]))
        st.set_drive("cantilever-1", vdc_v=0.0, vac_pk_v=0.0, on=False)
    st.close()
    table = read_truth_table(out, "cantilever-1", "probe")
    assert table is not None
    np.testing.assert_allclose(table["time_s"], times)
    t = truth_at(out, "cantilever-1", "probe", [times[0] - 0.5, times[0], times[1] + 9.0])
    assert t is not None
    assert np.isnan(t["f0_hz"][0])  # nothing recorded yet then
    np.testing.assert_allclose(t["vdc_at_die_v"][1:], [0.0, 6.0])
    assert t["f0_hz"][2] < t["f0_hz"][1] - 0.1  # softened under 6 V
    assert truth_at(out, "cantilever-1", "no-such-group", [0.0]) is None


def test_a_real_bench_file_has_no_truth(tmp_path: Path) -> None:
    missing = tmp_path / "none.h5"
    import h5py

    with h5py.File(missing, "w") as f:
        f.create_group("entry")
    assert read_truth_table(missing, "cantilever-1") is None
    assert truth_at(missing, "cantilever-1", "results", [0.0]) is None
    with pytest.raises(FileNotFoundError):
        read_truth_table(tmp_path / "absent.h5", "cantilever-1")


class _ConstantY:
    """A frequency-noise source holding y = δf/f at one value."""

    def __init__(self, y: float) -> None:
        self.y = y

    def sample(self, n: int, dt_s: float) -> np.ndarray:
        return np.full(n, self.y)

    def skip(self, duration_s: float) -> None:
        pass


def test_the_record_mean_frequency_carries_the_die_s_own_frequency_noise(
    tmp_path: Path,
) -> None:
    """The modes' frequencies in the truth are noise-free; ``y_drive_integral_s`` and
    ``y_drive_time_s`` give the die's own frequency noise over a record: with y held at
    2e-8 the record's mean frequency is f (1 + 2e-8), and the time counts only while the
    mode moves (at rest its noise cannot be seen)."""
    dev = "cantilever-1"
    st = simulated_station([dev], seed=0)
    die = st.bench.dies[dev]
    die.noise["z"].gen = _ConstantY(2e-8)
    die.noise["z"].buf = np.zeros(0)  # drop what the catalog generator had drawn
    out = tmp_path / "t.h5"
    f0 = st.device_spec(dev).mode("drive").f0_hz
    with open_run(st, "track", dev, {}, out, False) as run:
        fields = [Field("time", "s"), Field("n", "1")]
        data = run.create_data("rec", fields, signal="n", axes=["time"])
        st.clock.sleep(1.0)  # at rest: no drive, no visible frequency noise
        data.append(time=np.array([run.elapsed_s()]), n=np.array([0.0]))
        st.clock.sleep(1.0)
        data.append(time=np.array([run.elapsed_s()]), n=np.array([0.0]))
        st.hf2.set_oscillator(0, f0)
        st.set_drive(dev, vdc_v=3.0, vac_pk_v=1e-3)
        for _ in range(4):
            st.clock.sleep(0.5)
            data.append(time=np.array([run.elapsed_s()]), n=np.array([0.0]))
        st.set_drive(dev, vdc_v=0.0, vac_pk_v=0.0, on=False)
    st.close()
    table = read_truth_table(out, dev, "rec")
    assert table is not None
    assert table["y_drive_time_s"][1] == table["y_drive_time_s"][0]  # at rest
    moved = np.diff(table["y_drive_time_s"][2:])
    np.testing.assert_allclose(moved, 0.5, rtol=1e-6)
    np.testing.assert_allclose(np.diff(table["y_drive_integral_s"][2:]), 0.5 * 2e-8, rtol=1e-6)
    # the rows at rest add nothing to either integral: the mean is y over the driven time
    expected = np.mean(table["f_drive_bent_hz"]) * (1 + 2e-8)
    assert mean_frequency_hz(out, dev, "rec") == pytest.approx(expected, rel=1e-12)
    assert math.isnan(mean_frequency_hz(out, dev, "no-such-group"))
