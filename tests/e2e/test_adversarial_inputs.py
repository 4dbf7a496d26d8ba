"""Hostile analysis inputs (HDF5, NPZ) are refused in one line with exit 3 by ``allan``,
``analyze`` and ``report``; hypothesis mutates a real run file's structure; a corrupted
global heap, on which libhdf5 itself hangs, is refused by every reader within a time limit."""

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
from labgyro.run._heap import CorruptHeapError, check_collection
from tests.bounded import CallHungError, call_bounded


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


def _read_or_refuse(path: Path) -> str:
    try:
        read_run(path)
    except (InputFileError, ValueError, FileNotFoundError):
        return "refused"
    return "read"  # anything else (KeyError, a traceback) goes back as an error


@settings(
    max_examples=40,
    deadline=5000,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    # drawn anew every run: a drawn case once hung libhdf5 itself (a corrupted global heap,
    # now refused: test_a_corrupted_heap_is_refused_not_hung); each read runs in a forked
    # child with a time limit, so that a hang fails the test instead of blocking the suite
    # (docs/decisions.md, "Corrupted run files: a read that cannot hang")
)
@given(
    offset=st.integers(min_value=0, max_value=40_000),
    junk=st.binary(min_size=1, max_size=64),
)
def test_corrupted_run_file_is_read_or_refused(
    run_file: Path, tmp_path: Path, offset: int, junk: bytes
) -> None:
    """Bytes overwritten anywhere in a run file: read, or refused with an error, never a
    crash, never a hang."""
    path = _copy(run_file, tmp_path, "corrupt.h5")
    with path.open("r+b") as f:
        f.seek(min(offset, path.stat().st_size - 1))
        f.write(junk)
    try:
        got = call_bounded(lambda: _read_or_refuse(path), timeout_s=30)
    except CallHungError:
        pytest.fail(f"read_run hung on {len(junk)} bytes {junk.hex()} at offset {offset}")
    assert got.get("value") in ("read", "refused"), got


#: The object whose size the suite run's case changed (docs/decisions.md, "Corrupted run
#: files: a read that cannot hang"): object 26 of the file's global heap, 4 bytes ("rate").
STALL_OBJECT = 26
#: Its new size: the walk goes on at the wrong place and ends in the collection's zeroed
#: free space, a free-space object of size 0 (libhdf5's walk never advances past it).
STALL_SIZE = 105


def _heap_objects(data: bytes) -> tuple[int, dict[int, tuple[int, int]]]:
    """The first global heap collection of a file's bytes: its offset, and object index ->
    (offset of its header, its size)."""
    base = data.index(b"GCOL\x01")
    end = base + int.from_bytes(data[base + 8 : base + 16], "little")
    objects: dict[int, tuple[int, int]] = {}
    p = base + 16
    while p + 16 <= end:
        idx = int.from_bytes(data[p : p + 2], "little")
        size = int.from_bytes(data[p + 8 : p + 16], "little")
        if idx == 0:
            break
        objects[idx] = (p, size)
        p += 16 + (size + 7) // 8 * 8
    return base, objects


@pytest.fixture(scope="module")
def stalled_heap(run_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fuzz case that hung libhdf5: 5 bytes written 4 bytes into object 26's header
    (over its reserved bytes and the low byte of its size, 4 -> 105). In the suite run's
    file that was offset 2812; the offset moves with the length of the file's path (the
    run file stores it), so it is found from the collection, not written as a number."""
    data = run_file.read_bytes()
    _, objects = _heap_objects(data)
    header, size = objects[STALL_OBJECT]
    assert size == 4, f"object {STALL_OBJECT} is no longer the 4-byte 'rate': layout changed"
    junk = b"\xd3\x07\x5a\x11" + bytes([STALL_SIZE])  # 4 reserved bytes, then the size
    path = tmp_path_factory.mktemp("stall") / "stalled.h5"
    path.write_bytes(data[: header + 4] + junk + data[header + 9 :])
    return path


def test_the_stalled_heap_is_the_case_libhdf5_cannot_leave(stalled_heap: Path) -> None:
    """The regression file has libhdf5's endless walk (check_collection mirrors that walk
    and names the free-space object of size 0 it would stop at)."""
    data = stalled_heap.read_bytes()
    base, objects = _heap_objects(data)
    assert objects[STALL_OBJECT][1] == STALL_SIZE
    size = int.from_bytes(data[base + 8 : base + 16], "little")
    with pytest.raises(CorruptHeapError, match=r"free-space object .* of 0 bytes.*never return"):
        check_collection(data[base : base + size], base)


def _read(path: Path) -> str:
    read_run(path)
    return "read"


@pytest.mark.parametrize(
    "argv",
    [
        ("report", "{f}", "--out", "{d}/rep"),
        ("export", "{f}", "--format", "csv", "--out", "{d}/x.csv"),
        ("analyze", "{f}"),
        ("allan", "{f}"),
        ("run", "zero-rate", "--sim", "--device", "cantilever-1", "--resume", "{f}", "--quiet"),
    ],
    ids=lambda a: a[0] if a[0] != "run" else "resume",
)
def test_a_corrupted_heap_is_refused_not_hung(
    stalled_heap: Path, tmp_path: Path, argv: tuple[str, ...]
) -> None:
    """Every reader of the file ends, within a time limit, refused (exit 3) in one line
    naming the corrupted collection; a resume writes nothing (no backup, same bytes)."""
    path = _copy(stalled_heap, tmp_path, "stalled.h5")
    before = path.read_bytes()
    args = [a.format(f=path, d=tmp_path) for a in argv]
    try:
        got = call_bounded(lambda: _cli(*args), timeout_s=120)
    except CallHungError:
        pytest.fail(f"labgyro {' '.join(args)} hung on a corrupted global heap")
    assert "value" in got, got
    rc, err = got["value"]
    assert rc == 3, err
    assert "corrupted global heap collection at byte" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert path.read_bytes() == before
    assert not path.with_name(path.name + ".orig").exists()


def test_read_run_and_the_catalog_refuse_a_corrupted_heap(stalled_heap: Path) -> None:
    """``read_run`` raises ``InputFileError`` (exit 3 in the CLI); ``labgyro runs`` lists
    the file as skipped, with the reason, and exits 0; neither hangs."""
    try:
        got = call_bounded(lambda: _read(stalled_heap), timeout_s=60)
        runs = call_bounded(lambda: _cli("runs", str(stalled_heap.parent)), timeout_s=60)
    except CallHungError as exc:
        pytest.fail(f"a reader hung on a corrupted global heap: {exc}")
    assert got.get("error") == "InputFileError", got
    assert "free-space object" in got["message"] and "refused before reading" in got["message"]
    rc, err = runs["value"]
    assert rc == 0 and "skipped" in err and "corrupted" in err.lower(), err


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
