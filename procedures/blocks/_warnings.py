"""Warnings of a run: stored with its results, given back as a list.

A procedure that found figures outside their validity (``labgyro.analysis`` validity checks,
a lost lock, an edge of the record) writes the sentences with :func:`write_warnings`: the run
file's ``/entry/results/warnings`` is one string dataset, one warning per line (``""`` when
there are none), and ``/entry/results/warning_count`` their number. :func:`warnings_list`
turns the plain result back into the JSON list (``warnings``) every procedure reports.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from labgyro.run import Result, Run

__all__ = [
    "WARNINGS_KEY",
    "annotate_warnings",
    "generic_warnings",
    "warning_results",
    "warnings_list",
    "write_warnings",
]

#: The result (``/entry/results/<key>``) that holds the warnings.
WARNINGS_KEY = "warnings"


def warning_results(warnings: Sequence[str]) -> dict[str, Result]:
    """The results that store ``warnings`` (one per line; a newline inside one is a space)."""
    lines = [" ".join(str(w).split()) for w in warnings]
    return {
        WARNINGS_KEY: Result("\n".join(lines), None),
        "warning_count": Result(len(lines), None),
    }


def write_warnings(run: Run, warnings: Sequence[str]) -> list[str]:
    """Write ``warnings`` to the run's results; the list as JSON reports it."""
    run.write_results(warning_results(warnings))
    return warnings_list({WARNINGS_KEY: "\n".join(" ".join(str(w).split()) for w in warnings)})


def warnings_list(results: Mapping[str, Any]) -> list[str]:
    """The warnings of plain results (a stored string, a list, or none) as a list."""
    value = results.get(WARNINGS_KEY)
    if value is None:
        return []
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str):
        return [w for w in value.split("\n") if w]
    return [str(w) for w in value]


def generic_warnings(results: Mapping[str, Any]) -> list[str]:
    """Warnings any procedure's plain results call for, by their conventional keys: a lost
    lock (``locked`` false, ``unlocked_s`` > 0), a figure at the edge of its range
    (``*_at_edge`` true), a model that does not fit (``*lack_of_fit`` true)."""
    out: list[str] = []
    unlocked = results.get("unlocked_s")
    if results.get("locked") is False or (isinstance(unlocked, int | float) and unlocked > 0):
        extra = f" for {unlocked:.3g} s" if isinstance(unlocked, int | float) else ""
        out.append(f"the PLL was unlocked{extra}: the tracked frequencies are not the mode's there")
    for key, value in results.items():
        if key.endswith("_at_edge") and value is True:
            out.append(f"{key.removesuffix('_at_edge')}: at the edge of its range, an upper bound")
        if key.endswith("lack_of_fit") and value is True:
            out.append(f"{key}: the model does not fit the data within their errors")
    return out


def annotate_warnings(path: str | Path, warnings: Sequence[str]) -> None:
    """Store ``warnings`` in a finished run file that has none (``/entry/results/warnings``,
    the layout of :func:`write_warnings`), for procedures that do not write their own."""
    import h5py

    with h5py.File(path, "r+") as f:
        results = f.require_group("entry/results")
        if WARNINGS_KEY in results:
            return
        for name, res in warning_results(warnings).items():
            value = res.value
            if isinstance(value, str):
                results.create_dataset(name, data=value, dtype=h5py.string_dtype())
            else:
                results.create_dataset(name, data=value)
