"""Byte-for-byte comparison of HDF5 run files for the reliability tests.

:func:`content` reads every dataset (its bytes, dtype and shape) and every attribute of a
file; :func:`assert_kept` checks that a later state of the file still holds that content
bit for bit: a dataset may have grown (resizable 1-D datasets that a run appends to, and
matrix tables — 2-D, resizable along their rows, the simulator's truth — by rows), its
first rows must be the same bytes; attributes must be equal; nothing may have gone.
``ignore`` names the paths whose value a run is meant to replace (``/entry/status``, the
outcome datasets).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import h5py
import numpy as np

__all__ = ["OUTCOME", "assert_kept", "content"]

#: The datasets and groups a run rewrites when it ends or resumes (its outcome).
OUTCOME = (
    "/entry/status",
    "/entry/end_time",
    "/entry/duration_s",
    "/entry/abort_reason",
    "/entry/stop_request",
    "/entry/safe_state",
    "/entry/results",
    "/entry/settings/resumed_",
)


def _attr_bytes(value: Any) -> bytes:
    arr = np.asarray(value)
    if arr.dtype == object:
        return repr(arr.tolist()).encode()
    return arr.dtype.str.encode() + arr.tobytes()


def content(path: str | Path) -> dict[str, dict[str, Any]]:
    """Every object of the file: ``{"kind", "dtype", "shape", "data" (bytes per row for a
    1-D dataset), "attrs" (name -> bytes)}``, by HDF5 path."""
    out: dict[str, dict[str, Any]] = {}
    with h5py.File(path, "r", locking=False) as f:

        def visit(name: str, obj: Any) -> None:
            key = "/" + name
            attrs = {k: _attr_bytes(obj.attrs[k]) for k in obj.attrs}
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                arr = np.asarray(data)
                by_rows = arr.ndim == 2 and obj.maxshape[0] is None  # a matrix table
                if arr.dtype == object:
                    rows = [repr(v).encode() for v in np.atleast_1d(arr).tolist()]
                elif by_rows:
                    rows = [arr[k].tobytes() for k in range(arr.shape[0])]
                else:
                    rows = [np.atleast_1d(arr)[k : k + 1].tobytes() for k in range(arr.size)]
                out[key] = {
                    "kind": "dataset",
                    "dtype": str(obj.dtype),
                    "shape": obj.shape,
                    "data": rows if arr.ndim <= 1 or by_rows else [arr.tobytes()],
                    "attrs": attrs,
                    "rows_grow": by_rows,
                }
            else:
                out[key] = {"kind": "group", "attrs": attrs}

        f.visititems(visit)
        out["/"] = {"kind": "group", "attrs": {k: _attr_bytes(f.attrs[k]) for k in f.attrs}}
    return out


def _ignored(key: str, ignore: Iterable[str]) -> bool:
    return any(key == p or key.startswith(p if p.endswith("_") else p + "/") for p in ignore)


def assert_kept(
    before: dict[str, dict[str, Any]], path: str | Path, ignore: Iterable[str] = OUTCOME
) -> int:
    """Assert that the file at ``path`` still holds ``before`` (from :func:`content`) bit for
    bit, but for the ``ignore`` paths; returns the number of dataset rows compared."""
    ignore = tuple(ignore)
    after = content(path)
    compared = 0
    for key, old in before.items():
        if _ignored(key, ignore):
            continue
        assert key in after, f"{key} is gone"
        new = after[key]
        assert new["kind"] == old["kind"], key
        for name, value in old["attrs"].items():
            assert name in new["attrs"], f"attribute {name} of {key} is gone"
            assert new["attrs"][name] == value, f"attribute {name} of {key} changed"
        if old["kind"] != "dataset":
            continue
        assert new["dtype"] == old["dtype"], f"{key}: dtype {old['dtype']} -> {new['dtype']}"
        n = len(old["data"])
        if len(old["shape"]) == 1 or (len(old["shape"]) == 2 and old.get("rows_grow")):
            assert new["shape"][1:] == old["shape"][1:], key  # a matrix table's columns
            assert len(new["data"]) >= n, f"{key}: {n} rows became {len(new['data'])}"
        else:
            assert new["shape"] == old["shape"], key
        assert new["data"][:n] == old["data"], f"{key}: earlier rows changed"
        compared += n
    return compared
