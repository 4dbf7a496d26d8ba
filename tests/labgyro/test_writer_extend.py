"""labgyro.run's low-level column extension (``extend_dataset``): the same datasets, byte
for byte, as h5py's ``resize`` and slice assignment, for every kind a run writes."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from labgyro.run._writer import STR_DTYPE, extend_dataset

KINDS = {
    "f8": np.array([1.5, -2.25e-9, np.nan, 4.0e12]),
    "i8": np.array([1, -2, 3, 2**40], dtype="i8"),
    "int8": np.array([1, 0, -1, 1], dtype=np.int8),
    "bool": np.array([True, False, False, True]),
    "f4-into-f8": np.array([0.1, 0.2, 0.3, 0.4], dtype=np.float32),  # converted: fallback
}


def _create(f: h5py.File, name: str, dtype: object) -> h5py.Dataset:
    return f.create_dataset(name, shape=(0,), maxshape=(None,), chunks=(3,), dtype=dtype)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_extending_is_resize_and_assignment(tmp_path: Path, kind: str) -> None:
    values = KINDS[kind]
    dtype = "f8" if kind == "f4-into-f8" else values.dtype
    path = tmp_path / "x.h5"
    with h5py.File(path, "w") as f:
        low, high = _create(f, "low", dtype), _create(f, "high", dtype)
        for start, part in ((0, values[:1]), (1, values[1:1]), (1, values[1:])):
            extend_dataset(low, start, part)
            high.resize((start + len(part),))
            high[start : start + len(part)] = part
    with h5py.File(path, "r") as f:
        a, b = f["low"], f["high"]
        assert a.dtype == b.dtype and a.shape == b.shape == (4,) and a.maxshape == (None,)
        assert a[()].tobytes() == b[()].tobytes()
        np.testing.assert_array_equal(a[()], values.astype(dtype))


def test_text_goes_through_h5py(tmp_path: Path) -> None:
    with h5py.File(tmp_path / "t.h5", "w") as f:
        ds = _create(f, "mode", STR_DTYPE)
        extend_dataset(ds, 0, np.array(["drive", "sense"], dtype=object))
        extend_dataset(ds, 2, np.array(["ümlaut"], dtype=object))
        assert [v.decode() for v in ds[()]] == ["drive", "sense", "ümlaut"]
