"""The example scripts run on the simulated bench (their --quick variants)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from types import ModuleType

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_custom_rate_list() -> None:
    r = _load("custom_rate_list").main(quick=True)
    assert r["max_rate_dps"] == 1500.0
    assert math.isfinite(float(r["mismatch_hz"]))  # type: ignore[arg-type]


@pytest.mark.slow
def test_two_die_thermal() -> None:
    devices = _load("two_die_thermal").main(quick=True)
    assert set(devices) == {"cantilever-1", "crab-leg-2"}
    assert devices["crab-leg-2"]["tcf_ppm_per_c"] < devices["cantilever-1"]["tcf_ppm_per_c"] < 0


def test_analyze_existing_file() -> None:
    mod = _load("analyze_existing_file")
    out = mod.main(mod.demo_file())
    assert out["procedure"] == "zero-rate" and out["status"] == "completed"
    assert "allan" in out
