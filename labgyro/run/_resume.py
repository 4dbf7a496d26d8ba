"""Resuming an unfinished run into its own file: :class:`Resume`.

A resumable protocol (thermal plateaus, rate-table steps) that was killed, failed or
stopped can go on from its first missing row *into the same file*. The new
:class:`~labgyro.run.Run` rewrites the file (``overwrite``), so everything needed from the
earlier session is read first, and the original is kept as ``FILE.h5.orig`` until the new
run has completed. The earlier session's rows, logs and suspensions are copied into the new
file with their times shifted so that the earlier session ends ``gap_s`` (1 s) before the new
one starts: the time axes stay monotonic, the earlier times negative.

Every refusal is a :class:`~labgyro.core.StationConfigError` naming the file and
``--resume``, raised before anything is written::

    previous = Resume.open(path, "thermal")                    # missing, unreadable, other kind
    previous.check_setting("devices", list(cfg.devices))       # "devices differ: ..."
    n_done = previous.set_done(count_done(previous.file), len(cfg.temps_c), "plateau")
    ...                                                        # more checks, no instrument yet
    previous.backup()                                          # FILE.h5.orig
    with Run(path, ..., overwrite=True) as run:
        streams = ...
        previous.set_cutoff(end_of_the_last_completed_row_s)
        for stream in streams:
            previous.copy_rows(stream, keep=mask_of_the_completed_rows)
        previous.copy_logs(run)
        previous.copy_suspensions(run)
        ...
    previous.finish()                                          # the run completed: .orig goes

The CLI rebuilds the run's configuration from the file with :meth:`Resume.config_kwargs`
and :meth:`Resume.make_config`.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields as dataclass_fields
from dataclasses import is_dataclass
from pathlib import Path
from typing import Any, TypeVar

import h5py
import numpy as np
from numpy.typing import ArrayLike

from labgyro.core import StationConfigError
from labgyro.run._guard import RunFileBusyError, check_file_free
from labgyro.run._nexus import RunFile, read_run
from labgyro.run._run import DataStream, Run
from labgyro.run._suspend import Suspension, read_suspensions
from labgyro.run._writer import Field

__all__ = ["RESUME_KEY", "Resume"]

#: The "key" of every refusal (the CLI flag).
RESUME_KEY = "--resume"

#: Statuses of a run that did not complete (``running``: the process was killed).
UNFINISHED = ("running", "failed", "aborted")

_C = TypeVar("_C")


def _as_list(value: Any) -> list[Any]:
    """A setting as a flat list (a scalar becomes a one-element list)."""
    if value is None or isinstance(value, str | float | int | bool):
        return [value]
    return list(np.ravel(value))


def _fill(table: Mapping[str, np.ndarray], f: Field, n: int) -> np.ndarray:
    """Column ``f`` of an earlier file's group (a default fill if that file lacks it)."""
    if f.name in table:
        return np.asarray(table[f.name])
    if f.dtype == "str":
        return np.full(n, "", dtype=object)
    return np.zeros(n, dtype=f.dtype) if f.dtype != "f8" else np.full(n, math.nan)


