"""Estimation precision against the physical limit, on the simulated bench.

Resonance sweep: Monte-Carlo against the Cramér–Rao bound
----------------------------------------------------------
One default :func:`procedures.run_sweep` locates the mode (coarse search, fine sweep, fit);
then ``seeds`` sweeps of the same bench with different noise seeds are run on the *same* grid
(``center_hz`` and ``q_guess`` from that fit, no re-centring), each fitted by the product
(:func:`labgyro.analysis.fit_resonance`). Their spread is compared with the Cramér–Rao bound
of that grid:

* model: ``Z(f) = a L(f; f0, Q) + b0 + b1 (f − f_ref)``, ``L = j f f0/Q / (f0² − f² + j f f0/Q)``
  — 8 real parameters ``θ = [f0, Q, Re a, Im a, Re b0, Im b0, Re b1, Im b1]``;
* noise: white, complex Gaussian, independent between points, of known variance ``σ²`` per
  quadrature per point. ``σ²`` is the pooled ensemble variance of the points about their
  ensemble mean (``Σ_k Σ_i |Z_ki − Z̄_i|² / (2 N (K − 1))``) — the noise the simulated bench
  actually put on this sweep (detection chain, thermomechanical and frequency noise);
* truth: ``f0``, ``Q`` from the simulator (:func:`sim_backend.read_truth`: the softened
  natural frequency and its Q); ``a, b0, b1`` by linear least squares of the ensemble-mean
  sweep at that ``f0``, ``Q``;
* Fisher matrix ``F = Jᵀ J / σ²`` with ``J = ∂[Re Z; Im Z]/∂θ`` taken **numerically**
  (central differences of :func:`labgyro.analysis.resonance_model`) at the truth;
  ``CRB(θ_i) = sqrt((F⁻¹)_ii)`` — the covariance an efficient estimator reaches, which for
  known σ is the least-squares fit's covariance at the true parameters. The analytic
  :func:`labgyro.analysis.resonance_crb` is computed beside it as a check.

Figures: ``std(f0̂)/CRB(f0)`` and ``std(Q̂)/CRB(Q)`` (1.0 is the limit; 68 % interval of the
ratio from χ² with K − 1 degrees of freedom), the bias in units of the CRB, and how the
per-point noise near resonance compares with the sweep's edges (thermomechanical noise is
concentrated within a linewidth of f0, which is what would make the white model optimistic).

Tracked frequency: Allan deviation against the thermomechanical + detection limit
----------------------------------------------------------------------------------
:func:`procedures.run_track` (default drive, PLL bandwidth 10 Hz, amplitude loop on) records
the PLL oscillator frequency; its overlapping Allan deviation (fractional, ``y = δf/f0``) at
τ ≫ 1/BW is compared with the closed-loop white-FM floor set by the additive noise at the
PLL's detector. With ``S_n`` the one-sided voltage noise density at the HF2 input (V²/Hz:
HF2TA Johnson noise ``4 kB T/R_fb`` and op-amp noise ``(e_n 2π f C_port)²`` times ``G²``, plus the
HF2 input noise — the densities the simulator injects), each demodulated quadrature carries a
one-sided density ``S_n`` (Vrms units), so the detected phase noise of a tone of ``R`` Vrms
has a two-sided density

    ``S_φ = S_n / (2 R²)``  rad²/Hz,   and a τ-average has ``σ_φ²(τ) = S_n / (2 R² τ)``.

Locked, the loop turns phase into frequency through the resonator's phase slope
``dφ/df = 2Q/f0`` at f0, so ``σ_f(τ) = (f0/2Q) σ_φ(τ)``, i.e.

    ``σ_y,det(τ) = sqrt(S_n / (8 Q² R² τ))``   (white FM, ``h0 = S_n / (4 Q² R²)`` one-sided),

with ``R = |a|`` the **motional** response at f0 (Vrms; the feedthrough carries no frequency
information). The thermomechanical force noise ``4 kB T m ω0/Q`` gives, within the mode's
linewidth, displacement noise ``S_x = 4 kB T Q/(m ω0³)`` against the driven motion
``X_rms``, the same construction with ``S_n/R² → S_x/X_rms²``:

    ``σ_y,th(τ) = sqrt(kB T / (2 Q m ω0³ X_rms² τ))``   (Ekinci et al., J. Appl. Phys. 95, 2682).

The limit is ``σ_y,lim = sqrt(σ_y,det² + σ_y,th²)``, computed from the run's own locating fit
(``a``), the simulator's die (``m``, ``X_rms`` at the last poll, ``Q``, ``ω0``, ``T``) and its
noise densities. A phase detector that also sees a feedthrough ``b`` (``Z = a + b`` at f0)
measures the phase of ``Z``, which projects the noise on ``a`` with ``cos θ``,
``θ = arg a − arg Z``: it is expected at ``1/|cos θ|`` times the limit (given in the notes).
The die's own catalog frequency noise (white FM ``h0`` of the ARW, flicker, walk) is listed
beside it; it is far below this floor at these τ.

Scale factor
------------
From the rate-table run of the simulation-speed suite: the drive-mode scale factor's
uncertainty scaled to one minute of table time (``σ_SF · sqrt(T_lab / 60 s)``), against the
straight-line regression limit of the same steps when each step mean carries only the
white-FM floor above: ``σ_SF,lim = f0 sqrt(h0 / (2 T_dwell)) / sqrt(Σ (Ω_i − Ω̄)²)``.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from labgyro.analysis import edf_oadev, overlapping_adev, resonance_crb, resonance_model
from labgyro.analysis import fit_resonance as _fit
from labgyro.run import read_run
from sim_backend import read_truth, simulated_station

__all__ = ["numerical_crb", "rate_table_scale_factor", "sweep_monte_carlo", "track_adev"]

BOLTZMANN_J_PER_K = 1.380649e-23


def _std_ratio_interval(k: int, p: float = 0.683) -> tuple[float, float]:
    """Multipliers of a sample std ratio giving its two-sided ``p`` interval (χ², k − 1 dof)."""
    nu = k - 1
    lo = math.sqrt(nu / float(stats.chi2.ppf(0.5 * (1 + p), nu)))
    hi = math.sqrt(nu / float(stats.chi2.ppf(0.5 * (1 - p), nu)))
    return lo, hi


def numerical_crb(
    freq_hz: np.ndarray, theta: np.ndarray, f_ref_hz: float, sigma: float
) -> np.ndarray:
    """Cramér–Rao 1-σ bounds of ``θ = [f0, Q, Re a, Im a, Re b0, Im b0, Re b1, Im b1]``.

    ``F = Jᵀ J / σ²`` with the Jacobian of the stacked real and imaginary model by central
    differences (steps of 1e-5 of each parameter's natural scale), white noise ``σ`` per
    quadrature.
    """
    f0, q = float(theta[0]), float(theta[1])
    amp = abs(complex(theta[2], theta[3]))
    half = 0.5 * float(np.ptp(freq_hz))
    scale = np.array([f0 / q, q, amp, amp, amp, amp, amp / half, amp / half]) * 1e-5

    def model(p: np.ndarray) -> np.ndarray:
        z = resonance_model(
            freq_hz,
            p[0],
            p[1],
            complex(p[2], p[3]),
            complex(p[4], p[5]),
            complex(p[6], p[7]),
            f_ref_hz,
        )
        return np.concatenate([z.real, z.imag])

    jac = np.empty((2 * freq_hz.size, theta.size))
    for i in range(theta.size):
        dp = np.zeros(theta.size)
        dp[i] = scale[i]
        jac[:, i] = (model(theta + dp) - model(theta - dp)) / (2 * scale[i])
    # F = JᵀJ/σ², inverted through the column-scaled SVD (the columns span 10 decades)
    js = jac * scale  # derivatives with respect to p_i / scale_i: well-conditioned columns
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    cov = (vt.T / sv**2) @ vt * np.outer(scale, scale) * sigma**2
    return np.sqrt(np.diag(cov))


def _sweep_data(path: Path) -> tuple[np.ndarray, np.ndarray]:
    d = read_run(path).data["sweep"]
    return np.asarray(d["frequency"], dtype=float), np.asarray(d["x"] + 1j * d["y"])


def sweep_monte_carlo(device: str = "cantilever-1", seeds: int = 40) -> dict[str, Any]:
    """Monte-Carlo of f0 and Q from ``seeds`` sweeps on one grid, against the CRB."""
    from procedures import SweepConfig, run_sweep

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        st = simulated_station([device], seed=0)
        loc = run_sweep(st, SweepConfig(device), Path(tmp) / "locate.h5")
        cfg = SweepConfig(device, center_hz=loc.fit.f0_hz, q_guess=loc.fit.q, max_refinements=0)
        f0s, qs, f0_errs, q_errs, zs, walls = [], [], [], [], [], []
        grid: np.ndarray | None = None
        truth: dict[str, Any] = {}
        for k in range(seeds):
            st = simulated_station([device], seed=1000 + k)
            path = Path(tmp) / f"mc{k}.h5"
            t0 = time.perf_counter()
            out = run_sweep(st, cfg, path)
            walls.append(time.perf_counter() - t0)
            f, z = _sweep_data(path)
            if grid is None:
                grid = f
            elif not np.allclose(f, grid, rtol=0, atol=1e-9):
                raise RuntimeError("Monte-Carlo sweeps ran on different grids")
            f0s.append(out.fit.f0_hz)
            qs.append(out.fit.q)
            f0_errs.append(out.fit.f0_err_hz)
            q_errs.append(out.fit.q_err)
            zs.append(z)
            found = read_truth(path, device)
            truth = found.as_dict() if found is not None else {}
            path.unlink()
    assert grid is not None
    zz = np.array(zs)
    n_pts = grid.size
    z_mean = zz.mean(axis=0)
    dev = zz - z_mean
    sigma = math.sqrt(float(np.sum(np.abs(dev) ** 2)) / (2 * n_pts * (seeds - 1)))
    # truth and the linear parameters at it
    f0_t, q_t = float(truth["f0_hz"]), float(truth["q"])
    f_ref = float(np.mean(grid))
    lor = resonance_model(grid, f0_t, q_t, 1.0, 0.0, 0.0, f_ref)
    basis = np.stack([lor, np.ones_like(lor), (grid - f_ref).astype(complex)], axis=1)
    coef, *_ = np.linalg.lstsq(basis, z_mean, rcond=None)
    a, b0, b1 = (complex(c) for c in coef)
    theta = np.array([f0_t, q_t, a.real, a.imag, b0.real, b0.imag, b1.real, b1.imag])
    crb = numerical_crb(grid, theta, f_ref, sigma)
    analytic = resonance_crb(grid, f0_t, q_t, a, b0, b1, sigma)
    check = max(abs(crb[0] / analytic["f0_hz"] - 1.0), abs(crb[1] / analytic["q"] - 1.0))
    # per-point noise: within one linewidth of f0 against the outer fifth of the span
    var_pt = np.sum(np.abs(dev) ** 2, axis=0) / (2 * (seeds - 1))
    near = np.abs(grid - f0_t) <= 0.5 * f0_t / q_t
    edge = np.abs(grid - f_ref) >= 0.4 * float(np.ptp(grid))
    lo, hi = _std_ratio_interval(seeds)
    std_f0 = statistics.stdev(f0s)
    std_q = statistics.stdev(qs)
    return {
        "device": device,
        "seeds": seeds,
        "points": n_pts,
        "span_hz": float(np.ptp(grid)),
        "sigma_v": sigma,
        "noise_near_over_edges": math.sqrt(float(var_pt[near].mean() / var_pt[edge].mean())),
        "f0_true_hz": f0_t,
        "q_true": q_t,
        "std_f0_hz": std_f0,
        "std_q": std_q,
        "crb_f0_hz": float(crb[0]),
        "crb_q": float(crb[1]),
        "ratio_f0": std_f0 / float(crb[0]),
        "ratio_q": std_q / float(crb[1]),
        "ratio_ci": (lo, hi),
        "bias_f0_crb": (statistics.fmean(f0s) - f0_t) / float(crb[0]),
        "bias_q_crb": (statistics.fmean(qs) - q_t) / float(crb[1]),
        "fit_err_f0_over_crb": statistics.fmean(f0_errs) / float(crb[0]),
        "fit_err_q_over_crb": statistics.fmean(q_errs) / float(crb[1]),
        "crb_numeric_vs_analytic": check,
        "wall_per_sweep_s": statistics.fmean(walls),
        "wall_s": time.perf_counter() - t_start,
    }


def track_adev(
    device: str = "cantilever-1", duration_s: float = 60.0, seed: int = 7
) -> dict[str, Any]:
    """Allan deviation of the tracked frequency against the thermomechanical + detection
    limit (module docs)."""
    from procedures import TrackConfig, run_track
    from sim_backend import dominant_amplitudes

    st = simulated_station([device], seed=seed)
    bench: Any = st.bench
    die = bench.dies[device]
    motion: list[float] = []

    def on_poll(event: Any) -> None:  # after every append of the tracked frequencies
        if event.kind == "append" and event.name == "track":
            motion.append(dominant_amplitudes(die.x)[0])  # drive (z) axis, peak metres

    st.run_subscribers.append(on_poll)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "track.h5"
        out = run_track(st, TrackConfig(device, duration_s=duration_s), path)
        f_sw, z_sw = _sweep_data(path)
        found = read_truth(path, device)
    wall = time.perf_counter() - t0
    fit = _fit(f_sw, z_sw)
    truth: dict[str, Any] = found.as_dict() if found is not None else {}
    f0 = float(truth.get("f0_hz", fit.f0_hz))
    q = float(truth.get("q", fit.q))
    temp_k = float(truth.get("temp_c", 22.0)) + 273.15
    a = fit.amplitude
    z0 = a + fit.background_at(fit.f0_hz)
    cos_theta = abs(math.cos(np.angle(a) - np.angle(z0)))
    s_n = float(bench.hf2._noise_psd_v2_per_hz(0, f0))
    h0_det = s_n / (4.0 * q * q * abs(a) ** 2)
    x_rms = float(np.median(motion[len(motion) // 2 :])) / math.sqrt(2.0)
    w0 = 2 * math.pi * f0
    mass = float(die.params.mass_kg)
    h0_th = BOLTZMANN_J_PER_K * temp_k / (q * mass * w0**3 * x_rms**2)
    h0 = h0_det + h0_th
    # measured: fractional frequency of the PLL oscillator
    t, f = out.time_s, out.freq_hz
    rate = 1.0 / float(np.median(np.diff(t)))
    y = (f - np.mean(f)) / f0
    taus = np.array([0.1, 0.3, 1.0, 3.0])
    adev = overlapping_adev(y, rate, taus)
    lim = np.sqrt(h0 / (2.0 * adev.taus))
    ratio = adev.dev / lim
    i1 = int(np.argmin(np.abs(adev.taus - 1.0)))
    m1 = round(float(adev.taus[i1]) * rate)
    edf = float(edf_oadev(0, m1, y.size))
    ci = (
        math.sqrt(edf / float(stats.chi2.ppf(0.8415, edf))),
        math.sqrt(edf / float(stats.chi2.ppf(0.1585, edf))),
    )
    buf = die.noise.get("z")  # the die's own frequency noise (catalog ARW and BI)
    spec = getattr(getattr(buf, "gen", None), "spec", None)
    die_1s = float(spec.adev_model([adev.taus[i1]])[0]) if spec is not None else None
    return {
        "device": device,
        "duration_s": duration_s,
        "rate_hz": rate,
        "wall_s": wall,
        "taus_s": [float(x) for x in adev.taus],
        "adev": [float(x) for x in adev.dev],
        "limit": [float(x) for x in lim],
        "ratios": [float(x) for x in ratio],
        "ratio_1s": float(ratio[i1]),
        "ratio_1s_ci": (ci[0] * float(ratio[i1]), ci[1] * float(ratio[i1])),
        "h0_det": h0_det,
        "h0_th": h0_th,
        "die_adev_1s": die_1s,
        "s_n_v2_per_hz": s_n,
        "motional_v": abs(a),
        "x_rms_m": x_rms,
        "cos_theta": cos_theta,
        "expected_pll_ratio": 1.0 / cos_theta,
        "sigma_f_1s_hz": float(adev.dev[i1]) * f0,
        "f0_hz": f0,
        "q": q,
    }


def rate_table_scale_factor(fig: dict[str, Any], h0: float, f0_hz: float) -> dict[str, Any]:
    """Scale-factor uncertainty per minute of table time, from a rate-table child run.

    ``fig`` is :func:`benchmarks.simulation.protocol` ("rate-table") output; ``h0`` the
    white-FM floor (one-sided, 1/Hz) of the tracked frequency at the same drive.
    """
    res = fig["results"]
    sf = res.get("scale_factor_hz_per_dps")
    err = res.get("scale_factor_hz_per_dps_err", res.get("scale_factor_err_hz_per_dps"))
    rates = np.asarray(fig["extra"]["rates_dps"], dtype=float)
    dwell = float(fig["extra"]["dwell_s"])
    lab_min = float(fig["lab_s"]) / 60.0
    sxx = float(np.sum((rates - rates.mean()) ** 2))
    sigma_step = f0_hz * math.sqrt(h0 / (2.0 * dwell))
    limit = sigma_step / math.sqrt(sxx)
    nominal = 1.0 / 360.0  # κ/360 Hz per °/s per mode, κ = 1 (catalog angular gain)
    out: dict[str, Any] = {
        "sf_hz_per_dps": sf,
        "sf_err_hz_per_dps": err,
        "lab_min": lab_min,
        "steps": int(rates.size),
        "dwell_s": dwell,
        "limit_hz_per_dps": limit,
        "nominal_sf_hz_per_dps": nominal,
    }
    if err is not None:
        out["err_per_min_hz_per_dps"] = float(err) * math.sqrt(lab_min)
        out["err_per_min_ppm_nominal"] = float(err) * math.sqrt(lab_min) / nominal * 1e6
        out["ratio"] = float(err) / limit
    return out
