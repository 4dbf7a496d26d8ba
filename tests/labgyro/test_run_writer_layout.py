"""The run file's metadata written in h5py's low-level calls is the file h5py's high-level
``create_dataset`` / ``create_group`` / ``attrs[...]`` wrote (issue 19, a run's fixed cost):
every object's type, dataspace, creation properties, link name encoding, attributes and
value compared, property by property, with a reference written the old way."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.run import read_tree, write_tree, write_value

STR = h5py.string_dtype(encoding="utf-8")

TREE: dict[str, Any] = {
    "hf2li": {
        "serial": "dev1234",
        "options": ["PLL", "PID", "MF"],
        "oscs": {"0": {"freq_hz": 24_000.5}, "1": {"freq_hz": 0.0}},
        "demods": {str(d): {"order": 4, "enable": d % 2 == 0, "tc_s": 1e-3} for d in range(6)},
        "none_value": None,
        "ragged": [[1, 2], [3]],
        "big_int": 2**70,
        "numbers": [1.5, 2.5],
        "np_scalar": np.float32(0.25),
        "np_bool": np.bool_(True),
        "a/b": 1,
        "": "empty key",
        7: "int key",
    },
    "sample": {"name": "cantilever-1", "f0_hz": 40_000.0, "q": 12_000},
}


def _reference_value(group: h5py.Group, name: str, value: Any) -> None:
    """The writer's rules in h5py's high-level calls only (what it did before)."""
    if value is None:
        group.create_dataset(name, data="None", dtype=STR).attrs["none"] = True
    elif isinstance(value, str):
        group.create_dataset(name, data=value, dtype=STR)
    elif isinstance(value, list) and all(isinstance(v, str) for v in value):
        group.create_dataset(name, data=np.array(value, dtype=object), dtype=STR)
    elif (isinstance(value, list) and all(isinstance(v, float) for v in value)) or (
        isinstance(value, int | float | np.generic) and abs(float(value)) < 2**63
    ):
        group.create_dataset(name, data=np.asarray(value))
    else:
        text = json.dumps(value)
        group.create_dataset(name, data=text, dtype=STR).attrs["json"] = True


def _reference_tree(group: h5py.Group, mapping: Mapping[Any, Any]) -> None:
    for key, value in mapping.items():
        text = str(key)
        name = text.replace("/", "_")
        name = "_" + name if name in ("", ".") else name
        if isinstance(value, Mapping):
            sub = group.create_group(name)
            sub.attrs["NX_class"] = "NXcollection"
            _reference_tree(sub, value)
            obj: h5py.Group | h5py.Dataset = sub
        else:
            _reference_value(group, name, value)
            obj = group[name]
        if name != text or not isinstance(key, str):
            obj.attrs["original_name"] = text


def _attrs(obj: h5py.HLObject) -> dict[str, tuple[Any, ...]]:
    out = {}
    for name in obj.attrs:
        aid = h5py.h5a.open(obj.id, name.encode())
        out[name] = (aid.get_type(), aid.get_space().get_simple_extent_type(), obj.attrs[name])
    return out


def _timed(obj: h5py.HLObject) -> bool:
    """Whether the object header holds creation times (h5py's default: not)."""
    return bool(h5py.h5o.get_info(obj.id).ctime)


def _same_type(a: h5py.h5t.TypeID, b: h5py.h5t.TypeID) -> bool:
    if a != b:  # H5Tequal
        return False
    if isinstance(a, h5py.h5t.TypeStringID):
        return bool(a.get_cset() == b.get_cset() and a.is_variable_str() == b.is_variable_str())
    return True


def _compare(got: h5py.Group, ref: h5py.Group) -> int:
    """Compare every member of ``got`` with ``ref``'s; the number of objects compared."""
    assert list(got) == list(ref)
    n = 0
    for name in ref:
        g, r = got[name], ref[name]
        assert type(g) is type(r), name
        assert (
            got.id.links.get_info(name.encode()).cset == ref.id.links.get_info(name.encode()).cset
        )
        ga, ra = _attrs(g), _attrs(r)
        assert list(ga) == list(ra), name
        for key, (gt, gs, gv) in ga.items():
            rt, rs, rv = ra[key]
            assert _same_type(gt, rt) and gs == rs and type(gv) is type(rv) and gv == rv, (
                name,
                key,
            )
        if isinstance(r, h5py.Group):
            gp, rp = g.id.get_create_plist(), r.id.get_create_plist()
            assert _timed(g) == _timed(r), name
            assert gp.get_link_creation_order() == rp.get_link_creation_order()
            assert gp.get_attr_creation_order() == rp.get_attr_creation_order()
            n += 1 + _compare(g, r)
            continue
        assert _same_type(g.id.get_type(), r.id.get_type()), name
        assert (
            g.id.get_space().get_simple_extent_type() == r.id.get_space().get_simple_extent_type()
        )
        assert g.shape == r.shape and g.dtype == r.dtype, name
        gp, rp = g.id.get_create_plist(), r.id.get_create_plist()
        assert gp.get_layout() == rp.get_layout(), name
        assert _timed(g) == _timed(r), name
        assert gp.get_attr_creation_order() == rp.get_attr_creation_order(), name
        assert gp.get_fill_time() == rp.get_fill_time(), name
        assert gp.get_alloc_time() == rp.get_alloc_time(), name
        gv, rv = g[()], r[()]
        assert type(gv) is type(rv) and np.array_equal(gv, rv), name
        n += 1
    return n


def test_the_low_level_writer_makes_the_objects_h5py_made(tmp_path: Path) -> None:
    path = tmp_path / "tree.h5"
    with h5py.File(path, "w") as f:
        write_tree(f.create_group("got"), TREE)
        _reference_tree(f.create_group("ref"), TREE)
    with h5py.File(path, "r") as f:
        assert _compare(f["got"], f["ref"]) >= 40
        assert read_tree(f["got"]) == read_tree(f["ref"])
        assert read_tree(f["got"])["hf2li"]["7"] == "int key"


def test_rewriting_a_tree_and_a_value_replaces_the_members(tmp_path: Path) -> None:
    path = tmp_path / "tree.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("g")
        write_tree(g, {"a": {"x": 1}, "b": "old"})
        write_tree(g, {"a": {"y": 2.0}, "b": None})
        write_value(g, "c", "first")
        write_value(g, "c", "second")
    with h5py.File(path, "r") as f:
        assert read_tree(f["g"]) == {"a": {"y": 2.0}, "b": None, "c": "second"}
        assert dict(f["g/b"].attrs) == {"none": True}


@pytest.mark.parametrize("name", ["größe_c", "plain"])
def test_non_default_settings_fall_back_to_h5py(tmp_path: Path, name: str) -> None:
    """A non-ASCII name, or h5py's ``track_order`` on, is written by h5py's own calls."""
    cfg = h5py.get_config()
    path = tmp_path / "tree.h5"
    old = cfg.track_order
    try:
        cfg.track_order = name == "plain"
        with h5py.File(path, "w") as f:
            write_tree(f.create_group("got"), {name: {"v": 1.0, "s": "x"}})
            _reference_tree(f.create_group("ref"), {name: {"v": 1.0, "s": "x"}})
    finally:
        cfg.track_order = old
    with h5py.File(path, "r") as f:
        assert _compare(f["got"], f["ref"]) == 3


def test_results_are_the_objects_h5py_made(tmp_path: Path) -> None:
    from labgyro.run._writer import write_results

    checked = {
        "f0_hz": (40_000.5, "Hz", 0.02),
        "q": (12_000.0, "", 30.0),
        "mode": ("drive", None, None),
    }
    path = tmp_path / "results.h5"
    with h5py.File(path, "w") as f:
        write_results(f.create_group("got"), checked)
        ref = f.create_group("ref").create_group("results")
        ref.attrs["NX_class"] = "NXcollection"
        for name, (value, units, error) in checked.items():
            _reference_value(ref, name, value)
            if units is not None:
                ref[name].attrs["units"] = units
            if error is not None:
                _reference_value(ref, f"{name}_error", error)
                ref[f"{name}_error"].attrs["error_of"] = name
                if units is not None:
                    ref[f"{name}_error"].attrs["units"] = units
    with h5py.File(path, "r") as f:
        assert _compare(f["got"], f["ref"]) == 6


def test_an_nxdata_group_is_the_objects_h5py_made(tmp_path: Path) -> None:
    from labgyro.run import Field
    from labgyro.run._writer import CHUNK_ROWS, create_nxdata

    fields = [Field("frequency", "Hz"), Field("count", "", "i8"), Field("ok", "", "bool"),
              Field("note", "", "str", "a note")]  # fmt: skip
    path = tmp_path / "nxdata.h5"
    with h5py.File(path, "w") as f:
        got = f.create_group("got")
        create_nxdata(got, "sweep", fields, signal="count", axes="frequency", title="t", path=path)
        ref = f.create_group("ref").create_group("sweep")
        ref.attrs["NX_class"] = "NXdata"
        ref.attrs["signal"] = "count"
        ref.attrs.create("axes", ["frequency"], dtype=STR)
        ref.attrs["frequency_indices"] = np.int32(0)
        ref.create_dataset("title", data="t", dtype=STR)
        for fl in fields:
            ds = ref.create_dataset(
                fl.name, shape=(0,), maxshape=(None,), chunks=(CHUNK_ROWS,), dtype=fl.h5_dtype()
            )
            ds.attrs["units"] = fl.units
            ds.attrs["long_name"] = fl.long_name or fl.name
    with h5py.File(path, "r") as f:
        assert _compare(f["got"], f["ref"]) == 6
        for fl in fields:
            g, r = f["got/sweep"][fl.name], f["ref/sweep"][fl.name]
            assert g.chunks == r.chunks == (CHUNK_ROWS,) and g.maxshape == r.maxshape == (None,)


def test_the_cached_types_tell_numpys_equal_string_dtypes_apart() -> None:
    """NumPy finds h5py's UTF-8 and ASCII string dtypes equal (same hash): the writer's
    type cache must not hand one's HDF5 type to the other."""
    from labgyro.run._writer import _h5_types

    utf8, ascii_ = h5py.string_dtype("utf-8"), h5py.string_dtype("ascii")
    assert utf8 == ascii_ and hash(utf8) == hash(ascii_)  # the trap
    assert _h5_types(utf8)[0].get_cset() == h5py.h5t.CSET_UTF8
    assert _h5_types(ascii_)[0].get_cset() == h5py.h5t.CSET_ASCII
    assert _h5_types(utf8)[0].get_cset() == h5py.h5t.CSET_UTF8  # cached, still its own


def _reference_table(entry: h5py.Group, path: str, columns: Mapping[str, Any],
                     units: Mapping[str, str]) -> None:  # fmt: skip
    """A row table as ``append_table_rows`` wrote it in h5py's high-level calls."""
    from labgyro.run._writer import TABLE_CHUNK_ROWS

    group = entry
    for part in path.split("/"):
        if part not in group:
            group.create_group(part).attrs["NX_class"] = "NXcollection"
        group = group[part]
    group.attrs["table"] = True
    for col, values in columns.items():
        arr = np.asarray(values)
        dtype = {"b": np.dtype(bool), "i": np.dtype("i8"), "f": np.dtype("f8")}.get(
            arr.dtype.kind, STR
        )
        ds = group.create_dataset(
            col, shape=(0,), maxshape=(None,), chunks=(TABLE_CHUNK_ROWS,), dtype=dtype
        )
        if col in units:
            ds.attrs["units"] = str(units[col])
        ds.resize((len(arr),))
        ds[:] = arr.astype(object) if dtype is STR else arr


def test_a_table_is_the_objects_h5py_made(tmp_path: Path) -> None:
    """The truth recorder's tables (and every ``Run.write_table``): groups, the ``table``
    and ``units`` attributes and the chunked extendable columns made in low-level calls."""
    from labgyro.run._writer import TABLE_CHUNK_ROWS, append_table_columns, append_table_rows

    columns = {
        "time_s": [0.0, 0.25, 0.5],
        "f_drive_hz": [40_000.5, 40_000.25, 39_999.75],
        "contact": [False, True, False],
        "count": [1, 2, 3],
        "note": ["a", "bé", "c"],
    }
    units = {"time_s": "s", "f_drive_hz": "Hz"}
    rows = [dict(zip(columns, r, strict=True)) for r in zip(*columns.values(), strict=True)]
    path = tmp_path / "table.h5"
    with h5py.File(path, "w") as f:
        got_cols, got_rows, ref = (f.create_group(n) for n in ("cols", "rows", "ref"))
        assert append_table_columns(got_cols, "sim_truth/die-1/results", columns, units) == 3
        assert append_table_rows(got_rows, "sim_truth/die-1/results", rows[:1], units) == 1
        assert append_table_rows(got_rows, "sim_truth/die-1/results", rows[1:], units) == 3
        _reference_table(ref, "sim_truth/die-1/results", columns, units)
    with h5py.File(path, "r") as f:
        for got in ("cols", "rows"):
            assert _compare(f[got], f["ref"]) == 3 + len(columns)  # 3 groups
            for col in columns:
                g, r = f[got]["sim_truth/die-1/results"][col], f["ref/sim_truth/die-1/results"][col]
                assert g.chunks == r.chunks == (TABLE_CHUNK_ROWS,)
                assert g.maxshape == r.maxshape == (None,)


def _reference_metadata(f: h5py.File, path: Path, snap: Mapping[str, Any]) -> None:
    """``write_metadata`` as it was written before (h5py's high-level calls)."""
    from labgyro.run import source_revision

    f.attrs["NX_class"] = "NXroot"
    f.attrs["default"] = "entry"
    f.attrs["file_name"] = str(path.resolve())
    f.attrs["file_time"] = "2026-12-25T07:00:00"
    f.attrs["creator"] = "labgyro"
    f.attrs["HDF5_Version"] = h5py.version.hdf5_version
    f.attrs["h5py_version"] = h5py.version.version
    entry = f.create_group("entry")
    entry.attrs["NX_class"] = "NXentry"
    write_value(entry, "start_time", "2026-12-25T07:00:00")
    program = write_value(entry, "program_name", "labgyro")
    commit, dirty = source_revision()
    program.attrs["version"] = "0.1.0"
    program.attrs["git_commit"] = commit
    program.attrs["git_dirty"] = np.bool_(dirty)
    write_value(entry, "procedure", "sweep")
    write_value(entry, "status", "running")
    write_value(entry, "clock", "simulated")
    for name, nx_class, tree in (
        ("instrument", "NXinstrument", snap),
        ("sample", "NXsample", TREE["sample"]),
        ("settings", "NXparameters", {"points": 3, "span_hz": 10.0}),
    ):
        grp = entry.create_group(name)
        grp.attrs["NX_class"] = nx_class
        _reference_tree(grp, tree)
    write_value(entry["sample"], "name", "cantilever-1")


def test_the_metadata_is_the_objects_h5py_made(tmp_path: Path) -> None:
    """A run's metadata (root attributes, /entry and its four groups, the snapshot tree)
    written by ``write_metadata`` against the same written the old way."""
    from labgyro.run._writer import write_metadata

    snap = {k: v for k, v in TREE["hf2li"].items() if k != 7}
    got_path, ref_path = tmp_path / "got.h5", tmp_path / "ref.h5"
    with h5py.File(got_path, "w") as f:
        write_metadata(
            f, path=got_path, start_time="2026-12-25T07:00:00", procedure="sweep",
            program_version="0.1.0", simulated_clock=True, snapshot=lambda: snap,
            sample=TREE["sample"], settings={"points": 3, "span_hz": 10.0},
        )  # fmt: skip
    with h5py.File(ref_path, "w") as f:
        _reference_metadata(f, got_path, snap)
    with h5py.File(got_path, "r") as g, h5py.File(ref_path, "r") as r:
        ga, ra = _attrs(g), _attrs(r)
        assert list(ga) == list(ra)
        for key, (gt, gs, gv) in ga.items():
            rt, rs, rv = ra[key]
            assert _same_type(gt, rt) and gs == rs and gv == rv, key
        assert _compare(g, r) > 40
