"""Analysis of an existing run file: read it, re-fit, Allan deviation of a series.

    python examples/analyze_existing_file.py FILE.h5
    python examples/analyze_existing_file.py --demo     # makes a short zero-rate file first

Any run file opens with :func:`labgyro.run.read_run` (settings, data, results, status —
``interrupted`` for a killed run). A zero-rate file's tracked frequency goes through
:func:`labgyro.analysis.allan` as any series would.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from labgyro.analysis import allan
from labgyro.run import read_run
from sim_backend import simulated_station


def demo_file() -> Path:
    from procedures import ZeroRateConfig, run_zero_rate

    out = Path(tempfile.mkdtemp()) / "zero-rate.h5"
    run_zero_rate(
        simulated_station(["crab-leg-2"], seed=2),
        # 1w: the compiled loop's scheme (the thesis's default 3w runs on the slower open-loop
        # path until the compiled 3ω loop lands)
        ZeroRateConfig("crab-leg-2", duration_s=60.0, scheme="1w"),
        out,
    )
    return out


def main(path: Path) -> dict[str, object]:
    rf = read_run(path)
    print(f"{path}: {rf.procedure} on {rf.sample.get('name')}, status {rf.status}")
    for k, v in sorted(rf.results.items()):
        print(f"  {k:>32}: {v}")
    out: dict[str, object] = {"procedure": rf.procedure, "status": rf.status}
    if "blocks" in rf.data:
        f = rf.data["blocks"]["frequency"]
        t = rf.data["blocks"]["time"]
        sf = float(rf.results["scale_factor_hz_per_dps"].value)
        res = allan(f, 1.0 / float(t[1] - t[0]), units="hz", scale_factor_hz_per_dps=sf)
        d = res.to_dict()
        print(
            f"  Allan: ARW {d['arw_deg_per_sqrt_h']} deg/sqrt(h), "
            f"B {d['bias_instability_deg_per_h']} deg/h"
        )
        out["allan"] = d
    return out


if __name__ == "__main__":
    main(demo_file() if "--demo" in sys.argv or len(sys.argv) < 2 else Path(sys.argv[1]))
