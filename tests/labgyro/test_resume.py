"""Tests of labgyro.run.Resume and Run(append=True): refusals before anything is written,
rows, the backup kept until the resumed run completes, every earlier byte kept, the rows of
the interrupted step flagged partial in place."""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.core import SimClock, StationConfigError
from labgyro.run import (
    Field,
    Resume,
    Run,
    flag_suspender,
    read_run,
    read_suspensions,
)

FIELDS = [
    Field("step", "1", dtype="i8"),
    Field("label", "", dtype="str"),
    Field("rate", "deg/s"),
    Field("time", "s"),
]


class Station:
    def snapshot(self) -> dict[str, Any]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        return {}


def _run(
    path: Path,
    procedure: str = "toy",
    overwrite: bool = False,
    append: bool = False,
    **settings: Any,
) -> Run:
    base = {"device": "cantilever-1", "rates_dps": [0.0, 500.0, 1000.0], "dual": False,
            "vdc_v": 2.5}  # fmt: skip
    return Run(path, procedure=procedure, station=Station(), clock=SimClock(),
               sample={}, settings={**base, **settings}, program_version="0",
               overwrite=overwrite, append=append, handle_sigint=False)  # fmt: skip


def _first_session(path: Path, *, fail: bool = True) -> None:
    """Two of three steps done (times 10, 20), a log, a suspension, then a failure."""

    class CrashError(RuntimeError):
        pass

    run = _run(path)
    with pytest.raises(CrashError) if fail else contextlib.nullcontext(), run:
        data = run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        polls = []

        def locked() -> bool:  # unlocked at the first evaluation only
            polls.append(1)
            return len(polls) > 1

        run.add_suspender(flag_suspender("lock", locked, timeout_s=None, poll_s=1.0))
        for k, rate in enumerate((0.0, 500.0)):
            run.clock.sleep(10.0)
            run.log("plate", 25.0 + k, units="degC")
            data.append(step=k, label=f"s{k}", rate=rate, time=run.elapsed_s())
        run.checkpoint("after step 2")  # one suspension (closed)
        run.clock.sleep(5.0)
        run.log("plate", 99.0, units="degC")  # after the cutoff: dropped
        if fail:
            raise CrashError("power cut")


