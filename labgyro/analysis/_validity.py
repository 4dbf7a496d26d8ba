"""Validity of reported figures: the warnings a result must carry (issue 16, item 3).

Each function takes an analysis result and the conditions it was measured under, and returns
the sentences a reader must see beside the numbers: one per figure that lies outside the
validity of its model, with what to do instead. An empty list means every figure is reported
within its validity. The procedures store them with the results (``warnings``) and the
characterize summary shows them beside the rows they concern.

* :func:`rate_table_warnings` — a linear scale factor only where the response is linear; the
  Coriolis shift actually seen; the thesis's 0.05 % FS; lack of fit; lock lost;
* :func:`zero_rate_warnings` — σ_min (the Allan minimum) vs B (σ_min/0.664), an upper bound at
  the record's edge, which scale factor turned Hz into °/h; lock lost.
"""

from __future__ import annotations

import math
from typing import Any

from labgyro.analysis._ratetable import RateTableResult

__all__ = [
    "LINEAR_LIMIT_PPM_FS",
    "SIGMA_MIN_PER_B",
    "THESIS_NONLINEARITY_PPM_FS",
    "rate_table_warnings",
    "zero_rate_warnings",
]

#: Above this nonlinearity (1 % FS) a straight line does not describe the response.
LINEAR_LIMIT_PPM_FS = 1e4

#: sigma_min / B for a flicker-FM floor (IEEE 952: B = sigma_min / 0.664).
SIGMA_MIN_PER_B = math.sqrt(2.0 * math.log(2.0) / math.pi)

#: The thesis's rate-table claim (§5.3): nonlinearity below 0.05 % FS.
THESIS_NONLINEARITY_PPM_FS = 500.0

#: A shift below this fraction of the Coriolis shift k·Ω/360 is not the mode following the rate.
_MIN_SHIFT_FRACTION = 0.1


def _fix(drive: str, mismatch_hz: float | None, linewidth_hz: float) -> str:
    """What to do when the response is not linear, given the drive and the mode split."""
    if drive == "circular":
        return (
            "the tracked circular mode did not move linearly: check the orbit's amplitude "
            "balance and the lock (the split model does not apply to one circular mode)"
        )
    if mismatch_hz is not None and mismatch_hz > linewidth_hz:
        return (
            f"modes {mismatch_hz:.3g} Hz apart (linewidth {linewidth_hz:.3g} Hz): the frequency "
            "follows the split model sqrt(df0^2 + (k rate/180)^2), even in the rate; use "
            "--drive circular after match-modes"
        )
    if mismatch_hz is not None:
        return (
            f"modes {mismatch_hz:.3g} Hz apart, within a linewidth ({linewidth_hz:.3g} Hz): a "
            "single-electrode PLL follows neither circular mode; use --drive circular"
        )
    return (
        "with a single-electrode (linear) drive the tracked frequency moves linearly only with "
        "one circular mode of matched modes: run --dual to measure the split (split model), "
        "or --drive circular after match-modes"
    )


