"""The global heap guard (labgyro/run/_heap.py): every collection checked as libhdf5 walks
it, before libhdf5 does; corrupted ones refused, sound ones read as before. Every read of a
corrupted file runs in a forked child with a time limit (tests/bounded.py): on the code
before the guard, libhdf5 never returns from it."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from labgyro.run import (
    CorruptHeapError,
    HeapGuardFile,
    InputFileError,
    check_collection,
    open_run_file,
    validate_h5,
)
from tests.bounded import call_bounded


def _strings_file(path: Path) -> Path:
    """A file whose only global heap values are one dataset of strings (no string
    attribute: h5py writes none by itself)."""
    with h5py.File(path, "w") as f:
        f.create_dataset("log", data=np.array(["alpha", "beta", "gamma"], dtype=object),
                         dtype=h5py.string_dtype())  # fmt: skip
        f.create_dataset("x", data=np.arange(8.0))
    return path


def _collection(data: bytes) -> tuple[int, int]:
    base = data.index(b"GCOL\x01")
    return base, int.from_bytes(data[base + 8 : base + 16], "little")


def _objects(data: bytes, base: int, size: int) -> list[tuple[int, int, int]]:
    """(offset of the header, index, size) of each object, as libhdf5 walks them."""
    out, p = [], base + 16
    while p + 16 <= base + size:
        idx = int.from_bytes(data[p : p + 2], "little")
        n = int.from_bytes(data[p + 8 : p + 16], "little")
        out.append((p, idx, n))
        if idx == 0:
            break
        p += 16 + (n + 7) // 8 * 8
    return out


def _with_size(data: bytes, header: int, size: int) -> bytes:
    return data[: header + 8] + size.to_bytes(8, "little") + data[header + 16 :]


@pytest.fixture
def strings(tmp_path: Path) -> Path:
    return _strings_file(tmp_path / "strings.h5")


def test_a_sound_collection_passes_and_is_read_through_the_guard(strings: Path) -> None:
    data = strings.read_bytes()
    base, size = _collection(data)
    check_collection(data[base : base + size], base)  # no error
    objects = _objects(data, base, size)
    assert [n for _, idx, n in objects if idx] == [5, 4, 5]  # the three strings
    assert objects[-1][1] == 0 and objects[-1][0] + objects[-1][2] == base + size  # free space
    with h5py.File(HeapGuardFile(strings), "r") as f:
        assert list(f["log"].asstr()[()]) == ["alpha", "beta", "gamma"]
    validate_h5(strings)


def test_a_free_space_object_of_size_zero_is_refused(strings: Path, tmp_path: Path) -> None:
    """The walk's stall itself: a free-space object (index 0) that does not advance it."""
    data = strings.read_bytes()
    base, size = _collection(data)
    free = _objects(data, base, size)[-1][0]
    bad = _with_size(data, free, 0)
    with pytest.raises(CorruptHeapError, match=r"free-space object .* of 0 bytes.*never return"):
        check_collection(bad[base : base + size], base)


def test_an_object_past_the_collection_is_refused(strings: Path) -> None:
    """A size whose step leaves the collection (a pointer overflow in libhdf5 too)."""
    data = strings.read_bytes()
    base, size = _collection(data)
    header = _objects(data, base, size)[1][0]
    for n in (size, 2**64 - 8):
        bad = _with_size(data, header, n)
        with pytest.raises(CorruptHeapError, match="past the collection's end"):
            check_collection(bad[base : base + size], base)


def test_a_collection_declared_past_the_end_of_the_file_is_refused(
    strings: Path, tmp_path: Path
) -> None:
    data = strings.read_bytes()
    base, _ = _collection(data)
    bad = tmp_path / "long.h5"
    bad.write_bytes(data[: base + 8] + (len(data) * 2).to_bytes(8, "little") + data[base + 16 :])
    got = call_bounded(lambda: validate_h5(bad), timeout_s=60)
    assert got.get("error") == "InputFileError", got
    assert "past the end of the" in got["message"] and "/log" in got["message"], got


def test_a_dataset_of_strings_is_read_to_check_its_heap(strings: Path, tmp_path: Path) -> None:
    """A collection that only a dataset's strings use (no attribute reaches it) is checked
    by validate_h5 (naming the dataset) and by the guarded open_run_file."""
    data = strings.read_bytes()
    base, size = _collection(data)
    objects = _objects(data, base, size)
    beta, free = objects[1][0], objects[-1][0]
    bad = tmp_path / "stalled.h5"
    # "beta" grows until its step ends inside the zeroed free space: index 0, size 0 there
    bad.write_bytes(_with_size(data, beta, free + 16 - beta - 16))
    check = call_bounded(lambda: validate_h5(bad), timeout_s=60)
    assert check.get("error") == "InputFileError", check
    assert "/log: corrupted global heap collection" in check["message"], check

    def read_log() -> list[str]:
        with open_run_file(bad) as f:
            return list(f["log"].asstr()[()])

    got = call_bounded(read_log, timeout_s=60)
    assert got.get("error") == "CorruptHeapError", got
    assert "never return" in got["message"]


