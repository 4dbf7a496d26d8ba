"""Zurich Instruments' published HF2 examples on the default simulated bench, unchanged but
for the connection — run only where a copy of ``zhinst/labone-api-examples`` is on disk
(``LABGYRO_ZI_EXAMPLES`` = its root; CI has no network and skips). The outcomes of a full run
are the table of ``docs/hf2-compatibility.md``."""

from __future__ import annotations

import importlib.util
import inspect
import os
from pathlib import Path
from typing import Any

import pytest

from sim_backend import SimBench
from sim_backend.zi._vendor import hf2_connection_for_scripts

ROOT = os.environ.get("LABGYRO_ZI_EXAMPLES", "")
#: Examples that run to their end on the default bench (docs/hf2-compatibility.md).
RUN_TO_END = [
    "common/python/example_connect_config.py",
    "common/python/example_poll.py",
    "common/python/example_sweeper.py",
    "common/python/example_data_acquisition_continuous.py",
    "common/python/example_data_acquisition_grid.py",
    "common/python/example_save_device_settings_simple.py",
    "common/python/example_save_device_settings_expert.py",
    "hf2/python/example_pid_advisor_pll.py",
    "hf2/python/example_scope.py",
]


def _run(path: Path) -> Any:
    import matplotlib

    matplotlib.use("Agg")
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    params = inspect.signature(mod.run_example).parameters
    kw: dict[str, Any] = {k: v for k, v in (("hf2", True), ("plot", False)) if k in params}
    if "server_port" in params:
        kw["server_port"] = 8005
    bench = SimBench()
    with hf2_connection_for_scripts(bench.hf2, speed=10.0):
        return mod.run_example("dev1234", **kw)


@pytest.mark.skipif(not ROOT, reason="no local copy of zhinst/labone-api-examples")
@pytest.mark.parametrize("example", RUN_TO_END)
def test_vendor_example_runs_to_its_end(example: str, tmp_path: Path) -> None:
    path = Path(ROOT) / example
    if not path.is_file():
        pytest.skip(f"{example} is not in the local copy")
    cwd = os.getcwd()
    os.chdir(tmp_path)  # the examples save settings and data into the working directory
    try:
        _run(path)
    finally:
        os.chdir(cwd)
