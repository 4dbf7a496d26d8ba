"""The truth recorder of the simulated station: typed truth beside the data, on the run's
time axis, read back by the time of a measurement."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from labgyro.run import Field, Result
from procedures.blocks import open_run
from sim_backend import (
    DieTruth,
    mean_frequency_hz,
    read_truth,
    read_truth_table,
    simulated_station,
    truth_at,
    truth_path,
)

#: a truth table's columns: every DieTruth field and the run's time
COLUMNS = [*(f.name for f in dataclasses.fields(DieTruth)), "time_s"]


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


@pytest.mark.parametrize("device", ["cantilever-1", "crab-leg-2"])
def test_the_closed_form_frequencies_are_the_models_eigenproblems(device: str) -> None:
    """The truth row's bent and orbit frequencies (one quadratic in ω²) against the model's
    4×4 eigenproblems, biased and not, at and off rest, with and without a motion spring."""
    from sim_backend import SimBench
    from sim_backend._gyro import ElectrodeDrive, linear_orbit_frequencies_hz
    from sim_backend._truth import conservative_frequencies_hz

    model = SimBench(devices=[device], seed=1).dies[device].model
    named_orbits = 0
    for vdc in (0.0, 1.0, 3.0):
        for rate in (0.0, 1e-3, 0.5, -20.0, 1500.0, -1500.0):
            for dk in ((0.0, 0.0), (-0.01, 0.0), (-1.0, -0.5)):
                drives = {"bottom": ElectrodeDrive(vdc, 0.1, 40_000.0)}
                u, _ = model.static_state(drives)
                K, _c, G = model.matrices(drives, u, rate, amplitude_springs=dk)
                got = conservative_frequencies_hz(K, G, model.m)
                assert got is not None
                want = model.mode_frequencies_hz(drives, rate, amplitude_springs=dk)
                np.testing.assert_allclose(got[:2], want, rtol=0, atol=1e-9)
                if rate == 0.0:
                    assert got[2] is None  # linear eigenmodes: no orbit to name
                    # the 4×4 problem from the same matrices: the model's numbers, bit for bit
                    linear = linear_orbit_frequencies_hz(K, G, model.m)
                    assert linear == model.orbit_frequencies_hz(drives, rate, amplitude_springs=dk)
                    continue
                assert got[2] is not None
                orbit = model.orbit_frequencies_hz(drives, rate, amplitude_springs=dk)
                np.testing.assert_allclose(got[2], orbit, rtol=0, atol=1e-9)
                named_orbits += 1
    assert named_orbits == 3 * 5 * 3
    # past a pull-in (a stiffness not positive) it declines: the model's methods name it
    assert conservative_frequencies_hz(np.diag([-1.0, 2.0]), np.zeros((2, 2)), 1e-9) is None


def test_the_truth_at_rest_is_reused_while_only_the_drive_frequency_moves() -> None:
    """A PLL moves the drive's frequency at every poll; the natural and damped frequencies
    depend on the electrodes' ⟨V²⟩ only, so they are computed once (and stay equal to a
    fresh computation), and again when the bias changes."""
    from sim_backend import SimBench
    from sim_backend._gyro import ElectrodeDrive

    bench = SimBench(devices=["cantilever-1"], seed=1)
    die = bench.dies["cantilever-1"]
    calls = []
    real = die.model.mode_frequencies_hz

    def counted(*a: object, **k: object) -> tuple[float, float]:
        calls.append(k.get("damped", False))
        return real(*a, **k)  # type: ignore[arg-type]

    die.model.mode_frequencies_hz = counted  # type: ignore[method-assign]
    rest = [
        bench._truth_at_rest(die, {"bottom": ElectrodeDrive(1.0, 0.1, f, 0, 0.3)})
        for f in (39_945.0, 39_945.1, 39_946.0)
    ]
    assert len(calls) == 2  # natural and damped, once
    assert rest[0] == rest[1] == rest[2]
    moved = bench._truth_at_rest(die, {"bottom": ElectrodeDrive(2.0, 0.1, 39_945.0)})
    assert len(calls) == 4 and moved[0][0] < rest[0][0][0]  # more bias: softer, recomputed
    assert rest[0][0] == real({"bottom": ElectrodeDrive(1.0, 0.1, 39_945.0)}, die.rate_dps)


def test_a_taken_state_gives_its_row_after_the_die_moved_on() -> None:
    """``SimBench.truth_state`` is a copy: its row, computed after the die was driven
    elsewhere and stepped on, is bit for bit the row ``truth()`` gave when it was taken."""
    from sim_backend import simulated_station

    st = simulated_station(["cantilever-1"], seed=2)
    dev = "cantilever-1"
    st.set_drive(dev, vdc_v=1.0, vac_pk_v=0.1)
    st.clock.sleep(0.3)
    key, state = st.bench.truth_state(dev)
    then = st.bench.truth(dev)
    st.set_drive(dev, vdc_v=2.0, vac_pk_v=0.2)
    st.clock.sleep(0.3)
    now = st.bench.truth(dev)
    assert st.bench.truth_state(dev)[0] != key and now.vdc_at_die_v != then.vdc_at_die_v
    assert st.bench.truth_of(state).as_dict() == then.as_dict()
    st.set_drive(dev, vdc_v=0.0, vac_pk_v=0.0, on=False)
    st.close()


def _truth_run(out: Path, old_layout: bool) -> None:
    """A short run on the simulated bench with two truth tables (``probe``, ``results``);
    ``old_layout``: its truth written as the recorder wrote it before matrix tables (a group
    of one dataset per column, :meth:`Run.write_table_columns`), the same rows."""
    st = simulated_station(["cantilever-1"], seed=0)
    with open_run(st, "sweep", "cantilever-1", {}, out, False) as run:
        if old_layout:

            def as_columns(path: str, columns: Any, values: Any, units: Any, bools: Any) -> None:
                cols = {
                    name: np.array(col, dtype=bool if name in bools else np.float64)
                    for name, col in zip(columns, zip(*values, strict=True), strict=True)
                }
                run.write_table_columns(path, cols, units=units)

            run.write_table_matrix = as_columns  # type: ignore[method-assign,assignment]
        data = run.create_data(
            "probe", [Field("time", "s"), Field("vdc", "V")], signal="vdc", axes=["time"]
        )
        for vdc in (0.0, 3.0, 6.0):
            st.set_drive("cantilever-1", vdc_v=vdc, vac_pk_v=0.05)
            st.clock.sleep(6.0)  # sparse: each row written at once
            data.append(time=np.array([run.elapsed_s()]), vdc=np.array([vdc]))
        run.write_results({"n": Result(3, None)})
        st.set_drive("cantilever-1", vdc_v=0.0, vac_pk_v=0.0, on=False)
    st.close()


def test_files_written_before_matrix_tables_read_the_same(tmp_path: Path) -> None:
    """A truth table is one 2-D dataset now; a file written before (a group of columns)
    gives the same tables, rows, truth at given times, mean frequency and report entries
    through every reader."""
    import h5py

    from labgyro.report import RunView, render_html

    new, old = tmp_path / "new.h5", tmp_path / "old.h5"
    _truth_run(new, old_layout=False)
    _truth_run(old, old_layout=True)
    with h5py.File(new, "r") as fn, h5py.File(old, "r") as fo:
        for name in ("probe", "results"):
            assert isinstance(fn[f"entry/{truth_path('cantilever-1', name)}"], h5py.Dataset)
            assert isinstance(fo[f"entry/{truth_path('cantilever-1', name)}"], h5py.Group)
    for name in ("probe", "results"):
        t_new = read_truth_table(new, "cantilever-1", name)
        t_old = read_truth_table(old, "cantilever-1", name)
        assert t_new is not None and t_old is not None
        assert list(t_new) == list(t_old) == sorted(COLUMNS)
        for col in t_old:
            assert t_new[col].dtype == t_old[col].dtype, col
            np.testing.assert_array_equal(t_new[col], t_old[col], err_msg=col)
        assert read_truth(new, "cantilever-1", name) == read_truth(old, "cantilever-1", name)
    probe = read_truth_table(new, "cantilever-1", "probe")
    assert probe is not None and len(set(probe["vdc_at_die_v"])) == 3
    times = [0.0, *probe["time_s"], 99.0]
    at_new = truth_at(new, "cantilever-1", "probe", times)
    at_old = truth_at(old, "cantilever-1", "probe", times)
    assert at_new is not None and at_old is not None and list(at_new) == list(at_old)
    for col in at_old:
        np.testing.assert_array_equal(at_new[col], at_old[col], err_msg=col)
    m_new = mean_frequency_hz(new, "cantilever-1", "probe")
    assert math.isfinite(m_new) and m_new == mean_frequency_hz(old, "cantilever-1", "probe")

    def sim_entries(path: Path) -> list[tuple[str, str]]:
        html = render_html(RunView.load(path), [])
        return re.findall(r"id='result-(sim_[a-z0-9_]+)'.*?data-value='([^']*)'", html)

    entries = sim_entries(new)
    assert len(entries) == len(COLUMNS) - 1  # every float column of the results' row
    assert entries == sim_entries(old)
