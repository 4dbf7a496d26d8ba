"""Tests of labgyro.run: NeXus layout, exit handling, crash safety, round trips."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
from datetime import datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.core import LabgyroError, SimClock, WallClock
from labgyro.run import (
    DataStream,
    Field,
    Result,
    Run,
    RunAborted,
    RunExistsError,
    RunStateError,
    SafeStateTarget,
    read_run,
    read_tree,
    results_json,
    write_tree,
)

REPO_ROOT = Path(__file__).resolve().parents[2]

SNAPSHOT: dict[str, Any] = {
    "hf2li": {
        "demod": {"freq_hz": 24_000.5, "order": 4, "enabled": True},
        "serial": "dev1234",
        "offsets": [0.1, 0.2, 0.3],
        "channels": ["x", "y"],
        "label": None,
    },
    "rate_table": {"rate_dps": 0.0, "limit_dps": 900, "port": "COM3"},
}


class FakeStation:
    """Implements SafeStateTarget and records every call."""

    def __init__(
        self,
        safe_result: dict[str, str | None] | None = None,
        raise_in_safe: bool = False,
    ) -> None:
        self.calls: list[str] = []
        self._safe_result = (
            {"hf2li": None, "rate_table": None} if safe_result is None else safe_result
        )
        self._raise_in_safe = raise_in_safe

    def snapshot(self) -> dict[str, Any]:
        self.calls.append("snapshot")
        return SNAPSHOT

    def safe_state(self) -> dict[str, str | None]:
        self.calls.append("safe_state")
        if self._raise_in_safe:
            raise RuntimeError("bus on fire")
        return dict(self._safe_result)


def make_run(path: Path, station: FakeStation | None = None, **kwargs: Any) -> Run:
    return Run(
        path,
        procedure=kwargs.pop("procedure", "allan_variance"),
        station=station if station is not None else FakeStation(),
        clock=kwargs.pop("clock", SimClock(start_epoch=1_700_000_000.0)),
        sample=kwargs.pop("sample", {"name": "G7-04", "wafer": 3, "notes": None}),
        settings=kwargs.pop("settings", {"tau_s": [0.1, 1.0, 10.0], "duration_s": 3600.0}),
        program_version="0.1.0",
        **kwargs,
    )


RATE_FIELDS = [
    Field("time", "s", long_name="Time"),
    Field("rate", "deg/s", long_name="Angular rate"),
    Field("temperature", "degC"),
]


def _attr(obj: h5py.HLObject, name: str) -> Any:
    value = obj.attrs[name]
    return value.decode() if isinstance(value, bytes) else value


def _str(ds: h5py.Dataset) -> str:
    return str(ds.asstr()[()])


def completed_run(tmp_path: Path) -> tuple[Path, FakeStation]:
    path = tmp_path / "runs" / "day1" / "allan.nxs"
    station = FakeStation()
    clock = SimClock(start_epoch=1_700_000_000.0)
    with make_run(path, station, clock=clock) as run:
        assert run.status == "running"
        rate = run.create_data("rate", RATE_FIELDS, signal="rate", axes=["time"], title="Rate")
        freq = run.create_data(
            "frequency",
            [Field("time", "s"), Field("f_hz", "Hz")],
            signal="f_hz",
            axes=["time"],
        )
        for k in range(3):
            t = np.arange(10) + 10 * k
            rate.append(time=t, rate=0.01 * t, temperature=np.full(10, 25.0))
            freq.append(time=t, f_hz=24_000 + t)
            clock.sleep(10.0)
        run.log("chamber_temp", 25.1, units="degC")
        run.write_results(
            {
                "arw": Result(0.12, "deg/sqrt(h)", error=0.01),
                "bias_instability": Result(1.5, "deg/h"),
                "passed": Result(True, None),
                "operator": Result("ada", None),
                "n_tau": Result(3, None),
            }
        )
    assert run.status == "completed"
    return path, station


# --------------------------------------------------------------------------- 1. layout


def test_completed_run_layout(tmp_path: Path) -> None:
    path, station = completed_run(tmp_path)
    assert station.calls.count("safe_state") == 1
    assert station.calls.count("snapshot") == 1
    assert path.exists()

    with h5py.File(path, "r") as f:
        assert _attr(f, "NX_class") == "NXroot"
        assert _attr(f, "creator") == "labgyro"
        assert _attr(f, "file_name").endswith("allan.nxs")
        for key in ("file_time", "HDF5_Version", "h5py_version"):
            assert _attr(f, key)
        datetime.fromisoformat(_attr(f, "file_time"))

        # @default chain root -> entry -> first NXdata
        entry = f[_attr(f, "default")]
        assert entry.name == "/entry"
        assert _attr(entry, "NX_class") == "NXentry"
        assert _attr(entry, "default") == "rate"
        data = entry[_attr(entry, "default")]
        assert _attr(data, "NX_class") == "NXdata"
        assert _attr(data, "signal") == "rate"
        assert list(data.attrs["axes"]) == ["time"]
        assert int(data.attrs["time_indices"]) == 0
        assert _str(data["title"]) == "Rate"

        # metadata
        assert _str(entry["status"]) == "completed"
        assert _str(entry["procedure"]) == "allan_variance"
        assert _str(entry["clock"]) == "simulated"
        assert _str(entry["abort_reason"]) == ""
        start = datetime.fromisoformat(_str(entry["start_time"]))
        end = datetime.fromisoformat(_str(entry["end_time"]))
        assert start.tzinfo is not None and end.tzinfo is not None
        assert start.timestamp() == pytest.approx(1_700_000_000.0)
        assert float(entry["duration_s"][()]) == pytest.approx(30.0)
        assert _attr(entry["duration_s"], "units") == "s"
        prog = entry["program_name"]
        assert _str(prog) == "labgyro"
        assert _attr(prog, "version") == "0.1.0"
        assert isinstance(_attr(prog, "git_commit"), str) and _attr(prog, "git_commit")
        assert isinstance(prog.attrs["git_dirty"], np.bool_ | bool)
        assert h5py.check_string_dtype(entry["status"].dtype).length is None  # variable length

        # instrument / sample / settings
        inst = entry["instrument"]
        assert _attr(inst, "NX_class") == "NXinstrument"
        assert _attr(inst["hf2li"], "NX_class") == "NXcollection"
        assert _attr(inst["hf2li/demod"], "NX_class") == "NXcollection"
        assert float(inst["hf2li/demod/freq_hz"][()]) == 24_000.5
        assert bool(inst["hf2li/demod/enabled"][()]) is True
        assert _str(inst["hf2li/serial"]) == "dev1234"
        assert h5py.check_string_dtype(inst["hf2li/serial"].dtype).encoding == "utf-8"
        assert _str(inst["hf2li/label"]) == "None"
        assert bool(inst["hf2li/label"].attrs["none"]) is True
        np.testing.assert_allclose(inst["hf2li/offsets"][()], [0.1, 0.2, 0.3])
        assert read_tree(inst) == SNAPSHOT
        sample = entry["sample"]
        assert _attr(sample, "NX_class") == "NXsample"
        assert _str(sample["name"]) == "G7-04"
        settings = entry["settings"]
        assert _attr(settings, "NX_class") == "NXparameters"
        np.testing.assert_allclose(settings["tau_s"][()], [0.1, 1.0, 10.0])

        # every field of every NXdata: units, long_name, resizable 1-D, chunked
        nxdata = [g for g in entry.values() if g.attrs.get("NX_class") == "NXdata"]
        assert sorted(g.name for g in nxdata) == ["/entry/frequency", "/entry/rate"]
        for group in nxdata:
            assert _attr(group, "signal") in group
            for axis in group.attrs["axes"]:
                assert axis in group
            for name, ds in group.items():
                if name == "title":
                    continue
                assert "units" in ds.attrs, f"{ds.name} has no units"
                assert "long_name" in ds.attrs
                assert ds.ndim == 1 and ds.maxshape == (None,) and ds.chunks is not None
                assert ds.shape == (30,)
        assert _attr(entry["rate/rate"], "units") == "deg/s"
        assert _attr(entry["rate/rate"], "long_name") == "Angular rate"
        assert _attr(entry["rate/temperature"], "long_name") == "temperature"
        np.testing.assert_allclose(entry["rate/time"][()], np.arange(30))
        np.testing.assert_allclose(entry["rate/rate"][()], 0.01 * np.arange(30))

        # results
        res = entry["results"]
        assert _attr(res, "NX_class") == "NXcollection"
        assert float(res["arw"][()]) == 0.12
        assert _attr(res["arw"], "units") == "deg/sqrt(h)"
        assert float(res["arw_error"][()]) == 0.01
        assert _attr(res["bias_instability"], "units") == "deg/h"
        assert "bias_instability_error" not in res

        # safe state
        safe = entry["safe_state"]
        assert bool(safe.attrs["all_safe"]) is True
        assert {k: _str(v) for k, v in safe.items()} == {"hf2li": "ok", "rate_table": "ok"}

        # log
        log = entry["logs/chamber_temp"]
        assert _attr(log, "NX_class") == "NXlog"
        assert _attr(log["value"], "units") == "degC"
        assert _attr(log["time"], "units") == "s"
        np.testing.assert_allclose(log["time"][()], [30.0])


# --------------------------------------------------------------------------- 2. nexusformat


def test_independent_nexus_reader(tmp_path: Path) -> None:
    nexus = pytest.importorskip("nexusformat.nexus")
    path, _ = completed_run(tmp_path)
    root = nexus.nxload(str(path))
    try:
        plottable = root.plottable_data
        assert plottable is not None
        assert plottable.nxclass == "NXdata"
        assert plottable.nxname == "rate"
        assert plottable.nxsignal.nxname == "rate"
        assert [axis.nxname for axis in plottable.nxaxes] == ["time"]
        np.testing.assert_allclose(plottable.nxsignal.nxdata, 0.01 * np.arange(30))
        assert root.entry.plottable_data.nxname == "rate"
        assert str(root.entry.status.nxvalue) == "completed"
        assert root.entry.frequency.nxsignal.nxname == "f_hz"
    finally:
        root.nxfile.close()


# --------------------------------------------------------------------------- 3. exit paths


def test_exception_marks_run_failed_and_propagates(tmp_path: Path) -> None:
    path = tmp_path / "fail.nxs"
    station = FakeStation()
    with (
        pytest.raises(ValueError, match="lock-in lost reference") as excinfo,
        make_run(path, station) as run,
    ):
        stream = run.create_data("rate", RATE_FIELDS, signal="rate", axes=["time"])
        stream.append(time=[0.0, 1.0], rate=[0.1, 0.2], temperature=[25.0, 25.0])
        raise ValueError("lock-in lost reference")
    assert str(excinfo.value) == "lock-in lost reference"
    assert station.calls.count("safe_state") == 1
    assert run.status == "failed"
    rf = read_run(path)
    assert rf.status == "failed"
    assert not rf.interrupted
    assert "ValueError" in rf.abort_reason and "lock-in lost reference" in rf.abort_reason
    assert rf.end_time is not None
    np.testing.assert_allclose(rf.data["rate"]["rate"], [0.1, 0.2])
    with pytest.raises(RunStateError):
        stream.append(time=[2.0], rate=[0.3], temperature=[25.0])


def test_keyboard_interrupt_marks_run_aborted(tmp_path: Path) -> None:
    path = tmp_path / "ctrl_c.nxs"
    station = FakeStation()
    with pytest.raises(KeyboardInterrupt), make_run(path, station):
        raise KeyboardInterrupt
    assert station.calls.count("safe_state") == 1
    rf = read_run(path)
    assert rf.status == "aborted"
    assert "KeyboardInterrupt" in rf.abort_reason


def test_run_aborted_marks_run_aborted(tmp_path: Path) -> None:
    path = tmp_path / "abort.nxs"
    assert issubclass(RunAborted, LabgyroError)
    with pytest.raises(RunAborted, match="operator pressed stop"), make_run(path) as run:
        raise RunAborted("operator pressed stop")
    assert run.status == "aborted"
    rf = read_run(path)
    assert rf.status == "aborted"
    assert rf.abort_reason == "RunAborted: operator pressed stop"


def test_safe_state_error_recorded(tmp_path: Path) -> None:
    path = tmp_path / "unsafe.nxs"
    station = FakeStation(safe_result={"hf2li": None, "rate_table": "timeout stopping table"})
    with make_run(path, station):
        pass
    with h5py.File(path, "r") as f:
        safe = f["entry/safe_state"]
        assert bool(safe.attrs["all_safe"]) is False
        assert _str(safe["hf2li"]) == "ok"
        assert _str(safe["rate_table"]) == "timeout stopping table"
        assert _str(f["entry/status"]) == "completed"
    rf = read_run(path)
    assert rf.all_safe is False
    assert rf.safe_state == {"hf2li": "ok", "rate_table": "timeout stopping table"}


def test_safe_state_raising_still_writes_status(tmp_path: Path) -> None:
    path = tmp_path / "safe_raises.nxs"
    station = FakeStation(raise_in_safe=True)
    with pytest.raises(ZeroDivisionError), make_run(path, station):
        _ = 1 / 0
    assert station.calls.count("safe_state") == 1
    rf = read_run(path)
    assert rf.status == "failed"
    assert "ZeroDivisionError" in rf.abort_reason
    assert rf.all_safe is False
    assert any("bus on fire" in text for text in rf.safe_state.values())

    # and without an exception in the block the run still completes
    path2 = tmp_path / "safe_raises_ok.nxs"
    with make_run(path2, FakeStation(raise_in_safe=True)):
        pass
    rf2 = read_run(path2)
    assert rf2.status == "completed"
    assert rf2.all_safe is False


def test_snapshot_failure_on_enter_is_recorded(tmp_path: Path) -> None:
    class BadSnapshot(FakeStation):
        def snapshot(self) -> dict[str, Any]:
            self.calls.append("snapshot")
            raise OSError("instrument not answering")

    path = tmp_path / "bad_snapshot.nxs"
    station = BadSnapshot()
    run = make_run(path, station)
    with pytest.raises(OSError, match="not answering"), run:
        pytest.fail("block must not run")  # pragma: no cover
    assert station.calls == ["snapshot", "safe_state"]
    assert read_run(path).status == "failed"


# --------------------------------------------------------------------------- 4. crash safety

CHILD = """
import os, signal, sys
import numpy as np
from labgyro.core import WallClock
from labgyro.run import Field, Run

