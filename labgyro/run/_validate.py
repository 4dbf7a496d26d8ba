"""Reader-side checks of analysis inputs: a hostile HDF5 or NPZ file is refused in one line.

:func:`validate_h5` runs before :func:`~labgyro.run.read_run` (and before ``labgyro allan``
reads an HDF5 file); :func:`validate_npz` before an NPZ is read. They look at the file's
structure only (links, shapes, dtypes, declared sizes, a ``rate_hz`` attribute or array),
never at its data, and raise :class:`InputFileError` (a ``ValueError``: the CLI refuses it
with exit 3) naming the file, the object and what is wrong:

* a link that does not resolve (a soft link to nothing) or leaves the file (an external
  link), in any group;
* a dataset whose declared size exceeds :data:`MAX_DATASET_BYTES` (a sparse chunked dataset
  can declare terabytes in a few bytes of file), of more than :data:`MAX_NDIM` dimensions,
  or of a reference or opaque dtype;
* more than :data:`MAX_OBJECTS` objects;
* a ``rate_hz`` attribute (or NPZ array) that is not one finite positive number;
* a corrupted global heap collection (where HDF5 keeps the file's strings and other
  variable-length values), on which libhdf5 itself would hang: the file is opened through
  :class:`~labgyro.run._heap.HeapGuardFile`, which checks every collection before libhdf5
  walks it, and every attribute and dataset that holds variable-length values is read
  (a dataset of more than :data:`MAX_HEAP_VALUES` of them is refused), so that every
  collection the file's strings refer to has been checked before any reader opens the file
  the ordinary way (:func:`~labgyro.run.read_run`, a resume's append).
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from labgyro.core import LabgyroError
from labgyro.run._heap import REFERENCE_BYTES, CorruptHeapError, HeapGuardFile, check_vlen_type

__all__ = [
    "MAX_DATASET_BYTES",
    "MAX_HEAP_VALUES",
    "MAX_NDIM",
    "MAX_OBJECTS",
    "InputFileError",
    "validate_h5",
    "validate_npz",
]

#: Largest declared size of one dataset (a 3-hour record at 1800 Hz is 155 MB per column).
MAX_DATASET_BYTES = 4 * 1024**3
#: Most dimensions of a dataset.
MAX_NDIM = 8
#: Most objects (groups, datasets, links) in a file.
MAX_OBJECTS = 200_000
#: Most variable-length values (strings) of one dataset (a run file's longest, its event
#: log, holds thousands); each is read before the file is, to check its global heap.
MAX_HEAP_VALUES = 1 << 24


class InputFileError(LabgyroError, ValueError):
    """An analysis input that cannot be read safely: refused (exit 3) before reading data."""


def _refuse(path: Path, where: str, reason: str) -> InputFileError:
    return InputFileError(f"{path}: {where}: {reason}")


def check_rate_hz(value: Any, path: Path, where: str) -> float:
    """``value`` (an attribute or array) as one finite positive sample rate, or a refusal."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _refuse(path, where, f"rate_hz is not a number: {value!r}") from None
    if arr.size != 1:
        raise _refuse(path, where, f"rate_hz must be one number, got shape {arr.shape}")
    rate = float(arr.reshape(-1)[0])
    if not (math.isfinite(rate) and rate > 0):
        raise _refuse(path, where, f"rate_hz must be a finite number > 0, got {rate!r}")
    return rate


def _stored_spans(ds: h5py.Dataset) -> list[tuple[int, int]] | None:
    """Where a variable-length dataset's values are stored in the file (byte offset and
    size of each span, 16 bytes per value): contiguous, or chunked without filters; None
    for another layout (compact: the values are in the object header) or element type."""
    if h5py.check_vlen_dtype(ds.dtype) is None and h5py.check_string_dtype(ds.dtype) is None:
        return None  # a compound or an array holding variable-length parts
    dsid = ds.id
    if ds.chunks is None:
        offset, stored = dsid.get_offset(), int(dsid.get_storage_size())
        if offset is None or stored != REFERENCE_BYTES * ds.size:
            return None
        return [(int(offset), stored)]
    if dsid.get_create_plist().get_nfilters():
        return None
    spans = []
    for i in range(dsid.get_num_chunks()):
        info = dsid.get_chunk_info(i)
        spans.append((int(info.byte_offset), int(info.size)))
    return spans


