"""Zurich Instruments' published HF2 examples on the default simulated bench, unchanged but
for the connection — run only where a copy of ``zhinst/labone-api-examples`` is on disk
(``LABGYRO_ZI_EXAMPLES`` = its root) and of zhinst-toolkit's ``examples/`` folder
(``LABGYRO_ZI_TOOLKIT_EXAMPLES``); CI has no network and skips. The outcomes of a full run
are the table of ``docs/hf2-compatibility.md``.

A toolkit example is its Markdown file's Python cells run in order in one namespace, with
``Session(...)`` replaced by a session on ``bench.hf2_connection(speed=10)``, ``DEVXXXX`` by
the bench's serial, notebook magics dropped, ``plt.show`` a no-op, and the data-streaming
example's HF2LI block selected (``is_hf2 = True``, USB), as its comments tell an HF2 user.
"""

from __future__ import annotations

import importlib.util
import inspect
import os
import re
from pathlib import Path
from typing import Any

import pytest

from sim_backend import SimBench
from sim_backend.zi._vendor import hf2_connection_for_scripts

ROOT = os.environ.get("LABGYRO_ZI_EXAMPLES", "")
TOOLKIT = os.environ.get("LABGYRO_ZI_TOOLKIT_EXAMPLES", "")
#: zhinst-toolkit documentation examples that run to their end (docs/hf2-compatibility.md).
TOOLKIT_RUN_TO_END = [
    "hf2.md",
    "daq_module.md",
    "device_settings_module.md",
    "sweeper_module.md",
    "data_streaming_module.md",
]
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


def _run_toolkit_doc(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bench = SimBench()
    scope: dict[str, Any] = {"__name__": "__main__", "_sim_conn": bench.hf2_connection(speed=10)}
    show = plt.show
    plt.show = lambda *a, **k: None
    try:
        for cell in re.findall(r"```python\n(.*?)```", path.read_text(), re.S):
            code = "\n".join(ln for ln in cell.splitlines() if not ln.startswith("%"))
            code = code.replace("is_hf2 = False", "is_hf2 = True")
            code = code.replace('device_interface = "1GbE"', 'device_interface = "USB"')
            code = re.sub(r"Session\([^)\n]*\)", 'Session("localhost", connection=_sim_conn)', code)
            exec(compile(code.replace("DEVXXXX", bench.hf2_serial), str(path), "exec"), scope)
    finally:
        plt.show = show


@pytest.mark.skipif(not TOOLKIT, reason="no local copy of zhinst-toolkit's examples/")
@pytest.mark.parametrize("example", TOOLKIT_RUN_TO_END)
def test_toolkit_example_runs_to_its_end(example: str, tmp_path: Path) -> None:
    path = Path(TOOLKIT) / example
    if not path.is_file():
        pytest.skip(f"{example} is not in the local copy")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        _run_toolkit_doc(path)
    finally:
        os.chdir(cwd)
