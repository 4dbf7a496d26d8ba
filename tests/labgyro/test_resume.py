"""Tests of labgyro.run.Resume: refusals before anything is written, rows, time shift,
backup kept until the resumed run completes, copied logs and suspensions."""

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


def _run(path: Path, procedure: str = "toy", overwrite: bool = False, **settings: Any) -> Run:
    base = {"device": "cantilever-1", "rates_dps": [0.0, 500.0, 1000.0], "dual": False,
            "vdc_v": 2.5}  # fmt: skip
    return Run(path, procedure=procedure, station=Station(), clock=SimClock(),
               sample={}, settings={**base, **settings}, program_version="0",
               overwrite=overwrite, handle_sigint=False)  # fmt: skip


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


def test_rows_shift_copy_and_backup(tmp_path: Path) -> None:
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

    with pytest.raises(RuntimeError, match="set_cutoff"):
        previous.copy_logs(_run(tmp_path / "x.h5"))
    backup = previous.backup()
    assert backup == Path(str(path) + ".orig") and backup.read_bytes() == path.read_bytes()

    class CrashError(RuntimeError):
        pass

    with pytest.raises(CrashError), _run(path, overwrite=True) as run:  # a resumed run that fails
        assert previous.set_cutoff(20.0) == -21.0
        previous.copy_rows(run.create_data("steps", FIELDS, signal="rate", axes=["time"]))
        raise CrashError
    assert backup.exists()  # kept: the resumed run did not complete
    previous.finish()  # called by mistake after a failed resume: the backup stays
    assert backup.exists()
    with pytest.raises(StationConfigError, match="orig exists"):  # no second resume over it
        Resume.open(path, "thermal")
    with _run(path, overwrite=True):  # a resumed run that completes
        pass
    previous.finish()
    assert not backup.exists()
    previous.finish()  # no backup: nothing to do


def test_resumed_run_end_to_end(tmp_path: Path) -> None:
    path = tmp_path / "r.h5"
    _first_session(path)
    (s1,) = read_suspensions(path)
    previous = Resume.open(path, "toy", unfinished=True)
    previous.set_done(2, 3, "step")
    previous.backup()
    with _run(path, overwrite=True) as run:
        data = run.create_data("steps", [*FIELDS, Field("extra", "V")], signal="rate",
                               axes=["time"])  # fmt: skip
        shift = previous.set_cutoff(20.0)
        assert previous.copy_rows(data, np.array([True, True])) == 2
        assert previous.copy_rows(data, [], source="steps") == 0
        assert previous.copy_logs(run) == 1
        assert previous.copy_suspensions(run) == 1
        run.clock.sleep(3.0)
        data.append(step=2, label="s2", rate=1000.0, time=run.elapsed_s(), extra=1.0)
    previous.finish()
    assert not previous.backup_path.exists()
    rf = read_run(path)
    steps = rf.data["steps"]
    np.testing.assert_allclose(steps["time"], [10.0 + shift, 20.0 + shift, 3.0])
    assert steps["time"][1] == pytest.approx(-1.0)
    assert list(steps["label"]) == ["s0", "s1", "s2"]
    assert math.isnan(steps["extra"][0]) and steps["extra"][2] == 1.0
    np.testing.assert_allclose(rf.logs["plate"]["value"], [25.0, 26.0])  # 99 dropped
    np.testing.assert_allclose(rf.logs["plate"]["time"], [-11.0, -1.0])
    (s,) = read_suspensions(path)
    assert s.name == s1.name and s.start_s == pytest.approx(s1.start_s + shift)
    assert s.duration_s == pytest.approx(s1.duration_s) and s.outcome == s1.outcome


def test_open_suspension_is_kept_open_as_interrupted(tmp_path: Path) -> None:
    from labgyro.run import Suspension

    path = tmp_path / "r.h5"
    _first_session(path)
    previous = Resume.open(path, "toy")
    previous.suspensions = [Suspension("lock", 5.0, math.nan, "unlocked")]  # never ended
    with _run(path, overwrite=True) as run:
        previous.set_cutoff(20.0)
        assert previous.copy_suspensions(run) == 1
    (s,) = read_suspensions(path)
    assert s.outcome == "interrupted" and s.start_s == pytest.approx(-16.0)
    assert math.isnan(s.end_s)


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


def test_row_tables_are_copied_up_to_the_cutoff_shifted(tmp_path: Path) -> None:
    """What a subscriber wrote beside the data (Run.write_table) comes along on a resume:
    rows up to the cutoff, ``time_s`` shifted like the data; a table without ``time_s``
    whole."""
    path = tmp_path / "t.h5"
    with _run(path) as run:
        for t in (10.0, 20.0, 30.0):
            run.write_table("beside/steps", {"time_s": t, "value": t / 10}, units={"time_s": "s"})
        run.write_table("beside/notes", {"n": 7})
    previous = Resume.open(path, "toy")
    assert set(previous.tables[0]) == {"beside/steps", "beside/notes"}
    previous.backup()
    with _run(path, overwrite=True) as run:
        shift = previous.set_cutoff(20.0)
        assert previous.copy_tables(run) == 3  # two timed rows up to 20 s, the untimed one
    with h5py.File(path, "r") as f:
        steps = f["entry/beside/steps"]
        np.testing.assert_allclose(steps["time_s"][()], [10.0 + shift, 20.0 + shift])
        np.testing.assert_allclose(steps["value"][()], [1.0, 2.0])
        assert steps["time_s"].attrs["units"] == "s"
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
    """Rows after the last completed one (the interrupted step) are not dropped: they are
    kept bit for bit in /entry/resumed_partial/<group>, flagged partial."""
    path = tmp_path / "p.h5"
    run = _run(path)
    with pytest.raises(KeyboardInterrupt), run:  # Ctrl-C in the middle of step 3
        data = run.create_data("steps", FIELDS, signal="rate", axes=["time"])
        for k, (rate, t) in enumerate(((0.0, 10.0), (500.0, 20.0), (1000.0, 24.5))):
            data.append(step=k, label=f"s{k}", rate=rate, time=t)
        raise KeyboardInterrupt
    previous = Resume.open(path, "toy", unfinished=True)
    previous.backup()
    with _run(path, overwrite=True) as run2:
        previous.set_cutoff(20.0)
        stream = run2.create_data("steps", FIELDS, signal="rate", axes=["time"])
        t = previous.column("steps", "time")
        assert previous.copy_rows(stream, keep=t <= 20.0) == 2
    with h5py.File(path, "r") as f:
        part = f["entry/resumed_partial/steps"]
        assert bool(part.attrs["partial"]) and list(part.attrs["source_rows"]) == [2]
        assert part["time"][()].tolist() == [24.5] and part["rate"][()].tolist() == [1000.0]
        assert part["label"].asstr()[()].tolist() == ["s2"]
        assert part["time"].attrs["units"] == "s"
        assert f["entry/steps/time"].shape == (2,)
    previous.finish()
    assert not previous.backup_path.exists()
