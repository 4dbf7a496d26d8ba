"""The compiled kernels' warm-up gives each kernel its call sites' argument types."""

from __future__ import annotations

from pathlib import Path

import pytest

from labgyro.cli import main
from sim_backend import kernel_signatures, warm_kernels


def test_after_the_warm_up_a_sweep_and_a_locked_run_compile_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Every kernel has a signature after :func:`warm_kernels`; an open-loop sweep and a
    closed-loop (PLL + AGC) track run then add none: the warm-up's types are the runs'
    (a kernel given other types would compile or load a second signature in the run, and
    the benchmark would count its numba load in the procedure's ratio)."""
    cpu_s = warm_kernels()
    warm = kernel_signatures()
    assert set(cpu_s) == set(warm)
    assert all(n >= 1 for n in warm.values()), warm
    assert all(c >= 0.0 for c in cpu_s.values())
    argv = ["--sim", "--device", "cantilever-1", "--quiet", "--overwrite"]
    assert main(["run", "sweep", *argv, "--out", str(tmp_path / "s.h5")]) == 0
    assert kernel_signatures() == warm
    track = ["run", "track", *argv, "--duration-s", "1", "--out", str(tmp_path / "t.h5")]
    assert main(track) == 0
    assert kernel_signatures() == warm
    capsys.readouterr()