def _check_dataset(path: Path, name: str, ds: h5py.Dataset, guard: HeapGuardFile) -> None:
    if ds.ndim > MAX_NDIM:
        raise _refuse(path, name, f"{ds.ndim} dimensions (at most {MAX_NDIM})")
    dt = ds.dtype
    reference = h5py.check_ref_dtype(dt) is not None
    opaque = dt.kind == "V" and dt.names is None
    other_object = (
        dt.kind == "O" and h5py.check_string_dtype(dt) is None and h5py.check_vlen_dtype(dt) is None
    )
    if reference or opaque or other_object:
        raise _refuse(path, name, f"dtype {dt} (references or opaque data) is not read")
    declared = int(np.prod(ds.shape, dtype=np.float64) * max(dt.itemsize, 1)) if ds.shape else 0
    if declared > MAX_DATASET_BYTES:
        raise _refuse(
            path,
            name,
            f"declares {declared / 1024**3:.4g} GiB (shape {ds.shape}), over the "
            f"{MAX_DATASET_BYTES / 1024**3:g} GiB limit; refused before reading",
        )
    if _on_heap(dt):
        _check_type(path, name, ds.id.get_type())
        if ds.size > MAX_HEAP_VALUES:
            raise _refuse(
                path,
                name,
                f"{ds.size} variable-length values (at most {MAX_HEAP_VALUES}); refused "
                "before reading",
            )
        spans = _stored_spans(ds)
        if spans is not None:  # the stored lengths, before libhdf5 allocates them
            vlen = h5py.check_vlen_dtype(dt)
            text = h5py.check_string_dtype(dt) is not None
            item = 1 if text or vlen is None else max(np.dtype(vlen).itemsize, 1)
            guard.check_stored_values(spans, item, name)
            return  # every value and the collections they use checked, none read
        try:
            if ds.id.get_storage_size() > 0:  # nothing stored: no heap to check
                # loads (and so checks) every global heap collection it refers to
                ds.id.read(h5py.h5s.ALL, h5py.h5s.ALL, np.empty(ds.shape, dtype=dt))
        except CorruptHeapError:
            raise
        except Exception as exc:
            raise _refuse(path, name, f"values unreadable: {exc}") from None


def _check_type(path: Path, name: str, tid: Any) -> None:
    """Refuse a variable-length type of a kind libhdf5 crashes on (:func:`check_vlen_type`)."""
    try:
        check_vlen_type(tid.encode()[2:], "")
    except CorruptHeapError as exc:
        raise _refuse(path, name, f"{exc}; refused before reading") from None


def _on_heap(dt: np.dtype[Any]) -> bool:
    """True if values of ``dt`` live in the global heap (variable-length strings or
    sequences, h5py's object dtype, anywhere in a compound or array type)."""
    if dt.names is not None and dt.fields is not None:
        return any(_on_heap(dt.fields[n][0]) for n in dt.names)
    if dt.subdtype is not None:
        return _on_heap(dt.subdtype[0])
    return dt.kind == "O"


def _check_attrs(path: Path, name: str, obj: h5py.HLObject, guard: HeapGuardFile) -> None:
    """``rate_hz`` if there is one; the stored values of the variable-length attributes
    (h5py writes every ``str`` attribute so), then each of them read, which checks its
    global heap collections."""
    try:
        keys = list(obj.attrs.keys())
    except CorruptHeapError:
        raise
    except Exception as exc:  # h5py raises several types for damaged attribute headers
        raise _refuse(path, name, f"attributes unreadable: {exc}") from None
    done: set[str] = set()
    try:
        header = h5py.h5o.get_info(obj.id).addr if keys else None
    except Exception:  # a damaged header: its attributes are read one by one below
        header = None
    if header is not None:
        done = guard.check_attribute_values(header, name)
    for key in keys:
        if key == "rate_hz":
            try:
                value = obj.attrs[key]
            except CorruptHeapError:
                raise
            except Exception as exc:
                raise _refuse(path, f"{name}@rate_hz", f"unreadable: {exc}") from None
            check_rate_hz(value, path, f"{name}@rate_hz")
            continue
        if key in done:  # its stored values checked, or none on the heap
            continue
        try:
            attr = obj.attrs.get_id(key)
            dt, shape = attr.dtype, attr.shape
        except CorruptHeapError:
            raise
        except Exception:  # a type h5py cannot map: it never reads it (nor loads its heap)
            continue
        if shape is None or not _on_heap(dt):  # empty, or not on the global heap
            continue
        _check_type(path, f"{name}@{key}", attr.get_type())
        try:
            attr.read(np.empty(shape, dtype=dt))  # loads (so checks) the collections it uses
        except CorruptHeapError:
            raise
        except Exception as exc:
            raise _refuse(path, f"{name}@{key}", f"unreadable: {exc}") from None


