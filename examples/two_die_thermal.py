"""The thesis's temperature protocol on two dies at once (devices 1 and 2).

    python examples/two_die_thermal.py [--quick]

Both dies on the simulated hot plate, on the HF2's two output/input pairs; plateaus from
22 to 110 °C (``--quick``: three plateaus, short dwell); f0 and Q per plateau and the TCF of
each die against Table 6.4.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from procedures import ThermalConfig, run_thermal
from sim_backend import simulated_station


def main(quick: bool = False) -> dict[str, dict[str, object]]:
    devices = ("cantilever-1", "crab-leg-2")
    temps = (
        (22.0, 60.0, 100.0)
        if quick
        else (22.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0)
    )
    cfg = ThermalConfig(devices=devices, temps_c=temps, dwell_s=120.0 if quick else 25 * 60.0)
    # the dies in the state the protocol's drive is set for (Table 6.4's aged dies), as
    # `labgyro run thermal --sim` builds them
    station = simulated_station(list(devices), seed=3, hotplate=True, q_state=cfg.q_state)
    out = Path(tempfile.mkdtemp()) / "thermal.h5"
    outcome = run_thermal(station, cfg, out)
    print(f"file: {out}; lab time {outcome.lab_time_s / 3600:.2f} h")
    for dev, d in outcome.devices.items():
        print(f"{dev:>14}: TCF {d['tcf_ppm_per_c']:.3f} ± {d['tcf_err_ppm_per_c']:.3f} ppm/°C")
    return outcome.devices


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
