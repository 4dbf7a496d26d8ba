"""Validation of station data, and every problem told as one plain line.

pydantic's errors are turned into reasons a bench user can act on (``unknown key (did you
mean 'port'?); allowed keys: ...``, ``expected an integer, got '1' (string)``), located
by dotted key and, for a YAML file, by line; all problems of a document end up in one
:class:`~labgyro.core.StationConfigError`, one per line, whose ``key`` is the first
problem's key.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, NoReturn

from pydantic import BaseModel, ValidationError

from labgyro.core import StationConfigError
from labgyro.station._config._problems import (
    CROSS_CHECK_ERROR,
    ROOT_KEY,
    Loc,
    Problem,
    format_loc,
    key_path,
)
from labgyro.station._config._schema import StationConfig, cross_check, model_in

__all__ = ["describe", "parse", "parse_station_config", "raise_problems"]

_TYPE_NAMES = {
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "float_type": "a number",
    "float_parsing": "a number",
    "string_type": "a string",
    "bool_type": "true or false",
    "tuple_type": "a list",
    "list_type": "a list",
    "dict_type": "a mapping of keys",
    "model_type": "a mapping of keys",
    "model_attributes_type": "a mapping of keys",
}

_YAML_TYPE_NAMES: dict[type, str] = {
    bool: "boolean",
    int: "integer",
    float: "number",
    str: "string",
    list: "list",
    tuple: "list",
    dict: "mapping",
    type(None): "null",
}

_LIMITS = {
    "greater_than": "greater than",
    "greater_than_equal": "at least",
    "less_than": "less than",
    "less_than_equal": "at most",
}


def describe(value: object) -> str:
    """A value as the user wrote it, with its YAML type: ``'1' (string)``, ``null``.

    Parameters
    ----------
    value : object
        A value from the document.

    Returns
    -------
    str
        Its repr (cut at 60 characters) and YAML type name.
    """
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    kind = _YAML_TYPE_NAMES.get(type(value), type(value).__name__)
    if value is None:
        return "null"
    return f"{text} ({kind})"


def _model_at(loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The section model found at ``loc`` (list indices skipped), or None."""
    model: type[BaseModel] | None = StationConfig
    for part in loc:
        if isinstance(part, int):
            continue
        if model is None:
            return None
        field = model.model_fields.get(part)
        model = None if field is None else model_in(field.annotation)
    return model


def _unknown_key_reason(loc: Loc) -> str:
    """Reason for an unknown key: the closest allowed key and the list of allowed keys."""
    model = _model_at(loc[:-1])
    allowed = sorted(model.model_fields) if model else []
    name = str(loc[-1]) if loc else "?"
    hint = difflib.get_close_matches(name, allowed, n=1)
    reason = "unknown key"
    if hint:
        reason += f" (did you mean {hint[0]!r}?)"
    if allowed:
        reason += "; allowed keys: " + ", ".join(allowed)
    return reason


def _reason(error: Mapping[str, Any]) -> str:
    """One pydantic error as a plain reason (without the key)."""
    kind = str(error["type"])
    value = error.get("input")
    ctx = error.get("ctx") or {}
    if kind == "missing":
        return "required key is missing"
    if kind == "extra_forbidden":
        return _unknown_key_reason(tuple(error["loc"]))
    if kind in _TYPE_NAMES:
        return f"expected {_TYPE_NAMES[kind]}, got {describe(value)}"
    if kind == "value_error":
        message = str(ctx.get("error", error["msg"]))
        return message.removeprefix("Value error, ")
    if kind == "too_short":
        minimum = ctx.get("min_length", 1)
        plural = "entry" if minimum == 1 else "entries"
        return f"must have at least {minimum} {plural}"
    if kind == "finite_number":
        return f"must be a finite number, got {describe(value)}"
    if kind in _LIMITS:
        bound = next(iter(ctx.values()), "?")
        return f"must be {_LIMITS[kind]} {bound}, got {value!r}"
    if kind == "literal_error":
        return f"must be {ctx.get('expected', '?')}, got {describe(value)}"
    message = str(error["msg"]).replace("Input should be", "must be")
    return f"{message}, got {describe(value)}"


