"""Resuming an unfinished run in its own file: :class:`Resume`.

A resumable protocol (thermal plateaus, rate-table steps, a zero-rate recording) that was
killed, failed or stopped goes on from its first missing row *in the same file*, appending:
the new :class:`~labgyro.run.Run` opens the file with ``append=True``
(:mod:`labgyro.run._append`), so what the earlier sessions recorded (rows, time axes,
``start_time``, logs, suspensions, tables) stays bit-identical; the new session's samples
follow on the same time axis, 1 s after the latest one. The rows of the step that was
interrupted stay where they are, flagged partial (:meth:`~labgyro.run.DataStream.flag_partial`),
and the step is redone after them. A copy of the file is kept as ``FILE.h5.orig`` until the
resumed run completes (a resume killed in the middle of an HDF5 flush could leave the file
unreadable; the copy is the state before that resume).

Every refusal is a :class:`~labgyro.core.StationConfigError` naming the file and
``--resume``, raised before anything is written::

    previous = Resume.open(path, "thermal")                    # missing, unreadable, other kind
    previous.check_setting("devices", list(cfg.devices))       # "devices differ: ..."
    n_done = previous.set_done(count_done(previous.file), len(cfg.temps_c), "plateau")
    ...                                                        # more checks, no instrument yet
    previous.backup()                                          # FILE.h5.orig
    with Run(path, ..., append=True) as run:
        stream = run.create_data("plateaus", ...)              # the existing group, reopened
        stream.flag_partial(stream.read("plateau") < n_done, "interrupted plateau")
        rows = previous.rows("plateaus", fields, done_mask)    # the completed rows, as read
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

import numpy as np
from numpy.typing import ArrayLike

from labgyro.core import StationConfigError
from labgyro.run._guard import RunFileBusyError, check_file_free
from labgyro.run._nexus import RunFile, read_run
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


def _plain(f: Field, value: Any) -> Any:
    """One cell as a Python value: ``str`` for text, ``float`` for floats, else ``int``."""
    if f.dtype == "str":
        return str(value)
    return float(value) if f.h5_dtype().kind in "fc" else int(value)


class Resume:
    """An earlier, unfinished run file that a new run of the same protocol continues.

    Made by :meth:`open`. Attributes: ``path``, ``file`` (the :class:`~labgyro.run.RunFile`
    read before anything is appended: its ``data`` without the rows flagged partial),
    ``suspensions`` (its suspension record), ``n_done`` (completed rows, :meth:`set_done`).
    """

    def __init__(self, path: Path, file: RunFile, suspensions: Sequence[Suspension]) -> None:
        self.path = Path(path)
        self.file = file
        self.suspensions: list[Suspension] = list(suspensions)
        self.n_done = 0
        self._backup: Path | None = None

    # ------------------------------------------------------------------ opening, checks

    @classmethod
    def open(
        cls, path: str | os.PathLike[str], procedure: str, *, unfinished: bool = False
    ) -> Resume:
        """Read the run file ``path`` of ``procedure`` (and its suspensions) for a resume.

        Parameters
        ----------
        path : path-like
            The run file, appended to by the resumed run.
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
        try:
            check_file_free(path)
        except RunFileBusyError as exc:
            raise StationConfigError(str(path), RESUME_KEY, str(exc)) from None
        try:
            rf = read_run(path)
            self = cls(path, rf, ())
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
            self.suspensions = read_suspensions(path)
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
        backup is there: an existing backup (of an earlier resume that did not complete: the
        file before that resume, which appended to it since) is never replaced, and goes
        like a new one when this resume completes.
        """
        tmp = self.path.with_name(f".{self.path.name}.orig-{os.getpid()}")
        if not self.backup_path.exists():
            shutil.copy2(self.path, tmp)
            try:
                os.link(tmp, self.backup_path)
            except FileExistsError:
                pass  # another resume made it meanwhile: kept (the writer lock decides)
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

    # ------------------------------------------------------------------ rows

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
