"""``labgyro`` command line: device catalog, procedure runs, re-analysis of run files.

Results go to stdout (one JSON object with ``--json``); progress and logs go to stderr.
Exit codes: 0 success, 2 bad command line, 3 invalid station/interlock/catalog request (nothing
was touched), 4 instrument or run failure (and any uncaught exception: one line on stderr),
130 interrupted (Ctrl-C), 143 terminated (SIGTERM);
in every failing case the instruments were put in their safe state and the file says why.

``labgyro run NAME``, its options and ``--help``, ``labgyro analyze`` and ``labgyro
characterize`` are built from the procedure registry (:func:`procedures.registered_procedures`):
a procedure's settings and their defaults are declared once, on its config's fields. The other
commands (``devices``, ``allan``, ``report``, ``sim serve``) are modules of this package.

Start-up: :func:`main` builds only the sub-command it was given (its module imported then);
the others appear in ``--help`` by name and one-line help (:data:`COMMANDS`), so ``labgyro
--version``, ``--help`` and ``devices`` import neither the procedures nor the simulator,
zhinst, numba, scipy, h5py or matplotlib. :func:`_parser` without a selection builds them all.
"""

from __future__ import annotations

import argparse
import contextvars
import importlib
import signal
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

from labgyro import __version__
from labgyro.catalog import CatalogError
from labgyro.cli._common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    parse_numbers,
    terminated_error,
    terminated_if_made,
)
from labgyro.cli._parser import LabgyroParser
from labgyro.core import InstrumentError, InterlockError, LabgyroError, StationConfigError

if TYPE_CHECKING:
    from labgyro.cli._allan import LoadedSeries, add_allan_parser, cmd_allan, load_series
    from labgyro.cli._common import Terminated
    from labgyro.cli._params import add_config_args, config_kwargs
    from labgyro.cli._report import add_report_parser, cmd_report
    from labgyro.cli._run import add_procedure_parser

__all__ = [
    "COMMANDS",
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_REFUSED",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "Command",
    "LoadedSeries",
    "Terminated",
    "add_allan_parser",
    "add_config_args",
    "add_procedure_parser",
    "add_report_parser",
    "cmd_allan",
    "cmd_report",
    "config_kwargs",
    "load_series",
    "main",
    "parse_numbers",
    "selected_subcommand",
]


class Command(NamedTuple):
    """A top-level sub-command: its module, the function adding its parser, its help line."""

    module: str
    adder: str
    help: str


#: The top-level sub-commands, in ``--help`` order. ``help`` is the one-line help their
#: parser declares (tests/e2e/test_cli_startup.py checks that the two agree).
COMMANDS: dict[str, Command] = {
    "devices": Command("labgyro.cli._devices", "add_devices_parser", "list the device catalog"),
    "run": Command("labgyro.cli._run", "add_run_parser", "run a procedure"),
    "characterize": Command(
        "labgyro.cli._characterize",
        "add_characterize_parser",
        "the thesis sequence on one or more dies: one run file per step, index.json, summary",
    ),
    "allan": Command(
        "labgyro.cli._allan",
        "add_allan_parser",
        "Allan deviation, confidence intervals and IEEE 952 noise terms of a record",
    ),
    "sim": Command("labgyro.cli._sim", "add_sim_parser", "the simulated bench's instruments"),
    "report": Command(
        "labgyro.cli._report",
        "add_report_parser",
        "plots and a self-contained HTML report of a run file",
    ),
    "analyze": Command(
        "labgyro.cli._analyze",
        "add_analyze_parser",
        "re-analyze a run file (any status, also while it is written)",
    ),
    "runs": Command(
        "labgyro.cli._runs",
        "add_runs_parser",
        "list and filter run files (procedure, die, status, key results)",
    ),
    "summary": Command(
        "labgyro.cli._runs",
        "add_summary_parser",
        "cross-die, cross-run table and HTML page of a folder of run files",
    ),
    "export": Command(
        "labgyro.cli._export",
        "add_export_parser",
        "export a run file's results and series to CSV, Parquet or netCDF",
    ),
    "watch": Command(
        "labgyro.cli._watch",
        "add_watch_parser",
        "live page of a run file while it is written (127.0.0.1)",
    ),
    "campaign": Command(
        "labgyro.cli._campaign",
        "add_campaign_parser",
        "a virtual wafer: drawn dies characterized as Dask tasks, table and report",
    ),
}

#: Names re-exported from the sub-command modules, imported at first access (PEP 562).
_LAZY = {
    "LoadedSeries": "labgyro.cli._allan",
    "add_allan_parser": "labgyro.cli._allan",
    "cmd_allan": "labgyro.cli._allan",
    "load_series": "labgyro.cli._allan",
    "add_config_args": "labgyro.cli._params",
    "config_kwargs": "labgyro.cli._params",
    "add_report_parser": "labgyro.cli._report",
    "cmd_report": "labgyro.cli._report",
    "add_procedure_parser": "labgyro.cli._run",
    "Terminated": "labgyro.cli._common",
}

