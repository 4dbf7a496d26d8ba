"""Fits honest about their residuals (issue 16 item 4), checked against independent methods.

* a line that fits its errors keeps the textbook weighted least-squares errors (normal
  equations solved with numpy.linalg.lstsq) and no lack of fit;
* a model that does not fit is flagged (``lack_of_fit``) and its errors grow by about
  ``√(χ²/dof)`` (scipy.optimize.curve_fit with ``absolute_sigma=False`` scales them so);
* per-point errors that vary (plateaus averaged for different times) no longer pull the slope
  of a misfitting line: it comes back to the unweighted slope (numpy.polyfit);
* the 3ω gap fraction uses the electrode area the simulator uses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import curve_fit

from labgyro.analysis import analyze_rate_table, analyze_thermal, lack_of_fit, polyfit


def _wls_lstsq(x: np.ndarray, y: np.ndarray, sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted line by lstsq on the whitened system; covariance (AᵀWA)⁻¹."""
    a = np.column_stack([np.ones_like(x), x]) / sigma[:, None]
    coef, *_ = np.linalg.lstsq(a, y / sigma, rcond=None)
    return coef, np.linalg.inv(a.T @ a)


def test_a_line_within_its_errors_keeps_the_textbook_errors() -> None:
    rng = np.random.default_rng(3)
    x = np.linspace(22.0, 110.0, 10)
    sigma = np.linspace(0.05, 0.5, 10)
    y = 40195.0 - 0.06 * x + sigma * rng.standard_normal(10)
    fit = polyfit(x, y, 1, sigma, True)
    coef, cov = _wls_lstsq(x, y, sigma)
    assert not fit.lack_of_fit and fit.excess_sigma == 0.0
    np.testing.assert_allclose(fit.coef, coef, rtol=1e-10)
    np.testing.assert_allclose([fit.err(0), fit.err(1)], np.sqrt(np.diag(cov)), rtol=1e-8)


def test_a_curved_f_of_t_is_flagged_and_varying_errors_no_longer_pull_its_slope() -> None:
    # a crab-leg-like f(T): curved by far more than the plateau errors, which vary by 20x
    # (plateaus averaged for different times)
    x = np.array([22.0, 30, 40, 50, 60, 70, 80, 90, 100, 110])
    f_ref = 17283.0
    y = f_ref * (1 - 6.6e-6 * (x - 22) - 4e-8 * (x - 22) ** 2)
    sigma = np.where(np.arange(10) % 2 == 0, 0.002, 0.04)
    given = _wls_lstsq(x, y, sigma)[0][1]  # the slope the small errors pull
    unweighted = np.polyfit(x, y, 1)[0]
    fit = polyfit(x, y, 1, sigma, True)
    assert fit.lack_of_fit and fit.chi2_reduced > 100.0
    assert abs(fit.coef[1] - unweighted) < 0.02 * abs(given - unweighted)
    # its error is the unweighted fit's error from the residual scatter (numpy's cov)
    _, cov_unw = np.polyfit(x, y, 1, cov="unscaled")
    resid = y - np.polyval(np.polyfit(x, y, 1), x)
    err_unw = math.sqrt(cov_unw[0, 0] * float(np.sum(resid**2)) / 8)
    assert fit.err(1) == pytest.approx(err_unw, rel=0.05)
    res = analyze_thermal(x, y, f0_err_hz=sigma)
    assert res.linear_lack_of_fit and res.linear_excess_sigma_hz > 0.04
    assert res.tcf_err_ppm_per_c > 10 * 1e6 * _wls_lstsq(x, y, sigma)[1][1, 1] ** 0.5 / f_ref


def test_split_model_errors_scale_by_root_chi2_per_dof_when_it_does_not_fit() -> None:
    rng = np.random.default_rng(7)
    rate = np.concatenate([np.arange(0, 1501, 250), np.arange(1250, -1501, -250)]).astype(float)
    k, df0 = 1.0, 9.0
    sigma = np.full(rate.size, 0.01)
    # the modes follow the split model plus a systematic wobble 10x their errors
    wobble = 0.1 * np.sin(rate / 300.0)
    fd = 40189.0 - 0.5 * np.hypot(df0, k * rate / 180.0) + wobble
    fs = 40189.0 + 0.5 * np.hypot(df0, k * rate / 180.0) + sigma * rng.standard_normal(rate.size)
    sm = analyze_rate_table(rate, fd, fs, f_drive_err_hz=sigma, f_sense_err_hz=sigma).split_model
    assert sm is not None and sm.lack_of_fit
    chi2_red = sm.chi2 / sm.dof
    assert sm.errors_scaled_by == pytest.approx(math.sqrt(chi2_red))

    def model(r: np.ndarray, df: float, kk: float) -> np.ndarray:
        return np.hypot(df, kk * r / 180.0)

    split_sigma = np.hypot(sigma, sigma)
    p, cov = curve_fit(
        model, rate, np.abs(fs - fd), p0=[8.0, 0.9], sigma=split_sigma, absolute_sigma=False
    )
    assert sm.angular_gain == pytest.approx(p[1], rel=1e-6)
    assert sm.angular_gain_err == pytest.approx(math.sqrt(cov[1, 1]), rel=1e-3)
    assert sm.mismatch_err_hz == pytest.approx(math.sqrt(cov[0, 0]), rel=1e-3)


def test_lack_of_fit_is_a_chi2_tail_test() -> None:
    assert not lack_of_fit(23.0, 23)
    assert lack_of_fit(4497.0, 23)
    assert not lack_of_fit(math.nan, 5) and not lack_of_fit(10.0, 0)


@pytest.mark.parametrize("dev", ["cantilever-1", "crab-leg-2"])
def test_the_3w_gap_fraction_uses_the_electrode_area_the_simulator_uses(dev: str) -> None:
    from labgyro.catalog import device
    from procedures.blocks import gap_fraction_3w
    from sim_backend import GyroParams

    spec = device(dev)
    sim = GyroParams.from_catalog(spec).bottom
    gap, a_pk, f_a, gain, d = spec.geometry["gap_m"], 0.5, 20000.0, 1e6, 0.049
    if sim.is_comb:  # crab-leg-2: its 3ω current is (3/2) A ω_a (dC/dx) X, the catalog's dC/dx
        assert spec.electrode_slope_f_per_m("bottom") == pytest.approx(sim.dcdx_f_per_m)
        i3 = 1.5 * a_pk * 2 * math.pi * f_a * sim.dcdx_f_per_m * d * gap
    else:
        sim_area = sim.area_m2
        assert spec.effective_electrode_area_m2 == pytest.approx(sim_area, rel=1e-12)
        # the small-motion 3ω current of the simulated electrode gives back its motion/gap
        c0 = 8.8541878128e-12 * sim_area / gap
        i3 = 1.5 * a_pk * 2 * math.pi * f_a * c0 * d
    z3 = complex(i3 * gain / math.sqrt(2.0), 0.0)
    assert gap_fraction_3w(z3, a_pk, f_a, spec, "bottom", gain) == pytest.approx(d, rel=1e-9)
