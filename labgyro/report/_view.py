"""What the report needs of a run file: :class:`~labgyro.run.RunFile` plus labels and titles.

:func:`~labgyro.run.read_run` gives the data, units, signals and axes; the report also wants
the ``long_name`` of every field (axis labels) and the ``title`` of every NXdata group, which
:class:`RunView` reads from the file as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import numpy.typing as npt

from labgyro.report._format import display_units
from labgyro.run import RunFile, open_run_file, read_run, read_value

__all__ = ["DISPLAY_MAX_ROWS", "FloatArray", "RunView"]

FloatArray = npt.NDArray[np.float64]

#: Rows of an NXdata group the report reads at most (about): a longer group (a 3 h zero-rate
#: record, 19.4 M rows) is read as evenly spaced windows of consecutive rows
#: (:func:`labgyro.run.window_slices`), and every plot of it says so.
DISPLAY_MAX_ROWS = 1 << 18

#: Message shown for a run whose file still says ``running``.
INTERRUPTED_MESSAGE = (
    "The run never closed its file (its status is still 'running'): the process was killed, "
    "lost power or is still running. The file holds the data flushed before it stopped."
)


def _attr_text(obj: h5py.HLObject, name: str) -> str:
    value = obj.attrs.get(name, "")
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(-1)[0]
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return str(value)


@dataclass
class RunView:
    """A run file as the report sees it.

    Attributes
    ----------
    run : RunFile
        Everything :func:`~labgyro.run.read_run` found.
    long_names : dict
        NXdata name -> field name -> ``long_name`` attribute.
    titles : dict
        NXdata name -> its ``title`` dataset.
    log_long_names : dict
        NXlog name -> ``long_name`` of its values.
    """

    run: RunFile
    long_names: dict[str, dict[str, str]] = field(default_factory=dict)
    titles: dict[str, str] = field(default_factory=dict)
    log_long_names: dict[str, str] = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | Path, *, max_rows: int | None = DISPLAY_MAX_ROWS) -> RunView:
        """Read the run file at ``path``: every group of at most ``max_rows`` rows whole, a
        longer one in windows (:attr:`labgyro.run.RunFile.windowed`; None: every row).

        Raises
        ------
        FileNotFoundError
            No file at ``path``.
        ValueError
            Not a labgyro run file (no ``/entry`` group).
        OSError
            Not an HDF5 file.
        """
        run = read_run(path, max_rows=max_rows)
        view = cls(run=run)
        with open_run_file(run.path) as f:
            entry = f["entry"]
            for name in run.data:
                grp = entry[name]
                view.long_names[name] = {
                    k: _attr_text(ds, "long_name")
                    for k, ds in grp.items()
                    if isinstance(ds, h5py.Dataset) and "long_name" in ds.attrs
                }
                title = grp.get("title")
                if isinstance(title, h5py.Dataset) and title.ndim == 0:
                    text = read_value(title)
                    if isinstance(text, str) and text:
                        view.titles[name] = text
            logs = entry.get("logs")
            if isinstance(logs, h5py.Group):
                for name in run.logs:
                    value = logs[name].get("value")
                    if isinstance(value, h5py.Dataset) and "long_name" in value.attrs:
                        view.log_long_names[name] = _attr_text(value, "long_name")
        return view

    # ------------------------------------------------------------------ run level

    @property
    def status(self) -> str:
        """``completed``, ``failed``, ``aborted``, or ``interrupted`` for a never-closed run."""
        return "interrupted" if self.run.interrupted else self.run.status

    @property
    def message(self) -> str:
        """Why the run ended as it did (abort reason, or what "interrupted" means)."""
        if self.run.interrupted:
            return INTERRUPTED_MESSAGE
        if self.run.abort_reason:
            return self.run.abort_reason
        if self.run.status == "completed":
            return "The run completed."
        return ""

    @property
    def device(self) -> str:
        """Name of the device under test (``""`` if the sample has none)."""
        name = self.run.sample.get("name", self.run.sample.get("id", ""))
        return "" if name is None else str(name)

    # ------------------------------------------------------------------ data

    def has(self, group: str, *fields: str) -> bool:
        """Whether NXdata ``group`` exists and has every one of ``fields``."""
        cols = self.run.data.get(group)
        return cols is not None and all(f in cols for f in fields)

    def numeric(self, group: str, name: str) -> FloatArray | None:
        """Field ``name`` of NXdata ``group`` as float64, or None if missing or not numeric."""
        cols = self.run.data.get(group)
        if cols is None or name not in cols:
            return None
        arr = np.asarray(cols[name])
        if arr.dtype.kind not in "biuf":
            return None
        return np.asarray(arr, dtype=np.float64)

    def rows(self, group: str) -> int:
        """Rows of NXdata ``group`` in the file (more than were read when it was windowed)."""
        got = self.run.windowed.get(group)
        if got is not None:
            return int(got["rows"])
        return max((len(v) for v in self.run.data.get(group, {}).values()), default=0)

    def read_note(self, group: str) -> str:
        """How a windowed group was read, for a caption (``""``: every row was read)."""
        got = self.run.windowed.get(group)
        if got is None:
            return ""
        share = 100.0 * got["read"] / max(got["rows"], 1)
        return (
            f"decimated for display: {got['read']} of its {got['rows']} samples read "
            f"({share:.3g} %), {got['windows']} windows of {got['window_rows']} consecutive "
            "samples spread evenly over the record (the analysis used every sample)"
        )

    def units(self, group: str, name: str) -> str:
        """Units of field ``name`` of NXdata ``group`` (``""`` if none)."""
        return self.run.units.get(group, {}).get(name, "")

    def label(self, group: str, name: str, units: str | None = None) -> str:
        """Axis label ``long_name (units)`` of a field; ``units`` overrides the file's."""
        text = self.long_names.get(group, {}).get(name) or name
        u = display_units(self.units(group, name) if units is None else units)
        return f"{text} ({u})" if u else text

    def title(self, group: str) -> str:
        """Title of NXdata ``group``, or its name."""
        return self.titles.get(group, group)

    # ------------------------------------------------------------------ results

    def result(self, name: str) -> float | None:
        """Numeric value of result ``name`` (None if absent, textual or not finite)."""
        res = self.run.results.get(name)
        if res is None or isinstance(res.value, str):
            return None
        try:
            value = float(res.value)
        except (TypeError, ValueError):
            return None
        return value if math.isfinite(value) else None

    def result_error(self, name: str) -> float | None:
        """One-sigma error of result ``name`` (None if not stored)."""
        res = self.run.results.get(name)
        if res is None or res.error is None or not math.isfinite(res.error):
            return None
        return float(res.error)
