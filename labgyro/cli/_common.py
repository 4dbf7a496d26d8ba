"""What every command shares: exit codes, output, progress, the station, run files."""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labgyro.core import ProgressReporter, StationConfigError, dumps_strict

if TYPE_CHECKING:
    from labgyro.run import Terminated

__all__ = [
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_REFUSED",
    "EXIT_TERMINATED",
    "EXIT_USAGE",
    "RunHooks",
    "Terminated",
    "check_out",
    "common_run_args",
    "default_out",
    "emit",
    "ensure_numba_cache",
    "fmt",
    "parse_numbers",
    "progress",
    "run_result",
    "sim_truth",
    "station_for",
    "terminated_error",
    "terminated_if_made",
    "where_args",
]

EXIT_OK = 0
EXIT_USAGE = 2
EXIT_REFUSED = 3
EXIT_FAILED = 4
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143

#: Default TCP port of the live page (``labgyro watch --port``, ``labgyro run ... --watch``).
WATCH_PORT = 8765


def terminated_error() -> type[BaseException]:
    """The :class:`~labgyro.run.Terminated` exception (SIGTERM arrived: stop the run like
    Ctrl-C, safe state, status aborted), imported at its first use: the CLI's start-up does
    not import the run-file writer (h5py) for it."""
    from labgyro.run import Terminated

    return Terminated


def terminated_if_made() -> tuple[type[BaseException], ...]:
    """``(Terminated,)`` once :mod:`labgyro.run` is imported, else ``()`` (for an ``except``
    clause: nothing can have raised it before)."""
    run = sys.modules.get("labgyro.run")
    return (run.Terminated,) if run is not None else ()


if not TYPE_CHECKING:

    def __getattr__(name: str) -> Any:
        """``Terminated``, imported at its first use (:func:`terminated_error`)."""
        if name == "Terminated":
            return terminated_error()
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def progress(clock: Any, quiet: bool) -> ProgressReporter:
    """Progress on stderr (bar in a terminal, lines otherwise); ``--quiet`` silences it."""
    return ProgressReporter(clock, quiet)


# ----------------------------------------------------------------------------- output
def _err_key(key: str) -> str:
    stem = key.removesuffix("_hz").removesuffix("_f").removesuffix("_s").removesuffix("_v")
    return f"{stem}_err{key[len(stem) :]}"


def fmt(v: Any) -> str:
    """A value of the text table (floats to 6, or 10 for large ones, significant digits)."""
    if isinstance(v, float):
        return f"{v:.10g}" if abs(v) >= 1e3 else f"{v:.6g}"
    return str(v)


def _emit_table(obj: dict[str, Any], indent: str = "") -> None:
    # an error that is None (not computable) is printed on its own line, not as "± None"
    errs = {
        _err_key(k)
        for k in obj
        if _err_key(k) in obj and _err_key(k) != k and isinstance(obj[_err_key(k)], float | int)
    }
    for k, v in obj.items():
        if k in errs:
            continue
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            _emit_table(v, indent + "  ")
        elif isinstance(v, list):
            print(f"{indent}{k:<26} [{', '.join(fmt(x) for x in v)}]")
        elif _err_key(k) in obj and _err_key(k) != k:
            err = obj[_err_key(k)]
            pm = f" ± {err:.2g}" if isinstance(err, int | float) else ""
            print(f"{indent}{k:<26} {fmt(v)}{pm}")
        else:
            print(f"{indent}{k:<26} {fmt(v)}")


def emit(obj: dict[str, Any], as_json: bool) -> None:
    """Print ``obj``: one strict JSON object with ``--json``, else an aligned table."""
    if as_json:
        print(dumps_strict(obj))
    else:
        _emit_table(obj)