def _line_of(loc: Loc, lines: Mapping[Loc, int]) -> int | None:
    """YAML line of ``loc`` or of its closest located parent."""
    for end in range(len(loc), 0, -1):
        if loc[:end] in lines:
            return lines[loc[:end]]
    return None


def _problems_from(exc: ValidationError, lines: Mapping[Loc, int]) -> list[Problem]:
    """The field errors of a validation, located (cross-check duplicates dropped)."""
    problems = []
    for error in exc.errors():
        if error["type"] == CROSS_CHECK_ERROR:
            continue  # reported by cross_check with precise keys
        loc: Loc = tuple(error["loc"])
        problems.append(Problem(format_loc(loc), _reason(error), _line_of(loc, lines)))
    return problems


def _located(problems: Iterator[Problem], lines: Mapping[Loc, int]) -> list[Problem]:
    """Attach YAML line numbers to problems found on raw data."""
    return [Problem(p.key, p.reason, _line_of(key_path(p.key), lines)) for p in problems]


def _non_string_keys(
    data: object, loc: Loc = (), ancestors: frozenset[int] = frozenset()
) -> Iterator[Problem]:
    """Keys that are not strings (YAML ``yes:``, ``1:``, ``null:``), anywhere in ``data``."""
    if id(data) in ancestors:
        return  # recursive data: pydantic reports it
    ancestors = ancestors | {id(data)}
    if isinstance(data, Mapping):
        for key, value in data.items():
            if isinstance(key, str):
                yield from _non_string_keys(value, (*loc, key), ancestors)
            else:
                hint = ""
                if isinstance(key, bool) or key is None:
                    hint = " (YAML reads yes/no/on/off/true/false/null as values; quote the key)"
                yield Problem(
                    format_loc(loc),
                    f"keys must be strings, got key {describe(key)}{hint}",
                )
    elif isinstance(data, list | tuple):
        for index, value in enumerate(data):
            yield from _non_string_keys(value, (*loc, index), ancestors)


def raise_problems(source: str, problems: Sequence[Problem]) -> NoReturn:
    """Raise one :class:`StationConfigError` that lists every problem, one per line.

    Parameters
    ----------
    source : str
        The file (or source name) the problems are in.
    problems : sequence of Problem
        At least one problem; the first gives the error's ``key``.

    Raises
    ------
    StationConfigError
        Always.
    """

    def text(problem: Problem) -> str:
        return f"{problem.reason} (line {problem.line})" if problem.line else problem.reason

    first, rest = problems[0], problems[1:]
    reason = text(first) + "".join(f"\n{source}: {p.key}: {text(p)}" for p in rest)
    raise StationConfigError(source, first.key, reason)


def parse(data: object, source: str, lines: Mapping[Loc, int]) -> StationConfig:
    """Validate a loaded document, reporting every problem at once.

    Parameters
    ----------
    data : object
        The station document.
    source : str
        Name used as the file in error messages.
    lines : mapping
        YAML line of each location, when the document comes from a file (else empty).

    Returns
    -------
    StationConfig
        The validated configuration.

    Raises
    ------
    StationConfigError
        If anything is invalid.
    """
    if not isinstance(data, Mapping):
        reason = f"the top level must be a mapping of keys, got {describe(data)}"
        raise_problems(source, [Problem(ROOT_KEY, reason)])
    problems = _located(_non_string_keys(data), lines)
    if problems:
        raise_problems(source, problems)
    try:
        return StationConfig.model_validate(data)
    except ValidationError as exc:
        problems = _problems_from(exc, lines)
        fallback = Problem(ROOT_KEY, str(exc))
    tabor_valid = not any(p.key.startswith("instruments.tabor") for p in problems)
    problems += _located(cross_check(data, tabor_valid=tabor_valid), lines)
    raise_problems(source, problems or [fallback])


def parse_station_config(data: object, source: str = "<station>") -> StationConfig:
    """Validate already-loaded station data (e.g. a dict from YAML or JSON).

    Parameters
    ----------
    data : object
        The station document; must be a mapping.
    source : str, optional
        Name used as the file in error messages.

    Returns
    -------
    StationConfig
        The validated, frozen configuration.

    Raises
    ------
    StationConfigError
        If anything is invalid; the message lists every problem, one per line, each as
        ``source: dotted.key: reason``.
    """
    return parse(data, source, {})
