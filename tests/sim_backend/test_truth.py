"""The truth recorder of the simulated station: typed truth beside the data, on the run's
time axis, read back by the time of a measurement."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from labgyro.run import Field
from procedures.blocks import open_run
from sim_backend import read_truth_table, simulated_station, truth_at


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
