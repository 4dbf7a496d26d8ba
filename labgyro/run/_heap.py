"""A guard against corrupted global heaps: a read of a run file that cannot hang libhdf5.

HDF5 keeps every variable-length value (the strings of a run file: its attributes,
``/entry/status``, the settings and logs) in *global heap collections*: a block signed
``GCOL`` (version 1, three reserved bytes, the collection's size in bytes), then its
objects, each a 16-byte header (index: 2 bytes, reference count: 2, reserved: 4, size: 8)
and its data padded to 8 bytes; index 0 is the free space (its size counts its header and
is not padded), and fewer than 16 bytes left at the end are free space too.

libhdf5 (2.0.0 here; the same loop in the older sources read) walks those objects when it loads a
collection, advancing by each object's stored size, without checking that it advances:
a free-space object of size 0 (the zeros after a corrupted size sent the walk into the
padding) stops it in place, and the read never returns, at 100 % CPU inside a C call that
neither a signal handler nor a thread can interrupt (docs/decisions.md, "Corrupted run
files: a read that cannot hang"). A size that overflows the walk's pointer can send it
backwards, the same loop; a size past the collection's end makes libhdf5 read heap memory
outside the collection.

:class:`HeapGuardFile` is a read-only file object for h5py's ``fileobj`` driver whose every
read that starts a collection (``GCOL`` and version 1: libhdf5 itself refuses any other
version) first checks that collection as libhdf5 is about to walk it
(:func:`check_collection`): every object header inside it, every step forward, the objects
ending exactly at its end. A collection that fails is refused with
:class:`CorruptHeapError` (an ``OSError``), raised from the read, which h5py passes on to
the caller before libhdf5 parses a byte of it. libhdf5 reads a collection straight from
the driver (its metadata accumulator treats the global heap as raw data), so no collection
reaches it without passing through :meth:`HeapGuardFile.readinto`.

A stored variable-length value (4-byte length, 8-byte collection address, 4-byte object
index) whose length is corrupted makes libhdf5 allocate and clear that length, up to
4 GiB, before it finds the address wrong: :meth:`HeapGuardFile.check_stored_values` (a
dataset's values, read from the file's bytes) and :meth:`HeapGuardFile.check_attribute_values`
(the attributes of a version-1 object header) check each against its collection and
object first.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

__all__ = ["CorruptHeapError", "HeapGuardFile", "check_collection", "check_vlen_type"]

#: The signature and version that start a global heap collection.
COLLECTION_MAGIC = b"GCOL\x01"
#: Bytes of a collection's header (signature, version, reserved, size) and of an object's.
HEADER_BYTES = 16
OBJECT_HEADER_BYTES = 16
#: Bytes of one stored variable-length value: length (4), collection address (8), index (4).
REFERENCE_BYTES = 16


class CorruptHeapError(OSError):
    """A global heap collection that libhdf5 could not walk safely: refused before it does."""


def _align8(n: int) -> int:
    return (n + 7) & ~7


def check_vlen_type(message: bytes, where: str) -> None:
    """Refuse a variable-length datatype (``message``: its datatype message, as stored or
    as ``H5Tencode`` gives it after its 2-byte prefix) of neither kind a file may hold
    (sequence 0, string 1): libhdf5 2.0.0 decodes another kind and then, reading the
    values, crashes (SIGSEGV in ``H5VL_blob_put``, a write callback it never set up: two
    cases of the fuzz sweep, one corrupted byte each, on main too).

    Raises
    ------
    CorruptHeapError
        Naming ``where`` and the kind.
    """
    if len(message) >= 2 and message[0] & 0x0F == _VLEN_CLASS and message[1] & 0x0F > 1:
        raise CorruptHeapError(
            (f"{where}: " if where else "")
            + f"corrupted variable-length datatype of kind {message[1] & 0x0F} "
            "(0: sequence, 1: string; libhdf5 crashes reading another)"
        )


def check_collection(image: bytes, addr: int) -> dict[int, int]:
    """Check the global heap collection ``image`` (its whole declared size, read from byte
    ``addr`` of the file) as libhdf5 walks it.

    Parameters
    ----------
    image : bytes
        The collection, from its signature to its declared end.
    addr : int
        Its byte offset in the file (for the message).

    Returns
    -------
    dict of int to int
        Object index -> its size in bytes (the free space left out).

    Raises
    ------
    CorruptHeapError
        An object header that does not fit in the collection, a free-space object smaller
        than its own header (the walk would not advance), an object that ends past the
        collection (a walk that overflows, or reads outside it), or objects that do not end
        exactly at the collection's end.
    """
    size = len(image)
    where = f"corrupted global heap collection at byte {addr} ({size} bytes)"
    sizes: dict[int, int] = {}
    p = HEADER_BYTES
    while p < size:
        if p + OBJECT_HEADER_BYTES > size:  # a tail too short for a header: free space
            break
        idx = int.from_bytes(image[p : p + 2], "little")
        obj_size = int.from_bytes(image[p + 8 : p + 16], "little")
        if idx == 0:  # the free space: its size includes its header, unpadded
            need = obj_size
            if need < OBJECT_HEADER_BYTES:
                raise CorruptHeapError(
                    f"{where}: free-space object at offset {p} of {obj_size} bytes, smaller "
                    f"than its own {OBJECT_HEADER_BYTES}-byte header (libhdf5's walk of the "
                    "collection would stop there and never return)"
                )
        else:
            need = OBJECT_HEADER_BYTES + _align8(obj_size)
        if p + need > size:
            raise CorruptHeapError(
                f"{where}: object {idx} at offset {p} declares {obj_size} bytes, ending "
                f"{p + need - size} bytes past the collection's end"
            )
        if idx:
            sizes[idx] = obj_size
        p += need
    return sizes


class HeapGuardFile(io.RawIOBase):
    """A read-only raw file for ``h5py.File(HeapGuardFile(path), "r")`` that checks every
    global heap collection before libhdf5 reads it (module docs).

    Parameters
    ----------
    path : str or path-like
        The HDF5 file.

    Notes
    -----
    A checked collection is remembered by its offset (libhdf5 reads one twice when it is
    larger than its first, 4096-byte, read; and again after its cache evicted it).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__()
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_RDONLY)
        self._pos = 0
        self._checked: dict[int, dict[int, int]] = {}
        self._active = True

    def use_sizes(self, sizeof_addr: int, sizeof_size: int) -> None:
        """The file's sizes of addresses and lengths (its superblock; h5py:
        ``f.id.get_create_plist().get_sizes()``): the checks read 8-byte ones (HDF5's
        default, every labgyro file), and are off for a file with other sizes."""
        self._active = (sizeof_addr, sizeof_size) == (8, 8)

    # ---------------------------------------------------------------- io.RawIOBase

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        if whence == os.SEEK_SET:
            self._pos = offset
        elif whence == os.SEEK_CUR:
            self._pos += offset
        else:
            self._pos = os.fstat(self._fd).st_size + offset
        return self._pos

    def tell(self) -> int:
        return self._pos

    def readinto(self, buffer: WriteableBuffer) -> int:
        """Read at the current position into ``buffer``; a read that starts a global heap
        collection checks it first (:func:`check_collection`).

        Raises
        ------
        CorruptHeapError
            The collection read is corrupted (h5py raises it from the call that read it).
        """
        n = os.preadv(self._fd, [buffer], self._pos)
        view = memoryview(buffer)
        magic = len(COLLECTION_MAGIC)
        if self._active and n >= magic and view[:magic] == COLLECTION_MAGIC:
            self._check(self._pos)
        self._pos += n
        return n

    def close(self) -> None:
        if not self.closed:
            os.close(self._fd)
        super().close()

    # ---------------------------------------------------------------- the check

    def check_stored_values(
        self, spans: list[tuple[int, int]], item_bytes: int, where: str
    ) -> None:
        """Check a dataset's variable-length values as stored (``spans``: byte offset and
        size of each run of them in the file; per value a 4-byte length, the 8-byte
        address of a collection and a 4-byte object index) before libhdf5 reads them: it
        allocates (and clears) each value's stored length, up to 4 GiB, before it finds a
        corrupted address wrong (10 s and 2 GB for one value, measured).

        Parameters
        ----------
        spans : list of (int, int)
            Where the values are (contiguous: one span; chunked: one per chunk).
        item_bytes : int
            Bytes of one element of a sequence (1 for a string).
        where : str
            The dataset, for the message.

        Raises
        ------
        CorruptHeapError
            A value whose collection is not one (or is corrupted), whose object is not in
            it, or whose length exceeds its object.
        """
        if self._active:
            for offset, size in spans:
                self._check_values(os.pread(self._fd, size, offset), item_bytes, where)

    def check_attribute_values(self, header_addr: int, where: str) -> set[str]:
        """Check the stored values of every variable-length attribute in the object header
        at ``header_addr`` (as :meth:`check_stored_values`), before libhdf5 reads one.

        Only version-1 object headers (h5py's default, every labgyro file) with their
        attributes in the header are read; another header is left to libhdf5.

        Returns
        -------
        set of str
            The attributes done with: checked, or of a type without heap values. Any other
            (a compound or array type, a shared type, another header) is for the caller to
            read, which checks its collections as libhdf5 loads them.

        Raises
        ------
        CorruptHeapError
            As :meth:`check_stored_values`, naming ``where@<attribute>``.
        """
        done: set[str] = set()
        if not self._active:
            return done
        for name, raw, item, dtype in _attributes(self._read, header_addr):
            check_vlen_type(dtype, f"{where}@{name}")
            if raw is not None:
                self._check_values(raw, item, f"{where}@{name}")
            if item >= 0:
                done.add(name)
        return done

    def _read(self, offset: int, size: int) -> bytes:
        """At most ``size`` bytes at ``offset``, nothing past the end of the file (a
        corrupted offset or size reads nothing rather than failing)."""
        end = os.fstat(self._fd).st_size
        if not 0 <= offset < end:
            return b""
        return os.pread(self._fd, max(min(size, end - offset), 0), offset)

    def _check_values(self, raw: bytes, item_bytes: int, where: str) -> None:
        for k in range(0, len(raw) - REFERENCE_BYTES + 1, REFERENCE_BYTES):
            length = int.from_bytes(raw[k : k + 4], "little")
            addr = int.from_bytes(raw[k + 4 : k + 12], "little")
            idx = int.from_bytes(raw[k + 12 : k + 16], "little")
            if length == 0:  # an empty value: libhdf5 reads nothing
                continue
            what = f"{where}: value {k // REFERENCE_BYTES} ({length * item_bytes} bytes)"
            if addr not in self._checked and self._read(addr, 5) != COLLECTION_MAGIC:
                raise CorruptHeapError(
                    f"corrupted variable-length value {what} refers to byte {addr}, not a "
                    "global heap collection"
                )
            held = self._check(addr).get(idx)
            if held is None or length * item_bytes > held:
                raise CorruptHeapError(
                    f"corrupted variable-length value {what} refers to object {idx} of the "
                    f"collection at byte {addr}, which "
                    + ("has no such object" if held is None else f"holds {held} bytes")
                )

    def _check(self, addr: int) -> dict[int, int]:
        known = self._checked.get(addr)
        if known is not None:
            return known
        head = self._read(addr, HEADER_BYTES)
        declared = int.from_bytes(head[8:16], "little") if len(head) == HEADER_BYTES else 0
        file_size = os.fstat(self._fd).st_size
        if declared < HEADER_BYTES or addr + declared > file_size:
            raise CorruptHeapError(
                f"corrupted global heap collection at byte {addr} declares {declared} bytes: "
                + (
                    "smaller than its header"
                    if declared < HEADER_BYTES
                    else f"past the end of the {file_size}-byte file"
                )
            )
        sizes = check_collection(os.pread(self._fd, declared, addr), addr)
        self._checked[addr] = sizes
        return sizes


