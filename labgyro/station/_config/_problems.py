"""One problem found in a station file, and the dotted key paths that name it."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeAlias

__all__ = ["CROSS_CHECK_ERROR", "FILE_KEY", "ROOT_KEY", "Loc", "Problem", "format_loc", "key_path"]

#: Key shown for problems that concern the whole file.
FILE_KEY = "<file>"
#: Key shown for problems that concern the whole document.
ROOT_KEY = "<root>"

#: pydantic error type of the cross-field checks of StationConfig itself;
#: parse_station_config reports those checks itself, with precise keys, and drops the
#: model-level duplicate.
CROSS_CHECK_ERROR = "station_cross_check"

#: A location in the document: keys and list indices, as pydantic reports them.
Loc: TypeAlias = tuple[str | int, ...]


@dataclass(frozen=True)
class Problem:
    """One problem of a station file.

    Attributes
    ----------
    key : str
        Dotted key path (``wiring[0].drive_output``), or :data:`FILE_KEY` / :data:`ROOT_KEY`.
    reason : str
        What is wrong, in plain words.
    line : int or None
        YAML line of the key, when known.
    """

    key: str
    reason: str
    line: int | None = None


def format_loc(loc: Sequence[str | int]) -> str:
    """``("wiring", 0, "drive_output")`` -> ``"wiring[0].drive_output"``.

    Parameters
    ----------
    loc : sequence of str or int
        Keys and list indices from the document root.

    Returns
    -------
    str
        The dotted key path; :data:`ROOT_KEY` for the empty location.
    """
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or ROOT_KEY


def key_path(key: str) -> Loc:
    """Inverse of :func:`format_loc` for the keys built by the cross-field checks.

    Parameters
    ----------
    key : str
        A dotted key path such as ``wiring[1].sense_input``.

    Returns
    -------
    tuple of str or int
        ``("wiring", 1, "sense_input")``.
    """
    parts: list[str | int] = []
    for token in re.findall(r"[^.\[\]]+|\[\d+\]", key):
        parts.append(int(token[1:-1]) if token.startswith("[") else token)
    return tuple(parts)
