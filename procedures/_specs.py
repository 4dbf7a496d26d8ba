"""The registry entries: one :class:`~procedures.ProcedureSpec` per procedure.

Each entry names the procedure as the CLI and the run file do, its config (whose fields carry
the command-line metadata and the only copy of the defaults), its run and re-analysis
functions, the station instruments it needs and its main result keys with their units.
Each entry is a function that imports its protocol module and builds the spec, declared with
:func:`~procedures.declare_procedure`: the spec is built on first use, so importing this
module imports no protocol and ``get_procedure(name)`` imports that procedure's only (a
report of one run file). Adding a procedure: its protocol module, one entry here (see
docs/architecture.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labgyro.analysis import analyze_rate_table, rate_table_warnings
from labgyro.catalog import CatalogError
from labgyro.catalog import device as catalog_device
from labgyro.run import RunFile, results_json
from procedures._registry import ProcedureSpec, declare_procedure

__all__ = ["analyze_rate_table_run"]


def analyze_rate_table_run(rf: RunFile) -> dict[str, Any]:
    """Re-fit a rate-table run file from its per-step means (the ``steps`` group).

    Raises
    ------
    ValueError
        Fewer than 3 completed rate steps in the file.
    """
    st = rf.data.get("steps")
    if not st or len(st.get("rate", [])) < 3:
        raise ValueError(f"{rf.path}: fewer than 3 completed rate steps in the file")
    res = analyze_rate_table(
        st["rate"],
        st["frequency"],
        st.get("frequency_sense"),
        f_drive_err_hz=st.get("frequency_err"),
        f_sense_err_hz=st.get("frequency_sense_err"),
        direction=st.get("direction"),
    )
    out: dict[str, Any] = res.to_dict()
    out["warnings"] = _rate_table_rederived_warnings(rf, res, st)
    return out


def _rate_table_rederived_warnings(rf: RunFile, res: Any, steps: dict[str, Any]) -> list[str]:
    """The validity checks the run made (``rate_table_warnings``), re-derived from the file:
    the drive from its settings, the linewidth and angular gain from the catalog record of
    its die, the unlocked time from the steps' ``unlocked_s`` (issue 16: the re-analysis
    carries the same warnings as the run)."""
    dev = str(rf.sample.get("id") or rf.sample.get("name") or rf.settings.get("device") or "")
    try:
        spec = catalog_device(dev)
    except CatalogError:
        return [f"device {dev!r} not in the catalog: validity not re-derived"]
    mode = spec.mode("drive")
    gain = spec.gyro.get("angular_gain")
    unlocked = steps.get("unlocked_s")
    return rate_table_warnings(
        res,
        drive=str(rf.settings.get("drive") or "linear"),
        linewidth_hz=mode.f0_hz / mode.q_initial,
        angular_gain=float(gain) if gain else None,
        unlocked_s=float(np.nansum(unlocked)) if unlocked is not None else 0.0,
    )


def _softening_results(outcome: Any, device: str) -> dict[str, Any]:
    """The results and the per-step series (``f0_vs_vdc``)."""
    return {**results_json(outcome.results), "f0_vs_vdc": outcome.f0_vs_vdc}


def _thermal_results(outcome: Any, device: str) -> dict[str, Any]:
    """One die's thermal results, with that die's warnings (``thermal_warnings``)."""
    res = dict(outcome.devices.get(device, {}))
    from procedures._thermal import thermal_warnings

    res["warnings"] = thermal_warnings({device: res})
    return res


_HF2 = frozenset({"hf2"})


def _sweep() -> ProcedureSpec:
    """The spec of ``sweep`` (imports its protocol module)."""
    from procedures._sweep import SweepConfig, analyze_sweep, run_sweep

    return ProcedureSpec(
        "sweep",
        SweepConfig,
        run_sweep,
        analyze_sweep,
        _HF2,
        {"f0_hz": "Hz", "q": "", "cp_f": "F", "linewidth_hz": "Hz"},
        help="resonance sweep: f0, Q, Cp",
        result_groups=("model",),  # the fitted models, for drawing (model_<group>_*)
    )


declare_procedure("sweep", _sweep)


def _three_omega() -> ProcedureSpec:
    """The spec of ``three-omega`` (imports its protocol module)."""
    from procedures._three_omega import ThreeOmegaConfig, analyze_three_omega, run_three_omega

    return ProcedureSpec(
        "three-omega",
        ThreeOmegaConfig,
        run_three_omega,
        analyze_three_omega,
        _HF2,
        {"drive.f0_hz": "Hz", "drive.q": "", "drive.cp_f": "F", "sense.f0_hz": "Hz", "sense.q": ""},
        help="single-port 3ω: f0, Q, Cp of drive and sense",
        result_groups=("drive", "sense"),
    )


declare_procedure("three-omega", _three_omega)


def _softening() -> ProcedureSpec:
    """The spec of ``softening`` (imports its protocol module)."""
    from procedures._softening import SofteningConfig, analyze_softening, run_softening

    return ProcedureSpec(
        "softening",
        SofteningConfig,
        run_softening,
        analyze_softening,
        _HF2,
        {"pull_in_estimate_v": "V", "f0_unbiased_hz": "Hz", "max_vdc_v": "V"},
        help="resonance vs DC bias, pull-in estimate",
        results_of=_softening_results,
    )


declare_procedure("softening", _softening)


def _ringdown() -> ProcedureSpec:
    """The spec of ``ringdown`` (imports its protocol module)."""
    from procedures._ringdown import RingdownConfig, analyze_ringdown, run_ringdown

    return ProcedureSpec(
        "ringdown",
        RingdownConfig,
        run_ringdown,
        analyze_ringdown,
        _HF2,
        {"q": "", "f0_hz": "Hz", "q_sweep": ""},
        help="free-decay Q and f0",
        result_groups=("model",),  # the fitted models, for drawing (model_<group>_*)
    )


declare_procedure("ringdown", _ringdown)


def _track() -> ProcedureSpec:
    """The spec of ``track`` (imports its protocol module)."""
    from procedures._track import TrackConfig, run_track

    return ProcedureSpec(
        "track",
        TrackConfig,
        run_track,
        None,
        _HF2,
        {
            "f_drive_hz": "Hz",
            "f_sense_hz": "Hz",
            "locked": "",
            "lock_time_s": "s",
            "pll_bandwidth_hz": "Hz",
            "amplitude_v": "V",
        },
        help="lock the PLL on the drive mode and record its frequency",
        result_groups=("model",),  # the fitted models, for drawing (model_<group>_*)
    )


declare_procedure("track", _track)


def _rate_table() -> ProcedureSpec:
    """The spec of ``rate-table`` (imports its protocol module)."""
    from procedures._rate_table import RateTableConfig, run_rate_table

    return ProcedureSpec(
        "rate-table",
        RateTableConfig,
        run_rate_table,
        analyze_rate_table_run,
        frozenset({"hf2", "table"}),
        {
            "scale_factor_hz_per_dps": "Hz/(deg/s)",
            "nonlinearity_ppm_fs": "ppm",
            "nonlinearity_pct_output": "%",
            "asymmetry_ppm": "ppm",
            "angular_gain": "",
            "mismatch_hz": "Hz",
        },
        help="cyclic rate steps on the rate table: scale factor, nonlinearity, split model",
        description=(
            "Lock the PLL(s) at rest, step the rate table through the rate list (default "
            "0 → +1500 → 0 → −1500 → 0 °/s in 250 °/s steps), record the tracked "
            "frequencies for a dwell per step, fit scale factor, nonlinearity, asymmetry, "
            "hysteresis and (with --dual) the split model."
        ),
    )


declare_procedure("rate-table", _rate_table)


def _thermal() -> ProcedureSpec:
    """The spec of ``thermal`` (imports its protocol module)."""
    from procedures._thermal import ThermalConfig, analyze_thermal_run, run_thermal

    return ProcedureSpec(
        "thermal",
        ThermalConfig,
        run_thermal,
        analyze_thermal_run,
        frozenset({"hf2", "plate"}),
        {"tcf_ppm_per_c": "ppm/°C", "f0_hz": "Hz", "q": "", "temp_c": "°C"},
        help="temperature plateaus on the hot plate: f0, Q and TCF of one or two dies",
        description=(
            "Heat the plate through the plateaus (default 22, 30, 40, ..., 110 °C), dwell at "
            "each (default 25 min, or less with --settle), sweep and fit each die, then fit "
            "f(T) and Q(T): TCF in ppm/°C with its error. The heater is switched off on "
            "every exit path."
        ),
        results_of=_thermal_results,
    )


declare_procedure("thermal", _thermal)


def _spectrum() -> ProcedureSpec:
    """The spec of ``spectrum`` (imports its protocol module)."""
    from procedures._spectrum import SpectrumConfig, analyze_spectrum, run_spectrum

    return ProcedureSpec(
        "spectrum",
        SpectrumConfig,
        run_spectrum,
        analyze_spectrum,
        frozenset({"hf2", "spectrum"}),
        {"f_drive_hz": "Hz", "f0_hz": "Hz", "q": "", "3w_power_dbm": "dBm", "3w_dbc": "dBc"},
        help="harmonics (1ω, 3ω, 5ω) of the single-port current on the spectrum analyzer",
        description=(
            "Locate the mode with the 3ω method, drive it at half its resonance at a safe "
            "amplitude, read the 1ω, 3ω and 5ω lines with the HF2 and measure every harmonic "
            "on the N9010A (overview trace plus one zoom per line, marker to peak)."
        ),
    )


declare_procedure("spectrum", _spectrum)


def _zero_rate() -> ProcedureSpec:
    """The spec of ``zero-rate`` (imports its protocol module)."""
    from procedures._zero_rate import ZeroRateConfig, run_zero_rate

    return ProcedureSpec(
        "zero-rate",
        ZeroRateConfig,
        run_zero_rate,
        None,
        _HF2,
        {
            "arw_deg_per_sqrt_h": "deg/sqrt(h)",
            "bias_stability_sigma_min_deg_per_h": "deg/h",
            "bias_instability_tau_s": "s",
            "f_drive_hz": "Hz",
            "locked": "",
        },
        help="PLL-track at rest for a long time, stream to HDF5, Allan analysis",
    )


declare_procedure("zero-rate", _zero_rate)


def _match_modes() -> ProcedureSpec:
    """The spec of ``match-modes`` (imports its protocol module)."""
    from procedures._match_modes import MatchModesConfig, run_match_modes

    return ProcedureSpec(
        "match-modes",
        MatchModesConfig,
        run_match_modes,
        None,
        _HF2,
        {
            "tune_vdc_v": "V",
            "split_hz": "Hz",
            "split_linewidths": "",
            "initial_split_hz": "Hz",
            "converged": "",
        },
        help="electrostatic mode matching: tune a DC bias, measure the split, iterate",
        description=(
            "Locate both modes alone with the pure-AC 3ω probe, soften the higher one with a "
            "DC bias on its electrode (sidewall: sense, bottom: drive), measure the split and "
            "iterate (secant in V²) to a fraction of the linewidth; records every iteration "
            "and the tuning voltage, within the electrode's voltage limit."
        ),
    )


declare_procedure("match-modes", _match_modes)