class Station:
    def snapshot(self):
        return {"sim": {"rate_dps": 1.0}}
    def safe_state(self):
        return {"sim": None}

path = sys.argv[1]
run = Run(path, procedure="crash", station=Station(), clock=WallClock(),
          sample={"name": "crash-dummy"}, settings={}, program_version="0.1.0",
          flush_interval_s=3600.0)
run.__enter__()
stream = run.create_data("rate", [Field("time", "s"), Field("rate", "deg/s")],
                         signal="rate", axes=["time"])
run.log("temp", 20.0, units="degC")
n = 0
for batch in range(20):
    t = np.arange(n, n + 500, dtype=float)
    stream.append(time=t, rate=2.0 * t)
    n += 500
    run.flush(force=True)
flushed = n
# more samples that are appended but never explicitly flushed
for batch in range(3):
    t = np.arange(n, n + 500, dtype=float)
    stream.append(time=t, rate=2.0 * t)
    n += 500
print(flushed, flush=True)
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_leaves_valid_file(tmp_path: Path) -> None:
    path = tmp_path / "crash.nxs"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO_ROOT), env.get("PYTHONPATH", "")) if p)
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(CHILD), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    flushed = int(proc.stdout.strip())
    assert flushed == 10_000

    with h5py.File(path, "r") as f:
        assert _str(f["entry/status"]) == "running"
        assert "end_time" not in f["entry"]
        assert "safe_state" not in f["entry"]
        n_time = f["entry/rate/time"].shape[0]
        n_rate = f["entry/rate/rate"].shape[0]
    assert n_time >= flushed and n_rate >= flushed

    rf = read_run(path)
    assert rf.status == "running"
    assert rf.interrupted is True
    assert rf.procedure == "crash"
    assert rf.clock == "wall"
    assert rf.sample == {"name": "crash-dummy"}
    times = rf.data["rate"]["time"]
    assert times.shape[0] >= flushed
    np.testing.assert_array_equal(times[:flushed], np.arange(flushed, dtype=float))
    np.testing.assert_array_equal(rf.data["rate"]["rate"][:flushed], 2.0 * times[:flushed])
    assert rf.units["rate"] == {"time": "s", "rate": "deg/s"}
    assert rf.logs["temp"]["units"] == "degC"


