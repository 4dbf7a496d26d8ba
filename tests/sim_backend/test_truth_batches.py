"""The truth recorder takes a row at every recorded poll and writes them in batches: the
file ends with every row, in time order, whether the batch was full, flushed by the
results, or flushed at close."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.run import Field, Result
from procedures.blocks import open_run
from sim_backend import (
    DieTruth,
    TruthRecorder,
    read_truth_table,
    simulated_station,
    truth_path,
)


def test_batched_rows_all_reach_the_file_in_order(tmp_path: Path) -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    st.truth.batch_rows = 4  # 10 polls: two full batches, the rest flushed by the results
    out = tmp_path / "b.h5"
    times: list[float] = []
    with open_run(st, "sweep", "cantilever-1", {}, out, False) as run:
        data = run.create_data(
            "probe", [Field("time", "s"), Field("vdc", "V")], signal="vdc", axes=["time"]
        )
        for i in range(10):
            st.set_drive("cantilever-1", vdc_v=0.5 * i, vac_pk_v=0.0)
            st.clock.sleep(0.5)
            times.append(run.elapsed_s())
            data.append(time=np.array([times[-1]]), vdc=np.array([0.5 * i]))
        run.write_results({"n": Result(10, None)})
        st.clock.sleep(0.5)
        data.append(time=np.array([run.elapsed_s()]), vdc=np.array([0.0]))  # flushed at close
        times.append(run.elapsed_s())
        st.set_drive("cantilever-1", vdc_v=0.0, vac_pk_v=0.0, on=False)
    st.close()
    table = read_truth_table(out, "cantilever-1", "probe")
    assert table is not None
    np.testing.assert_allclose(table["time_s"], times)
    np.testing.assert_allclose(table["vdc_at_die_v"], [0.5 * i for i in range(10)] + [4.5])
    results = read_truth_table(out, "cantilever-1", "results")
    assert results is not None and len(results["time_s"]) == 1
    assert results["time_s"][0] == pytest.approx(times[9])


def test_batch_rows_must_be_positive() -> None:
    st = simulated_station(["cantilever-1"], seed=0)
    with pytest.raises(ValueError, match="batch_rows"):
        TruthRecorder(st.bench, batch_rows=0)
    st.close()


@pytest.mark.parametrize("wall_s, writes", [(0.0, 6), (3600.0, 1)])
def test_pending_rows_are_written_once_per_wall_interval(
    tmp_path: Path, wall_s: float, writes: int
) -> None:
    """Rows of one table wait at most ``max_pending_wall_s`` of wall time (the run's flush
    interval by default): at 0 every row is written when taken; at an hour only the
    first (a table's first row is written at once) and then the rest at close."""
    st = simulated_station(["cantilever-1"], seed=0)
    st.truth.max_pending_wall_s = wall_s
    out = tmp_path / "w.h5"
    calls: list[int] = []
    with open_run(st, "sweep", "cantilever-1", {}, out, False) as run:
        original = run.write_table_matrix

        def counted(path: str, columns: Any, values: Any, **kw: Any) -> None:
            calls.append(len(values))
            original(path, columns, values, **kw)

        run.write_table_matrix = counted  # type: ignore[method-assign,assignment]
        data = run.create_data(
            "probe", [Field("time", "s"), Field("vdc", "V")], signal="vdc", axes=["time"]
        )
        for _ in range(6):
            st.clock.sleep(0.5)
            data.append(time=np.array([run.elapsed_s()]), vdc=np.array([0.0]))
        n_during = len(calls)
    st.close()
    table = read_truth_table(out, "cantilever-1", "probe")
    assert table is not None and len(table["time_s"]) == 6
    assert n_during == writes
    assert sum(calls) == 6


def test_the_batched_columns_are_the_rows_the_bench_gives(tmp_path: Path) -> None:
    """Every truth row the recorder writes (taken at each append, kept as values, written
    as columns in batches) is, bit for bit, the row :meth:`SimBench.truth` gives at that
    append, written row by row through :meth:`Run.write_table_rows` (the previous path)
    by a second subscriber of the same run; two data groups per poll, as a zero-rate's."""
    st = simulated_station(["cantilever-1"], seed=3)
    st.truth.batch_rows = 3
    out = tmp_path / "c.h5"
    with open_run(st, "sweep", "cantilever-1", {}, out, False) as run:

        def by_rows(event: Any) -> None:
            if event.kind == "append" and event.name == "probe":
                row = {**st.bench.truth("cantilever-1").as_dict(), "time_s": run.elapsed_s()}
                run.write_table_rows("rows/probe", [row], units=DieTruth.units())

        run.subscribe(by_rows)
        fields = [Field("time", "s"), Field("vdc", "V")]
        probe = run.create_data("probe", fields, signal="vdc", axes=["time"])
        other = run.create_data("other", fields, signal="vdc", axes=["time"])
        for i in range(8):
            st.set_drive("cantilever-1", vdc_v=0.25 * i, vac_pk_v=0.05)
            st.clock.sleep(0.5)
            probe.append(time=np.array([run.elapsed_s()]), vdc=np.array([0.25 * i]))
            other.append(time=np.array([run.elapsed_s()]), vdc=np.array([0.25 * i]))
        st.set_drive("cantilever-1", vdc_v=0.0, vac_pk_v=0.0, on=False)
    st.close()
    table = read_truth_table(out, "cantilever-1", "probe")
    twin = read_truth_table(out, "cantilever-1", "other")
    with h5py.File(out, "r") as f:
        rows = {c: ds[()] for c, ds in f["entry/rows/probe"].items()}
        matrix = f[f"entry/{truth_path('cantilever-1', 'probe')}"]
        assert isinstance(matrix, h5py.Dataset) and matrix.shape == (8, len(rows))
    assert table is not None and twin is not None
    assert list(table) == list(rows) and len(table["time_s"]) == 8  # the same column order
    for col, values in rows.items():
        assert table[col].dtype == values.dtype, col
        np.testing.assert_array_equal(table[col], values, err_msg=col)
        np.testing.assert_array_equal(twin[col], values, err_msg=col)
    assert len(set(table["vdc_at_die_v"])) == 8  # the rows follow the drive
