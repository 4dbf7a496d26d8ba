"""``labgyro run spectrum``: the 1ω/3ω/5ω lines of the single-port current on the N9010A.

Its options are :class:`procedures.SpectrumConfig`'s fields (the registry); :data:`SPECTRUM`
adds the simulator's truth to the generic ``labgyro run`` command. The simulated bench gets
the simulated EXA on the die's HF2 input (``simulated_station(..., spectrum=True)``); a real
bench needs an ``instruments.spectrum_analyzer`` section in its station file.

``--json`` prints the components (``<k>w_power_dbm``, ``<k>w_current_pk_a``, ``<k>w_dbc``,
``<k>w_floor_dbm``, ``<k>w_detected`` per harmonic), the HF2 readout of the same lines
(``hf2_<k>w_dbm``, ``<k>w_minus_hf2_db``) and, on the simulated bench, ``sim_truth``: the
line powers of the model the simulated analyzer was showing.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from labgyro.cli._common import RunHooks, sim_truth

__all__ = ["SPECTRUM"]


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


def _finish(
    result: dict[str, Any],
    outcome: Any,
    args: argparse.Namespace,
    station: Any,
    cfg: Any,
    out: Path,
) -> None:
    if args.sim:
        # the natural frequency under the working drive: at the last line zoom
        at_drive = sim_truth(args, out, cfg.device, f"line_{max(cfg.harmonics)}w")
        if at_drive is not None:
            key = "f_drive_hz" if cfg.mode == "drive" else "f_sense_hz"
            result["sim_f_at_drive_hz"] = at_drive[key]
        result["sim_truth"] = _sim_truth(
            station, float(outcome.results["f_drive_hz"].value), sorted(cfg.harmonics)
        )


#: ``labgyro run spectrum``: the simulator's truth added to the JSON object.
SPECTRUM = RunHooks(finish=_finish)
