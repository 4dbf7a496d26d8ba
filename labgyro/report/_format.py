"""Text of numbers with uncertainties and units, shared by the plots and the HTML page."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["display_units", "format_plain", "format_quantity"]

#: Units that take an SI prefix when the value is very small or very large.
_PREFIXABLE = frozenset({"F", "V", "A", "s", "Hz", "m", "W", "N", "Ohm", "Ω"})
_PREFIXES = {-18: "a", -15: "f", -12: "p", -9: "n", -6: "µ", -3: "m", 0: "", 3: "k", 6: "M"}


def _prefix(value: float, units: str) -> tuple[float, str]:
    """Scale and prefixed units for ``value``: SI prefixes outside [1e-3, 1e6)."""
    if units not in _PREFIXABLE or value == 0 or not math.isfinite(value):
        return 1.0, units
    mag = abs(value)
    if 1e-3 <= mag < 1e6:
        return 1.0, units
    exp3 = math.floor(math.log10(mag) / 3.0) * 3
    exp3 = min(max(exp3, -18), 6)
    return 10.0**exp3, f"{_PREFIXES[exp3]}{units}"


def _with_units(text: str, units: str) -> str:
    return f"{text} {units}" if units and units != "1" else text


#: Units as a reader writes them (the files store ASCII spellings).
_DISPLAY_UNITS = {
    "deg/s": "°/s",
    "deg/h": "°/h",
    "deg/sqrt(h)": "°/√h",
    "deg/h/sqrt(Hz)": "°/h/√Hz",
    "deg/s^2": "°/s²",
    "Hz/(deg/s)": "Hz/(°/s)",
    "mHz/(deg/s)": "mHz/(°/s)",
    "degC": "°C",
    "ppm/degC": "ppm/°C",
    "Hz/V^2": "Hz/V²",
    "deg": "°",
}


def display_units(units: str | None) -> str:
    """The units as printed: ``deg/h`` -> ``°/h``, ``Hz/V^2`` -> ``Hz/V²``; ``1`` -> ``""``."""
    if not units or units == "1":
        return ""
    return _DISPLAY_UNITS.get(units, units)


def _error_digits(e: float) -> tuple[float, int]:
    """The error rounded by the Particle Data Group rule and its number of decimals.

    The three leading digits of the error decide: 100-354 keep two significant digits,
    355-949 one, 950-999 round up to 1000 and keep two (``0.0055`` -> ``0.005``,
    ``0.0035`` -> ``0.0035``, ``0.0098`` -> ``0.010``).
    """
    exp = math.floor(math.log10(e))
    lead3 = round(e / 10.0 ** (exp - 2))
    if lead3 >= 1000:
        exp, lead3 = exp + 1, 100
    if lead3 < 355:
        sig = 2
    elif lead3 < 950:
        sig = 1
    else:
        exp, sig = exp + 1, 2
    decimals = sig - 1 - exp
    return round(e, decimals) if decimals > 0 else round(
        e / 10.0**-decimals
    ) * 10.0**-decimals, decimals


def _pm(v: float, e: float) -> str:
    """``v ± e``: ``e`` rounded by the PDG rule (one or two significant digits), ``v`` to the
    same decimal place."""
    e, decimals = _error_digits(e)
    lead = math.floor(math.log10(abs(v))) + 1 if v != 0 else 1
    if lead + decimals > 12:  # an error far below the value's last digits
        return f"{v:.10g} ± {e:.2g}"
    if decimals > 0:
        return f"{v:.{decimals}f} ± {e:.{decimals}f}"
    step = 10.0 ** (-decimals)
    return f"{round(v / step) * step:.0f} ± {round(e / step) * step:.0f}"


def format_quantity(value: Any, units: str | None = None, error: float | None = None) -> str:
    """``value ± error units`` with the error to one or two significant digits (PDG rule).

    The value is rounded to the error's last digit; without an error it gets 6 significant
    digits (10 from 1000 up, so frequencies keep their decimals). Values in F, V, A, s, Hz,
    m, ... below 1e-3 or from 1e6 up take an SI prefix (``3.500034 ± 0.000020 pF``). Units
    ``"1"`` (dimensionless) are not written. Booleans (``yes``/``no``), integers and strings
    are written as they are.
    """
    u = display_units(units)
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, str):
        return _with_units(value, u)
    if isinstance(value, int) and error is None:
        return _with_units(str(value), u)
    try:
        v = float(value)
    except (TypeError, ValueError):
        return _with_units(str(value), u)
    if not math.isfinite(v):
        return _with_units(str(v), u)
    scale, u = _prefix(v, u)
    v /= scale
    if error is not None and math.isfinite(error) and error > 0:
        e = float(error) / scale
        if v != 0 and not 1e-3 <= abs(v) < 1e9:  # a shared power of ten
            exp = math.floor(math.log10(abs(v)))
            return _with_units(f"({_pm(v / 10.0**exp, e / 10.0**exp)})e{exp}", u)
        return _with_units(_pm(v, e), u)
    return _with_units(f"{v:.10g}" if abs(v) >= 1e3 else f"{v:.6g}", u)


def format_plain(value: Any) -> str:
    """Text of a setting or snapshot value (floats to 10 significant digits)."""
    if value is None:
        return "None"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.10g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(format_plain(v) for v in value) + "]"
    return str(value)
