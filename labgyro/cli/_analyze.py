"""``labgyro analyze FILE.h5``: re-analyze a run file with its procedure's registered analysis.

Every run file is analysable with the data it holds, whatever its status (an aborted or
killed run included): the output says what was computed (``analysis``), from which data
(``analysis_source``) and what could not be (``not_computed``, with the reason). A
zero-rate file, which has no registered re-analysis, gets the Allan analysis of its
recorded series here: the block means (``/entry/blocks``) if present, else the raw
``/entry/zero_rate`` samples averaged into uniform blocks (the poll timing is not
uniform), with the taus the procedure uses (from 1/BW up). The validity checks are
re-derived too (``warnings``: the rate table's and the zero-rate's own, the generic ones for
the others), beside the run's (``stored_warnings``, ``warnings_as_stored``). Exit codes:
0 analysed (also partly, see ``not_computed``), 3 not a run file, 4 nothing could be
computed.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from labgyro.cli._batch import add_batch_args, analyze_one, is_batch, run_batch
from labgyro.cli._common import EXIT_FAILED, EXIT_OK, emit
from labgyro.core import StationConfigError

__all__ = ["add_analyze_parser", "analyze_file", "analyze_zero_rate", "cmd_analyze"]


def add_analyze_parser(sub: Any) -> None:
    """Add ``labgyro analyze`` to the top-level sub-parsers."""
    a = sub.add_parser(
        "analyze",
        help="re-analyze a run file (any status, also while it is written)",
        description=(
            "Re-analyze a run file from its raw data with its procedure's analysis (a "
            "zero-rate file: the Allan analysis of its recorded series). Works on completed, "
            "failed, aborted and interrupted files and on a file still being written; says "
            "what it could and could not compute."
        ),
        allow_abbrev=False,
    )
    a.add_argument("file", metavar="FILE.h5", help="run file, or a folder or glob (batch)")
    a.add_argument("--json", action="store_true", help="print one JSON object")
    add_batch_args(a)
    a.set_defaults(func=cmd_analyze)


def _analysis(procedure: str) -> Any:
    """The registered re-analysis of ``procedure`` (None: unknown, or it has none)."""
    from procedures import get_procedure

    try:
        return get_procedure(procedure).analyze
    except KeyError:
        return None


def _setting(rf: Any, name: str) -> float | None:
    value = rf.settings.get(name)
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) and x > 0 else None


def _zero_rate_series(rf: Any) -> tuple[np.ndarray, float, str]:
    """Uniform frequency samples of a zero-rate file, their period and where they came from."""
    from labgyro.cli._allan import uniform_blocks

    blocks = rf.data.get("blocks", {})
    t, f = blocks.get("time"), blocks.get("frequency")
    if t is not None and f is not None and min(len(t), len(f)) >= 16:
        n = min(len(t), len(f))
        period = float(np.median(np.diff(np.asarray(t[:n], dtype=float))))
        return np.asarray(f[:n], dtype=float), period, f"/entry/blocks ({n} block means)"
    raw = rf.data.get("zero_rate", {})
    t, f = raw.get("time"), raw.get("frequency")
    if t is None or f is None or min(len(t), len(f)) < 16:
        raise ValueError("no recorded series (/entry/blocks or /entry/zero_rate) of 16 samples")
    n = min(len(t), len(f))
    tt = np.asarray(t[:n], dtype=float)
    period = max(float(np.median(np.diff(tt))), 0.01)
    values, empty = uniform_blocks(tt, np.asarray(f[:n], dtype=float), period)
    return (
        values,
        period,
        (
            f"/entry/zero_rate ({n} samples at irregular poll times, averaged into "
            f"{values.size} blocks of {period:.4g} s, {empty} empty blocks interpolated)"
        ),
    )


def analyze_zero_rate(rf: Any) -> dict[str, Any]:
    """Allan analysis of a zero-rate run file's recorded series (see the module docstring).

    Raises
    ------
    ValueError
        No series long enough, or no scale factor in the file.
    """
    from labgyro.analysis import allan

    values, period, source = _zero_rate_series(rf)
    sf_res = rf.results.get("scale_factor_hz_per_dps")
    sf = _setting(rf, "scale_factor_used_hz_per_dps")
    if sf is None and sf_res is not None and isinstance(sf_res.value, int | float):
        sf = float(sf_res.value)
    if sf is None:
        raise ValueError("no scale factor in the file (scale_factor_used_hz_per_dps)")
    bw = _setting(rf, "bandwidth_hz")
    tau_min = max(period, 1.0 / bw) if bw else period
    n_oct = math.floor(math.log2(max(2.0, values.size * period / 5.0 / tau_min)))
    taus = period * np.unique(np.round(tau_min * 2.0 ** np.arange(n_oct + 1) / period))
    res = allan(values, 1.0 / period, taus=taus, units="hz", scale_factor_hz_per_dps=sf)
    summary = res.to_dict(units="dps")
    keys = (
        "arw_deg_per_sqrt_h",
        "bias_instability_deg_per_h",
        "bias_instability_tau_s",
        "rrw_deg_per_h_per_sqrt_h",
        "adev_min_deg_per_h",
        "adev_min_tau_s",
    )
    out: dict[str, Any] = {k: summary.get(k) for k in keys}
    out.update(
        {f"{k}_err": summary[f"{k}_err"] for k in keys if summary.get(f"{k}_err") is not None}
    )
    out["record_s"] = float(values.size * period)
    out["warnings"] = _zero_rate_rederived_warnings(rf, summary, sf)
    out["analysis_source"] = (
        f"{source}; scale factor {sf:.6g} Hz/(°/s); taus from {tau_min:.3g} s "
        f"({'1/PLL bandwidth' if bw and tau_min > period else 'the block period'}) up to a "
        "fifth of the record"
    )
    return out


def _zero_rate_rederived_warnings(rf: Any, summary: dict[str, Any], sf: float) -> list[str]:
    """The run's validity checks (``zero_rate_warnings``) on the re-analysis: the record's
    length and the scale factor's source from the settings, the unlocked time from the
    stored results."""
    from labgyro.analysis import zero_rate_warnings

    duration = _setting(rf, "duration_s")
    source = rf.settings.get("scale_factor_source")
    unlocked = rf.results.get("unlocked_s")
    unlocked_s = float(unlocked.value) if unlocked is not None else 0.0
    return zero_rate_warnings(
        summary,
        duration_s=duration if duration is not None else float("nan"),
        scale_factor_hz_per_dps=sf,
        scale_factor_source=str(source) if source else "given",
        unlocked_s=unlocked_s if math.isfinite(unlocked_s) else 0.0,
    )


def _warnings_out(out: dict[str, Any], rf: Any) -> None:
    """``warnings`` of the re-analysis (its procedure's checks, or the generic ones on the
    re-analysis and the stored results), the run's own (``stored_warnings``) and whether
    they agree (``warnings_as_stored``)."""
    from procedures import generic_warnings, thermal_warnings, warnings_list

    stored_plain = {k: r.value for k, r in rf.results.items()}
    if "warnings" not in out and isinstance(out.get("devices"), dict):  # thermal, per die
        out["warnings"] = thermal_warnings(out["devices"])
    if "warnings" not in out:
        out["warnings"] = generic_warnings({**stored_plain, **out})
    if "warnings" in stored_plain:
        stored = warnings_list(stored_plain)
        out["stored_warnings"] = stored
        out["warnings_as_stored"] = stored == out["warnings"]


def _recorded_vs(out: dict[str, Any], rf: Any, keys: list[str]) -> None:
    """The file's own results beside the re-analysis, so that any difference is visible."""
    stored = {k: rf.results[k].value for k in keys if k in rf.results}
    if stored:
        out["stored_results"] = stored


