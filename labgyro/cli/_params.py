"""Command-line options generated from a config dataclass's field metadata.

Each field declared with :func:`procedures.param` becomes one option; its default, type,
choices and help come from the declaration (the default is written nowhere else).
:func:`add_config_args` adds the options, :func:`config_kwargs` turns the parsed options
back into the config's keyword arguments (an option not given leaves the field's default).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Collection
from typing import Any

from labgyro.cli._common import parse_numbers
from labgyro.core import StationConfigError
from procedures import ConfigParam, config_params

__all__ = ["add_config_args", "config_kwargs", "option_default"]


def option_default(cp: ConfigParam) -> Any:
    """The argparse default of a field's option (None: not given, the field's default)."""
    p = cp.param
    if cp.kind is bool:
        return False
    if cp.required or cp.default is None or p.append or (cp.multiple and cp.kind is float):
        return None
    if cp.multiple:
        return list(cp.default)
    return cp.default / p.scale if p.scale != 1.0 else cp.default


def _show(value: Any) -> str:
    if isinstance(value, tuple | list):
        return " ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _help(cp: ConfigParam) -> str:
    p = cp.param
    text = p.help.replace("%", "%%")
    if p.units and p.units not in ("1",):
        text += f" [{p.units}]".replace("%", "%%")
    elif cp.kind in (int, float):  # a number says what it counts or that it has no units
        text += " [integer]" if cp.kind is int else " [dimensionless]"
    if cp.kind is bool or cp.required or cp.default is None:
        return text
    shown = cp.default
    if p.scale != 1.0 and not cp.multiple:
        shown = cp.default / p.scale
    return f"{text} (default: {_show(shown)})"


def _add(parser: argparse.ArgumentParser, cp: ConfigParam) -> None:
    p = cp.param
    kw: dict[str, Any] = {"dest": p.dest, "help": _help(cp), "default": option_default(cp)}
    if cp.kind is bool:
        kw["action"] = "store_true"
        parser.add_argument(p.flag, **kw)
        return
    if p.metavar is not None:
        kw["metavar"] = p.metavar
    if p.choices is not None:
        kw["choices"] = list(p.choices)
    if cp.kind in (int, float) and not (cp.multiple and cp.kind is float):
        kw["type"] = cp.kind
    if p.append:
        kw["action"] = "append"
    elif cp.multiple:
        kw["nargs"] = "+"
    if cp.required and not p.optional:
        kw["required"] = True
        del kw["default"]
    parser.add_argument(p.flag, **kw)


def add_config_args(
    parser: argparse.ArgumentParser, config_type: type, *, skip: Collection[str] = ()
) -> None:
    """Add one option per field of ``config_type`` that carries a :class:`procedures.Param`
    (except the fields named in ``skip``)."""
    for cp in config_params(config_type):
        if cp.name not in skip:
            _add(parser, cp)


#: What a list of numbers holds, for the "no ... given" refusal.
_WHAT = {"rates_dps": "rate", "temps_c": "temperature", "thermal_temps_c": "temperature"}


def _allowed_values(name: str) -> tuple[float, ...] | None:
    """The fixed set of values a field takes (None: any finite number)."""
    if name == "current_gain_v_per_a":
        from drivers.zurich import CURRENT_GAINS_V_PER_A

        return tuple(float(g) for g in CURRENT_GAINS_V_PER_A)
    return None


def _check_scalar(cp: ConfigParam, v: Any) -> None:
    """Refuse (exit 3, before any file or instrument is touched) a non-finite number or a
    value outside a field's fixed set (the HF2TA's current gains)."""
    flag = cp.param.flag
    if isinstance(v, float) and not math.isfinite(v):
        raise StationConfigError("<command line>", flag, f"not finite: {v!r}")
    allowed = _allowed_values(cp.name)
    if allowed is not None and isinstance(v, int | float) and float(v) not in allowed:
        shown = ", ".join(f"{a:g}" for a in allowed)
        raise StationConfigError("<command line>", flag, f"must be one of {shown}, got {v!r}")


def _value(cp: ConfigParam, v: Any) -> Any:
    p = cp.param
    if cp.multiple and cp.kind is float:
        return parse_numbers(v, p.flag, _WHAT.get(cp.name, "value"))
    if cp.multiple:
        return tuple(v)
    if p.zero_means_none and v == 0:
        return None
    _check_scalar(cp, v)
    return v * p.scale if p.scale != 1.0 else v


def config_kwargs(
    args: argparse.Namespace, config_type: type, *, skip: Collection[str] = ()
) -> dict[str, Any]:
    """The keyword arguments of ``config_type`` from the parsed options (fields whose
    option was not given are left out: they keep their defaults)."""
    kw: dict[str, Any] = {}
    for cp in config_params(config_type):
        if cp.name in skip:
            continue
        v = getattr(args, cp.param.dest)
        if cp.kind is bool:
            kw[cp.name] = (not v) if cp.param.negate else bool(v)
        elif v is not None:
            kw[cp.name] = _value(cp, v)
    return kw
