"""A 20 Vpp drive slip on the simulated bench: the run fails (exit 4) naming the overloaded
HF2 input and the drive, never the refusal's "nothing was touched" (exit 3)."""

from __future__ import annotations

from pathlib import Path

import pytest

from labgyro.cli import EXIT_FAILED, main


def test_a_20_vpp_sweep_fails_on_the_input_overload(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sweep.h5"
    rc = main(
        [
            "run",
            "sweep",
            "--sim",
            "--device",
            "cantilever-1",
            "--drive-vpp",
            "20",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert rc == EXIT_FAILED, err
    assert "HF2 input 1 overloaded at 20 Vpp drive: lower the drive or raise the input range" in err
    assert "refused" not in err
    assert out.is_file()  # the run file records the failed run
