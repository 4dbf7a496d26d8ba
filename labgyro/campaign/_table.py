"""The campaign table: one row per die, written to Parquet with pandas and pyarrow.

Columns: ``die_id``, ``index``, ``design``, ``status``, ``reason``, ``bench_seed``, the drawn
parameters as ``param.<name>`` (``param.beam_width_m``, ``param.d_gap_m``,
``param.f_drive_hz`` ...), and every numeric result of every step as ``<step>.<key>``
(``three-omega.drive.f0_hz``, ``three-omega.drive.f0_err_hz`` ...: the uncertainty is the
step's own ``_err`` column beside its value), plus ``<step>.status``. Wall-clock times are
not in the table (they are in each ``die.json``): the same campaign gives the same table
whatever the cluster.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["flatten_record", "read_table", "records_frame", "write_table"]


def _flatten(prefix: str, obj: Any, out: dict[str, Any]) -> None:
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(obj, bool):
        out[prefix] = float(obj)
    elif isinstance(obj, int | float) or obj is None:
        out[prefix] = None if obj is None else float(obj)
    # lists (curves) stay in the run files and die.json: the table holds scalars


def flatten_record(rec: Mapping[str, Any]) -> dict[str, Any]:
    """One die's record as one table row."""
    row: dict[str, Any] = {
        "die_id": rec["id"],
        "index": int(rec["index"]),
        "design": rec["design"],
        "status": rec["status"],
        "reason": rec.get("reason", ""),
        "bench_seed": int(rec["bench_seed"]),
    }
    _flatten("param", rec.get("parameters", {}), row)
    for st in rec.get("steps", []):
        row[f"{st['step']}.status"] = st["status"]
        row[f"{st['step']}.file"] = st.get("file", "")
        row[f"{st['step']}.lab_time_s"] = st.get("lab_time_s")
        _flatten(st["step"], st.get("results", {}), row)
    return row


def records_frame(records: Sequence[Mapping[str, Any]]) -> Any:
    """The table as a :class:`pandas.DataFrame`, sorted by die index."""
    import pandas as pd

    df = pd.DataFrame([flatten_record(r) for r in records])
    if len(df):
        df = df.sort_values("index", kind="stable").reset_index(drop=True)
    return df


def write_table(records: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Write the table to ``path`` (Parquet, atomically: a reader never sees half a file)."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}")
    records_frame(records).to_parquet(tmp, engine="pyarrow", index=False)
    os.replace(tmp, p)
    return p


def read_table(path: str | Path) -> Any:
    """The campaign table (a DataFrame)."""
    import pandas as pd

    return pd.read_parquet(path, engine="pyarrow")