# --------------------------------------------------------------------------- 5. validation


def test_overwrite_refused_before_anything_happens(tmp_path: Path) -> None:
    path = tmp_path / "exists.nxs"
    path.write_bytes(b"precious data")
    station = FakeStation()
    with pytest.raises(RunExistsError, match=re.escape(str(path))) as excinfo:
        make_run(path, station)
    assert isinstance(excinfo.value, FileExistsError)
    assert isinstance(excinfo.value, LabgyroError)
    assert station.calls == []
    assert path.read_bytes() == b"precious data"

    with make_run(path, station, overwrite=True):
        pass
    assert read_run(path).status == "completed"


def test_bad_signal_and_axes_rejected(tmp_path: Path) -> None:
    with make_run(tmp_path / "bad.nxs") as run:
        with pytest.raises(ValueError, match="signal 'omega'"):
            run.create_data("a", RATE_FIELDS, signal="omega", axes=["time"])
        with pytest.raises(ValueError, match="axis 'tau'"):
            run.create_data("b", RATE_FIELDS, signal="rate", axes=["tau"])
        with pytest.raises(ValueError, match="both signal and axis"):
            run.create_data("c", RATE_FIELDS, signal="rate", axes=["rate"])
        with pytest.raises(ValueError, match="duplicate field"):
            run.create_data("d", [Field("t", "s"), Field("t", "s")], signal="t", axes=["t"])
        with pytest.raises(ValueError, match="data name"):
            run.create_data("x/y", RATE_FIELDS, signal="rate", axes=["time"])
        assert not any(k in run.entry for k in "abcd")
        stream = run.create_data("ok", RATE_FIELDS, signal="rate", axes="time")
        assert isinstance(stream, DataStream)
        with pytest.raises(ValueError, match="already exists"):
            run.create_data("ok", RATE_FIELDS, signal="rate", axes=["time"])
        with pytest.raises(ValueError, match="missing"):
            stream.append(time=[1.0], rate=[1.0])
        with pytest.raises(ValueError, match="unknown"):
            stream.append(time=[1.0], rate=[1.0], temperature=[1.0], bogus=[1.0])
        with pytest.raises(ValueError, match="different lengths"):
            stream.append(time=[1.0, 2.0], rate=[1.0], temperature=[1.0])
        assert len(stream) == 0
        stream.append(time=1.0, rate=2.0, temperature=3.0)
        assert len(stream) == 1
        assert run.entry["ok/time"].shape == (1,)
    with pytest.raises(ValueError, match="dtype"):
        Field("x", "s", dtype="nonsense")


