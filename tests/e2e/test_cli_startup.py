"""Start-up of the ``labgyro`` command: ``--version``, ``--help`` and ``devices`` import none of
the heavy modules (the procedures, the simulator, zhinst, numba, scipy, h5py, matplotlib);
the top-level help lists every sub-command with the help line its own parser declares; a
``--sim`` run imports no heavy module it does not use (scipy.signal, matplotlib, Dask ...)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from labgyro import cli

HEAVY = ("procedures", "sim_backend", "zhinst", "numba", "scipy", "h5py", "matplotlib")

_PROBE = """
import contextlib, io, json, sys
from labgyro.cli import main
heavy_names = set(sys.argv.pop(1).split(","))
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        rc = main(sys.argv[1:])
    except SystemExit as exc:
        rc = exc.code
heavy = sorted({m.split(".")[0] for m in sys.modules} & heavy_names)
print(json.dumps({"rc": rc, "heavy": heavy, "out": out.getvalue()}))
"""


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["devices"], ["devices", "--json"]])
def test_light_commands_import_no_heavy_module(argv: list[str]) -> None:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, ",".join(HEAVY), *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.splitlines()[-1])
    assert got["rc"] in (0, None)
    assert got["heavy"] == []
    if argv[0] == "devices":
        assert "cantilever-1" in got["out"]
    elif argv[0] == "--help":
        assert all(name in got["out"] for name in cli.COMMANDS)


def test_the_help_lines_are_those_of_the_subcommand_parsers() -> None:
    full = cli._parser()  # no selection: every sub-command's parser
    sub = next(a for a in full._actions if isinstance(a, argparse._SubParsersAction))
    declared = {a.dest: a.help for a in sub._choices_actions}
    assert declared == {name: c.help for name, c in cli.COMMANDS.items()}
    assert list(sub.choices) == list(cli.COMMANDS)


def test_a_selected_subcommand_parses_as_before() -> None:
    token = cli._SELECTED.set("devices")
    try:
        args = cli._parser().parse_args(["devices", "--json"])
    finally:
        cli._SELECTED.reset(token)
    assert args.json is True and callable(args.func)


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "ringdown", "--sim", "--device", "cantilever-1", "--repeats", "2", "--json"],
        ["run", "rate-table", "--sim", "--device", "cantilever-1", "--rates", "0", "100"],
        ["run", "sweep", "--sim", "--device", "crab-leg-2", "--mode", "sense", "--vdc", "3"],
    ],
)
def test_a_selected_procedure_parses_as_with_every_parser(argv: list[str]) -> None:
    """``labgyro run NAME`` builds NAME's parser only; its namespace is the full parser's."""
    full = vars(cli._parser().parse_args(argv))
    tokens = cli._SELECTED.set(argv[0]), cli._SELECTED_SUB.set(argv[1])
    try:
        parser = cli._parser()
        selected = vars(parser.parse_args(argv))
    finally:
        cli._SELECTED_SUB.reset(tokens[1])
        cli._SELECTED.reset(tokens[0])
    run = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    procs = next(
        a for a in run.choices["run"]._actions if isinstance(a, argparse._SubParsersAction)
    )
    assert list(procs.choices) == [argv[1]]  # no other procedure's parser was built
    func_full, func_sel = full.pop("func"), selected.pop("func")
    assert selected == full
    assert func_sel.func is func_full.func and func_sel.args == func_full.args


def test_terminated_is_the_runs_keyboard_interrupt() -> None:
    import labgyro.run

    # one class, labgyro.run's: a KeyboardInterrupt, so no `except Exception` swallows it
    assert cli.Terminated is labgyro.run.Terminated
    assert issubclass(cli.Terminated, KeyboardInterrupt)
    assert not issubclass(cli.Terminated, Exception)
    assert cli.terminated_if_made() == (cli.Terminated,)  # caught by main before Ctrl-C


def test_a_sim_run_imports_only_what_it_uses(tmp_path: Path) -> None:
    """``labgyro run sweep --sim``: neither at its first simulated step nor at its end has it
    imported scipy.signal/scipy.stats (the simulator's first-order filters are compiled),
    matplotlib, pandas, pyarrow, Dask or xarray. A structural check; the CPU figures are the
    benchmark row's (benchmarks/speed.py, ``sim_startup``), not asserted."""
    from benchmarks import speed

    got = speed.sim_startup(out_dir=tmp_path)
    assert got["rc"] == 0
    assert "scipy.signal" in speed.HEAVY_UNUSED and "matplotlib" in speed.HEAVY_UNUSED
    assert got["imported_at_first_step"] == []
    assert got["imported_at_end"] == []
    # the probe saw the simulated HF2 step, after the start-up and before the end
    assert 0.0 < got["first_step_cpu_s"] < got["end_cpu_s"]
    # its parts, in the order the child measures them (third-party, packages, the command)
    assert 0.0 < got["third_party_cpu_s"] < got["before_main_cpu_s"] < got["first_step_cpu_s"]
    assert (tmp_path / "startup-sweep.h5").exists()


def test_a_track_run_ends_without_scipy_signal(tmp_path: Path) -> None:
    """A PLL-locked run's results include the designed loop's 63 % rise time
    (``pll_step_t63_s``): it is stepped by scipy.linalg's expm, so a track run imports
    neither scipy.signal nor scipy.stats up to its end (they cost ~1 s of CPU)."""
    from benchmarks import speed

    got = speed.sim_startup(
        ("track", "--device", "cantilever-1", "--duration-s", "2"), out_dir=tmp_path
    )
    assert got["rc"] == 0
    assert got["imported_at_end"] == [], got["imported_at_end"]
    assert (tmp_path / "startup-track.h5").exists()


def test_the_report_and_analysis_packages_import_no_scipy() -> None:
    """scipy (~0.4 s of CPU, scipy.optimize alone) is imported at a fit's first call, not by
    importing ``labgyro.analysis``, ``labgyro.report`` or the procedures' registry: a report
    of a run file that needs no fit (thermal, zero-rate, rate table, match-modes) skips it."""
    code = (
        "import sys, labgyro.analysis, labgyro.report, procedures; "
        "print([m for m in sys.modules if m == 'scipy' or m.startswith('scipy.')])"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert proc.stdout.strip() == "[]", proc.stdout


def test_a_selected_command_builds_no_other_command_parser() -> None:
    """``labgyro run ...`` builds the ``run`` parser alone; with no command, or a misspelt
    one, every command is there (the help, the "invalid choice" message naming them)."""

    def commands(selected: str | None) -> list[str]:
        token = cli._SELECTED.set(selected)
        try:
            parser = cli._parser()
        finally:
            cli._SELECTED.reset(token)
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        return list(sub.choices)

    every = commands(None)
    assert "run" in every and "devices" in every and len(every) > 5
    assert commands("run") == ["run"]
    assert commands("rnu") == every == commands("")
    with pytest.raises(SystemExit):
        token = cli._SELECTED.set("rnu")
        try:
            cli._parser().parse_args(["rnu"])
        finally:
            cli._SELECTED.reset(token)