def _scalar(value: Any) -> float | int | bool | str:
    """A table cell as a Python scalar (bytes of a string column decoded)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    item = value.item() if hasattr(value, "item") else value
    return item


def _read_tables(
    path: Path,
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, str]]]:
    """Every row table (:meth:`Run.write_table`) of a run file: columns and units."""
    tables: dict[str, dict[str, np.ndarray]] = {}
    units: dict[str, dict[str, str]] = {}
    try:
        with h5py.File(path, "r") as f:
            entry = f.get("entry")
            if not isinstance(entry, h5py.Group):
                return tables, units

            def visit(name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Group) and bool(obj.attrs.get("table", False)):
                    cols = {c: obj[c] for c in obj if isinstance(obj[c], h5py.Dataset)}
                    tables[name] = {c: d[()] for c, d in cols.items()}
                    units[name] = {
                        c: str(d.attrs["units"]) for c, d in cols.items() if "units" in d.attrs
                    }

            entry.visititems(visit)
    except OSError:
        pass
    return tables, units


def _plain(f: Field, value: Any) -> Any:
    """One cell as a Python value: ``str`` for text, ``float`` for floats, else ``int``."""
    if f.dtype == "str":
        return str(value)
    return float(value) if f.h5_dtype().kind in "fc" else int(value)


class Resume:
    """An earlier, unfinished run file that a new run of the same protocol continues.

    Made by :meth:`open`. Attributes: ``path``, ``file`` (the :class:`~labgyro.run.RunFile`
    read before anything is rewritten), ``suspensions`` (its suspension record), ``n_done``
    (completed rows, :meth:`set_done`), ``cutoff_s`` and ``shift_s`` (:meth:`set_cutoff`).
    """

    def __init__(self, path: Path, file: RunFile, suspensions: Sequence[Suspension]) -> None:
        self.path = Path(path)
        self.file = file
        self.suspensions: list[Suspension] = list(suspensions)
        self.n_done = 0
        self.cutoff_s: float | None = None
        self.shift_s = 0.0
        self._backup: Path | None = None
        #: the row tables of the file (path under /entry -> columns), and their units
        self.tables: tuple[dict[str, dict[str, np.ndarray]], dict[str, dict[str, str]]] = (
            {},
            {},
        )

    # ------------------------------------------------------------------ opening, checks

    @classmethod
    def open(
        cls, path: str | os.PathLike[str], procedure: str, *, unfinished: bool = False
    ) -> Resume:
        """Read the run file ``path`` of ``procedure`` (and its suspensions) for a resume.

        Parameters
        ----------
        path : path-like
            The run file, rewritten later by the resumed run.
        procedure : str
            The procedure it must be a run of.
        unfinished : bool
            Refuse a run that completed (or has an unknown status): only ``running``
            (killed), ``failed`` and ``aborted`` runs resume.

        Raises
        ------
        StationConfigError
            ``no such run file``; ``cannot read it: ...``; ``is a 'x' run, not a <procedure>
            one``; with ``unfinished``, ``the run completed: nothing to resume`` or ``unknown
            status 'x'``.
        """
        path = Path(path)
        if not path.is_file():
            raise StationConfigError(str(path), RESUME_KEY, "no such run file")
        backup = path.with_name(path.name + ".orig")
        if backup.exists():
            raise StationConfigError(
                str(path),
                RESUME_KEY,
                f"{backup.name} exists: an earlier --resume did not complete and it holds the "
                "original run; move it back over the file (or aside) before resuming again",
            )
        try:
            check_file_free(path)
        except RunFileBusyError as exc:
            raise StationConfigError(str(path), RESUME_KEY, str(exc)) from None
        try:
            rf = read_run(path)
            self = cls(path, rf, ())
            self.tables = _read_tables(path)
        except Exception as exc:  # a damaged or foreign file: refused before anything is written
            raise StationConfigError(
                str(path), RESUME_KEY, f"cannot read it as a run file: {type(exc).__name__}: {exc}"
            ) from None
        if rf.procedure != procedure:
            raise self.refuse(f"is a {rf.procedure!r} run, not a {procedure} one")
        if unfinished and rf.status == "completed":
            raise self.refuse("the run completed: nothing to resume")
        if unfinished and rf.status not in UNFINISHED:
            raise self.refuse(f"unknown status {rf.status!r}")
        try:
            self.suspensions = read_suspensions(path)  # read now: the file is rewritten later
        except Exception as exc:
            raise self.refuse(f"cannot read its suspensions: {type(exc).__name__}: {exc}") from None
        return self

    @property
    def settings(self) -> dict[str, Any]:
        """The earlier run's ``/entry/settings``."""
        return self.file.settings

    @property
    def status(self) -> str:
        """The earlier run's status (``running`` if it was killed)."""
        return self.file.status

    @property
    def abort_reason(self) -> str:
        """Why the earlier run ended (``""`` if it was killed)."""
        return self.file.abort_reason

    def refuse(self, reason: str) -> StationConfigError:
        """The error to raise for a refusal of this resume (names the file, ``--resume``)."""
        return StationConfigError(str(self.path), RESUME_KEY, reason)

    def check_setting(self, key: str, want: Any, *, label: str | None = None) -> None:
        """Refuse unless setting ``key`` of the file equals ``want``.

        How it compares follows ``want``: a ``bool`` as a flag, a ``str`` as text, a number
        within 1e-9 relative, a list or tuple item by item (as text if ``want`` holds only
        text, else as floats). ``label`` names the setting in the message (default ``key``):
        ``"<label> differs: the file has X, asked Y"`` (``differ`` for a list).
        """
        name = key if label is None else label
        got = self.settings.get(key)
        if isinstance(want, bool):
            if bool(got) != want:
                raise self.refuse(f"{name} differs: the file has {bool(got)}, asked {want}")
        elif isinstance(want, str):
            if str(got) != want:
                raise self.refuse(f"{name} differs: the file has {got!r}, asked {want!r}")
        elif isinstance(want, int | float):
            if not isinstance(got, int | float) or not math.isclose(
                float(got), float(want), rel_tol=1e-9, abs_tol=1e-12
            ):
                raise self.refuse(f"{name} differs: the file has {got!r}, asked {want:g}")
        else:
            self._check_list(name, got, list(want))

    def _check_list(self, name: str, got: Any, want: list[Any]) -> None:
        raw = _as_list(got)
        if want and all(isinstance(w, str) for w in want):
            got_list: list[Any] = [str(v) for v in raw]
        else:
            want = [float(w) for w in want]
            got_list = [str(v) for v in raw]
            with contextlib.suppress(TypeError, ValueError):
                got_list = [float(v) for v in np.asarray(raw, dtype=float)]
        if got_list != want:
            raise self.refuse(f"{name} differ: the file has {got_list}, asked {want}")

    def require_data(self, *groups: str) -> None:
        """Refuse unless the file has every NXdata group named (``no a, b data in it``)."""
        missing = [g for g in groups if g not in self.file.data]
        if missing:
            raise self.refuse(f"no {', '.join(missing)} data in it")

    def column(self, group: str, name: str, dtype: Any = float) -> np.ndarray:
        """Column ``name`` of the file's NXdata ``group`` (empty if absent)."""
        return np.asarray(self.file.data.get(group, {}).get(name, []), dtype=dtype)

    def n_rows(self, group: str) -> int:
        """Rows of the file's NXdata ``group`` (0 if absent)."""
        table = self.file.data.get(group, {})
        return len(next(iter(table.values()))) if table else 0

    def set_done(self, n_done: int, total: int, what: str) -> int:
        """Record that ``n_done`` of the ``total`` rows (plateaus, steps) are complete.

        Raises
        ------
        StationConfigError
            ``every <what> is already complete: nothing to do`` when ``n_done >= total``.
        """
        if n_done >= total:
            raise self.refuse(f"every {what} is already complete: nothing to do")
        self.n_done = int(n_done)
        return self.n_done

    # ------------------------------------------------------------------ configuration

    def config_kwargs(self, cls: type[Any]) -> dict[str, Any]:
        """The file's settings that are fields of the dataclass ``cls`` (as stored)."""
        if not is_dataclass(cls):
            raise TypeError(f"{cls!r} is not a dataclass")
        return {
            f.name: self.settings[f.name] for f in dataclass_fields(cls) if f.name in self.settings
        }

    def make_config(self, cls: Callable[..., _C], kwargs: Mapping[str, Any]) -> _C:
        """``cls(**kwargs)``; a TypeError/ValueError is refused as ``its settings: ...``."""
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            raise self.refuse(f"its settings: {exc}") from None

    # ------------------------------------------------------------------ backup

    @property
    def backup_path(self) -> Path:
        """``FILE.h5.orig``, the copy of the file kept until the resumed run completes."""
        return self.path.with_name(self.path.name + ".orig")

    def backup(self) -> Path:
        """Copy the file to :attr:`backup_path` (call it once every check has passed).

        The copy is made under a temporary name and linked to ``FILE.h5.orig`` only if no
        backup is there: an existing backup (of an earlier resume that did not complete) is
        never replaced.

        Raises
        ------
        StationConfigError
            A backup already exists (another resume made it meanwhile).
        """
        tmp = self.path.with_name(f".{self.path.name}.orig-{os.getpid()}")
        shutil.copy2(self.path, tmp)
        try:
            os.link(tmp, self.backup_path)
        except FileExistsError:
            raise self.refuse(
                f"{self.backup_path.name} appeared meanwhile: another resume?"
            ) from None
        finally:
            with contextlib.suppress(OSError):
                os.remove(tmp)
        self._backup = self.backup_path
        return self._backup

    def finish(self) -> None:
        """The resumed run completed: remove the backup (if made), but only once the file
        reads back ``completed`` (a failed or interrupted resume keeps it). Never raises."""
        if self._backup is None:
            return
        try:
            completed = read_run(self.path).status == "completed"
        except Exception:
            completed = False
        if completed:
            with contextlib.suppress(OSError):
                os.remove(self._backup)
            self._backup = None

    # ------------------------------------------------------------------ copying

    def set_cutoff(self, cutoff_s: float, gap_s: float = 1.0) -> float:
        """Keep what the earlier session recorded up to ``cutoff_s`` (its time axis); the
        shift of its times, ``-cutoff_s - gap_s``, so that it ends ``gap_s`` before now.
        """
        self.cutoff_s = float(cutoff_s)
        self.shift_s = -self.cutoff_s - float(gap_s)
        return self.shift_s

    def _cutoff(self) -> float:
        if self.cutoff_s is None:
            raise RuntimeError("Resume.set_cutoff() must be called before copying")
        return self.cutoff_s

    def rows(
        self, group: str, fields: Sequence[Field], keep: ArrayLike | None = None
    ) -> list[dict[str, Any]]:
        """The rows ``keep`` (a boolean mask or indices; all if None) of the file's ``group``
        as dicts of Python values, one key per field (unshifted; missing columns filled).
        """
        table = self.file.data.get(group, {})
        size = self.n_rows(group)
        idx = self._indices(size, keep)
        cols = {f.name: _fill(table, f, size) for f in fields}
        return [{f.name: _plain(f, cols[f.name][k]) for f in fields} for k in idx]

    @staticmethod
    def _indices(size: int, keep: ArrayLike | None) -> np.ndarray:
        if keep is None:
            return np.arange(size)
        arr = np.asarray(keep)
        return np.flatnonzero(arr) if arr.dtype == bool else arr.astype(int)

    def copy_rows(
        self, stream: DataStream, keep: ArrayLike | None = None, *, source: str | None = None
    ) -> int:
        """Append the rows ``keep`` (mask or indices; all if None) of the file's NXdata
        ``source`` (default: the stream's name) to ``stream``, ``time`` shifted by
        :attr:`shift_s`, missing columns filled (NaN, 0, ""). Returns the rows copied.
        """
        table = self.file.data.get(source or stream.name, {})
        if not table:
            return 0
        size = self.n_rows(source or stream.name)
        idx = self._indices(size, keep)
        if not idx.size:
            return 0
        cols = {f.name: _fill(table, f, size)[idx] for f in stream.fields}
        if "time" in cols:
            cols["time"] = cols["time"].astype(float) + self.shift_s
        stream.append(**cols)
        dropped = np.setdiff1d(np.arange(size), idx)
        if dropped.size:
            self._keep_partial(stream, source or stream.name, table, size, dropped)
        return int(idx.size)

    def _keep_partial(
        self,
        stream: DataStream,
        source: str,
        table: Mapping[str, np.ndarray],
        size: int,
        dropped: np.ndarray,
    ) -> None:
        """The earlier session's rows that are redone (the interrupted step's samples), kept
        beside the data in ``/entry/resumed_partial/<source>`` and flagged partial: same
        columns, times as that session recorded them (attribute ``shift_s`` places them on
        this file's axis)."""
        run = stream._run
        with run._atomic():
            entry = run._require_running("keep the interrupted rows")
            top = entry.require_group("resumed_partial")
            top.attrs["NX_class"] = "NXcollection"
            name = source
            k = 1
            while name in top:
                k += 1
                name = f"{source}_{k}"
            grp = top.create_group(name)
            grp.attrs["NX_class"] = "NXcollection"
            grp.attrs["partial"] = np.bool_(True)
            grp.attrs["source_rows"] = dropped.astype(np.int64)
            grp.attrs["shift_s"] = float(self.shift_s)
            grp.attrs["description"] = (
                f"rows of /entry/{source} recorded after the last completed one (cutoff "
                f"{self.cutoff_s} s) by the interrupted session; redone after the resume"
            )
            for f in stream.fields:
                values = _fill(table, f, size)[dropped]
                if f.dtype == "str":
                    values = np.array([_plain(f, v) for v in values], dtype=object)
                ds = grp.create_dataset(f.name, data=values, dtype=f.h5_dtype())
                ds.attrs["units"] = f.units
        run.flush(force=True)

    def copy_logs(self, run: Run) -> int:
        """Append every log value recorded up to the cutoff to ``run``'s logs, shifted.

        Returns the number of logs copied.
        """
        cutoff = self._cutoff()
        n = 0
        for name, log in self.file.logs.items():
            t = np.asarray(log["time"], dtype=float)
            sel = t <= cutoff
            if sel.any():
                values = np.asarray(log["value"], dtype=float)[sel]
                run.log(name, values, units=log["units"], time_s=t[sel] + self.shift_s)
                n += 1
        return n

    def copy_tables(self, run: Run) -> int:
        """Append the rows of every row table of the earlier file (:meth:`Run.write_table`,
        e.g. what a run subscriber recorded beside the data) to the same table of ``run``.

        A table with a ``time_s`` column keeps its rows up to the cutoff, shifted like the
        data; one without keeps every row. Returns the rows copied.
        """
        cutoff = self._cutoff()
        tables, units = self.tables
        n = 0
        for name, cols in tables.items():
            size = min((len(v) for v in cols.values()), default=0)
            keep = np.ones(size, dtype=bool)
            if "time_s" in cols:
                keep = np.asarray(cols["time_s"], dtype=float)[:size] <= cutoff
            for k in np.flatnonzero(keep):
                row = {c: _scalar(v[k]) for c, v in cols.items()}
                if "time_s" in row:
                    row["time_s"] = float(row["time_s"]) + self.shift_s
                run.write_table(name, row, units=units[name])
                n += 1
        return n

    def copy_suspensions(self, run: Run) -> int:
        """Write the earlier suspensions that started by the cutoff into ``run``'s record.

        Their times are shifted; one still open when that session ended is kept open
        (``outcome`` ``interrupted``). Returns how many.
        """
        cutoff = self._cutoff()
        keep = [x for x in self.suspensions if x.start_s <= cutoff]
        if not keep:
            return 0

        def write() -> None:
            record = run._open_suspensions()
            for x in keep:
                closed = math.isfinite(x.end_s)
                row = Suspension(
                    x.name,
                    x.start_s + self.shift_s,
                    x.value,
                    x.message,
                    end_s=x.end_s + self.shift_s if closed else math.nan,
                    outcome=x.outcome if closed else "interrupted",
                )
                k = record.start(row)
                if closed:
                    record.end(k, row)

        run._write_locked(write)
        return len(keep)
