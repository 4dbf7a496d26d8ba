"""A guard against corrupted global heaps: a read of a run file that cannot hang libhdf5.

HDF5 keeps every variable-length value (the strings of a run file: its attributes,
``/entry/status``, the settings and logs) in *global heap collections*: a block signed
``GCOL`` (version 1, three reserved bytes, the collection's size in bytes), then its
objects, each a 16-byte header (index: 2 bytes, reference count: 2, reserved: 4, size: 8)
and its data padded to 8 bytes; index 0 is the free space (its size counts its header and
is not padded), and fewer than 16 bytes left at the end are free space too.

libhdf5 (2.0.0 here, and every version read) walks those objects when it loads a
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
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

__all__ = ["CorruptHeapError", "HeapGuardFile", "check_collection"]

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
        if n >= len(COLLECTION_MAGIC) and view[: len(COLLECTION_MAGIC)] == COLLECTION_MAGIC:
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
        for offset, size in spans:
            self._check_values(os.pread(self._fd, size, offset), item_bytes, where)

    def _check_values(self, raw: bytes, item_bytes: int, where: str) -> None:
        for k in range(0, len(raw) - REFERENCE_BYTES + 1, REFERENCE_BYTES):
            length = int.from_bytes(raw[k : k + 4], "little")
            addr = int.from_bytes(raw[k + 4 : k + 12], "little")
            idx = int.from_bytes(raw[k + 12 : k + 16], "little")
            if length == 0:  # an empty value: libhdf5 reads nothing
                continue
            what = f"{where}: value {k // REFERENCE_BYTES} ({length * item_bytes} bytes)"
            if os.pread(self._fd, len(COLLECTION_MAGIC), addr) != COLLECTION_MAGIC:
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
        head = os.pread(self._fd, HEADER_BYTES, addr)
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
