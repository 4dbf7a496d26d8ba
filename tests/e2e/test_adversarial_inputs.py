"""Hostile analysis inputs (HDF5, NPZ) are refused in one line with exit 3 by ``allan``,
``analyze`` and ``report``; hypothesis mutates a real run file's structure."""

from __future__ import annotations

import contextlib
import io
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labgyro.core import SimClock
from labgyro.run import Field, InputFileError, Run, read_run, validate_h5, validate_npz


class _Station:
    def snapshot(self) -> dict[str, object]:
        return {"hf2li": {"amplitude_v": 0.0}}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


@pytest.fixture(scope="module")
def run_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small, valid run file (a 'zero-rate'-like record with rate_hz)."""
    path = tmp_path_factory.mktemp("inputs") / "good.h5"
    with Run(
        path, procedure="zero-rate", station=_Station(), clock=SimClock(), sample={},
        settings={"rate_hz": 100.0}, program_version="t",
    ) as run:  # fmt: skip
        d = run.create_data(
            "zero_rate", [Field("time", "s"), Field("rate", "deg/s")], signal="rate", axes="time"
        )
        d.append(time=np.arange(4096) / 100.0, rate=np.sin(np.arange(4096.0)))
        run.entry["zero_rate"].attrs["rate_hz"] = 100.0
    return path


def _cli(*argv: str) -> tuple[int, str]:
    from labgyro.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(list(argv))
    return rc, err.getvalue()


def _copy(run_file: Path, tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    shutil.copy(run_file, path)
    return path


def _dangling(f: h5py.File) -> None:
    f["entry/ghost"] = h5py.SoftLink("/entry/nowhere")


def _external(f: h5py.File) -> None:
    f["entry/outside"] = h5py.ExternalLink("/etc/passwd", "/x")


def _empty_rate(f: h5py.File) -> None:
    f["entry/zero_rate"].attrs["rate_hz"] = np.zeros(0)


def _vector_rate(f: h5py.File) -> None:
    f["entry/zero_rate"].attrs["rate_hz"] = np.array([100.0, 200.0])


def _nan_rate(f: h5py.File) -> None:
    f["entry/zero_rate"].attrs["rate_hz"] = np.nan


def _sparse_huge(f: h5py.File) -> None:
    f.create_dataset("entry/huge", shape=(100 * 1024**3,), dtype="f8", chunks=(1024,))


def _reference(f: h5py.File) -> None:
    ds = f.create_dataset("entry/refs", shape=(1,), dtype=h5py.ref_dtype)
    ds[0] = f["entry"].ref


MUTATIONS = {
    "dangling link": (_dangling, "dangling soft link"),
    "external link": (_external, "external link"),
    "empty rate_hz": (_empty_rate, "rate_hz must be one number"),
    "vector rate_hz": (_vector_rate, "rate_hz must be one number"),
    "nan rate_hz": (_nan_rate, "finite number > 0"),
    "huge sparse dataset": (_sparse_huge, "GiB"),
    "reference dtype": (_reference, "references"),
}


@pytest.mark.parametrize("case", sorted(MUTATIONS))
def test_hostile_hdf5_refused_by_every_reader(run_file: Path, tmp_path: Path, case: str) -> None:
    mutate, needle = MUTATIONS[case]
    path = _copy(run_file, tmp_path, "hostile.h5")
    with h5py.File(path, "a") as f:
        mutate(f)
    with pytest.raises(InputFileError, match=needle):
        validate_h5(path)
    for argv in (("allan", str(path)), ("analyze", str(path)), ("report", str(path))):
        rc, err = _cli(*argv, *(("--out", str(tmp_path / "rep")) if argv[0] == "report" else ()))
        assert rc == 3, (argv, err)
        assert "Traceback" not in err and needle in err, (argv, err)
        assert len(err.strip().splitlines()) == 1, err


def test_the_good_file_passes(run_file: Path) -> None:
    validate_h5(run_file)
    assert read_run(run_file).status == "completed"


def test_not_hdf5_refused(tmp_path: Path) -> None:
    path = tmp_path / "fake.h5"
    path.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\x00" * 100)
    with pytest.raises(InputFileError):
        validate_h5(path)


@pytest.mark.parametrize(
    ("rate", "needle"), [(np.array([1.0, 2.0]), "one number"), (np.array(-5.0), "> 0")]
)
def test_hostile_npz_refused(tmp_path: Path, rate: np.ndarray, needle: str) -> None:
    path = tmp_path / "x.npz"
    np.savez(path, rate=np.zeros(100), rate_hz=rate)
    with pytest.raises(InputFileError, match=needle):
        validate_npz(path)
    rc, err = _cli("allan", str(path))
    assert rc == 3 and needle in err, err


@settings(
    max_examples=40,
    deadline=3000,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    # the same 40 cases every run: a random case once hung libhdf5 itself (5 bytes at offset
    # 2812, inside the global heap that holds the file's strings, shifted its objects; reading
    # /entry/status then never returned: docs/decisions.md, "a corrupted global heap")
    derandomize=True,
)
@given(
    offset=st.integers(min_value=0, max_value=40_000),
    junk=st.binary(min_size=1, max_size=64),
)
def test_corrupted_run_file_is_read_or_refused(
    run_file: Path, tmp_path: Path, offset: int, junk: bytes
) -> None:
    """Bytes overwritten anywhere in a run file: read, or refused with an error, never a crash."""
    path = _copy(run_file, tmp_path, "corrupt.h5")
    with path.open("r+b") as f:
        f.seek(min(offset, path.stat().st_size - 1))
        f.write(junk)
    with contextlib.suppress(InputFileError, ValueError, FileNotFoundError):
        read_run(path)  # anything else (KeyError, a traceback) fails the test


def _poll_record(tmp_path: Path, name: str, late_every: int) -> Path:
    """A zero-rate-like record at 1800 Hz whose polls came late every ``late_every`` samples
    (as the project's own zero-rate files: a few steps of 0.62 and 1.05 ms)."""
    path = tmp_path / name
    t = np.arange(20_000) / 1800.0
    t[late_every::late_every] += 0.0003
    rng = np.random.default_rng(3)
    with Run(
        path, procedure="zero-rate", station=_Station(), clock=SimClock(), sample={},
        settings={}, program_version="t",
    ) as run:  # fmt: skip
        d = run.create_data("zr", [Field("time", "s"), Field("rate", "deg/s")], signal="rate",
                            axes="time")  # fmt: skip
        d.append(time=t, rate=rng.normal(0.0, 1.0, t.size))
    return path


def test_allan_reads_a_run_file_with_late_polls(tmp_path: Path) -> None:
    path = _poll_record(tmp_path, "late.h5", 2000)
    from labgyro.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["allan", str(path), "--dataset", "/entry/zr/rate"])
    assert rc == 0
    text = out.getvalue()
    # block means of the median step (1/1800 s), stated with the result
    assert "averaged into" in text and "uniform blocks of 0.0005556 s" in text


def test_allan_states_the_block_means_of_an_irregular_axis(tmp_path: Path) -> None:
    path = _poll_record(tmp_path, "irregular.h5", 3)  # a third of the steps irregular
    out = io.StringIO()
    from labgyro.cli import main

    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["allan", str(path), "--dataset", "/entry/zr/rate"])
    assert rc == 0
    assert "is not uniform" in out.getvalue() and "empty blocks interpolated" in out.getvalue()
