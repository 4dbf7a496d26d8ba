"""Strict JSON for what labgyro prints and writes beside its HDF5 files."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

__all__ = ["dumps_strict", "finite"]


def finite(o: Any) -> Any:
    """NaN and infinities become None (null): strict JSON has no spelling for them."""
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [finite(v) for v in o]
    return o


def _default(o: Any) -> Any:
    if hasattr(o, "tolist"):  # numpy arrays and scalars
        return finite(o.tolist())
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot serialise {type(o).__name__}")


def dumps_strict(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` with NaN -> null, numpy scalars and paths converted, ``allow_nan=False``."""
    return json.dumps(finite(obj), default=_default, allow_nan=False, **kwargs)
