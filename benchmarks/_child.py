"""Run one protocol on a fresh simulated bench in a child process; report time and memory.

``python -m benchmarks._child '{"protocol": "sweep", "device": "cantilever-1"}'`` prints one
JSON line: ``lab_s`` (simulated lab time of the run), ``wall_s`` (wall time of the run only,
imports and bench construction excluded), ``peak_rss_mb`` (:func:`peak_rss_mb`: the peak
resident memory of this interpreter alone, a fresh one per protocol, so the figure is that
protocol's peak), the procedure's plain ``results`` and ``extra`` figures. Protocol
``baseline`` builds the bench and returns: the peak memory every other protocol starts from.

:func:`run_child` runs it and parses the line; the JSON also carries ``skipped`` (a reason)
when a protocol is not registered (or its module does not import).
"""

from __future__ import annotations

import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["peak_rss_mb", "run_child"]


def peak_rss_mb() -> float:
    """Peak resident memory (MB) of this process since its interpreter started.

    ``VmHWM`` of ``/proc/self/status``: the high-water mark of this process's own address
    space, which ``exec`` starts afresh. ``getrusage(RUSAGE_SELF).ru_maxrss`` is not that
    figure on Linux: the kernel carries the parent's resident size at the ``fork``/``vfork``
    into the child's ``ru_maxrss`` across the ``exec``, so a child started by a parent
    holding 1.2 GB reports at least 1.2 GB, whatever it ran (every memory row of
    ``benchmarks/RESULTS.md`` §1 once read 1214 MB, the benchmark process's own peak).
    Falls back to ``ru_maxrss`` where ``/proc`` has no ``VmHWM`` (not Linux).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """JSON-able copy: numbers and strings only, NaN/inf to None."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, bool | int | str) or v is None:
            out[k] = v
        elif isinstance(v, float):
            out[k] = v if math.isfinite(v) else None
    return out


def _station(spec: dict[str, Any]) -> Any:
    from sim_backend import simulated_station  # here: peak_rss_mb's importers need no bench

    proto = spec["protocol"]
    devices = spec.get("devices") or [spec.get("device", "cantilever-1")]
    return simulated_station(
        devices,
        seed=int(spec.get("seed", 2)),
        table=proto == "rate-table",
        hotplate=proto == "thermal",
        hf2_options=("PLL", "PID", "MF") if spec.get("circular") else ("PLL", "PID"),
    )


def _run(spec: dict[str, Any], station: Any, out: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run the protocol; (plain results, extra figures)."""
    from labgyro.run import results_json
    from procedures import get_procedure

    proto = spec["protocol"]
    dev = spec.get("device", "cantilever-1")
    extra: dict[str, Any] = {}
    if proto == "baseline":
        return {}, extra
    if proto == "sweep":
        from procedures import SweepConfig, run_sweep

        return results_json(run_sweep(station, SweepConfig(dev), out).results), extra
    if proto == "three-omega":
        from procedures import ThreeOmegaConfig, run_three_omega

        r3 = results_json(
            run_three_omega(station, ThreeOmegaConfig(dev), out).results, groups=("drive", "sense")
        )
        flat3 = {f"{m}.{k}": v for m, d in r3.items() if isinstance(d, dict) for k, v in d.items()}
        return flat3, extra
    if proto == "softening":
        from procedures import SofteningConfig, run_softening

        return results_json(run_softening(station, SofteningConfig(dev), out).results), extra
    if proto == "rate-table":
        rt = get_procedure(proto)
        rates = tuple(float(r) for r in spec["rates_dps"]) if "rates_dps" in spec else None
        kw: dict[str, Any] = {} if rates is None else {"rates_dps": rates}
        if "drive_vpp" in spec:
            kw["drive_vpp"] = float(spec["drive_vpp"])
        if spec.get("circular"):
            # matched modes under the pure-AC drive, as `--mismatch-hz 0 --drive circular`
            kw["drive"] = "circular"
            a = rt.config_for(dev).circular_vpk
            station.bench.set_circular_mismatch(dev, 0.0, bottom_vpk=a)
        cfg = rt.config_for(dev, **kw)
        o = rt.run(station, cfg, out)
        extra["rates_dps"] = [float(r) for r in cfg.rates_dps]
        extra["dwell_s"] = cfg.dwell_s
        extra["bandwidth_hz"] = cfg.bandwidth_hz
        return results_json(o.results), extra
    if proto == "thermal":
        th = get_procedure(proto)
        cfg_t = th.config(devices=tuple(spec["devices"]))
        ot = th.run(station, cfg_t, out)
        extra["plateaus_c"] = [float(t) for t in cfg_t.temps_c]
        extra["dwell_s"] = cfg_t.dwell_s
        flat = {f"{d}.{k}": v for d, dd in ot.devices.items() for k, v in dd.items()}
        return flat, extra
    raise ValueError(f"unknown protocol {proto!r}")


def _importable(proto: str) -> str | None:
    """None when the protocol is registered (or is the baseline), else why not."""
    if proto == "baseline":
        return None
    try:
        from procedures import get_procedure

        get_procedure(proto)
    except Exception as exc:  # anything a half-written module raises
        return f"{type(exc).__name__}: {exc}"
    return None


def main(argv: list[str]) -> None:
    """Child entry point: run the spec given as JSON in ``argv[0]``, print one JSON line."""
    spec = json.loads(argv[0])
    why = _importable(spec["protocol"])
    if why is not None:
        print(json.dumps({"skipped": why}))
        return
    station = _station(spec)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run.h5"
            lab0 = station.clock.now()
            t0 = time.perf_counter()
            results, extra = _run(spec, station, out)
            wall = time.perf_counter() - t0
            lab = station.clock.now() - lab0
            size = out.stat().st_size if out.exists() else 0
    finally:
        close = getattr(station.bench, "close", None)
        if close is not None:
            close()
    rss = peak_rss_mb()
    print(
        json.dumps(
            {
                "lab_s": lab,
                "wall_s": wall,
                "peak_rss_mb": rss,
                "file_mb": size / 1e6,
                "results": _plain(results),
                "extra": extra,
            }
        )
    )


def run_child(spec: dict[str, Any], timeout_s: float = 900.0) -> dict[str, Any]:
    """Run ``spec`` in a fresh interpreter and return its JSON line (``skipped`` if so).

    A child that fails returns ``{"error": last line of its stderr}``.
    """
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks._child", json.dumps(spec)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
        cwd=Path(__file__).resolve().parent.parent,
    )
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        err = proc.stderr.strip().splitlines()
        return {"error": err[-1] if err else f"exit code {proc.returncode}"}
    fig: dict[str, Any] = json.loads(lines[-1])
    return fig


if __name__ == "__main__":
    main(sys.argv[1:])