def parse_numbers(values: list[str] | None, option: str, what: str) -> tuple[float, ...] | None:
    """``["0", "250,500", "-250"]`` → ``(0.0, 250.0, 500.0, -250.0)``; None stays None.

    Raises StationConfigError (exit 3) naming ``option`` for a non-number, a non-finite
    value or an empty list.
    """
    if values is None:
        return None
    out: list[float] = []
    for v in values:
        for part in v.replace(",", " ").split():
            try:
                x = float(part)
            except ValueError:
                raise StationConfigError(
                    "<command line>", option, f"not a number: {part!r}"
                ) from None
            if not math.isfinite(x):
                raise StationConfigError("<command line>", option, f"not finite: {part!r}")
            out.append(x)
    if not out:
        raise StationConfigError("<command line>", option, f"no {what} given")
    return tuple(out)


# ----------------------------------------------------------------------------- arguments
def where_args(p: argparse.ArgumentParser) -> None:
    """``--sim`` or ``--station FILE`` (exactly one)."""
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--sim", action="store_true", help="run on the simulated bench")
    where.add_argument("--station", metavar="FILE", help="station file of the real bench")


def common_run_args(p: argparse.ArgumentParser, *, device: bool = True) -> None:
    """The options of every ``labgyro run`` procedure (``--device`` unless ``device`` is
    False: the procedure's config declares it)."""
    where_args(p)
    if device:
        p.add_argument("--device", required=True, help="catalog device id (see 'labgyro devices')")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the simulated bench [integer] (default: 0)"
    )
    p.add_argument("--out", metavar="FILE.h5", help="run file (default runs/PROC-ID-TIME.h5)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--watch",
        action="store_true",
        help="serve the live page of the run on http://127.0.0.1:PORT/ while it runs "
        "(the address goes to stderr; see 'labgyro watch')",
    )
    p.add_argument(
        "--watch-port",
        type=int,
        default=WATCH_PORT,
        metavar="N",
        help=f"TCP port of --watch on 127.0.0.1 [port number] (default {WATCH_PORT}; 0: any "
        "free port)",
    )


# ----------------------------------------------------------------------------- station, files
def ensure_numba_cache() -> None:
    """Give numba a writable cache directory before it is imported (``--sim`` only).

    numba caches the simulator's compiled kernels beside their source (``__pycache__``) or in
    the user's home; with neither writable (a read-only install run by a user without a
    home) every ``--sim`` run failed with "no locator available". When ``NUMBA_CACHE_DIR``
    is not set and the source tree is not writable, it is set to a private directory under
    the system's temporary directory (the user-wide cache in the home is not relied on). Nothing
    is done once numba is imported.
    """
    if "NUMBA_CACHE_DIR" in os.environ or "numba" in sys.modules:
        return
    spec = importlib.util.find_spec("sim_backend")
    roots = list(spec.submodule_search_locations or []) if spec is not None else []
    if roots and _writable_tree(Path(roots[0])):
        return
    cache = Path(tempfile.gettempdir()) / f"labgyro-numba-{os.getuid()}"
    try:
        cache.mkdir(mode=0o700, exist_ok=True)
    except OSError:
        return  # numba will say why it cannot cache
    os.environ["NUMBA_CACHE_DIR"] = str(cache)


def _writable_tree(root: Path) -> bool:
    """True if numba can write the ``__pycache__`` of the package's modules."""
    for sub in (root, *(d for d in root.iterdir() if d.is_dir())):
        cache = sub / "__pycache__"
        target = cache if cache.is_dir() else sub
        if any(sub.glob("*.py")) and not os.access(target, os.W_OK):
            return False
    return True


def station_for(args: argparse.Namespace, devices: list[str], **sim_options: Any) -> Any:
    """The station of ``--sim`` (with ``sim_options`` for
    :func:`sim_backend.simulated_station`: table, hotplate, spectrum, q_state,
    readout_noise) or of ``--station FILE``."""
    from labgyro.station import Station, load_station_config

    if args.sim:
        ensure_numba_cache()
        from sim_backend import simulated_station

        return simulated_station(devices, seed=args.seed, **sim_options)
    cfg = load_station_config(args.station)
    drive_pk_v, sense_pk_v = _asked_drive(args)
    Station.preflight(  # refused here (exit 3) before anything connects
        cfg, devices, source=str(args.station), drive_pk_v=drive_pk_v, sense_pk_v=sense_pk_v
    )
    return Station.connect(cfg, source=str(args.station))


