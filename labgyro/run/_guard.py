"""One writer per run file, a disk-space reserve, and who holds a file.

Every :class:`~labgyro.run.Run` holds a :class:`WriterLock` while its file is open: an
exclusive ``flock`` on ``FILE.h5.lock`` beside the run file, which names the writer (pid and
command line) and carries a reserve of disk space (:data:`RESERVE_BYTES`, allocated with
``posix_fallocate``). A second writer (a second run, a ``--resume``, an ``--overwrite``) is
refused with :class:`RunFileBusyError` naming the holder, before it touches the file. The
lock is released by the kernel when the process dies (a killed run leaves a stale
``.lock`` file that the next writer takes over).

The reserve is the run's way of finishing cleanly on a full disk: when a write fails with
``ENOSPC`` (or ``EDQUOT``), the run releases the reserve (:meth:`WriterLock.release_reserve`)
so that the HDF5 library can write its metadata, the outcome (``failed``, the reason) and
close a file that opens with every sample written before the failure.

:func:`file_holders` lists the processes that have a file open (Linux ``/proc``; elsewhere
only what ``flock`` tells): ``--overwrite`` never destroys a file that a reader or a writer
has open.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from pathlib import Path

import h5py

from labgyro.core import LabgyroError

__all__ = [
    "LOW_SPACE_BYTES",
    "RESERVE_BYTES",
    "RunFileBusyError",
    "RunWriteError",
    "WriterLock",
    "check_file_free",
    "file_holders",
    "lock_path",
    "open_live",
]

#: Disk space kept free beside a run file for its last metadata, outcome and close.
RESERVE_BYTES = 512 * 1024
#: A run stops (cleanly, before the HDF5 library meets a full disk) when less is left.
LOW_SPACE_BYTES = 256 * 1024
#: errno values of a full disk or quota: the reserve is released and the file finished.
SPACE_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class RunFileBusyError(LabgyroError, ValueError):
    """Another process writes (or has open) the run file: refused (exit 3), nothing touched."""


class RunWriteError(LabgyroError, OSError):
    """A write to the run file failed (disk full, I/O error): the run stops (exit 4)."""


def open_live(path: str | os.PathLike[str]) -> h5py.File:
    """Open a run file read-only while a run may be writing it (a live viewer).

    Without HDF5's file lock (the writer holds it), so it never blocks nor is blocked; it
    sees the file as of the writer's last flush (at most ``flush_interval_s``, 1 s, old).
    Re-open it (or call ``refresh()`` on a dataset) to see newer rows; a read that races a
    flush may fail with an ``OSError``/``KeyError``: retry at the next poll.
    """
    return h5py.File(path, "r", locking=False)


def lock_path(path: Path) -> Path:
    """``FILE.h5.lock``, the writer lock beside the run file ``path``."""
    return path.with_name(path.name + ".lock")


def _describe(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return f"process {pid}"
    cmd = " ".join(p.decode("utf-8", "replace") for p in raw.split(b"\0") if p)
    return f"process {pid} ({cmd[:120]})" if cmd else f"process {pid}"


def file_holders(path: Path) -> list[str]:
    """The other processes (of this user) that have ``path`` open, from ``/proc/*/fd``.

    Empty where ``/proc`` is not available or ``path`` does not exist.
    """
    try:
        st = os.stat(path)
    except OSError:
        return []
    proc = Path("/proc")
    if not proc.is_dir():
        return []
    me = os.getpid()
    found: list[str] = []
    for entry in proc.iterdir():
        if not entry.name.isdigit() or int(entry.name) == me:
            continue
        try:
            fds = list((entry / "fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                fst = os.stat(fd)
            except OSError:
                continue
            if (fst.st_dev, fst.st_ino) == (st.st_dev, st.st_ino):
                found.append(_describe(int(entry.name)))
                break
    return found


def _lock_holder(path: Path) -> str | None:
    """Who holds the writer lock of ``path`` (None if nobody)."""
    lock = lock_path(path)
    try:
        fd = os.open(lock, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            text = os.pread(fd, 512, 0).decode("utf-8", "replace").split("\0")[0].strip()
            return text or "another process"
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _hdf5_locked(path: Path) -> bool:
    """True if a process holds the HDF5 library's own lock on ``path``."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def check_file_free(path: Path) -> None:
    """Refuse a run file that another process writes or has open.

    Raises
    ------
    RunFileBusyError
        Naming the writer (its lock), or the processes that have the file open.
    """
    holder = _lock_holder(path)
    if holder is not None:
        raise RunFileBusyError(
            f"run file {path} is being written by {holder}; refusing to touch it"
        )
    _check_not_open(path)


def _check_not_open(path: Path) -> None:
    if not path.exists():
        return
    holders = file_holders(path)
    if holders or _hdf5_locked(path):
        who = ", ".join(holders) if holders else "another process (HDF5 file lock)"
        raise RunFileBusyError(f"run file {path} is open in {who}; refusing to overwrite it")


class WriterLock:
    """The exclusive writer lock of one run file, with its disk-space reserve.

    Parameters
    ----------
    path : Path
        The run file.
    reserve_bytes : int
        Disk space allocated in the lock file, released on a full disk.
    """

    def __init__(self, path: Path, reserve_bytes: int = RESERVE_BYTES) -> None:
        self.path = Path(path)
        self.lock = lock_path(self.path)
        self._reserve_bytes = int(reserve_bytes)
        self._fd: int | None = None
        self._text = b""

    def acquire(self) -> None:
        """Take the lock and allocate the reserve.

        Raises
        ------
        RunFileBusyError
            Another process holds the lock, or has the run file open.
        RunWriteError
            The lock file or its reserve cannot be written (no space, read-only directory).
        """
        for _ in range(5):
            fd = self._open_locked()
            st, fst = _stat_or_none(self.lock), os.fstat(fd)
            if st is not None and (st.st_dev, st.st_ino) == (fst.st_dev, fst.st_ino):
                break
            os.close(fd)  # the file was replaced while we waited: take the new one
        else:  # pragma: no cover - a lock file replaced five times in a row
            raise RunFileBusyError(f"cannot take the writer lock {self.lock}")
        self._fd = fd
        self._text = f"{_describe(os.getpid())}\0".encode()
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, self._text, 0)
            if self._reserve_bytes > 0:
                os.posix_fallocate(fd, 0, len(self._text) + self._reserve_bytes)
        except OSError as exc:
            self.release()
            raise RunWriteError(
                exc.errno or errno.EIO,
                f"cannot write the writer lock of {self.path} with its "
                f"{self._reserve_bytes // 1024} KiB disk reserve ({exc.strerror or exc}): "
                "the disk is full or the directory is not writable",
            ) from exc
        try:  # a reader, or a writer that is not labgyro
            _check_not_open(self.path)
        except RunFileBusyError:
            self.release()
            raise

    def _open_locked(self) -> int:
        try:
            fd = os.open(self.lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise RunWriteError(
                exc.errno or errno.EIO, f"cannot create the writer lock {self.lock}: {exc}"
            ) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 512, 0).decode("utf-8", "replace").split("\0")[0].strip()
            os.close(fd)
            raise RunFileBusyError(
                f"run file {self.path} is being written by {holder or 'another process'}; "
                "refusing to touch it"
            ) from None
        return fd

    def release_reserve(self) -> bool:
        """Give the reserve back to the file system (a full disk); True if there was one."""
        if self._fd is None:
            return False
        with contextlib.suppress(OSError):
            os.ftruncate(self._fd, len(self._text))
            return True
        return False

    def release(self) -> None:
        """Remove the lock file and release the lock. Never raises."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        with contextlib.suppress(OSError):
            st, fst = _stat_or_none(self.lock), os.fstat(fd)
            if st is not None and (st.st_dev, st.st_ino) == (fst.st_dev, fst.st_ino):
                os.unlink(self.lock)
        with contextlib.suppress(OSError):
            os.close(fd)


def _stat_or_none(path: Path) -> os.stat_result | None:
    try:
        return os.stat(path)
    except OSError:
        return None
