"""``labgyro export RUN.h5 --format csv|parquet|netcdf --out PATH``.

Writes the run's results (``name, value, error, units``: one-sigma errors in the value's
units) and every recorded series with its units (CSV headers ``field [units]``, Parquet
schema metadata, netCDF ``units`` and ``uncertainty`` attributes). Exit codes: 0 written,
3 the file is missing or not a run file (nothing written), 4 the output cannot be written.
"""

from __future__ import annotations

import argparse
from typing import Any

from labgyro.cli._common import EXIT_OK, emit
from labgyro.core import StationConfigError

__all__ = ["add_export_parser", "cmd_export"]


def add_export_parser(sub: Any) -> None:
    """Add ``labgyro export`` to the top-level sub-parsers."""
    e = sub.add_parser(
        "export",
        help="export a run file's results and series to CSV, Parquet or netCDF",
        description=(
            "Export a run file: results (value, one-sigma error, units) and every recorded "
            "series with its units. csv and parquet write a folder (results.<ext> and one "
            "<series>.<ext> per NXdata group); netcdf writes one file (h5netcdf)."
        ),
        allow_abbrev=False,
    )
    e.add_argument("file", metavar="RUN.h5", help="labgyro run file (any status)")
    e.add_argument(
        "--format",
        required=True,
        choices=["csv", "parquet", "netcdf"],
        help="output format (required)",
    )
    e.add_argument(
        "--out",
        required=True,
        metavar="PATH",
        help="output folder (csv, parquet) or file (netcdf) (required)",
    )
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    """Export the run file; print the files written."""
    from labgyro.run import export_run, read_run

    try:
        read_run(args.file)
    except (FileNotFoundError, ValueError, OSError) as exc:
        raise StationConfigError(str(args.file), "RUN.h5", str(exc)) from None
    try:
        written = export_run(args.file, args.format, args.out)
    except ImportError as exc:
        raise StationConfigError("<command line>", "--format", str(exc)) from None
    emit(
        {"file": str(args.file), "format": args.format, "written": [str(p) for p in written]},
        args.json,
    )
    return EXIT_OK