def _largest(args: argparse.Namespace, *names: str) -> float | None:
    values = [getattr(args, n, None) for n in names]
    flat = [abs(float(v)) for v in values if isinstance(v, int | float) and not isinstance(v, bool)]
    return max(flat) if flat else None


def _asked_drive(args: argparse.Namespace) -> tuple[float | None, float | None]:
    """The peak voltages at the die the command line asks for (bottom, sidewall electrode):
    the largest ``--vdc``/``--vdc-min``/``--vdc-max`` plus half ``--drive-vpp``, and
    ``--sense-vdc``; None for what it does not set (the procedure checks its defaults)."""
    vdc = _largest(args, "vdc", "vdc_min", "vdc_max")
    vpp = _largest(args, "drive_vpp")
    drive = None if vdc is None and vpp is None else (vdc or 0.0) + (vpp or 0.0) / 2
    return drive, _largest(args, "sense_vdc")


def sim_truth(args: argparse.Namespace, out: Path, device: str, name: str = "results") -> Any:
    """What the simulated bench recorded beside the run in ``/entry/sim_truth`` (the last
    row of ``<device>/<name>``: ``results`` when the run wrote its results, else a data
    group's); None on a real bench."""
    if not args.sim:
        return None
    from sim_backend import read_truth

    return read_truth(out, device, name)


def check_out(out: Path, overwrite: bool) -> Path:
    """Refuse (exit 3, nothing touched) to replace an existing run file without --overwrite,
    or a file that another process writes or has open (even with --overwrite)."""
    if out.exists() and not overwrite:
        raise StationConfigError(str(out), "--out", "file exists (use --overwrite)")
    from labgyro.run import RunFileBusyError, check_file_free

    try:
        check_file_free(out)
    except RunFileBusyError as exc:
        raise StationConfigError(str(out), "--out", str(exc)) from None
    return out


def default_out(procedure: str, device: str) -> Path:
    """``runs/<procedure>-<device>-<time>.h5``."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{procedure}-{device}-{stamp}.h5"


def run_result(
    args: argparse.Namespace,
    procedure: str,
    out: Path,
    station: Any,
    started: tuple[float, float],
    results: dict[str, Any],
) -> dict[str, Any]:
    """The JSON object of a completed run: identity, results, ``warnings``, lab and wall time
    (``started``: the wall and lab clocks at the start).

    ``warnings`` is the list the procedure wrote with its results; a procedure that writes
    none gets the generic checks (:func:`procedures.generic_warnings`), stored in its file too.
    """
    from procedures import annotate_warnings, generic_warnings, warnings_list

    t0, lab0 = started
    if "warnings" in results:
        warnings = warnings_list(results)
    else:
        warnings = generic_warnings(results)
        annotate_warnings(out, warnings)
    return {
        "device": args.device,
        "procedure": procedure,
        "file": str(out),
        "status": "completed",
        **results,
        "warnings": warnings,
        "lab_time_s": station.clock.now() - lab0,
        "wall_time_s": time.perf_counter() - t0,
    }


@dataclass(frozen=True)
class RunHooks:
    """What ``labgyro run NAME`` adds to the registry's declaration of a procedure.

    Attributes
    ----------
    extra_args : callable or None
        Adds options that are not config fields (``--resume``, simulator-only options).
    command : callable or None
        ``command(args, spec) -> exit code`` replacing the generic run command.
    sim_options : callable or None
        ``sim_options(args) -> dict``: more options of the simulated station.
    finish : callable or None
        ``finish(result, outcome, args, station, cfg, out)``: adds to the JSON object (the
        simulator's truth, extra figures; ``out`` is the run file).
    """

    extra_args: Callable[[argparse.ArgumentParser], None] | None = None
    command: Callable[[argparse.Namespace, Any], int] | None = None
    sim_options: Callable[[argparse.Namespace], dict[str, Any]] | None = None
    finish: Callable[[dict[str, Any], Any, argparse.Namespace, Any, Any, Path], None] | None = None