def test_numbers_need_no_heap_and_are_read_as_before(strings: Path) -> None:
    with open_run_file(strings) as f:
        np.testing.assert_array_equal(f["x"][()], np.arange(8.0))
    with open_run_file(strings, guard_heap=False) as f:
        np.testing.assert_array_equal(f["x"][()], np.arange(8.0))


def test_a_file_that_is_not_hdf5_is_not_a_run_file(tmp_path: Path) -> None:
    path = tmp_path / "junk.h5"
    path.write_bytes(b"GCOL\x01" + b"\x00" * 64)
    with pytest.raises(ValueError, match="cannot be opened as an HDF5 run file"):
        open_run_file(path)
    with pytest.raises(InputFileError):
        validate_h5(path)


def _first_value(path: Path) -> int:
    with h5py.File(path, "r") as f:
        offset = f["log"].id.get_offset()
    assert offset is not None  # contiguous: the 16-byte stored values are at this offset
    return int(offset)


@pytest.mark.parametrize(
    ("length", "addr", "needle"),
    [
        (0xCFBE_3A47, 174833170236493, "not a global heap collection"),  # the fuzz's 10 s case
        (1000, None, "holds 5 bytes"),  # "alpha" said to be 1000 bytes long
    ],
)
def test_a_corrupted_stored_value_is_refused_before_libhdf5_allocates_it(
    strings: Path, tmp_path: Path, length: int, addr: int | None, needle: str
) -> None:
    """A string's stored length (4 bytes of its 16) corrupted: libhdf5 allocated and
    cleared that many bytes (3.5 GB: 10 s, 2 GB resident) before it found the address
    wrong; the guard checks every stored value against its heap object first."""
    data = bytearray(strings.read_bytes())
    at = _first_value(strings)
    data[at : at + 4] = length.to_bytes(4, "little")
    if addr is not None:
        data[at + 4 : at + 12] = addr.to_bytes(8, "little")
    bad = tmp_path / "value.h5"
    bad.write_bytes(bytes(data))
    got = call_bounded(lambda: validate_h5(bad), timeout_s=30)
    assert got.get("error") == "InputFileError", got
    assert "/log: corrupted variable-length value" in got["message"] and needle in got["message"]


def test_a_corrupted_attribute_value_is_refused_before_libhdf5_allocates_it(
    strings: Path, tmp_path: Path
) -> None:
    """The same in an attribute (the fuzz's other 10 s case, a ``long_name``): its stored
    value is found in the object header (version 1, h5py's default) and checked."""
    with h5py.File(strings, "a") as f:
        f["x"].attrs["units"] = "Hz"
    data = bytearray(strings.read_bytes())
    heaps = [i for i in range(len(data) - 5) if data[i : i + 5] == b"GCOL\x01"]
    refs = [(2).to_bytes(4, "little") + a.to_bytes(8, "little") for a in heaps]  # "Hz"
    (at,) = [i for r in refs for i in range(len(data)) if data[i : i + 12] == r]
    data[at : at + 12] = (0x9E32_7373).to_bytes(4, "little") + (2**61 + 3).to_bytes(8, "little")
    bad = tmp_path / "attr.h5"
    bad.write_bytes(bytes(data))
    got = call_bounded(lambda: validate_h5(bad), timeout_s=30)
    assert got.get("error") == "InputFileError", got
    assert "/x@units" in got["message"] and "not a global heap collection" in got["message"]


def test_a_variable_length_type_of_unknown_kind_is_refused(strings: Path, tmp_path: Path) -> None:
    """One corrupted byte of a string type's class bits (the fuzz sweep's two crashes: kind
    8 and 10, neither sequence nor string): libhdf5 decodes it and segfaults reading the
    values (on main too); refused from the type before any value is read."""
    data = bytearray(strings.read_bytes())
    # the stored datatype message: version 1, class 9; string, UTF-8; 16 bytes a value
    (at,) = [i for i in range(len(data) - 8) if data[i : i + 8] == b"\x19\x01\x01\x00\x10\0\0\0"]
    data[at + 1] = (data[at + 1] & 0xF0) | 0x08
    bad = tmp_path / "kind.h5"
    bad.write_bytes(bytes(data))
    got = call_bounded(lambda: validate_h5(bad), timeout_s=30)  # a crash fails here too
    assert got.get("error") == "InputFileError", got
    assert "/log: corrupted variable-length datatype of kind 8" in got["message"], got


def test_a_string_type_of_unknown_encoding_is_refused(strings: Path, tmp_path: Path) -> None:
    """The sweep's three TypeErrors ("Unknown string encoding", h5py's, from validate_h5
    itself): now a refusal naming the dataset."""
    data = bytearray(strings.read_bytes())
    (at,) = [i for i in range(len(data) - 8) if data[i : i + 8] == b"\x19\x01\x01\x00\x10\0\0\0"]
    data[at + 2] = 0x0A  # the character set: 10, neither ASCII (0) nor UTF-8 (1)
    bad = tmp_path / "charset.h5"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match="/log: unreadable: Unknown string encoding"):
        validate_h5(bad)
