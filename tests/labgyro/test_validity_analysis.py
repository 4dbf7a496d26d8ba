"""Every figure valid for its conditions, or flagged (issue 16, item 3): the validity checks."""

from __future__ import annotations

import numpy as np

from labgyro.analysis import (
    SIGMA_MIN_PER_B,
    analyze_rate_table,
    rate_table_warnings,
    zero_rate_warnings,
)

RATES = np.array([0, 500, 1000, 1500, 1000, 500, 0, -500, -1000, -1500, -1000, -500, 0], float)
DIRECTION = np.array([1, 1, 1, 1, -1, -1, -1, -1, -1, -1, 1, 1, 1])
LW_HZ = 40189.0 / 1850.0


def _modes(df0_hz: float, k: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    half = 0.5 * np.hypot(df0_hz, k * RATES / 180.0)
    return 40189.0 - half, 40189.0 + half


def test_a_linear_circular_response_has_no_warning() -> None:
    rng = np.random.default_rng(2)
    f = 40189.0 + RATES / 360.0 + 1e-4 * rng.standard_normal(RATES.size)
    res = analyze_rate_table(RATES, f, f_drive_err_hz=np.full(RATES.size, 1e-4))
    assert rate_table_warnings(res, drive="circular", linewidth_hz=LW_HZ, angular_gain=1.0) == []


def test_split_modes_refuse_the_linear_scale_factor_and_give_the_fix() -> None:
    fd, fs = _modes(296.0)
    res = analyze_rate_table(RATES, fd, fs)
    ws = rate_table_warnings(res, drive="linear", linewidth_hz=LW_HZ, angular_gain=1.0)
    assert any("response not linear" in w and "296 Hz apart" in w for w in ws), ws
    assert any("--drive circular after match-modes" in w for w in ws), ws
    # the even response barely moves the frequency: the shift check fires as well
    assert any("Coriolis shift" in w for w in ws), ws


def test_linear_drive_on_matched_modes_is_flagged() -> None:
    # the PLL sits between the two circular modes: a tiny, even shift (issue 16: 143 682 379
    # ppm FS reported silently)
    rng = np.random.default_rng(4)
    f = 40189.0 + 0.023 * (RATES / 1500.0) ** 2 + 1e-4 * rng.standard_normal(RATES.size)
    res = analyze_rate_table(RATES, f, f_drive_err_hz=np.full(RATES.size, 1e-4))
    ws = rate_table_warnings(res, drive="linear", linewidth_hz=LW_HZ, angular_gain=1.0)
    assert any("response not linear" in w for w in ws), ws
    assert any("0.023 Hz" in w or "Coriolis shift" in w for w in ws), ws
    assert any("does not fit" in w for w in ws), ws  # chi2/dof in the thousands


def test_above_the_thesis_bound_and_a_lost_lock_are_flagged() -> None:
    f = 40189.0 + RATES / 360.0 + 6e-3 * (RATES / 1500.0) ** 2  # ~900 ppm FS, linear enough
    res = analyze_rate_table(RATES, f)
    ws = rate_table_warnings(
        res, drive="circular", linewidth_hz=LW_HZ, angular_gain=1.0, unlocked_s=3.0
    )
    assert any("0.05 % FS" in w for w in ws), ws
    assert any("unlocked for 3 s" in w for w in ws), ws


def test_zero_rate_edge_is_an_upper_bound_and_names_sigma_min_and_b() -> None:
    summary = {
        "bias_instability_deg_per_h": 100.0,
        "bias_instability_tau_s": 120.0,
        "bias_instability_at_edge": True,
    }
    ws = zero_rate_warnings(
        summary,
        duration_s=600.0,
        scale_factor_hz_per_dps=1 / 360,
        scale_factor_source="catalog angular gain / 360",
    )
    edge = [w for w in ws if "upper bound" in w]
    assert edge and f"sigma_min {SIGMA_MIN_PER_B * 100:.3g}" in edge[0] and "B = " in edge[0]
    assert any("not a scale factor measured at this operating point" in w for w in ws), ws
    measured = zero_rate_warnings(
        {**summary, "bias_instability_at_edge": False},
        duration_s=600.0,
        scale_factor_hz_per_dps=1 / 360,
        scale_factor_source="measured by the rate-table step (04-rate-table.h5, circular drive)",
    )
    assert measured == []


def test_a_nonlinearity_above_the_bound_says_whether_a_longer_dwell_helps() -> None:
    """Noise-limited steps: lengthen the dwell; a bend the line does not fit: it will not."""
    rng = np.random.default_rng(5)
    noisy = 40189.0 + RATES / 360.0 + 1.5e-3 * rng.standard_normal(RATES.size)
    res = analyze_rate_table(RATES, noisy, f_drive_err_hz=np.full(RATES.size, 1.5e-3))
    assert res.drive.nonlinearity_ppm_fs > 500 and not res.drive.lack_of_fit
    ws = rate_table_warnings(res, drive="circular", linewidth_hz=LW_HZ, angular_gain=1.0)
    assert any("0.05 % FS" in w and "lengthen the dwell" in w for w in ws), ws
    bent = 40189.0 + RATES / 360.0 - 8e-3 * (RATES / 1500.0) ** 2
    res = analyze_rate_table(RATES, bent, f_drive_err_hz=np.full(RATES.size, 5e-4))
    ws = rate_table_warnings(res, drive="circular", linewidth_hz=LW_HZ, angular_gain=1.0)
    assert any("systematic bend, which a longer dwell does not remove" in w for w in ws), ws
