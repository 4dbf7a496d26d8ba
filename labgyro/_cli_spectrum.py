"""``labgyro run spectrum``: the 1ω/3ω/5ω lines of the single-port current on the N9010A.

Hooked into ``labgyro run`` by :func:`add_spectrum_parser` (``rsub`` is the ``run``
sub-parsers object). The simulated bench gets the simulated EXA on the die's HF2 input
(``Station.simulated(..., spectrum=True)``); a real bench needs an
``instruments.spectrum_analyzer`` section in its station file.

``--json`` prints the components (``<k>w_power_dbm``, ``<k>w_current_pk_a``, ``<k>w_dbc``,
``<k>w_floor_dbm``, ``<k>w_detected`` per harmonic), the HF2 readout of the same lines
(``hf2_<k>w_dbm``, ``<k>w_minus_hf2_db``) and, on the simulated bench, ``sim_truth``: the
line powers of the model the simulated analyzer was showing.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from labgyro.cli import EXIT_OK, _common_run_args, _emit, _Progress, _result, _run_common

__all__ = ["add_spectrum_parser", "cmd_spectrum"]


def add_spectrum_parser(rsub: Any) -> None:
    """Add ``spectrum`` to the ``labgyro run`` sub-parsers."""
    p = rsub.add_parser(
        "spectrum",
        help="harmonics (1ω, 3ω, 5ω) of the single-port current on the spectrum analyzer",
        description=(
            "Locate the mode with the 3ω method, drive it at half its resonance at a safe "
            "amplitude, read the 1ω, 3ω and 5ω lines with the HF2 and measure every harmonic "
            "on the N9010A (overview trace plus one zoom per line, marker to peak)."
        ),
    )
    _common_run_args(p)
    p.add_argument("--mode", choices=("drive", "sense"), default="drive", help="mode to drive")
    p.add_argument(
        "--drive-vpp",
        type=float,
        default=None,
        metavar="V",
        help="largest AC drive at the die, peak-to-peak (default the catalog test voltage)",
    )
    p.add_argument(
        "--target-gap-fraction",
        type=float,
        default=0.03,
        help="motion amplitude the working drive aims at (fraction of the gap)",
    )
    p.add_argument(
        "--f0-hz",
        type=float,
        default=None,
        help="mechanical resonance to drive at half of (default: located by a 3ω sweep)",
    )
    p.add_argument(
        "--harmonics",
        type=int,
        nargs="+",
        default=[1, 2, 3, 4, 5],
        metavar="K",
        help="lines to measure, in multiples of the drive frequency",
    )
    p.add_argument("--rbw-hz", type=float, default=10.0, help="RBW of the line zooms")
    p.add_argument("--current-gain", type=float, default=1e6, metavar="V_PER_A", help="HF2TA gain")
    p.set_defaults(func=cmd_spectrum)


def _sim_truth(station: Any, f_drive_hz: float, harmonics: list[int]) -> dict[str, Any]:
    """Model line powers the simulated analyzer showed at its last sweep."""
    exa = getattr(station.bench, "exa", None)
    if exa is None:
        return {}
    out: dict[str, Any] = {}
    for k in harmonics:
        f = k * f_drive_hz
        p_w = sum(ln.power_w for ln in exa.last_lines if abs(ln.freq_hz - f) <= 1e-6 * max(f, 1.0))
        out[f"{k}w_power_dbm"] = 10.0 * math.log10(p_w / 1e-3) if p_w > 0 else None
    return out


def cmd_spectrum(args: argparse.Namespace) -> int:
    """Run the spectrum procedure and print its results."""
    from procedures import SpectrumConfig, run_spectrum

    cfg = SpectrumConfig(
        device=args.device,
        mode=args.mode,
        drive_vpp=args.drive_vpp,
        target_gap_fraction=args.target_gap_fraction,
        f0_hz=args.f0_hz,
        harmonics=tuple(args.harmonics),
        rbw_hz=args.rbw_hz,
        current_gain_v_per_a=args.current_gain,
    )
    out, station, t0, lab0 = _run_common(args, "spectrum", spectrum=True)
    try:
        outcome = run_spectrum(
            station,
            cfg,
            out,
            progress=_Progress(station.clock, args.quiet),
            overwrite=args.overwrite,
        )
        result = _result(args, "spectrum", out, station, t0, lab0, outcome.results)
        if args.sim:
            from sim_backend import read_truth

            # the natural frequency under the working drive: at the last line zoom
            at_drive = read_truth(out, cfg.device, f"line_{max(cfg.harmonics)}w")
            if at_drive is not None:
                key = "f_drive_hz" if cfg.mode == "drive" else "f_sense_hz"
                result["sim_f_at_drive_hz"] = at_drive[key]
            result["sim_truth"] = _sim_truth(
                station, float(outcome.results["f_drive_hz"]), sorted(cfg.harmonics)
            )
        _emit(result, args.json)
        return EXIT_OK
    finally:
        station.close()