def test_results_round_trip(tmp_path: Path) -> None:
    path, _ = completed_run(tmp_path)
    rf = read_run(path)
    assert rf.results == {
        "arw": Result(0.12, "deg/sqrt(h)", error=0.01),
        "bias_instability": Result(1.5, "deg/h"),
        "passed": Result(True, None),
        "operator": Result("ada", None),
        "n_tau": Result(3, None),
    }
    assert type(rf.results["passed"].value) is bool
    assert type(rf.results["n_tau"].value) is int
    assert rf.status == "completed" and not rf.interrupted
    assert rf.procedure == "allan_variance"
    assert rf.program_version == "0.1.0"
    assert rf.settings == {"tau_s": [0.1, 1.0, 10.0], "duration_s": 3600.0}
    assert rf.sample == {"name": "G7-04", "wafer": 3, "notes": None}
    assert rf.instrument == SNAPSHOT
    assert rf.duration_s == pytest.approx(30.0)
    assert set(rf.data) == {"rate", "frequency"}
    assert rf.signals == {"rate": "rate", "frequency": "f_hz"}
    assert rf.axes["rate"] == ["time"]
    assert rf.units["rate"] == {"time": "s", "rate": "deg/s", "temperature": "degC"}
    np.testing.assert_allclose(rf.data["frequency"]["f_hz"], 24_000 + np.arange(30))