#: Object header message types read: a continuation (more messages elsewhere), an attribute.
_CONTINUATION, _ATTRIBUTE = 0x10, 0x0C
#: The datatype class of variable-length types; of the types that may hold them
#: (compound, array): those are read by the caller.
_VLEN_CLASS = 9
_HOLDERS = (6, 10)
#: Most continuation chunks followed in one header (a corrupted one may point in a cycle).
_MAX_CHUNKS = 64


def _attributes(
    read: Callable[[int, int], bytes], addr: int
) -> Iterator[tuple[str, bytes | None, int, bytes]]:
    """Each attribute of the version-1 object header at ``addr`` (nothing for another
    header), as :func:`_attribute` gives it."""
    prefix = read(addr, 16)
    if len(prefix) < 16 or prefix[0] != 1:
        return
    chunks = [(addr + 16, int.from_bytes(prefix[8:12], "little"))]
    seen: set[int] = set()
    while chunks and len(seen) < _MAX_CHUNKS:
        start, size = chunks.pop()
        if start in seen:
            continue
        seen.add(start)
        block = read(start, size)
        p = 0
        while p + 8 <= len(block):
            kind = int.from_bytes(block[p : p + 2], "little")
            length = int.from_bytes(block[p + 2 : p + 4], "little")
            body = block[p + 8 : p + 8 + length]
            if kind == _CONTINUATION and len(body) >= 16:
                chunks.append(
                    (int.from_bytes(body[:8], "little"), int.from_bytes(body[8:16], "little"))
                )
            elif kind == _ATTRIBUTE:
                yield _attribute(body)
            p += 8 + length


