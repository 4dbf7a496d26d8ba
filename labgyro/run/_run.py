"""The :class:`Run` context manager: one NeXus/HDF5 file per procedure run.

A run writes its metadata (program, procedure, station snapshot, sample, settings) when it
starts, streams measured data into resizable datasets while it runs, and, however it ends,
puts the station in a safe state and records how it ended::

    with Run(path, procedure="allan", station=station, clock=clock, sample={"name": "G7"},
             settings={"tau_s": [0.1, 1.0]}, program_version="0.1.0") as run:
        data = run.create_data("rate", [Field("time", "s"), Field("rate", "deg/s")],
                               signal="rate", axes=["time"])
        data.append(time=t, rate=omega)
        run.write_results({"arw": Result(0.12, "deg/sqrt(h)", error=0.01)})

The file is valid at every moment: it is flushed after the metadata, and at most every
``flush_interval_s`` seconds of wall time while data are appended. A process killed in the
middle of a run leaves a file that opens, with ``/entry/status == "running"`` and every sample
appended before the last flush (:func:`~labgyro.run.read_run` reports it ``interrupted``).

Stopping, checkpoints and suspenders
------------------------------------
A procedure calls :meth:`Run.checkpoint` at its safe points (between sweep points, steps,
polls). There a pending stop request raises :class:`StopRequested` (a :class:`RunAborted`:
status ``"aborted"``), and the run's suspenders (:meth:`Run.add_suspender`) are evaluated:
while one is out of band the checkpoint waits on the run's clock and records the suspension,
then returns, or raises :class:`SuspendTimeout` (status ``"failed"``).

A stop is requested by the first Ctrl-C while the run is open (see
:mod:`labgyro.run._interrupt`: the second Ctrl-C raises :class:`KeyboardInterrupt` at once) or
by :meth:`Run.request_stop`. As a safety net for procedures without explicit checkpoints,
:meth:`DataStream.append`, :meth:`Run.log` and :meth:`Run.sleep` are *implicit* checkpoints:
after writing they raise :class:`StopRequested` for a pending stop, but only once per run
(so that cleanup code that appends or waits after the stop is not cut short), and they do not
evaluate suspenders. An explicit :meth:`Run.checkpoint` raises for a pending stop every time
(a procedure that swallowed the first one still stops at its next checkpoint): never call it
from cleanup code.

::

    with Run(...) as run:
        run.add_suspender(threshold_suspender("plate temperature", plate.temperature_c,
                                              84.5, 85.5, units="degC",
                                              resume_after_s=60, timeout_s=1800))
        for f in grid:
            run.checkpoint(f"point {f:.1f} Hz")
            ...
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
import re
import threading
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, ClassVar, Literal, Protocol, TypeVar, runtime_checkable

import h5py
import numpy as np
from numpy.typing import ArrayLike

from labgyro.core import Clock, LabgyroError
from labgyro.run._append import (
    PARTIAL_TABLE,
    last_time_s,
    rebuild_unclosed,
    reopen_entry,
    reopen_nxdata,
    write_resume_outcome,
)
from labgyro.run._events import RunEvent, RunSubscriber, Subscribers
from labgyro.run._guard import LOW_SPACE_BYTES, SPACE_ERRNOS, RunWriteError, WriterLock
from labgyro.run._interrupt import TwoStageSigint
from labgyro.run._matrix import append_table_matrix
from labgyro.run._nexus import (
    Result,
    ResultRecord,
    iso_time,
    result_records,
    results_of_records,
)
from labgyro.run._suspend import Suspender, Suspension, SuspensionWatch, _Record
from labgyro.run._writer import (
    Field,
    append_columns,
    append_log,
    append_table_columns,
    append_table_row,
    append_table_rows,
    check_name,
    check_results,
    column_array,
    create_nxdata,
    write_metadata,
    write_outcome,
    write_results,
)

__all__ = [
    "DataStream",
    "Run",
    "RunAborted",
    "RunExistsError",
    "RunStateError",
    "SafeStateTarget",
    "StopRequested",
    "SuspendTimeout",
    "Terminated",
    "interrupt_behind",
]

_log = logging.getLogger(__name__)


def _written_records(
    records: Mapping[str, ResultRecord],
    checked: Mapping[str, tuple[Any, str | None, float | None]],
) -> dict[str, ResultRecord]:
    """The datasets of ``/entry/results`` (:func:`result_records`, in the file's name
    order) after :func:`write_results` wrote ``checked`` over ``records``: what reading the
    group back would give, without reading it (a spectrum's 58 results cost ~9 ms to read)."""
    out = dict(records)
    for name, (value, units, error) in checked.items():
        err_name = f"{name}_error"
        if err_name in out and out[err_name][2] is not None:
            del out[err_name]
        out[name] = (value, units, None)  # write_value stores a checked value as it reads
        if error is not None:
            out[err_name] = (float(error), units, name)
    return {n: out[n] for n in sorted(out, key=lambda n: n.encode("utf-8"))}


def interrupt_behind(exc: BaseException | None) -> KeyboardInterrupt | None:
    """The interrupt (Ctrl-C, SIGTERM's :class:`Terminated`, a :class:`StopRequested`)
    behind a :class:`SystemError`, else None.

    A signal handler that raises while a compiled (numba) function is being called leaves
    its exception set as the call returns; CPython then raises ``SystemError: ... returned a
    result with an exception set`` with the handler's exception as its ``__cause__``. It is
    the stop that was asked for, not a bug: found by a SIGTERM during a three-omega sweep.
    """
    for _ in range(8):  # a short chain: SystemError <- (SystemError <-) the interrupt
        if not isinstance(exc, SystemError):
            return None
        inner = exc.__cause__ or exc.__context__
        if isinstance(inner, KeyboardInterrupt):
            return inner
        exc = inner
    return None


RunStatus = Literal["pending", "running", "completed", "aborted", "failed"]


_T = TypeVar("_T")


class RunAborted(LabgyroError):  # noqa: N818 - name fixed by the API
    """Raise inside a run to stop it on purpose; the run's status becomes ``"aborted"``.

    Subclasses may end the run with another status (:attr:`run_status`).
    """

    #: Status of a run that this exception leaves.
    run_status: ClassVar[RunStatus] = "aborted"


class StopRequested(RunAborted, KeyboardInterrupt):
    """A stop was requested and the run reached a checkpoint; status ``"aborted"``.

    Raised by :meth:`Run.checkpoint` (and the implicit checkpoints) after the first Ctrl-C
    of the run or a :meth:`Run.request_stop`. It is a :class:`RunAborted` (the run ends
    ``aborted``) and also a :class:`KeyboardInterrupt`, so whatever treats Ctrl-C
    (``labgyro``'s exit code 130, pytest, an ``except KeyboardInterrupt``) treats a stop at
    a checkpoint the same way.

    Attributes
    ----------
    reason : str
        Why the stop was requested (``"Ctrl-C"`` for the keyboard).
    where : str
        The checkpoint that raised it.
    source : str
        ``"ctrl-c"`` or ``"request"``.
    """

    def __init__(self, reason: str, where: str, source: str) -> None:
        self.reason = reason
        self.where = where
        self.source = source
        who = "by user" if source == "ctrl-c" else "on request"
        super().__init__(f"stopped {who} at a checkpoint ({where}): {reason}")


class SuspendTimeout(RunAborted):
    """A suspender stayed out of band for its ``timeout_s``; the run's status is ``"failed"``.

    Attributes
    ----------
    name : str
        The suspender.
    suspension : Suspension
        Its record (start, end, first reading and message).
    last_message : str
        The condition's latest message.
    """

    run_status: ClassVar[RunStatus] = "failed"

    def __init__(self, suspender: Suspender, suspension: Suspension, last_message: str) -> None:
        self.name = suspender.name
        self.suspension = suspension
        self.last_message = last_message
        super().__init__(
            f"suspender {suspender.name!r} stayed out of band for "
            f"{suspension.duration_s:.6g} s (timeout {suspender.timeout_s:g} s): {last_message}"
        )


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: the run stops at once like a second Ctrl-C (safe state, status
    ``"aborted"``; the CLI exits 143).

    A :class:`KeyboardInterrupt` and not an :class:`Exception` (unlike :class:`RunAborted`),
    so that no ``except Exception`` of a procedure or a driver swallows it.
    """

    #: Status of a run that this exception leaves.
    run_status: ClassVar[RunStatus] = "aborted"


def _terminated(signum: int) -> Terminated:
    return Terminated(f"terminated by signal {signum}")


class RunExistsError(LabgyroError, FileExistsError):
    """The run file already exists and ``overwrite`` was not given."""


class RunStateError(LabgyroError, RuntimeError):
    """A :class:`Run` method was called while the run was not running."""


@runtime_checkable
class SafeStateTarget(Protocol):
    """What a :class:`Run` needs of a station."""

    def snapshot(self) -> dict[str, Any]:
        """Nested dict of every instrument setting (str/float/int/bool/list/None leaves)."""
        ...

    def safe_state(self) -> dict[str, str | None]:
        """Make every instrument safe: name -> None if made safe, else the error text.

        Must never raise (a :class:`Run` guards against it anyway).
        """
        ...


class DataStream:
    """Appends rows to the datasets of one NXdata group (made by :meth:`Run.create_data`)."""

    def __init__(
        self, run: Run, group: h5py.Group, fields: Sequence[Field], n_rows: int = 0
    ) -> None:
        self._run = run
        self._group = group
        self._fields = tuple(fields)
        self._names = {f.name for f in self._fields}
        # each numeric column's stored dtype, resolved once: an array already of that dtype
        # is kept as it is (what ``column_array`` returns for it), without a call per append
        self._numeric: dict[str, np.dtype[Any]] = {
            f.name: f.h5_dtype() for f in self._fields if f.dtype != "str"
        }
        self._n = int(n_rows)
        self._written = int(n_rows)  # rows in the file; the rest wait in ``_pending``
        self._name = str(group.name).rsplit("/", 1)[-1]  # (an HDF5 call per look-up)
        self._pending: list[dict[str, np.ndarray]] = []
        self._datasets: dict[str, h5py.Dataset] | None = None  # looked up at the first write

    @property
    def name(self) -> str:
        """Name of the NXdata group."""
        return self._name

    @property
    def fields(self) -> tuple[Field, ...]:
        """The columns, in creation order."""
        return self._fields

    def __len__(self) -> int:
        """Number of rows in the group (a resumed run's earlier rows included)."""
        return self._n

    def read(self, name: str) -> np.ndarray:
        """Every row of column ``name`` as stored (a resumed run's earlier rows included,
        partial ones too).

        Raises
        ------
        KeyError
            No such field.
        """
        if name not in self._names:
            raise KeyError(f"{self.name}: no field {name!r}")
        with self._run._atomic():
            self._run._require_running(f"read {self.name!r}")
            self._write_pending()
            return np.asarray(self._group[name][: self._n])

    def _write_pending(self) -> None:
        """Write the rows appended since the last write to the datasets (one resize and one
        write per column, whatever the number of appends); the caller holds the run's lock
        and turns a failing write into :class:`RunWriteError`."""
        if not self._pending:
            return
        if len(self._pending) == 1:
            merged = self._pending[0]
        else:
            merged = {n: np.concatenate([p[n] for p in self._pending]) for n in self._pending[0]}
        if self._datasets is None:
            self._datasets = {f.name: self._group[f.name] for f in self._fields}
        self._written = append_columns(self._group, merged, self._written, self._datasets)
        self._pending.clear()

    def flag_partial(self, keep: ArrayLike, reason: str) -> int:
        """Flag the rows from the first one ``keep`` (a boolean mask over :meth:`read`'s
        rows) does not keep to the last as partial (``/entry/partial_rows``): they stay in
        the file, and :func:`~labgyro.run.read_run` gives them in ``RunFile.partial``.

        Returns the number of rows flagged (0 if ``keep`` keeps them all).
        """
        mask = np.asarray(keep, dtype=bool)
        if mask.shape != (self._n,):
            raise ValueError(f"{self.name}: keep has shape {mask.shape}, not ({self._n},)")
        dropped = np.flatnonzero(~mask)
        if not dropped.size:
            return 0
        start = int(dropped[0])
        self._run.flag_partial(self.name, start, self._n, reason)
        return self._n - start

    def append(self, **columns: ArrayLike) -> None:
        """Append rows: one keyword per field, all of the same length (scalars count as 1).

        The rows are kept in memory and written to the datasets when the run flushes
        (:meth:`Run.flush`, called here: it writes and flushes only when
        ``flush_interval_s`` of wall time has passed since the last flush; always when the
        run closes, and before :meth:`read`): one resize and one write per column for all
        the appends of that interval, and the same values in the file, at the same
        durability (a killed process keeps every row up to the last flush). An append is an
        implicit checkpoint: once the rows are taken, a pending stop request raises
        :class:`StopRequested` (once per run; see the module docs).

        Raises
        ------
        ValueError
            A field is missing, an unknown name is given, or the lengths differ.
        RunStateError
            The run is not running.
        StopRequested
            A stop was requested (the rows were written first).
        """
        run = self._run
        if run._file is None or run._status != "running":
            run._require_running(f"append to {self.name!r}")
        if columns.keys() != self._names:
            self._refuse_fields(columns)
        arrays = {f.name: self._column(f, columns[f.name]) for f in self._fields}
        n_new = -1
        for a in arrays.values():
            if n_new != len(a):
                if n_new >= 0:
                    lengths = {n: len(a) for n, a in arrays.items()}
                    raise ValueError(f"{self.name}: columns have different lengths {lengths}")
                n_new = len(a)
        if n_new > 0:
            with self._run._atomic():
                self._run._check_space(sum(int(a.nbytes) for a in arrays.values()))
                self._pending.append(arrays)
                self._n += n_new
            self._run._notify(RunEvent("append", self._run, name=self.name, data=arrays))
        self._run.flush()
        if self._run._stop is not None:
            self._run._implicit_checkpoint(f"after appending to {self.name!r}")

    def _refuse_fields(self, columns: Mapping[str, ArrayLike]) -> None:
        """The :class:`ValueError` of an append whose keywords are not the fields."""
        names = [f.name for f in self._fields]
        missing = [n for n in names if n not in columns]
        unknown = [n for n in columns if n not in self._names]
        raise ValueError(
            f"{self.name}: append needs exactly the fields {names}"
            + (f"; missing {missing}" if missing else "")
            + (f"; unknown {unknown}" if unknown else "")
        )

    def _column(self, field: Field, values: ArrayLike) -> np.ndarray:
        """``values`` as column ``field`` stores them (:func:`column_array`); a 1-D array
        already of the column's dtype as it is, which is what ``column_array`` gives."""
        dt = self._numeric.get(field.name)
        if (
            dt is not None
            and type(values) is np.ndarray
            and values.ndim == 1
            and values.dtype == dt
        ):
            return values
        return column_array(self.name, field, values)


class Run:
    """A procedure run recorded in one NeXus/HDF5 file; a context manager.

    Parameters
    ----------
    path : str | os.PathLike
        The run file to create (parent directories are created).
    procedure : str
        Name of the procedure being run.
    station : SafeStateTarget
        The station: snapshotted at the start, made safe at the end.
    clock : Clock
        Source of the start/end times and of the duration.
    sample : dict
        Description of the device under test (``"name"`` becomes ``/entry/sample/name``).
    settings : dict
        The procedure's settings, written to ``/entry/settings``.
    program_version : str
        Version of labgyro (attribute ``version`` of ``/entry/program_name``).
    flush_interval_s : float
        Minimum wall time between two flushes triggered by appends.
    overwrite : bool
        Replace an existing file at ``path`` (refused otherwise).
    handle_sigint : bool
        While the run is open (entered in the main thread), handle Ctrl-C in two stages: the
        first press requests a stop at the next checkpoint, the second raises
        :class:`KeyboardInterrupt` at once (:mod:`labgyro.run._interrupt`). The previous
        handler is restored when the run closes. False leaves SIGINT alone.
    append : bool
        Resume the existing run file ``path`` in place (:mod:`labgyro.run._append`): nothing
        recorded is rewritten; ``start_time`` stays the file's; the run time goes on 1 s
        after the latest time in the file; :meth:`create_data` of an existing group appends
        to it; a record of the session goes to ``/entry/resumes``. ``sample`` and
        ``settings`` are recorded there (only the ``resumed_*`` settings are updated).

    Raises
    ------
    RunExistsError
        ``path`` exists and neither ``overwrite`` nor ``append`` is given (checked before
        anything else happens).
    FileNotFoundError
        ``append`` and no file at ``path``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        procedure: str,
        station: SafeStateTarget,
        clock: Clock,
        sample: dict[str, Any],
        settings: dict[str, Any],
        program_version: str,
        flush_interval_s: float = 1.0,
        overwrite: bool = False,
        handle_sigint: bool = True,
        append: bool = False,
    ) -> None:
        self._path = Path(path)
        if self._path.is_dir():
            raise RunExistsError(f"run file path {self._path} is a directory")
        if append and not self._path.is_file():
            raise FileNotFoundError(f"no run file at {self._path} to append to")
        if self._path.exists() and not (overwrite or append):
            raise RunExistsError(
                f"run file {self._path} already exists; refusing to overwrite it "
                "(choose another path or pass overwrite=True)"
            )
        if not isinstance(procedure, str) or not procedure:
            raise ValueError(f"procedure must be a non-empty string, got {procedure!r}")
        if not (isinstance(flush_interval_s, int | float) and math.isfinite(flush_interval_s)):
            raise ValueError(f"flush_interval_s must be a finite number, got {flush_interval_s!r}")
        if flush_interval_s < 0:
            raise ValueError(f"flush_interval_s must be >= 0, got {flush_interval_s}")
        self._procedure = procedure
        self._station = station
        self._clock = clock
        self._sample = sample
        self._settings = settings
        self._program_version = str(program_version)
        self._flush_interval_s = float(flush_interval_s)
        self._overwrite = overwrite
        self._append = bool(append)
        self._resume_k = 0  # the number of this resume (append), 0 for a new file
        self._status: RunStatus = "pending"
        self._file: h5py.File | None = None
        self._entry: h5py.Group | None = None  # /entry of the open file, once looked up
        self._tables: dict[str, Any] = {}  # the checked datasets of each written table
        self._t0 = 0.0
        self._start_time = ""
        self._last_flush = -math.inf
        self._deferring = 0  # open flushes_deferred blocks
        self._deferred_flush = False  # a forced flush asked for inside them
        self._lock = threading.RLock()
        self._streams: dict[str, DataStream] = {}
        self._handle_sigint = bool(handle_sigint)
        self._sigint = TwoStageSigint(self._on_sigint, _terminated)
        self._writer_lock = WriterLock(self._path)
        #: the first failed write (disk full, I/O error): every later write is refused
        self._write_error: RunWriteError | None = None
        self._pending_bytes = 0  # appended since the last flush (what the flush will write)
        #: the write error raised by the space check (the library never failed): the rows
        #: kept before it still fit in the reserve, and are written when the run closes
        self._space_error: RunWriteError | None = None
        # (reason, source, elapsed_s) of the first stop request; set without a lock (the
        # SIGINT handler may set it while the main thread holds any lock)
        self._stop: tuple[str, str, float] | None = None
        self._stop_delivered = False
        self._watch = SuspensionWatch(self._open_suspensions, self._write_locked)
        self._subscribers = Subscribers()
        self._opened = False  # the "open" event was delivered
        self._results: dict[str, Result] = {}  # /entry/results as read back after each write
        # the datasets of /entry/results as written (result_records), None: not known
        self._result_records: dict[str, ResultRecord] | None = None

    def __repr__(self) -> str:
        return f"Run({str(self._path)!r}, procedure={self._procedure!r}, status={self._status!r})"

    # ------------------------------------------------------------------ properties

    @property
    def status(self) -> RunStatus:
        """``"pending"``, ``"running"``, ``"completed"``, ``"aborted"`` or ``"failed"``."""
        return self._status

    @property
    def path(self) -> Path:
        """The run file."""
        return self._path

    @property
    def procedure(self) -> str:
        """Name of the procedure."""
        return self._procedure

    @property
    def start_time(self) -> str:
        """ISO 8601 start time ("" before the run starts)."""
        return self._start_time

    @property
    def entry(self) -> h5py.Group:
        """The open ``/entry`` group (only while running), every appended row written to it
        (a direct reader sees what :meth:`DataStream.read` sees)."""
        if self._file is None or self._status != "running":
            raise RunStateError(f"run file {self._path} is not open (status {self._status})")
        with self._atomic():
            self._write_streams()
        return self._file["entry"]

    @property
    def clock(self) -> Clock:
        """The clock the run waits on and times with (the station's)."""
        return self._clock

    @property
    def stop_requested(self) -> bool:
        """True once a stop was requested (Ctrl-C or :meth:`request_stop`)."""
        return self._stop is not None

    @property
    def stop_reason(self) -> str | None:
        """The reason given with the first stop request, or None."""
        return None if self._stop is None else self._stop[0]

    @property
    def suspenders(self) -> tuple[Suspender, ...]:
        """The suspenders evaluated at every :meth:`checkpoint`."""
        return self._watch.suspenders

    @property
    def suspensions(self) -> tuple[Suspension, ...]:
        """Every suspension of this run so far (also in ``/entry/suspensions``)."""
        return tuple(self._watch.history)

    @property
    def results(self) -> dict[str, Result]:
        """Every result in ``/entry/results`` as :func:`~labgyro.run.read_run` gives it
        (value, units, error paired the same way), read back after each
        :meth:`write_results`; still there once the run is closed. A procedure's outcome
        carries this, so a live run and its file give the same :class:`Result` objects."""
        return dict(self._results)

    def elapsed_s(self) -> float:
        """Clock seconds since the run started."""
        return self._clock.now() - self._t0

    def _require_running(self, action: str) -> h5py.Group:
        if self._file is None or self._status != "running":
            raise RunStateError(f"cannot {action}: run {self._path} is {self._status}, not running")
        if self._entry is None:
            self._entry = self._file["entry"]  # looked up once (an HDF5 call per append)
        return self._entry

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> Run:
        if self._status != "pending":
            raise RunStateError(f"run {self._path} was already started (status {self._status})")
        self._path.parent.mkdir(parents=True, exist_ok=True)
        # installed before the file exists: a Ctrl-C once the file is there is a stop request
        if self._handle_sigint and not self._sigint.install():
            _log.debug("run %s: SIGINT left to the previous handler", self._path)
        try:
            if self._path.exists() and not (self._overwrite or self._append):
                raise FileExistsError(self._path)
            self._writer_lock.acquire()  # refused if another process has the file open
            if self._append and rebuild_unclosed(self._path):
                _log.warning("run file %s: left by a killed writer, rebuilt to append", self._path)
            mode = "r+" if self._append else ("w" if self._overwrite else "x")
            self._file = h5py.File(self._path, mode)
        except FileExistsError as exc:
            self._status = "failed"
            self._writer_lock.release()
            self._sigint.uninstall()
            raise RunExistsError(
                f"run file {self._path} already exists; refusing to overwrite it"
            ) from exc
        except BaseException:
            self._status = "failed"
            self._writer_lock.release()
            self._sigint.uninstall()
            raise
        self._status = "running"
        try:
            if self._append:
                self._reopen()
            else:
                self._t0 = self._clock.now()
                self._start_time = iso_time(self._clock.epoch())
                self._write_metadata()
            self.flush(force=True)
            self._opened = True
            self._notify(RunEvent("open", self))
        except BaseException as exc:
            self._finish(exc)
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> Literal[False]:
        """Make the station safe, record how the run ended and close the file.

        Never swallows the exception (always returns False). A Ctrl-C or SIGTERM that a
        compiled call wrapped in a :class:`SystemError` (:func:`interrupt_behind`) ends the
        run as that interrupt would, and is raised in its place.
        """
        inner = interrupt_behind(exc)
        self._finish(exc if inner is None else inner)
        if inner is not None:
            raise inner
        return False

    def _write_metadata(self) -> None:
        assert self._file is not None
        write_metadata(
            self._file,
            path=self._path,
            start_time=self._start_time,
            procedure=self._procedure,
            program_version=self._program_version,
            simulated_clock=self._clock.simulated,
            snapshot=self._station.snapshot,
            sample=self._sample,
            settings=self._settings,
        )

    def _reopen(self) -> None:
        """Append mode: the run time goes on 1 s after the file's latest time; the file's
        ``start_time`` is kept; the session is recorded in ``/entry/resumes``."""
        assert self._file is not None
        entry = self._file["entry"]
        offset_s = last_time_s(entry) + 1.0
        self._t0 = self._clock.now() - offset_s
        snap = self._station.snapshot()
        if not isinstance(snap, Mapping):
            raise TypeError(f"station.snapshot() returned {type(snap).__name__}, not a mapping")
        self._start_time, self._resume_k = reopen_entry(
            self._file,
            start_time=iso_time(self._clock.epoch()),
            time_offset_s=offset_s,
            settings={**self._settings, "sample": self._sample},
            snapshot=snap,
        )

    @property
    def resume_number(self) -> int:
        """Which resume of its file this run is (1, 2 ...; 0 for a new file)."""
        return self._resume_k

    def _call_safe_state(self) -> tuple[dict[str, str], bool]:
        try:
            raw = self._station.safe_state()
        except Exception as exc:
            _log.error("station.safe_state() raised", exc_info=True)
            return {"station": f"safe_state() raised {type(exc).__name__}: {exc}"}, False
        if not isinstance(raw, Mapping):
            return {"station": f"safe_state() returned {type(raw).__name__}, not a mapping"}, False
        outcome: dict[str, str] = {}
        all_safe = True
        for name, err in raw.items():
            if err is None:
                outcome[str(name)] = "ok"
            else:
                all_safe = False
                outcome[str(name)] = str(err) or "error (no message)"
        return outcome, all_safe

    def _finish(self, exc: BaseException | None) -> None:
        status: RunStatus
        reason = ""
        if exc is None:
            status = "completed"
        else:
            if isinstance(exc, RunAborted):
                status = exc.run_status
            elif isinstance(exc, KeyboardInterrupt):
                status = "aborted"
            else:
                status = "failed"
            text = str(exc)
            reason = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        if exc is None and self._stop is not None:
            _log.warning(
                "run %s: the stop request (%s) came after the last checkpoint; the run completed",
                self._path,
                self._stop[0],
            )
        if self._write_error is not None and not isinstance(exc, RunWriteError):
            status = "failed"
            reason = f"RunWriteError: {self._write_error}" + (f" (then {reason})" if reason else "")
        self._sigint.begin_cleanup()
        errors: list[BaseException] = []
        outcome: dict[str, str] = {"station": "safe_state() did not return"}
        all_safe = False
        try:
            try:
                outcome, all_safe = self._call_safe_state()
            except KeyboardInterrupt:
                outcome = {
                    "station": "safe_state() abandoned: interrupted (Ctrl-C) before it returned"
                }
                raise
        finally:
            try:
                self._close_file(outcome, all_safe, status, reason, errors)
            finally:
                self._writer_lock.release()
                if not self._sigint.uninstall():
                    _log.warning(
                        "run %s: another SIGINT handler replaced the run's; left in place",
                        self._path,
                    )
        if errors:
            if exc is None:
                raise errors[0]
            for problem in errors:
                _log.error("could not finalise run file %s: %r", self._path, problem)
        self._raise_held_signal(exc)

    def _raise_held_signal(self, exc: BaseException | None) -> None:
        """A SIGTERM that came during the safe state, raised now that the file is closed."""
        try:
            self._sigint.end_cleanup()
        except Terminated as term:
            if isinstance(exc, Terminated):
                return
            raise term from exc

    def _close_file(
        self,
        outcome: dict[str, str],
        all_safe: bool,
        status: RunStatus,
        reason: str,
        errors: list[BaseException],
    ) -> None:
        """Write the outcome, flush and close the file (after a failed write: the disk
        reserve released first); problems go to ``errors``."""
        if (self._write_error is not None or self._space_left_bytes() < LOW_SPACE_BYTES) and (
            self._writer_lock.release_reserve()
        ):
            _log.error("run file %s: disk reserve released to finish the file", self._path)
        try:
            with self._locked():
                if self._file is not None and self._write_error in (None, self._space_error):
                    # the rows kept since the last flush (counted by the space check)
                    self._write_streams()
        except Exception as err:
            errors.append(err)
        try:
            with self._locked():
                if self._opened:
                    self._notify(RunEvent("close", self, status=status))
                if self._file is not None:
                    self._write_outcome(outcome, all_safe, status, reason)
        except Exception as err:
            errors.append(err)
        finally:
            try:
                with self._locked():
                    if self._file is not None:
                        self._file.flush()
                        self._file.close()
            except Exception as err:
                errors.append(err)
            finally:
                self._file = None
                self._entry = None
                self._tables = {}
                self._status = status

    def _write_outcome(
        self, outcome: dict[str, str], all_safe: bool, status: RunStatus, reason: str
    ) -> None:
        assert self._file is not None
        if self._resume_k:
            write_resume_outcome(
                self._file["entry"],
                self._resume_k,
                status=status,
                end_time=iso_time(self._clock.epoch()),
            )
        write_outcome(
            self._file["entry"],
            safe_state=outcome,
            all_safe=all_safe,
            status=status,
            reason=reason,
            stop=self._stop,
            stop_delivered=self._stop_delivered,
            end_time=iso_time(self._clock.epoch()),
            duration_s=float(self._clock.now() - self._t0),
        )

    # ------------------------------------------------------------------ stop, checkpoints

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        """Hold the file lock; a second Ctrl-C (or SIGTERM) inside waits until it ends."""
        with self._sigint.deferred(), self._lock:
            yield

    @contextlib.contextmanager
    def _atomic(self) -> Iterator[None]:
        """A write section: :meth:`_locked`, refused after a failed write, and a failing
        write (the HDF5 library's OSError/RuntimeError) turned into :class:`RunWriteError`."""
        with self._locked():
            if self._write_error is not None:
                raise RunWriteError(
                    self._write_error.errno, f"run file writes stopped: {self._write_error}"
                )
            try:
                yield
            except (OSError, RuntimeError) as err:
                if isinstance(err, LabgyroError):
                    raise
                raise self._on_write_error(err) from err

    def _space_left_bytes(self) -> int:
        """Free bytes on the run file's disk (a large number where it cannot be read)."""
        try:
            st = os.statvfs(self._path.parent)
        except OSError:  # pragma: no cover - no statvfs
            return 1 << 62
        return int(st.f_bavail * st.f_frsize)

    def _check_space(self, n_bytes: int) -> None:
        """Stop the run before the disk is full (the HDF5 library never sees ENOSPC then).

        Called before ``n_bytes`` of samples are appended: the free space of the file's
        disk is read (one ``statvfs``, about a microsecond) and the run stops with
        :class:`RunWriteError` when what is left, less what the next flush writes, falls
        under :data:`~labgyro.run._guard.LOW_SPACE_BYTES`. (HDF5 write failures are mostly
        not raised by h5py: this check is what detects a full disk.)
        """
        self._pending_bytes += n_bytes
        left = self._space_left_bytes() - self._pending_bytes
        if left < LOW_SPACE_BYTES:
            self._pending_bytes -= n_bytes  # not kept
            first = self._write_error is None
            err = self._on_write_error(
                OSError(
                    errno.ENOSPC,
                    f"{max(left, 0) // 1024} KiB left on the disk of {self._path.parent}, "
                    f"under the {LOW_SPACE_BYTES // 1024} KiB needed to finish the file",
                )
            )
            if first:
                self._space_error = err
            raise err

    def _on_write_error(self, err: BaseException) -> RunWriteError:
        """Record the first failed write; the error that stops the run."""
        if self._write_error is not None:
            return self._write_error
        text = str(err)
        code = getattr(err, "errno", None)
        found = re.search(r"errno = (\d+)", text)
        if code is None and found:
            code = int(found.group(1))
        full = code in SPACE_ERRNOS
        first = text.splitlines()[0] if text else ""
        what = "the disk is full" if full else "the file could not be written"
        self._write_error = RunWriteError(
            code or errno.EIO,
            f"writing run file {self._path} failed ({what}): {first or repr(err)}; "
            "the run stops, the file keeps every sample written before",
        )
        _log.error("%s", self._write_error)
        return self._write_error

    def _on_sigint(self) -> None:
        # first Ctrl-C, from the signal handler: set the request, nothing else
        if self._stop is None:
            self._stop = ("Ctrl-C", "ctrl-c", self._clock.now() - self._t0)

    def request_stop(self, reason: str = "stop requested") -> None:
        """Ask the run to stop at its next checkpoint (what the first Ctrl-C does).

        Callable from any thread (a GUI, a watchdog). Only the first request counts. The
        next checkpoint raises :class:`StopRequested` with ``reason``.
        """
        if self._stop is None:
            self._stop = (str(reason) or "stop requested", "request", self.elapsed_s())

    def _raise_stop(self, where: str) -> None:
        stop = self._stop
        if stop is None:
            return
        self._stop_delivered = True
        raise StopRequested(stop[0], where, stop[1])

    def _implicit_checkpoint(self, where: str) -> None:
        """A pending stop raises here, but only the first time (cleanup may append or wait)."""
        if self._stop is not None and not self._stop_delivered:
            self._raise_stop(where)

    def checkpoint(self, where: str = "") -> None:
        """A safe point of the procedure: stop here if asked, wait here while suspended.

        Call it where stopping leaves nothing half done (between sweep points, steps,
        polls), never from cleanup code. In order:

        1. a pending stop request (Ctrl-C once, :meth:`request_stop`) raises
           :class:`StopRequested`, at every checkpoint until the run ends;
        2. the suspenders are evaluated; while any is out of band the checkpoint records the
           suspension in ``/entry/suspensions``, waits on the run's clock (polling every
           suspender's ``poll_s``) until all have held for their ``resume_after_s``, then
           returns. A suspension reaching its ``timeout_s`` raises :class:`SuspendTimeout`;
           a stop request while suspended raises :class:`StopRequested`.

        Parameters
        ----------
        where : str
            Names the checkpoint in the stop message (``"point 57/201"``).

        Raises
        ------
        StopRequested, SuspendTimeout
            As above.
        RunStateError
            The run is not running.
        """
        self._require_running("pass a checkpoint")
        label = f"checkpoint {where!r}" if where else "checkpoint"
        self._raise_stop(label)
        if not self._watch:
            return
        outcome = "error"  # how open suspensions end if an exception leaves the loop
        try:
            state = self._watch.poll(self.elapsed_s())
            while state.timed_out is None and state.suspended:
                self._clock.sleep(state.wait_s)
                if self._stop is not None:
                    outcome = "stopped"
                    self._raise_stop(f"{label}, while suspended")
                state = self._watch.poll(self.elapsed_s())
            if state.timed_out is not None:
                outcome = "aborted"
                raise SuspendTimeout(*state.timed_out)
        except KeyboardInterrupt as exc:
            if not isinstance(exc, StopRequested):
                outcome = "interrupted"
            raise
        finally:
            self._watch.close_all(self.elapsed_s(), outcome)

    def sleep(self, duration_s: float, *, slice_s: float = 1.0) -> None:
        """Wait ``duration_s`` on the run's clock, in slices that are implicit checkpoints.

        A pending stop request ends the wait early with :class:`StopRequested` (only if no
        checkpoint raised it before: safe in cleanup code). Suspenders are not evaluated.
        """
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"cannot sleep {duration_s!r} s")
        if not (math.isfinite(slice_s) and slice_s > 0):
            raise ValueError(f"slice_s must be > 0, got {slice_s!r}")
        end = self._clock.now() + duration_s
        self._implicit_checkpoint("while waiting")
        while (left := end - self._clock.now()) > 0:
            self._clock.sleep(min(slice_s, left))
            self._implicit_checkpoint("while waiting")

    # ------------------------------------------------------------------ suspenders

    def add_suspender(self, suspender: Suspender) -> None:
        """Evaluate ``suspender`` at every :meth:`checkpoint` from now on.

        Raises
        ------
        ValueError
            A suspender of the same name is already watched.
        RunStateError
            The run is not running.
        """
        self._require_running(f"add suspender {getattr(suspender, 'name', suspender)!r}")
        self._watch.add(suspender)

    def remove_suspender(self, name: str) -> None:
        """Stop evaluating the suspender ``name`` (e.g. the PLL one once the PLL is off).

        Raises
        ------
        KeyError
            No suspender of that name.
        """
        self._watch.remove(name)

    def _write_locked(self, fn: Callable[[], _T]) -> _T:
        with self._atomic():
            self._require_running("record a suspension")
            out = fn()
            self.flush(force=True)
            return out

    def _open_suspensions(self) -> _Record:
        entry = self._require_running("record suspensions")
        return _Record(entry, self._start_time)

    # ------------------------------------------------------------------ subscribers

    def subscribe(self, fn: RunSubscriber) -> None:
        """Deliver every :class:`RunEvent` of this run to ``fn`` from now on.

        Callable before the run is entered or while it is open; if it is open, ``fn``
        receives the ``"open"`` event at once. A subscriber that raises is logged and
        detached (see :mod:`labgyro.run._events`): it never breaks the run.

        Raises
        ------
        RunStateError
            The run has ended.
        TypeError
            ``fn`` is not callable.
        """
        if self._status not in ("pending", "running"):
            raise RunStateError(f"cannot subscribe to run {self._path}: it is {self._status}")
        self._subscribers.add(fn)
        if self._opened and self._status == "running":
            self._subscribers.deliver(RunEvent("open", self), only=fn)

    def _notify(self, event: RunEvent) -> None:
        if len(self._subscribers):
            self._subscribers.deliver(event)

    # ------------------------------------------------------------------ writing

    def write_table(
        self,
        path: str,
        row: Mapping[str, float | int | bool | str],
        units: Mapping[str, str] | None = None,
    ) -> None:
        """Append one row of scalar columns to the table ``/entry/<path>``.

        The table is an NXcollection group (``path`` may name subgroups, ``"sim_truth/rate"``)
        holding one extendable 1-D dataset per column, created at the first row with a
        ``units`` attribute where ``units`` gives one; every later row has the same columns.
        Flushed like every other write (at most every ``flush_interval_s``). Not a
        checkpoint, and delivers no event (subscribers may call it).

        Raises
        ------
        ValueError
            A bad path or column name, or columns/units that differ from the table's.
        TypeError
            A value that is not a float/int/bool/str scalar or does not fit its column.
        RunStateError
            The run is not running.
        """
        with self._atomic():
            entry = self._require_running(f"write table {path!r}")
            append_table_rows(entry, path, [row], units, self._tables)
        self.flush()

    def write_table_rows(
        self,
        path: str,
        rows: Sequence[Mapping[str, float | int | bool | str]],
        units: Mapping[str, str] | None = None,
    ) -> None:
        """Append several rows to the table ``/entry/<path>`` at once (:meth:`write_table`
        for each in turn, each column resized once; none written if one is refused).

        Raises
        ------
        ValueError, TypeError, RunStateError
            As :meth:`write_table`.
        """
        with self._atomic():
            entry = self._require_running(f"write table {path!r}")
            append_table_rows(entry, path, rows, units, self._tables)
        self.flush()

    def write_table_columns(
        self,
        path: str,
        columns: Mapping[str, ArrayLike],
        units: Mapping[str, str] | None = None,
    ) -> None:
        """Append rows given as columns (name -> 1-D sequence of one length) to the table
        ``/entry/<path>``: the same table and values as :meth:`write_table_rows` with those
        rows, each column checked once instead of each cell (none written if one is
        refused).

        Raises
        ------
        ValueError, TypeError, RunStateError
            As :meth:`write_table`; also columns of different lengths.
        """
        with self._atomic():
            entry = self._require_running(f"write table {path!r}")
            append_table_columns(entry, path, columns, units, self._tables)
        self.flush()

    @contextlib.contextmanager
    def flushes_deferred(self) -> Iterator[None]:
        """A block whose forced flushes (:meth:`create_data`'s ...) are made once, when it
        ends without an exception: a procedure creating several data groups at once pays
        one HDF5 flush (~0.5 ms each on a run's file) instead of one per group; nothing is
        written in between that a flush at the end does not cover. An exception leaves the
        flush to the run's exit path (which flushes and closes the file). Blocks nest."""
        self._deferring += 1
        ok = False
        try:
            yield
            ok = True
        finally:
            self._deferring -= 1
            if not self._deferring and self._deferred_flush:
                self._deferred_flush = False
                if ok:
                    self.flush(force=True)

    def write_table_matrix(
        self,
        path: str,
        columns: Sequence[str],
        values: ArrayLike,
        units: Mapping[str, str] | None = None,
        bools: Collection[str] = (),
    ) -> None:
        """Append rows of numbers (``values``: ``(m, len(columns))``) to the matrix table
        ``/entry/<path>``: ONE extendable 2-D float64 dataset with the attributes
        ``columns``, ``units`` and ``dtypes`` (``bools``: flag columns, stored 0/1 and read
        back as bool), made at the first call; read by ``read_table_any``. A path that
        holds a column table (a file written before, resumed) is appended to as columns.
        Flushed like every other write; no event.

        Raises
        ------
        ValueError, TypeError, RunStateError
            As :meth:`write_table_columns`; also rows of another shape.
        """
        with self._atomic():
            entry = self._require_running(f"write table {path!r}")
            append_table_matrix(entry, path, columns, values, units, bools, self._tables)
        self.flush()

    def flush(self, force: bool = False) -> None:
        """Flush the file if ``flush_interval_s`` of wall time passed since the last flush.

        With ``force`` the file is flushed at once (inside :meth:`flushes_deferred`: at the
        end of that block). Does nothing when the file is not open.
        """
        if force and self._deferring:
            self._deferred_flush = True
            return
        if not force and time.monotonic() - self._last_flush < self._flush_interval_s:
            return  # not due (checked again under the lock when it is)
        with self._locked():
            if self._file is None or self._write_error is not None:
                return
            now = time.monotonic()
            if force or now - self._last_flush >= self._flush_interval_s:
                try:
                    self._write_streams()
                    self._file.flush()
                except (OSError, RuntimeError) as err:
                    if isinstance(err, LabgyroError):
                        raise
                    raise self._on_write_error(err) from err
                self._last_flush = now
                self._pending_bytes = 0

    def _write_streams(self) -> None:
        """Write every stream's rows kept since the last flush (the caller holds the lock)."""
        for stream in self._streams.values():
            stream._write_pending()

    def create_data(
        self,
        name: str,
        fields: Sequence[Field],
        *,
        signal: str,
        axes: Sequence[str],
        title: str = "",
    ) -> DataStream:
        """Create the NXdata group ``/entry/<name>`` and return its :class:`DataStream`.

        Every field becomes an empty, chunked, resizable 1-D dataset with ``units`` and
        ``long_name`` attributes. The first NXdata created becomes ``/entry@default``.

        Raises
        ------
        ValueError
            Bad or duplicate name, no fields, duplicate field names, or ``signal``/``axes``
            not among the fields.
        """
        with self._atomic():
            entry = self._require_running(f"create data {name!r}")
            if self._append and name in entry and name not in self._streams:
                group, complete, n_rows = reopen_nxdata(entry, name, fields, self._path)
                stream = DataStream(self, group, list(fields), n_rows)
                if complete < n_rows:
                    self._flag_partial(entry, name, complete, n_rows, "incomplete row")
            else:
                group = create_nxdata(
                    entry, name, fields, signal=signal, axes=axes, title=title, path=self._path
                )
                stream = DataStream(self, group, list(fields))
            self._streams[name] = stream
            self.flush(force=True)
            return stream

    def flag_partial(self, data: str, start: int, stop: int, reason: str) -> None:
        """Flag rows ``start:stop`` of the NXdata ``data`` partial (``/entry/partial_rows``,
        with this session's number and ``reason``); they stay where they are.

        Raises
        ------
        ValueError
            ``0 <= start <= stop`` does not hold.
        """
        if not 0 <= int(start) <= int(stop):
            raise ValueError(f"partial rows {start}:{stop} of {data!r}")
        with self._atomic():
            entry = self._require_running(f"flag rows of {data!r}")
            self._flag_partial(entry, data, int(start), int(stop), reason)
        self.flush(force=True)

    def _flag_partial(self, entry: h5py.Group, data: str, start: int, stop: int, why: str) -> None:
        row = {"data": data, "start": start, "stop": stop, "session": self._resume_k}
        append_table_row(entry, PARTIAL_TABLE, {**row, "reason": str(why)})

    def write_results(self, results: Mapping[str, Result]) -> None:
        """Write ``results`` to ``/entry/results`` (NXcollection) and flush.

        Each result is a scalar dataset with a ``units`` attribute (when units are given);
        a result with an error also gets ``<name>_error`` (attribute ``error_of``). Calling
        again adds results, replacing those of the same name.

        Raises
        ------
        ValueError
            A bad name, or two results whose datasets would collide.
        TypeError
            A value that is not float/int/str/bool, or a non-numeric error.
        """
        with self._atomic():
            entry = self._require_running("write results")
            checked = check_results(results)
            records = self._result_records
            if records is None and "results" in entry:  # a resumed run's, read once
                records = result_records(entry["results"])
            self._result_records = None  # until the write is whole
            write_results(entry, checked)
            records = _written_records(records or {}, checked)
            self._results = results_of_records(records)
            self._result_records = records
            self.flush(force=True)
        self._notify(RunEvent("results", self, data=dict(results)))

    def log(
        self,
        name: str,
        value: ArrayLike,
        *,
        units: str,
        time_s: ArrayLike | None = None,
        long_name: str = "",
    ) -> None:
        """Append to the time series ``/entry/logs/<name>`` (an NXlog), creating it if needed.

        Parameters
        ----------
        name : str
            Log name.
        value : array_like
            One value or a 1-D array of values (stored as float64).
        units : str
            Units of the values; must match those of an existing log of the same name.
        time_s : array_like, optional
            Times in seconds since the run started, one per value; defaults to the clock's
            current time for every value.
        long_name : str
            Label of the values (on creation only).

        Like :meth:`DataStream.append`, a log is an implicit checkpoint: once written, a
        pending stop request raises :class:`StopRequested` (once per run).
        """
        with self._atomic():
            entry = self._require_running(f"log {name!r}")
            check_name(name, "log name")
            values = np.atleast_1d(np.asarray(value, dtype=np.float64))
            if values.ndim != 1:
                raise ValueError(f"log {name!r}: values must be 1-D, got shape {values.shape}")
            if time_s is None:
                times = np.full(values.shape, self.elapsed_s(), dtype=np.float64)
            else:
                times = np.atleast_1d(np.asarray(time_s, dtype=np.float64))
                if times.shape != values.shape:
                    raise ValueError(f"log {name!r}: {times.size} times for {values.size} values")
            append_log(
                entry,
                name,
                values,
                times,
                units=units,
                long_name=long_name,
                start_time=self._start_time,
            )
        self.flush()
        self._implicit_checkpoint(f"after logging {name!r}")
