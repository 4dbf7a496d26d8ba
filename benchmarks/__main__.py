"""Run every benchmark, print the figures, and rewrite ``benchmarks/RESULTS.md``.

``python -m benchmarks`` (about a minute on 2 cores). Figures, not assertions.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from benchmarks import analysis, simulation, zero_rate
from benchmarks._machine import machine

RESULTS = Path(__file__).with_name("RESULTS.md")


def main() -> None:
    """Measure, print, write RESULTS.md."""
    rows: list[tuple[str, str, str, str]] = []
    print(f"machine: {machine()}")
    s = simulation.stream()
    rows.append(
        (
            "simulation: 1.8 kSa/s demodulator stream (cantilever-1, all noise on)",
            f"{s['ratio_median']:.0f}x median, {s['ratio_best']:.0f}x best of 5",
            "simulated s per wall s",
            ">= 500",
        )
    )
    print(rows[-1])
    for name, dev in (
        ("sweep", "cantilever-1"),
        ("sweep", "crab-leg-2"),
        ("three-omega", "cantilever-1"),
        ("three-omega", "crab-leg-2"),
        ("softening", "cantilever-1"),
    ):
        r = simulation.procedure(name, dev)
        rows.append(
            (
                f"simulation: {name} on {dev}",
                f"{r['ratio_median']:.0f}x ({r['lab_s']:.0f} s lab in {r['wall_s']:.1f} s)",
                "lab s per wall s",
                "",
            )
        )
        print(rows[-1])
    for n in (1_000_000, 10_000_000):
        a = analysis.oadev_vs_allantools(n)
        rows.append(
            (
                f"analysis: overlapping ADEV, {n:.0e} samples, octave taus",
                f"{a['labgyro_s']:.2f} s vs allantools {a['allantools_s']:.2f} s "
                f"({a['allantools_s'] / a['labgyro_s']:.1f}x), "
                f"max rel diff {a['max_rel_diff']:.1e}",
                "wall s",
                "faster than allantools",
            )
        )
        print(rows[-1])
    for dur in (600.0, 3 * 3600.0):
        z = zero_rate.recording("cantilever-1", dur)
        rows.append(
            (
                f"simulation: zero-rate {dur / 3600:.2g} h at 1.8 kSa/s (cantilever-1, PLL + AGC)",
                f"{z['lab_s'] / z['wall_s']:.0f}x ({z['wall_s']:.0f} s wall), peak RSS "
                f"{z['peak_rss_mb']:.0f} MB, file {z['file_mb']:.0f} MB, "
                f"{z['n_samples']:.3g} samples",
                "lab s per wall s",
                "peak memory independent of duration",
            )
        )
        print(rows[-1])
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Benchmark results",
        "",
        f"Measured by `python -m benchmarks` on {stamp}.",
        f"Machine: {machine()}.",
        "",
        "| figure | value | unit | target |",
        "|---|---|---|---|",
        *(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows),
        "",
    ]
    RESULTS.write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