def _attribute(body: bytes) -> tuple[str, bytes | None, int, bytes]:
    """An attribute message's name; its stored values and bytes per sequence element if
    its type is variable-length (and stored in the message); ``(name, None, 0)`` for a
    type without heap values; ``(name, None, -1)`` for one this does not read (compound,
    array, shared or unknown: the caller reads the attribute); last, its datatype message
    (empty if shared)."""
    if len(body) < 8 or body[0] not in (1, 2, 3):
        return "", None, -1, b""
    version, flags = body[0], body[1] if body[0] > 1 else 0
    name_size = int.from_bytes(body[2:4], "little")
    type_size = int.from_bytes(body[4:6], "little")
    space_size = int.from_bytes(body[6:8], "little")
    name_at = 9 if version == 3 else 8
    name = body[name_at : name_at + name_size].split(b"\0", 1)[0].decode("utf-8", "replace")
    pad = _align8 if version == 1 else (lambda n: n)
    type_at = name_at + pad(name_size)
    dtype = body[type_at : type_at + type_size]
    if flags & 1 or len(dtype) < 8:  # a shared (named) datatype: its class is elsewhere
        return name, None, -1, b""
    kind = dtype[0] & 0x0F
    if kind in _HOLDERS:
        return name, None, -1, dtype
    if kind != _VLEN_CLASS:
        return name, None, 0, dtype
    base = dtype[8:]
    is_string = dtype[1] & 0x03 == 1
    item = 1 if is_string or len(base) < 8 else max(int.from_bytes(base[4:8], "little"), 1)
    values = body[type_at + pad(type_size) + pad(space_size) :]
    return name, values[: len(values) // REFERENCE_BYTES * REFERENCE_BYTES], item, dtype