def cmd_analyze(args: argparse.Namespace) -> int:
    """Print the file's identity and status and its procedure's re-analysis."""
    if is_batch(args.file):
        return run_batch(args, args.file, analyze_one)
    out = analyze_file(args.file)
    emit(out, args.json)
    return EXIT_OK if "analysis_error" not in out else EXIT_FAILED


def analyze_file(path: str) -> dict[str, Any]:
    """The re-analysis object of one run file: what was computed, ``not_computed`` (what
    could not be, and why) and ``analysis_error`` when nothing could be computed."""
    from labgyro.run import read_run

    try:
        rf = read_run(path)
    except (FileNotFoundError, ValueError, OSError) as exc:
        raise StationConfigError(str(path), "FILE", str(exc)) from None
    status = "interrupted" if rf.interrupted else rf.status
    out: dict[str, Any] = {
        "file": str(rf.path),
        "procedure": rf.procedure,
        "status": status,
        "device": rf.sample.get("name", ""),
    }
    if rf.abort_reason:
        out["abort_reason"] = rf.abort_reason
    if status != "completed":
        out["note"] = f"the run is {status}: analysed with the data it holds"
    fn = analyze_zero_rate if rf.procedure == "zero-rate" else _analysis(rf.procedure)
    not_computed: dict[str, str] = {}
    if fn is None:
        not_computed["analysis"] = f"procedure {rf.procedure!r} has no re-analysis"
    else:
        try:
            result = fn(rf)
            out.update(result)
            not_computed.update(
                {k: "not determined from these data" for k, v in result.items() if v is None}
            )
        except (ValueError, KeyError, IndexError) as exc:
            not_computed["analysis"] = f"{type(exc).__name__}: {exc}"
    if "analysis" not in not_computed:
        _warnings_out(out, rf)
    if rf.procedure == "zero-rate":
        _recorded_vs(
            out, rf, ["arw_deg_per_sqrt_h", "bias_instability_deg_per_h", "bias_instability_tau_s"]
        )
    if not_computed:
        out["not_computed"] = not_computed
    if "analysis" in not_computed:
        out["analysis_error"] = not_computed["analysis"]
    return out