def test_refusals_before_anything_is_written(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    with pytest.raises(StationConfigError, match="no such run file"):
        Resume.open(path, "toy")
    _first_session(path)
    before = path.read_bytes()
    with pytest.raises(StationConfigError, match="is a 'toy' run, not a thermal one"):
        Resume.open(path, "thermal")
    previous = Resume.open(path, "toy", unfinished=True)
    assert previous.status == "failed" and "power cut" in previous.abort_reason
    with pytest.raises(StationConfigError, match=r"--resume: device differs: the file has "
                       r"'cantilever-1', asked 'crab-leg-2'"):  # fmt: skip
        previous.check_setting("device", "crab-leg-2")
    with pytest.raises(StationConfigError, match="rates_dps differ: the file has"):
        previous.check_setting("rates_dps", [0.0, 500.0, 750.0])
    with pytest.raises(StationConfigError, match="rates differ"):
        previous.check_setting("rates_dps", (0.0, 500.0), label="rates")
    with pytest.raises(StationConfigError, match=r"vdc_v differs: the file has 2\.5, asked 3"):
        previous.check_setting("vdc_v", 3.0)
    with pytest.raises(StationConfigError, match="dual differs"):
        previous.check_setting("dual", True)
    with pytest.raises(StationConfigError, match="no table, sweep data in it"):
        previous.require_data("steps", "table", "sweep")
    with pytest.raises(StationConfigError, match="every step is already complete"):
        previous.set_done(3, 3, "step")
    previous.check_setting("device", "cantilever-1")
    previous.check_setting("rates_dps", (0, 500, 1000))
    previous.check_setting("vdc_v", 2.5 * (1 + 1e-12))
    previous.check_setting("dual", False)
    previous.require_data("steps")
    assert previous.set_done(2, 3, "step") == 2
    assert path.read_bytes() == before  # nothing written, no backup made
    assert not previous.backup_path.exists()


def test_unfinished_only(tmp_path: Path) -> None:
    path = tmp_path / "done.h5"
    _first_session(path, fail=False)
    assert Resume.open(path, "toy").status == "completed"
    with pytest.raises(StationConfigError, match="the run completed: nothing to resume"):
        Resume.open(path, "toy", unfinished=True)
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(StationConfigError, match="cannot read it"):
        Resume.open(junk, "toy")


def test_rows_and_backup(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    _first_session(path)
    previous = Resume.open(path, "toy", unfinished=True)
    previous.set_done(2, 3, "step")
    assert previous.n_rows("steps") == 2 and previous.n_rows("nope") == 0
    np.testing.assert_array_equal(previous.column("steps", "step", int), [0, 1])
    rows = previous.rows("steps", [*FIELDS, Field("extra", "V")], [1])
    assert rows == [{"step": 1, "label": "s1", "rate": 500.0, "time": 20.0,
                     "extra": rows[0]["extra"]}]  # fmt: skip
    assert math.isnan(rows[0]["extra"]) and isinstance(rows[0]["step"], int)
    backup = previous.backup()
    assert backup == Path(str(path) + ".orig") and backup.read_bytes() == path.read_bytes()
    original = backup.read_bytes()

    class CrashError(RuntimeError):
        pass

    with pytest.raises(CrashError), _run(path, append=True) as run:  # a resume that fails
        run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        raise CrashError
    assert backup.exists()  # kept: the resumed run did not complete
    previous.finish()  # called by mistake after a failed resume: the backup stays
    assert backup.exists()
    again = Resume.open(path, "toy", unfinished=True)  # the file (appended to) resumes again
    assert again.backup() == backup and backup.read_bytes() == original  # never replaced
    with _run(path, append=True):  # a resumed run that completes
        pass
    previous.finish()
    assert not backup.exists()
    previous.finish()  # no backup: nothing to do


def test_resumed_run_appends_and_keeps_every_byte(tmp_path: Path) -> None:
    """The earlier session's rows, time axis, logs, suspensions and start_time are what they
    were, bit for bit; the new rows follow on the same time axis 1 s after the latest time."""
    from tests.h5_content import assert_kept, content

    path = tmp_path / "r.h5"
    _first_session(path)
    before = content(path)
    (s1,) = read_suspensions(path)
    first = read_run(path)
    assert first.duration_s is not None
    previous = Resume.open(path, "toy", unfinished=True)
    previous.set_done(2, 3, "step")
    previous.backup()
    with _run(path, append=True, resumed_from_step=2) as run:
        assert run.start_time == first.start_time and run.resume_number == 1
        assert run.elapsed_s() == pytest.approx(first.duration_s + 1.0)
        data = run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        assert len(data) == 2 and data.read("time").tolist() == [10.0, 20.0]
        assert data.flag_partial(np.ones(2, bool), "nothing") == 0
        run.clock.sleep(3.0)
        data.append(step=2, label="s2", rate=1000.0, time=run.elapsed_s())
        run.log("plate", 27.0, units="degC")
    previous.finish()
    assert not previous.backup_path.exists()
    assert assert_kept(before, path) > 0
    rf = read_run(path)
    assert rf.status == "completed" and rf.start_time == first.start_time
    t_resume = first.duration_s + 1.0
    np.testing.assert_allclose(rf.data["steps"]["time"], [10.0, 20.0, t_resume + 3.0])
    assert list(rf.data["steps"]["label"]) == ["s0", "s1", "s2"]
    np.testing.assert_allclose(rf.logs["plate"]["value"], [25.0, 26.0, 99.0, 27.0])
    assert np.all(np.diff(rf.logs["plate"]["time"]) > 0)
    (s,) = read_suspensions(path)
    assert (s.start_s, s.end_s, s.outcome) == (s1.start_s, s1.end_s, s1.outcome)
    (rec,) = rf.resumes
    assert rec["previous_status"] == "failed" and "power cut" in rec["previous_abort_reason"]
    assert rec["time_offset_s"] == pytest.approx(t_resume) and rec["status"] == "completed"
    assert rf.settings["resumed_from_step"] == 2


@dataclass(frozen=True)
class ToyConfig:
    device: str
    rates_dps: tuple[float, ...] = (0.0,)
    dual: bool = False

    def __post_init__(self) -> None:
        if not self.rates_dps:
            raise ValueError("no rates")


def test_config_from_the_file(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    _first_session(path)
    previous = Resume.open(path, "toy")
    kw = previous.config_kwargs(ToyConfig)
    assert set(kw) == {"device", "rates_dps", "dual"}  # vdc_v is no field of ToyConfig
    kw["rates_dps"] = tuple(kw["rates_dps"])
    assert previous.make_config(ToyConfig, kw) == ToyConfig("cantilever-1", (0.0, 500.0, 1000.0))
    with pytest.raises(StationConfigError, match="its settings: no rates"):
        previous.make_config(ToyConfig, {**kw, "rates_dps": ()})
    with pytest.raises(TypeError):
        previous.config_kwargs(dict)


def test_row_tables_are_kept_and_appended_to(tmp_path: Path) -> None:
    """What a subscriber wrote beside the data (Run.write_table) stays as written on a
    resume; the resumed session's rows follow."""
    path = tmp_path / "t.h5"
    with _run(path) as run:
        for t in (10.0, 20.0, 30.0):
            run.write_table("beside/steps", {"time_s": t, "value": t / 10}, units={"time_s": "s"})
        run.write_table("beside/notes", {"n": 7})
    with _run(path, append=True) as run:
        run.write_table("beside/steps", {"time_s": run.elapsed_s(), "value": 9.0},
                        units={"time_s": "s"})  # fmt: skip
    with h5py.File(path, "r") as f:
        steps = f["entry/beside/steps"]
        np.testing.assert_allclose(steps["time_s"][()], [10.0, 20.0, 30.0, 31.0])
        np.testing.assert_allclose(steps["value"][()], [1.0, 2.0, 3.0, 9.0])
        assert list(f["entry/beside/notes/n"][()]) == [7]


@pytest.mark.parametrize("damage", ["truncated", "no settings", "not hdf5"])
def test_damaged_file_refused_before_anything_is_written(tmp_path: Path, damage: str) -> None:
    path = tmp_path / "d.h5"
    _first_session(path)
    if damage == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif damage == "no settings":
        with h5py.File(path, "a") as f:
            f["entry/settings"].attrs["NX_class"] = np.zeros((2, 2))
            del f["entry/status"]
            f["entry/status"] = np.arange(3)  # not a string
    else:
        path.write_bytes(b"garbage" * 100)
    before = path.read_bytes()
    with pytest.raises(StationConfigError, match="--resume"):
        Resume.open(path, "toy", unfinished=True)
    assert path.read_bytes() == before  # nothing written
    assert not Path(str(path) + ".orig").exists()


def test_interrupted_rows_are_kept_flagged_partial(tmp_path: Path) -> None:
    """Rows after the last completed one (the interrupted step) stay where they are, bit for
    bit, flagged partial in /entry/partial_rows; read_run gives them apart."""
    from tests.h5_content import assert_kept, content

    path = tmp_path / "p.h5"
    run = _run(path)
    with pytest.raises(KeyboardInterrupt), run:  # Ctrl-C in the middle of step 3
        data = run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        for k, (rate, t) in enumerate(((0.0, 10.0), (500.0, 20.0), (1000.0, 24.5))):
            data.append(step=k, label=f"s{k}", rate=rate, time=t)
        raise KeyboardInterrupt
    before = content(path)
    with _run(path, append=True) as run2:
        stream = run2.create_data("steps", FIELDS, signal="rate", axes=["time"])
        assert stream.flag_partial(stream.read("time") <= 20.0, "interrupted step") == 1
        stream.append(step=2, label="s2", rate=1000.0, time=run2.elapsed_s())
    assert_kept(before, path)
    rf = read_run(path)
    assert rf.data["steps"]["time"].tolist() == [10.0, 20.0, rf.data["steps"]["time"][2]]
    assert rf.data["steps"]["time"][2] > 24.5
    assert rf.partial["steps"]["time"].tolist() == [24.5]
    assert list(rf.partial["steps"]["label"]) == ["s2"]
    # read in windows (a report's read): rows 0-2, the flagged one among them kept apart
    shown = read_run(path, max_rows=3)
    assert shown.windowed["steps"] == {"rows": 4, "read": 3, "windows": 1, "window_rows": 3}
    assert shown.data["steps"]["time"].tolist() == [10.0, 20.0]
    assert list(shown.data["steps"]["label"]) == ["s0", "s1"]
    assert shown.partial["steps"]["time"].tolist() == [24.5]
    assert list(shown.partial["steps"]["label"]) == ["s2"]
    with h5py.File(path, "r") as f:
        assert f["entry/steps/time"].shape == (4,)
        table = f["entry/partial_rows"]
        assert table["data"].asstr()[()].tolist() == ["steps"]
        assert (table["start"][0], table["stop"][0], table["session"][0]) == (2, 3, 1)


def test_a_row_cut_in_the_middle_of_an_append_is_kept_flagged(tmp_path: Path) -> None:
    """A process killed between two columns of one append leaves columns of different
    lengths: the resumed run extends the short ones and flags the row, nothing is cut."""
    path = tmp_path / "cut.h5"
    with _run(path) as run:
        data = run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        data.append(step=0, label="s0", rate=0.0, time=1.0)
    with h5py.File(path, "a") as f:  # the second append reached only "step" and "label"
        for name, value in (("step", 1), ("label", "s1")):
            f[f"entry/steps/{name}"].resize((2,))
            f[f"entry/steps/{name}"][1] = value
    with _run(path, append=True) as run:
        stream = run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        assert len(stream) == 2
    rf = read_run(path)
    assert rf.data["steps"]["step"].tolist() == [0] and rf.partial["steps"]["step"].tolist() == [1]
    assert list(rf.partial["steps"]["label"]) == ["s1"]


def test_a_file_left_by_a_killed_writer_is_rebuilt_value_for_value(tmp_path: Path) -> None:
    """A file still ``running`` (its writer died) is copied object by object into a fresh
    file before the resumed run appends (HDF5 may not write again into what a dead writer
    left); every value and attribute is what it was, the datasets still grow."""
    from tests.h5_content import assert_kept, content

    path = tmp_path / "k.h5"
    _first_session(path)
    with h5py.File(path, "a") as f:  # what a SIGKILL leaves: status still "running"
        f["entry/status"][()] = "running"
        for name in ("end_time", "duration_s", "abort_reason"):
            del f[f"entry/{name}"]
    before, inode = content(path), path.stat().st_ino
    with _run(path, append=True) as run:
        data = run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        data.append(step=2, label="s2", rate=1000.0, time=run.elapsed_s())
    assert path.stat().st_ino != inode  # rebuilt
    assert assert_kept(before, path) > 0
    assert read_run(path).data["steps"]["label"].tolist() == ["s0", "s1", "s2"]
