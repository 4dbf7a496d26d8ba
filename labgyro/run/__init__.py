"""Run files: one NeXus/HDF5 file per procedure run, written by :class:`Run`.

Writing: :class:`Run` (context manager), :class:`Field`, :class:`DataStream`,
:class:`Result`, :class:`RunAborted`, :meth:`Run.write_table`. Per-event consumers:
:meth:`Run.subscribe` with a :data:`RunSubscriber` receiving :class:`RunEvent`. Stopping
and pausing: :meth:`Run.checkpoint`, :meth:`Run.request_stop` (and the two-stage Ctrl-C),
:class:`StopRequested`;
:class:`Suspender` (:func:`threshold_suspender`, :func:`flag_suspender`) with
:meth:`Run.add_suspender`, :class:`SuspendTimeout`. Reading: :func:`read_run` ->
:class:`RunFile`, :func:`read_suspensions` -> :class:`Suspension`. Resuming an unfinished
run into its own file: :class:`Resume`. A catalog of run files (readable while being
written): :func:`open_run_file`, :func:`summarize_run`, :func:`find_runs`; pandas/xarray
views and exports: :func:`results_frame`, :func:`data_frames`, :func:`run_dataset`,
:func:`export_run`. The command line's JSON form of results: :func:`results_json`. Generic
helpers:
:func:`write_tree` / :func:`read_tree`, :func:`write_value` / :func:`read_value`; a table
of numbers as one 2-D dataset (:meth:`Run.write_table_matrix`), read in either layout by
:func:`read_table_any` (:func:`read_table_matrix`, :func:`is_table_matrix`).

Modules: ``_run`` the lifecycle (enter/exit, status, safe state, signals, checkpoints,
suspenders, subscribers), ``_writer`` the NeXus writer (layout, datasets, values),
``_nexus`` the reader, ``_matrix`` matrix tables (one 2-D dataset per table),
``_suspend`` suspenders and their record, ``_events`` run events, ``_resume`` resuming an
unfinished run into its own file, ``_append`` what a resumed
:class:`Run` (``append=True``) writes into that file (never over what is there), ``_guard``
one writer per file (:class:`RunFileBusyError`) and the disk reserve that lets a run finish
its file on a full disk (:class:`RunWriteError`), ``_validate`` the checks of an input file
before it is read (:func:`validate_h5`), ``_heap`` the guard that checks every global heap
collection (the file's strings) before libhdf5 walks it (:class:`HeapGuardFile`,
:class:`CorruptHeapError`: libhdf5 hangs on a corrupted one).
"""

from __future__ import annotations

from labgyro.run._catalog import (
    NotARunFileError,
    error_partner,
    find_runs,
    iter_run_files,
    open_run_file,
    result_key,
    summarize_run,
)
from labgyro.run._events import RunEvent, RunSubscriber
from labgyro.run._export import (
    EXPORT_FORMATS,
    data_frames,
    export_run,
    results_frame,
    run_dataset,
)
from labgyro.run._guard import (
    RunFileBusyError,
    RunWriteError,
    check_file_free,
    file_holders,
    open_live,
)
from labgyro.run._heap import CorruptHeapError, HeapGuardFile, check_collection
from labgyro.run._matrix import is_table_matrix, read_table_any, read_table_matrix
from labgyro.run._nexus import (
    Result,
    RunFile,
    iso_time,
    json_error_key,
    read_run,
    read_tree,
    read_value,
    results_json,
    window_slices,
)
from labgyro.run._resume import Resume
from labgyro.run._run import (
    DataStream,
    Run,
    RunAborted,
    RunExistsError,
    RunStateError,
    SafeStateTarget,
    StopRequested,
    SuspendTimeout,
    Terminated,
    interrupt_behind,
)
from labgyro.run._suspend import (
    Suspender,
    Suspension,
    flag_suspender,
    read_suspensions,
    threshold_suspender,
)
from labgyro.run._validate import InputFileError, validate_h5, validate_npz
from labgyro.run._writer import Field, source_revision, write_tree, write_value

__all__ = [
    "EXPORT_FORMATS",
    "CorruptHeapError",
    "DataStream",
    "Field",
    "HeapGuardFile",
    "InputFileError",
    "NotARunFileError",
    "Result",
    "Resume",
    "Run",
    "RunAborted",
    "RunEvent",
    "RunExistsError",
    "RunFile",
    "RunFileBusyError",
    "RunStateError",
    "RunSubscriber",
    "RunWriteError",
    "SafeStateTarget",
    "StopRequested",
    "SuspendTimeout",
    "Suspender",
    "Suspension",
    "Terminated",
    "check_collection",
    "check_file_free",
    "data_frames",
    "error_partner",
    "export_run",
    "file_holders",
    "find_runs",
    "flag_suspender",
    "interrupt_behind",
    "is_table_matrix",
    "iso_time",
    "iter_run_files",
    "json_error_key",
    "open_live",
    "open_run_file",
    "read_run",
    "read_suspensions",
    "read_table_any",
    "read_table_matrix",
    "read_tree",
    "read_value",
    "result_key",
    "results_frame",
    "results_json",
    "run_dataset",
    "source_revision",
    "summarize_run",
    "threshold_suspender",
    "validate_h5",
    "validate_npz",
    "window_slices",
    "write_tree",
    "write_value",
]