#: The sub-command :func:`main` was given (None: build every sub-command's parser).
_SELECTED: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "labgyro_cli_command", default=None
)
#: The word after it (:func:`selected_subcommand`).
_SELECTED_SUB: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "labgyro_cli_subcommand", default=None
)


def __getattr__(name: str) -> Any:
    """The sub-command modules' public names, imported on first access."""
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _parser() -> argparse.ArgumentParser:
    """The ``labgyro`` parser: every sub-command's, or only the one :func:`main` selected
    (argparse only parses the one given). With no command selected, or one that is not a
    command (a misspelling), the others are there by name and help line, for the help and
    the "invalid choice" message; with a command selected they are not built at all (13
    argparse parsers, ~1 ms of a ``labgyro run``)."""
    p = LabgyroParser(
        prog="labgyro",
        description="Characterize FM MEMS gyroscopes on a real or simulated bench.",
    )
    p.add_argument("--version", action="version", version=f"labgyro {__version__}")
    sub: Any = p.add_subparsers(dest="command", required=True, parser_class=LabgyroParser)
    selected = _SELECTED.get()
    known = selected in COMMANDS
    for name, command in COMMANDS.items():
        if selected is None or selected == name:
            getattr(importlib.import_module(command.module), command.adder)(sub)
        elif not known:
            sub.add_parser(name, help=command.help, add_help=False)
    return p


def _command_of(argv: Sequence[str]) -> str:
    """The sub-command named on the command line ('' when none: ``--help``, ``--version``)."""
    return next((a for a in argv if not a.startswith("-")), "")


def _subcommand_of(argv: Sequence[str]) -> str:
    """The word right after the sub-command (``run sweep``: ``sweep``), '' when there is
    none or it is an option."""
    command = _command_of(argv)
    if not command:
        return ""
    i = list(argv).index(command)
    nxt = argv[i + 1] if i + 1 < len(argv) else ""
    return "" if nxt.startswith("-") else nxt


def selected_subcommand() -> str | None:
    """The word after the sub-command of the command line :func:`main` parses (``run
    sweep``: ``sweep``; '' without one), None when no command line is being parsed (then
    every sub-parser is built): a sub-command with sub-commands of its own builds only that
    one's parser."""
    return _SELECTED_SUB.get()


def _on_sigterm(signum: int, frame: object) -> None:
    raise terminated_error()(f"terminated by signal {signum}")


def _skip_hdf5_teardown_after_write_failure(exc: BaseException) -> None:
    """After a failed write (full disk) the run file is finished and closed, but the HDF5
    library may still hold objects it could not write, and its teardown at exit can crash
    (exit 139): exit 4 at interpreter shutdown without that teardown."""
    from labgyro.run import RunWriteError

    if isinstance(exc, RunWriteError):
        import atexit
        import os

        def hard_exit() -> None:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(EXIT_FAILED)

        atexit.register(hard_exit)


_SAFE = "instruments were put in their safe state"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``labgyro`` command.

    SIGTERM (a batch system, ``kill``) is turned into an abort of the run in progress: the
    run's ``finally`` puts every instrument in its safe state and the file says ``aborted``.
    """
    args_in = list(sys.argv[1:] if argv is None else argv)
    token = _SELECTED.set(_command_of(args_in))
    token_sub = _SELECTED_SUB.set(_subcommand_of(args_in))
    try:
        args = _parser().parse_args(args_in)
    finally:
        _SELECTED_SUB.reset(token_sub)
        _SELECTED.reset(token)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        rc: int = args.func(args)
        return rc
    except terminated_if_made() as exc:
        print(f"labgyro: {exc}; instruments were put in their safe state", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("labgyro: interrupted; instruments were put in their safe state", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (StationConfigError, InterlockError, CatalogError, ValueError) as exc:
        print(f"labgyro: refused: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except (InstrumentError, LabgyroError, RuntimeError, OSError) as exc:
        print(f"labgyro: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        _skip_hdf5_teardown_after_write_failure(exc)
        return EXIT_FAILED
    except Exception as exc:  # a bug: still one line and a documented code, never exit 1
        run_mod = sys.modules.get("labgyro.run")
        inner = run_mod.interrupt_behind(exc) if run_mod is not None else None
        if inner is not None:  # a signal's stop that a compiled call wrapped (SystemError)
            if isinstance(inner, terminated_if_made()):
                print(f"labgyro: {inner}; {_SAFE}", file=sys.stderr)
                return EXIT_TERMINATED
            print(f"labgyro: interrupted; {_SAFE}", file=sys.stderr)
            return EXIT_INTERRUPTED
        first = str(exc).splitlines()[0] if str(exc) else ""
        print(f"labgyro: internal error: {type(exc).__name__}: {first}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, previous)
