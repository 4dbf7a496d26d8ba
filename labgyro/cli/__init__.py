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
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

from labgyro import __version__
from labgyro.catalog import CatalogError
from labgyro.cli._allan import LoadedSeries, add_allan_parser, cmd_allan, load_series
from labgyro.cli._analyze import add_analyze_parser
from labgyro.cli._characterize import add_characterize_parser
from labgyro.cli._common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_TERMINATED,
    EXIT_USAGE,
    Terminated,
    parse_numbers,
)
from labgyro.cli._devices import add_devices_parser
from labgyro.cli._params import add_config_args, config_kwargs
from labgyro.cli._report import add_report_parser, cmd_report
from labgyro.cli._run import add_procedure_parser, add_run_parser
from labgyro.cli._sim import add_sim_parser
from labgyro.core import InstrumentError, InterlockError, LabgyroError, StationConfigError

__all__ = [
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_REFUSED",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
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
]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="labgyro",
        description="Characterize FM MEMS gyroscopes on a real or simulated bench.",
    )
    p.add_argument("--version", action="version", version=f"labgyro {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    add_devices_parser(sub)
    add_run_parser(sub)
    add_characterize_parser(sub)
    add_allan_parser(sub)
    add_sim_parser(sub)
    add_report_parser(sub)
    add_analyze_parser(sub)
    return p


def _on_sigterm(signum: int, frame: object) -> None:
    raise Terminated(f"terminated by signal {signum}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``labgyro`` command.

    SIGTERM (a batch system, ``kill``) is turned into an abort of the run in progress: the
    run's ``finally`` puts every instrument in its safe state and the file says ``aborted``.
    """
    args = _parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        rc: int = args.func(args)
        return rc
    except Terminated as exc:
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
        return EXIT_FAILED
    except Exception as exc:  # a bug: still one line and a documented code, never exit 1
        first = str(exc).splitlines()[0] if str(exc) else ""
        print(f"labgyro: internal error: {type(exc).__name__}: {first}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, previous)