def test_results_validation(tmp_path: Path) -> None:
    with make_run(tmp_path / "res.nxs") as run:
        with pytest.raises(TypeError, match="value"):
            run.write_results({"bad": Result([1, 2], None)})  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="both need"):
            run.write_results({"x": Result(1.0, "s", 0.1), "x_error": Result(2.0, "s")})
        run.write_results({"x": Result(1.0, "s", 0.1)})
        run.write_results({"x": Result(2.0, "s")})  # replaces, drops the old error
        assert "x_error" not in run.entry["results"]
    assert read_run(tmp_path / "res.nxs").results == {"x": Result(2.0, "s")}


def test_write_tree_read_tree_round_trip(tmp_path: Path) -> None:
    tree: dict[str, Any] = {
        "a": 1,
        "b": 2.5,
        "c": "text ✓",
        "d": None,
        "e": True,
        "f": [1, 2, 3],
        "g": ["x", "y"],
        "h": {"i": {"j": [[1.0, 2.0], [3.0, 4.0]]}},
        "k": [1, "mixed", None],
        "l": [],
        "m/n": "slash",
        "big": 2**70,
    }
    with h5py.File(tmp_path / "tree.h5", "w") as f:
        write_tree(f, tree)
        assert f["h"].attrs["NX_class"] == "NXcollection"
        assert h5py.check_string_dtype(f["c"].dtype).length is None
        back = read_tree(f)
    assert back == tree
    with h5py.File(tmp_path / "tree2.h5", "w") as f, pytest.raises(TypeError):
        write_tree(f, {"obj": object()})