def rate_table_warnings(
    res: RateTableResult,
    *,
    drive: str,
    linewidth_hz: float,
    angular_gain: float | None,
    unlocked_s: float = 0.0,
) -> list[str]:
    """The warnings of a rate-table analysis.

    Parameters
    ----------
    res : RateTableResult
        The analysis (drive line, and split model with both modes tracked).
    drive : str
        ``"linear"`` (one electrode) or ``"circular"`` (matched modes, one circular mode).
    linewidth_hz : float
        The drive mode's linewidth f0/Q (Hz): the scale of "matched".
    angular_gain : float or None
        The die's expected angular gain k (catalog), for the expected shift k·Ω_max/360.
    unlocked_s : float
        Time the PLL spent unlocked during the steps (s).

    Returns
    -------
    list of str
        One sentence per figure outside its validity (empty: all valid).
    """
    out: list[str] = []
    d = res.drive
    nl = d.nonlinearity_ppm_fs
    mismatch = res.split_model.mismatch_hz if res.split_model is not None else None
    if not math.isfinite(nl) or nl > LINEAR_LIMIT_PPM_FS:
        asym = "" if d.asymmetry_ppm is None else f", asymmetry {d.asymmetry_ppm:.3g} ppm"
        out.append(
            f"response not linear (nonlinearity {nl:.4g} ppm FS{asym}): the linear scale "
            f"factor {d.scale_factor_hz_per_dps:.3g} Hz/(deg/s) does not describe it; "
            + _fix(drive, mismatch, linewidth_hz)
        )
    elif nl > THESIS_NONLINEARITY_PPM_FS:
        out.append(
            f"nonlinearity {nl:.4g} ppm FS is above the thesis's 0.05 % FS (500 ppm): "
            + _nonlinearity_advice(d.noise_nonlinearity_ppm_fs, d.lack_of_fit)
        )
    if angular_gain:
        expected_hz = abs(angular_gain) * res.max_rate_dps / 360.0
        seen_hz = abs(d.shift_at_max_rate_hz)
        if seen_hz < _MIN_SHIFT_FRACTION * expected_hz:
            out.append(
                f"shift {seen_hz:.3g} Hz at {res.max_rate_dps:g} deg/s is below "
                f"{_MIN_SHIFT_FRACTION:.0%} of the Coriolis shift k rate/360 = "
                f"{expected_hz:.3g} Hz: the PLL is not following a rate-dependent mode"
            )
    if d.lack_of_fit:
        out.append(
            f"the line does not fit the steps within their errors (chi2/dof = "
            f"{d.chi2 / max(d.dof, 1):.4g}): errors widened by an excess scatter of "
            f"{d.excess_sigma_hz:.3g} Hz per step"
        )
    sm = res.split_model
    if sm is not None and sm.lack_of_fit:
        out.append(
            f"the split model does not fit (chi2 = {sm.chi2:.4g} on {sm.dof} dof): the errors of "
            f"k and df0 are scaled by sqrt(chi2/dof) = {sm.errors_scaled_by:.3g}"
        )
    if unlocked_s > 0.0:
        out.append(
            f"the PLL was unlocked for {unlocked_s:.3g} s during the steps: those steps' "
            "frequencies are not the mode's (run with the lock suspender on)"
        )
    return out


def zero_rate_warnings(
    summary: dict[str, Any],
    *,
    duration_s: float,
    scale_factor_hz_per_dps: float,
    scale_factor_source: str,
    unlocked_s: float = 0.0,
) -> list[str]:
    """The warnings of a zero-rate (Allan) analysis.

    Parameters
    ----------
    summary : dict
        :meth:`~labgyro.analysis.AllanResult.to_dict` of the record's analysis.
    duration_s : float
        The record's length (s).
    scale_factor_hz_per_dps : float
        The scale factor that turned Hz into deg/s.
    scale_factor_source : str
        Where it came from (``"given"``, ``"measured ..."``: no warning; ``"catalog angular
        gain / 360"`` ...: a warning that it was not measured at this operating point).
    unlocked_s : float
        Time the PLL spent unlocked during the record (s).

    Returns
    -------
    list of str
    """
    out: list[str] = []
    b = summary.get("bias_instability_deg_per_h")
    tau = summary.get("bias_instability_tau_s")
    if summary.get("bias_instability_at_edge") and b is not None:
        at = "" if tau is None else f" (tau = {tau:.3g} s of a {duration_s:.4g} s record)"
        sigma_min = SIGMA_MIN_PER_B * float(b)
        out.append(
            f"the Allan curve still falls at the record's last tau{at}: sigma_min "
            f"{sigma_min:.3g} deg/h (and B = sigma_min/0.664 = {float(b):.3g} deg/h) is an "
            "upper bound, not the minimum; record longer (--duration-s)"
        )
    if scale_factor_source != "given" and not scale_factor_source.startswith("measured"):
        out.append(
            f"deg/h through {scale_factor_source} ({scale_factor_hz_per_dps:.4g} Hz/(deg/s)), "
            "not a scale factor measured at this operating point: measure it with the rate "
            "table at the same drive and pass --scale-factor"
        )
    if unlocked_s > 0.0:
        out.append(
            f"the PLL was unlocked for {unlocked_s:.3g} s of the record: those samples are not "
            "the mode's frequency"
        )
    return out


def _nonlinearity_advice(noise_ppm_fs: float, lack_of_fit: bool) -> str:
    """What would bring a nonlinearity above the thesis's bound down: a longer dwell when
    the steps' own noise gives most of it, nothing of the kind when the line does not fit."""
    if lack_of_fit and math.isfinite(noise_ppm_fs):
        return (
            f"the steps' noise alone gives ~{noise_ppm_fs:.3g} ppm FS and the line does not "
            "fit them: a systematic bend, which a longer dwell does not remove"
        )
    if math.isfinite(noise_ppm_fs):
        return (
            f"the steps' noise alone gives ~{noise_ppm_fs:.3g} ppm FS (it falls as "
            "1/sqrt(dwell)): lengthen the dwell (--dwell-s) before quoting it"
        )
    return "lengthen the dwell (--dwell-s) or check the lock before quoting it"
