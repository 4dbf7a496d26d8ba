"""A signal's stop that a compiled call wrapped in a SystemError ends the run as the stop."""

from __future__ import annotations

from pathlib import Path

import pytest

from labgyro.core import SimClock
from labgyro.run import Run, Terminated, interrupt_behind, read_run


class _Station:
    def snapshot(self) -> dict[str, object]:
        return {"hf2li": {"amplitude_v": 0.0}}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


def _wrapped(inner: BaseException) -> SystemError:
    """What CPython raises when a function returns while the handler's exception is set
    (``_Py_CheckFunctionResult``): a SystemError whose cause is that exception."""
    err = SystemError(
        "CPUDispatcher(<function evolve_block>) returned a result with an exception set"
    )
    err.__cause__ = inner
    return err


def test_interrupt_behind_finds_the_signal_s_exception() -> None:
    term = Terminated("terminated by SIGTERM")
    assert interrupt_behind(_wrapped(term)) is term
    ctrl_c = KeyboardInterrupt()
    assert interrupt_behind(_wrapped(_wrapped(ctrl_c))) is ctrl_c
    assert interrupt_behind(_wrapped(ValueError("x"))) is None
    assert interrupt_behind(SystemError("a real one")) is None
    assert interrupt_behind(RuntimeError("x")) is None and interrupt_behind(None) is None


def test_a_wrapped_sigterm_aborts_the_run_and_is_raised_in_its_place(tmp_path: Path) -> None:
    """Found by `test_cli.py::test_signal_mid_run_leaves_a_safe_aborted_file[TERM]`: a SIGTERM
    inside the compiled block step of a three-omega sweep ended 'failed', exit 4."""
    path = tmp_path / "r.h5"
    term = Terminated("terminated by SIGTERM")
    run = Run(path, procedure="sweep", station=_Station(), clock=SimClock(), sample={},
              settings={}, program_version="t")  # fmt: skip
    with pytest.raises(Terminated) as got, run:
        raise _wrapped(term)
    assert got.value is term
    rf = read_run(path)
    assert rf.status == "aborted" and rf.safe_state


def test_the_cli_maps_a_wrapped_interrupt_to_its_exit_code(monkeypatch: pytest.MonkeyPatch) -> None:
    """Outside a run (no Run to unwrap it), the CLI still exits 143 / 130, not 4."""
    import labgyro.cli as cli
    from labgyro.cli import _common

    def boom(_args: object) -> int:
        raise _wrapped(Terminated("terminated by SIGTERM"))

    parser = cli._parser()
    args = parser.parse_args(["devices"])
    monkeypatch.setattr(args, "func", boom, raising=False)
    monkeypatch.setattr(cli, "_parser", lambda: type("P", (), {"parse_args": lambda s, a: args})())
    assert cli.main(["devices"]) == _common.EXIT_TERMINATED