def test_run_lifecycle_guards(tmp_path: Path) -> None:
    station = FakeStation()
    assert isinstance(station, SafeStateTarget)
    run = make_run(tmp_path / "guards.nxs", station, clock=WallClock(), flush_interval_s=0.0)
    assert run.status == "pending"
    with pytest.raises(RunStateError):
        _ = run.entry
    with pytest.raises(RunStateError):
        run.create_data("rate", RATE_FIELDS, signal="rate", axes=["time"])
    with run:
        assert run.path == tmp_path / "guards.nxs"
        assert run.entry.name == "/entry"
        run.flush()
        run.flush(force=True)
    with pytest.raises(RunStateError), run:
        pass  # pragma: no cover
    rf = read_run(tmp_path / "guards.nxs")
    assert rf.clock == "wall"
    assert station.calls.count("safe_state") == 1
    with pytest.raises(ValueError, match="flush_interval_s"):
        make_run(tmp_path / "neg.nxs", flush_interval_s=-1.0)


def test_run_results_are_what_read_run_gives(tmp_path: Path) -> None:
    """``Run.results``: the file's results read back after each write (an error stored as
    its own result paired, a NaN error dropped), the same after close as ``read_run``."""
    with make_run(tmp_path / "r.h5") as run:
        run.write_results({"f0_hz": Result(40000.5, "Hz", 0.02), "n": Result(3, None)})
        assert run.results["f0_hz"] == Result(40000.5, "Hz", 0.02)
        run.write_results(
            {
                "tcf_ppm_per_c": Result(-1.6, "ppm/degC"),
                "tcf_err_ppm_per_c": Result(0.1, "ppm/degC"),
                "gain": Result(float("nan"), None, float("nan")),
            }
        )
    live = run.results
    assert live["tcf_ppm_per_c"] == Result(-1.6, "ppm/degC", 0.1)  # paired as read_run does
    assert live["gain"].error is None and live["n"] == Result(3, None)
    stored = read_run(tmp_path / "r.h5").results
    assert set(live) == set(stored)
    assert all(live[k] == stored[k] for k in stored if k != "gain")


def test_results_json_names_errors_and_nests_groups() -> None:
    res = {
        "f0_hz": Result(1.0, "Hz", 0.1),
        "cp_f": Result(2e-12, "F", 1e-15),
        "pull_in_estimate_v": Result(45.0, "V", 0.5),
        "q": Result(1800.0, "1", 20.0),
        "locked": Result(True, None),
        "drive_f0_hz": Result(3.0, "Hz", 0.3),
    }
    assert results_json(res) == {
        "f0_hz": 1.0, "f0_err_hz": 0.1, "cp_f": 2e-12, "cp_err_f": 1e-15,
        "pull_in_estimate_v": 45.0, "pull_in_estimate_err_v": 0.5, "q": 1800.0, "q_err": 20.0,
        "locked": True, "drive_f0_hz": 3.0, "drive_f0_err_hz": 0.3,
    }  # fmt: skip
    nested = results_json(res, groups=("drive", "sense"))
    assert nested["drive"] == {"f0_hz": 3.0, "f0_err_hz": 0.3} and "sense" not in nested
    assert "drive_f0_hz" not in nested