def _check_link(path: Path, f: h5py.File, group: h5py.Group, name: str, full: str) -> None:
    link = group.get(name, getlink=True)
    if isinstance(link, h5py.ExternalLink):
        raise _refuse(path, full, f"external link to {link.filename}:{link.path} is not followed")
    if isinstance(link, h5py.SoftLink):
        target = link.path
        try:
            ok = f.get(full) is not None
        except (KeyError, RuntimeError, OSError):
            ok = False
        if not ok:
            raise _refuse(path, full, f"dangling soft link to {target!r}")


def validate_h5(path: str | Path) -> None:
    """Refuse an HDF5 file whose structure is unsafe to read (module docs).

    Raises
    ------
    FileNotFoundError
        No file at ``path``.
    InputFileError
        Not HDF5, damaged, or one of the checks above fails (one line, naming the object).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no file at {path}" + (" (a folder)" if path.is_dir() else ""))
    try:
        if not h5py.is_hdf5(path):
            raise _refuse(path, "file", "not a readable HDF5 file")
        raw = HeapGuardFile(path)
    except InputFileError:
        raise
    except Exception as exc:
        raise _refuse(path, "file", f"cannot open it: {exc}") from None
    with raw:
        where = ["file"]  # the object being checked, for a corrupted heap's message
        try:
            try:
                f = h5py.File(raw, "r")
            except Exception as exc:  # opening reads no global heap: not HDF5, or damaged
                raise _refuse(path, "file", f"cannot open it as HDF5: {exc}") from None
            with f:
                raw.use_sizes(*f.id.get_create_plist().get_sizes())
                _walk(path, f, where, raw)
        except CorruptHeapError as exc:
            raise _refuse(path, where[0], f"{exc}; refused before reading") from None


def _walk(path: Path, f: h5py.File, where: list[str], guard: HeapGuardFile) -> None:
    """Every object of ``f`` (opened on ``guard``); ``where[0]`` names the one being
    checked."""
    count = 0
    pending: list[h5py.Group] = [f]
    seen: set[Any] = set()
    where[0] = "/"
    _check_attrs(path, "/", f, guard)
    while pending:
        group = pending.pop()
        where[0] = str(group.name)
        try:
            names = list(group.keys())
        except CorruptHeapError:
            raise
        except Exception as exc:
            raise _refuse(path, str(group.name), f"group unreadable: {exc}") from None
        for name in names:
            count += 1
            if count > MAX_OBJECTS:
                raise _refuse(path, "file", f"more than {MAX_OBJECTS} objects")
            full = where[0] = f"{group.name.rstrip('/')}/{name}"
            _check_link(path, f, group, name, full)
            try:
                obj = group[name]
            except CorruptHeapError:
                raise
            except Exception as exc:
                raise _refuse(path, full, f"unreadable: {exc}") from None
            _check_attrs(path, full, obj, guard)
            if isinstance(obj, h5py.Dataset):
                try:
                    _check_dataset(path, full, obj, guard)
                except (CorruptHeapError, InputFileError):
                    raise
                except Exception as exc:  # a damaged type or layout h5py cannot map
                    raise _refuse(path, full, f"unreadable: {exc}") from None
            elif isinstance(obj, h5py.Group):
                key = obj.id.__hash__()
                if key not in seen:  # a hard link cycle is walked once
                    seen.add(key)
                    pending.append(obj)


def validate_npz(path: str | Path) -> None:
    """Refuse an NPZ archive that is unsafe to read: not a zip, members whose declared size
    exceeds :data:`MAX_DATASET_BYTES`, or a ``rate_hz`` that is not one positive number.

    Raises
    ------
    InputFileError
        One line naming the file and the member.
    """
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (zipfile.BadZipFile, OSError) as exc:
        raise _refuse(path, "file", f"not an NPZ archive: {exc}") from None
    for info in infos:
        if info.file_size > MAX_DATASET_BYTES:
            raise _refuse(path, info.filename, f"declares {info.file_size} bytes uncompressed")
    try:
        with np.load(path, allow_pickle=False) as npz:
            if "rate_hz" in npz.files:
                check_rate_hz(npz["rate_hz"], path, "array 'rate_hz'")
    except InputFileError:
        raise
    except Exception as exc:
        raise _refuse(path, "file", f"cannot read it: {exc}") from None
