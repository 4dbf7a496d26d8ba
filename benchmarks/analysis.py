"""Analysis speed: Allan deviation against allantools on the same data; resonance fit time.

* :func:`oadev_vs_allantools`: the bare overlapping ADEV (octave τ) of labgyro and allantools.
* :func:`allan_ci_vs_allantools`: the whole estimate with 68 % confidence intervals. labgyro:
  :func:`labgyro.analysis.allan` (overlapping ADEV, per-τ noise identification, Greenhall EDF,
  χ² intervals, and also its noise-term fit and IEEE 952 read-offs). allantools, as its
  documentation does it: ``oadev``, then per τ ``autocorr_noise_id`` on the phase (white FM
  where it cannot tell, at the longest τ), ``edf_greenhall`` and ``confidence_interval``.
  Where both identify the same noise the intervals differ by design by up to ~10 %:
  labgyro models the phase of interval-mean rate samples as point samples
  (``sampled_phase``), allantools follows the paper's ``F = m`` (17 % more EDF at m = 1);
  the number of τ where the identifications differ is reported.
* :func:`fit_time`: :func:`labgyro.analysis.fit_resonance` on the fine sweep of a simulated
  :func:`procedures.run_sweep`, against the lab time that sweep took.
"""

from __future__ import annotations

import contextlib
import io
import math
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from labgyro.analysis import allan, fit_resonance, overlapping_adev, taus_for
from labgyro.run import read_run
from sim_backend import simulated_station


def _series(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.asarray(rng.standard_normal(n) + np.cumsum(rng.standard_normal(n)) * 1e-3)


def oadev_vs_allantools(n: int, seed: int = 0) -> dict[str, float]:
    """Wall seconds of labgyro's and allantools' oadev (octave taus) on ``n`` samples."""
    import allantools

    y = _series(n, seed)
    rate = 1000.0
    taus = taus_for(n, rate, "octave")
    t0 = time.perf_counter()
    ours = overlapping_adev(y, rate, taus)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, theirs, _, _ = allantools.oadev(y, rate=rate, data_type="freq", taus=ours.taus)
    t_theirs = time.perf_counter() - t0
    rel = float(np.max(np.abs(ours.dev / theirs - 1)))
    return {"labgyro_s": t_ours, "allantools_s": t_theirs, "max_rel_diff": rel}


def allan_ci_vs_allantools(n: int, seed: int = 0) -> dict[str, float]:
    """Wall seconds of an overlapping ADEV with 68 % intervals (octave τ), both libraries."""
    import allantools

    y = _series(n, seed)
    rate = 1000.0
    taus = taus_for(n, rate, "octave")
    t0 = time.perf_counter()
    ours = allan(y, rate, taus=taus, units="dps")
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    tt, dev, _, _ = allantools.oadev(y, rate=rate, data_type="freq", taus=ours.taus)
    phase = allantools.frequency2phase(y, rate)
    lo = np.empty(tt.size)
    hi = np.empty(tt.size)
    alphas = np.zeros(tt.size, dtype=int)
    for j, tau in enumerate(tt):
        m = round(float(tau) * rate)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # its "don't know" notes
                alpha = round(float(allantools.autocorr_noise_id(phase, af=m)[0]))
        except Exception:  # too few points at the longest τ: white FM, as allantools' docs
            alpha = 0
        alphas[j] = alpha
        edf = allantools.edf_greenhall(
            alpha=alpha, d=2, m=m, N=len(phase), overlapping=True, modified=False
        )
        lo[j], hi[j] = allantools.confidence_interval(dev=dev[j], edf=edf)
    t_theirs = time.perf_counter() - t0
    width = np.abs((ours.upper - ours.lower) / ours.dev / ((hi - lo) / dev) - 1)
    same = np.asarray(ours.alpha) == alphas
    return {
        "labgyro_s": t_ours,
        "allantools_s": t_theirs,
        "max_rel_diff_dev": float(np.max(np.abs(ours.dev / dev - 1))),
        "max_rel_diff_ci_width_same_id": float(np.max(width[same])) if same.any() else math.nan,
        "n_taus": int(tt.size),
        "n_noise_id_differ": int(np.count_nonzero(~same)),
    }


def fit_time(device: str = "cantilever-1", repeats: int = 200, seed: int = 2) -> dict[str, Any]:
    """Median wall time of ``fit_resonance`` on a simulated sweep's fine-sweep data."""
    from procedures import SweepConfig, run_sweep

    st = simulated_station([device], seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "s.h5"
        lab0 = st.clock.now()
        run_sweep(st, SweepConfig(device), path)
        lab = st.clock.now() - lab0
        d = read_run(path).data["sweep"]
    f = np.asarray(d["frequency"], dtype=float)
    z = np.asarray(d["x"] + 1j * d["y"])
    fit_resonance(f, z)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fit_resonance(f, z)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return {
        "device": device,
        "points": int(f.size),
        "fit_s": med,
        "fit_best_s": min(times),
        "sweep_lab_s": lab,
        "fraction_of_sweep": med / lab,
    }