def test_run_results_kept_equal_the_results_read_back(tmp_path: Path) -> None:
    """``Run.results`` is built from what ``write_results`` wrote, not read back (issue 19):
    after every write it equals ``read_results`` of the file, in the file's order and with
    the same value types — replaced results, dropped and own-result errors, NaN, a big int,
    names that sort differently as bytes and as text, and results already in the file."""
    from labgyro.run._nexus import read_results
    from labgyro.run._writer import check_results, write_results

    def same(got: dict[str, Result], want: dict[str, Result]) -> None:
        assert list(got) == list(want)
        for name, r in want.items():
            g = got[name]
            assert repr(g) == repr(r) and type(g.value) is type(r.value), name

    writes: list[dict[str, Result]] = [
        {"f0_hz": Result(40000.5, "Hz", 0.02), "n": Result(3, None), "Zeta": Result(True, None)},
        {"f0_hz": Result(40001.0, "Hz")},  # replaced, its error dataset dropped
        {"tcf_ppm_per_c": Result(-1.6, "ppm/degC"), "tcf_err_ppm_per_c": Result(0.1, "ppm/degC")},
        {"gain": Result(float("nan"), None, float("nan")), "big": Result(2**70, None)},
        {"é_note": Result("bé", None), "q": Result(12000.0, "", 30.0), "n": Result("three", None)},
        {"q_error": Result(1.0, None)},  # a result of its own where an error was
    ]
    with make_run(tmp_path / "r.h5") as run:
        write_results(run.entry, check_results({"old_hz": Result(1.0, "Hz", 0.5)}))  # resumed
        for results in writes:
            run.write_results(results)
            same(run.results, read_results(run.entry["results"]))
    assert "old_hz" in run.results
    same(run.results, read_run(tmp_path / "r.h5").results)


def test_an_append_stores_what_column_array_makes_of_each_value(tmp_path: Path) -> None:
    """Issue 19 (hostpoll): an array already of its column's dtype is kept as it is, every
    other value goes through ``column_array``; the file holds the same values and dtypes
    either way, and a refused append says what it said before."""
    from labgyro.run._writer import column_array

    fields = [
        Field("time", "s"),
        Field("code", "1", dtype="i4"),
        Field("flag", "1", dtype="i1"),
        Field("ok", "1", dtype="bool"),
        Field("label", "1", dtype="str"),
    ]
    appends: list[dict[str, Any]] = [
        # the fast path: 1-D arrays in the columns' own dtypes
        {
            "time": np.array([0.0, 0.5]),
            "code": np.array([1, 2], dtype=np.int32),
            "flag": np.array([0, 1], dtype=np.int8),
            "ok": np.array([True, False]),
            "label": np.array(["a", "b"], dtype=object),
        },
        # other dtypes, byte orders, lists and scalars: converted
        {
            "time": np.array([1.0, 1.5], dtype=">f8"),
            "code": np.array([3, 4], dtype=np.int64),
            "flag": [1, 0],
            "ok": [True, False],
            "label": ["c", "d"],
        },
        {"time": 2.0, "code": 5, "flag": np.int8(1), "ok": True, "label": "e"},
    ]
    with make_run(tmp_path / "fast.nxs", flush_interval_s=60.0) as run:
        stream = run.create_data("polls", fields, signal="code", axes=["time"])
        for cols in appends:
            stream.append(**cols)
        first = stream._pending[0]  # not flushed yet: the arrays the run keeps
        assert all(first[n] is appends[0][n] for n in ("time", "code", "flag", "ok"))
        assert first["label"] is not appends[0]["label"]  # text: always converted
        with pytest.raises(ValueError, match=r"missing \['label'\]; unknown \['lbl'\]"):
            stream.append(time=1.0, code=1, flag=1, ok=True, lbl="x")
        with pytest.raises(ValueError, match="columns have different lengths"):
            stream.append(time=[1.0, 2.0], code=1, flag=1, ok=True, label="x")
        with pytest.raises(TypeError, match="cannot be stored as i4"):
            stream.append(time=1.0, code=np.array([1.5]), flag=1, ok=True, label="x")
        assert len(stream) == 5
    with h5py.File(tmp_path / "fast.nxs", "r") as f:
        group = f["entry/polls"]
        for fld in fields:
            want = np.concatenate([column_array("polls", fld, c[fld.name]) for c in appends])
            ds = group[fld.name]
            got = ds.asstr()[()] if fld.dtype == "str" else ds[()]
            assert ds.dtype == fld.h5_dtype() and got.dtype.kind == want.dtype.kind
            assert got.tolist() == want.tolist(), fld.name
