"""A rate-table run with a custom rate list, written against the Python API.

    python examples/custom_rate_list.py [--quick]

On the simulated bench (the dies sit on the simulated ARMS-200): both modes tracked, a
rate list of the scientist's choosing, the scale factor, nonlinearity and split model.
Replace ``simulated_station(...)`` by ``Station.from_file("bench.yaml")`` for the lab.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from procedures import RateTableConfig, run_rate_table
from sim_backend import simulated_station


def main(quick: bool = False) -> dict[str, object]:
    rates = (0, 300, 600, 900, 600, 300, 0, -300, -600, -900, -600, -300, 0)
    if quick:
        rates = (0, 750, 1500, 750, 0, -750, -1500, -750, 0)
    station = simulated_station(["cantilever-1"], seed=7, table=True)
    out = Path(tempfile.mkdtemp()) / "rate-table.h5"
    cfg = RateTableConfig("cantilever-1", rates_dps=tuple(float(r) for r in rates),
                          dwell_s=1.0 if quick else 3.0, dual=True)  # fmt: skip
    outcome = run_rate_table(station, cfg, out)
    r = outcome.results  # name -> Result(value, units, error), as read_run(out) gives them
    print(f"file: {out}")
    for key in ("scale_factor_hz_per_dps", "angular_gain", "mismatch_hz", "max_rate_dps"):
        res = r[key]
        err = "" if res.error is None else f" ± {res.error:.3g}"
        print(f"{key:>26}: {res.value}{err} {res.units or ''}")
    return {k: v.value for k, v in r.items()}


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
