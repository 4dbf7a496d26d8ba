"""Shared machinery of the resonance procedures: locate a mode, sweep across it, fit it.

A *probe* describes how a mode is excited and read: which HF2 output drives which electrode
(and so which oscillator sets the drive frequency), which input and demodulator read the die
current, and at which harmonic the motion appears — 1 for the DC-bias method (drive at ω0,
force 2·Vdc·Vac at ω0, motional current at 1ω), 3 for the single-port pure-AC method (drive at
ω0/2, force at ω0, motional current at 3ω_a). Frequencies in this module are *mechanical*
(the frequency of the motion): the oscillator runs at ``f_mech / divisor``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from drivers.zurich import SweepResult, SweepSettings
from labgyro.analysis import ResonanceFit, fit_resonance
from labgyro.run import DataStream, Result, Run
from labgyro.station import Station
from procedures.blocks._overload import overload_context
from procedures.blocks._probe import SWEEP_FIELDS, Probe, capacitance_from_1w, mech_freq

__all__ = [
    "append_sweep",
    "coarse_search",
    "edge_background",
    "fine_sweep",
    "fit_model_results",
    "fit_results",
    "locate_mode",
    "mean_complex",
    "search_range_hz",
    "sweep_stream",
    "timing",
]


def timing(f0_hz: float, q: float, inaccuracy: float) -> tuple[float, float, float]:
    """(tc_s, settle_s, rate_hz) for a mode of resonance ``f0_hz`` and quality ``q``.

    The filter is a quarter of the mode's amplitude decay time ``τ = Q/(π f0)`` and every
    point waits until the mechanical transient has decayed to ``inaccuracy``.
    """
    tau = q / (math.pi * f0_hz)
    tc = min(1.0, max(1e-5, tau / 4.0))
    settle = tau * math.log(1.0 / inaccuracy)
    rate = min(230e3, max(1800.0, 4.0 / tc))
    return tc, settle, rate


def _configure(station: Station, probe: Probe, f_mech: float, q: float, inacc: float) -> float:
    tc, settle, rate = timing(f_mech, q, inacc)
    hf2 = station.hf2
    hf2.configure_demod(
        probe.demod,
        input=probe.input,
        osc=probe.osc,
        tc_s=tc,
        rate_hz=rate,
        harmonic=probe.harmonic,
        order=probe.order,
    )
    if probe.feedthrough_demod is not None:
        hf2.configure_demod(
            probe.feedthrough_demod,
            input=probe.input,
            osc=probe.osc,
            tc_s=tc,
            rate_hz=rate,
            harmonic=1,
            order=probe.order,
        )
    return settle


def _sweep(
    station: Station,
    probe: Probe,
    lo_mech: float,
    hi_mech: float,
    points: int,
    *,
    settle_s: float,
    inaccuracy: float,
    avg_samples: int,
    avg_tc: float,
    progress: Callable[[float], None] | None,
) -> dict[int, SweepResult]:
    extra = () if probe.feedthrough_demod is None else (probe.feedthrough_demod,)
    with overload_context(station, probe.output, probe.input):
        res = _sweep_multi(
            station,
            probe,
            lo_mech,
            hi_mech,
            points,
            extra,
            settle_s=settle_s,
            inaccuracy=inaccuracy,
            avg_samples=avg_samples,
            avg_tc=avg_tc,
            progress=progress,
        )
    return {d: loops[0] for d, loops in res.items()}


def _sweep_multi(
    station: Station,
    probe: Probe,
    lo_mech: float,
    hi_mech: float,
    points: int,
    extra: tuple[int, ...],
    *,
    settle_s: float,
    inaccuracy: float,
    avg_samples: int,
    avg_tc: float,
    progress: Callable[[float], None] | None,
) -> dict[int, list[SweepResult]]:
    return station.hf2.sweep_multi(
        SweepSettings(
            lo_mech / probe.divisor,
            hi_mech / probe.divisor,
            points,
            demod=probe.demod,
            osc=probe.osc,
            settle_s=settle_s,
            settle_inaccuracy=inaccuracy,
            avg_samples=avg_samples,
            avg_tc=avg_tc,
            extra_demods=extra,
        ),
        progress=progress,
    )


def edge_background(freq: np.ndarray, z: np.ndarray, frac: float = 0.1) -> np.ndarray:
    """Linear complex background through the first and last ``frac`` of a sweep."""
    n = max(2, int(len(freq) * frac))
    idx = np.r_[0:n, len(freq) - n : len(freq)]
    coef = np.polyfit(freq[idx] - freq.mean(), z[idx], 1)
    return np.asarray(np.polyval(coef, freq - freq.mean()))


def coarse_search(
    station: Station,
    probe: Probe,
    lo_mech: float,
    hi_mech: float,
    q_guess: float,
    *,
    progress: Callable[[float], None] | None = None,
) -> tuple[dict[int, SweepResult], float]:
    """Sweep ``[lo, hi]`` at half a nominal linewidth per point; return data and the peak."""
    f_mid = 0.5 * (lo_mech + hi_mech)
    lw = f_mid / q_guess
    n = int(min(2000, max(41, math.ceil((hi_mech - lo_mech) / (lw / 2)))))
    settle = _configure(station, probe, f_mid, q_guess, math.exp(-3))
    station.hf2.set_oscillator(probe.osc, lo_mech / probe.divisor)
    station.clock.sleep(settle)
    res = _sweep(
        station,
        probe,
        lo_mech,
        hi_mech,
        n,
        settle_s=settle,
        inaccuracy=0.05,
        avg_samples=1,
        avg_tc=2.0,
        progress=progress,
    )
    main = res[probe.demod]
    f = mech_freq(main, probe)
    motional = np.abs(main.z_v - edge_background(f, main.z_v))
    return res, float(f[int(np.argmax(motional))])


def fine_sweep(
    station: Station,
    probe: Probe,
    center_mech: float,
    q_guess: float,
    *,
    points: int,
    span_linewidths: float,
    inaccuracy: float,
    avg_tc: float,
    max_refinements: int,
    where: str,
    progress: Callable[[float], None] | None = None,
) -> tuple[ResonanceFit, dict[int, SweepResult]]:
    """Sweep ``span_linewidths`` linewidths around ``center_mech`` and fit; re-centre and
    re-span (up to ``max_refinements`` times) while the fit disagrees with the assumptions."""
    lw = center_mech / q_guess
    center = center_mech
    fit: ResonanceFit | None = None
    res: dict[int, SweepResult] = {}
    for attempt in range(max_refinements + 1):
        half = 0.5 * span_linewidths * lw
        settle = _configure(station, probe, center, center / lw, inaccuracy)
        lo = max(1.0, center - half)
        station.hf2.set_oscillator(probe.osc, lo / probe.divisor)
        station.clock.sleep(settle)
        res = _sweep(
            station,
            probe,
            lo,
            center + half,
            points,
            settle_s=settle,
            inaccuracy=inaccuracy,
            avg_samples=8,
            avg_tc=avg_tc,
            progress=progress,
        )
        main = res[probe.demod]
        try:
            fit = fit_resonance(mech_freq(main, probe), main.z_v)
        except ValueError as exc:
            raise ValueError(
                f"{where}: no resonance found around {center:.1f} Hz ({exc}); check the "
                "wiring, raise the drive, or give q_guess / center_hz"
            ) from exc
        new_lw = fit.f0_hz / fit.q
        good = 0.5 < new_lw / lw < 2.0 and abs(fit.f0_hz - center) < 0.25 * half
        if good or attempt == max_refinements:
            break
        center, lw = fit.f0_hz, new_lw
    assert fit is not None
    return fit, res


def append_sweep(stream: DataStream, res: SweepResult, probe: Probe) -> None:
    """Append a sweep to an NXdata stream of :data:`SWEEP_FIELDS`."""
    stream.append(
        frequency=mech_freq(res, probe),
        r=res.r_v,
        x=res.x_v,
        y=res.y_v,
        phase=res.phase_rad,
        x_std=res.x_std_v,
        y_std=res.y_std_v,
        count=res.count,
    )


def fit_results(
    fit: ResonanceFit, *, vac_pk_v: float | None, transimpedance_v_per_a: float
) -> dict[str, Result]:
    """Results of a resonance fit, with units, as written to the run file.

    ``vac_pk_v`` given: the fit's background is the 1ω feedthrough (DC-bias method) and
    yields the port capacitance.
    """
    out = {
        "f0_hz": Result(fit.f0_hz, "Hz", fit.f0_err_hz),
        "q": Result(fit.q, "1", fit.q_err),
        "linewidth_hz": Result(fit.f0_hz / fit.q, "Hz"),
        "amplitude_v": Result(abs(fit.amplitude), "V"),
        "residual_rms_v": Result(fit.residual_rms, "V"),
        "n_points": Result(fit.n_points, "1"),
    }
    if vac_pk_v is not None:
        bg = fit.background_at(fit.f0_hz)
        cp = capacitance_from_1w(bg, fit.f0_hz, vac_pk_v, transimpedance_v_per_a)
        cov = fit.covariance
        var_b = float(cov[4, 4] + cov[5, 5]) / 2.0
        out["cp_f"] = Result(cp, "F", cp * math.sqrt(var_b) / max(abs(bg), 1e-300))
        out["background_v"] = Result(abs(bg), "V")
    return out


def fit_model_results(fit: ResonanceFit, group: str) -> dict[str, Result]:
    """The fitted model of the sweep in NXdata ``group``, as results ``model_<group>_*``.

    Every parameter of the model (f0, Q, the complex amplitude, background and background
    slope, the background's reference frequency) and the residual RMS: enough for a report
    to draw the fit and its residuals from the file without refitting (without SciPy).
    """
    p = f"model_{group}_"
    a, b0, b1 = fit.amplitude, fit.background, fit.background_slope_per_hz
    return {
        f"{p}f0_hz": Result(fit.f0_hz, "Hz", fit.f0_err_hz),
        f"{p}q": Result(fit.q, "1", fit.q_err),
        f"{p}amplitude_re_v": Result(a.real, "V"),
        f"{p}amplitude_im_v": Result(a.imag, "V"),
        f"{p}background_re_v": Result(b0.real, "V"),
        f"{p}background_im_v": Result(b0.imag, "V"),
        f"{p}background_slope_re_v_per_hz": Result(b1.real, "V/Hz"),
        f"{p}background_slope_im_v_per_hz": Result(b1.imag, "V/Hz"),
        f"{p}f_ref_hz": Result(fit.f_ref_hz, "Hz"),
        f"{p}residual_rms_v": Result(fit.residual_rms, "V"),
        f"{p}n_points": Result(fit.n_points, "1"),
    }


def mean_complex(values: Sequence[complex]) -> complex:
    """Mean of complex values (helper for readability)."""
    return complex(np.mean(np.asarray(values)))


def search_range_hz(
    spec_sweep_hz: tuple[float, float], f0_hz: float, q: float
) -> tuple[float, float]:
    """The coarse-search range: the catalog's sweep range, widened to ±5 linewidths of f0."""
    lw = f0_hz / q
    return max(1.0, min(spec_sweep_hz[0], f0_hz - 5 * lw)), max(spec_sweep_hz[1], f0_hz + 5 * lw)


def locate_mode(
    station: Station,
    probe: Probe,
    sweep_hz: tuple[float, float],
    f0_guess_hz: float,
    q_guess: float,
    *,
    points: int = 121,
    where: str = "",
    avg_tc: float = 10.0,
) -> tuple[ResonanceFit, dict[int, SweepResult]]:
    """Coarse search then fine sweep (1e-3 settling, ``avg_tc`` filter time constants of
    averaging per point): the fitted mode.

    The drive must already be on; the oscillator is moved by the sweeps.
    """
    lo, hi = search_range_hz(sweep_hz, f0_guess_hz, q_guess)
    _, center = coarse_search(station, probe, lo, hi, q_guess)
    return fine_sweep(
        station,
        probe,
        center,
        q_guess,
        points=points,
        span_linewidths=10.0,
        inaccuracy=1e-3,
        avg_tc=avg_tc,
        max_refinements=2,
        where=where,
    )


def sweep_stream(run: Run, name: str, title: str) -> DataStream:
    """An NXdata group of :data:`SWEEP_FIELDS` (signal R against frequency)."""
    return run.create_data(name, SWEEP_FIELDS, signal="r", axes=["frequency"], title=title)
