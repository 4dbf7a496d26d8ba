"""The ``save/*`` nodes of the simulated LabOne modules (sweeper, data acquisition).

``save/save`` = 1 writes the module's results into ``<save/directory>/<save/filename>_NNN/``
(a new numbered directory at each save, as the real modules do) and the node returns to 0
when the file is written. ``save/fileformat``: 0 MATLAB (``scipy.io.savemat``), 1 CSV, 4 HDF5
(h5py); ZView (2) and SXM (3) are refused with a clear error.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SAVE_ENUMS", "SAVE_NODES", "save_results"]

SAVE_NODES: dict[str, tuple[str, Any, str]] = {
    "/save/directory": ("String", "", "None"),
    "/save/filename": ("String", "", "None"),
    "/save/fileformat": ("Integer", 0, "None"),
    "/save/save": ("Integer", 0, "None"),
    "/save/saveonread": ("Integer", 0, "None"),
    "/save/csvseparator": ("String", ";", "None"),
    "/save/csvlocale": ("String", "C", "None"),
}
SAVE_ENUMS = {"/save/fileformat": {"mat": 0, "csv": 1, "zview": 2, "sxm": 3, "hdf5": 4}}


def _flatten(prefix: str, value: Any, out: dict[str, np.ndarray]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{prefix}/{k}", v, out)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _flatten(f"{prefix}/{i:03d}", v, out)
    else:
        arr = np.asarray(value)
        if arr.dtype.kind in "biufc":
            out[prefix.strip("/")] = arr


def save_results(values: dict[str, Any], results: Mapping[str, Any], stem: str) -> Path:
    """Write ``results`` as the module's ``save/*`` nodes say; returns the directory.

    Parameters
    ----------
    values : dict
        The module's node values (``/save/directory`` ... keys).
    results : mapping
        What ``read(flat=True)`` returns.
    stem : str
        File name stem when ``save/filename`` is empty (the module's name).
    """
    base = Path(str(values["/save/directory"]) or ".")
    name = str(values["/save/filename"]) or stem
    fmt = int(values["/save/fileformat"])
    if fmt in (2, 3):
        raise RuntimeError(f"save/fileformat {fmt} (ZView/SXM) needs an impedance/AFM option")
    taken = [
        int(m.group(1))
        for p in base.glob(f"{name}_*")
        if (m := re.fullmatch(re.escape(name) + r"_(\d{3})", p.name))
    ]
    folder = base / f"{name}_{max(taken, default=-1) + 1:03d}"
    folder.mkdir(parents=True, exist_ok=False)
    arrays: dict[str, np.ndarray] = {}
    for path, res in results.items():
        _flatten(path, res, arrays)
    if fmt == 4:
        import h5py

        with h5py.File(folder / f"{name}.h5", "w") as h5:
            for key, arr in arrays.items():
                h5.create_dataset(key, data=arr)
    elif fmt == 1:
        sep = str(values["/save/csvseparator"]) or ";"
        with (folder / f"{name}.csv").open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, delimiter=sep)
            for key, arr in arrays.items():
                w.writerow([key, *np.ravel(arr).tolist()])
    else:
        from scipy.io import savemat

        savemat(folder / f"{name}.mat", {re.sub(r"\W", "_", k): v for k, v in arrays.items()})
    return folder
