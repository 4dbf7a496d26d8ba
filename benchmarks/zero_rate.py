"""Zero-rate recording: wall time and peak memory of long PLL recordings at 1.8 kSa/s.

Each duration runs in a fresh process (:func:`benchmarks._child.peak_rss_mb`: the peak
resident memory of that process alone): a bounded-memory recording has the same peak for
10 minutes and for 3 hours.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = """
import json, sys, time
from benchmarks._child import peak_rss_mb
from sim_backend import simulated_station
from procedures import ZeroRateConfig, run_zero_rate
dev, dur, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
st = simulated_station([dev], seed=1)
t0 = time.perf_counter()
res = run_zero_rate(st, ZeroRateConfig(dev, duration_s=dur, rate_hz=1800.0), out)
wall = time.perf_counter() - t0
rss = peak_rss_mb()
print(json.dumps({"wall_s": wall, "lab_s": st.clock.now(), "peak_rss_mb": rss,
                  "n_samples": res.results["n_samples"].value, "file_mb": 0}))
"""


def recording(device: str, duration_s: float) -> dict[str, float]:
    """One zero-rate run of ``duration_s`` in a child process: wall, lab, peak RSS, file size."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "z.h5"
        proc = subprocess.run(
            [sys.executable, "-c", _CHILD, device, str(duration_s), str(out)],
            capture_output=True,
            text=True,
            check=True,
            cwd=Path(__file__).resolve().parent.parent,
        )
        fig: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
        fig["file_mb"] = out.stat().st_size / 1e6
    return fig
