"""The PLL design's closed-loop step response against SciPy's ``lsim`` (what it replaced)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lsim

from labgyro.analysis import design_pll


@pytest.mark.parametrize(
    ("f0_hz", "q", "bandwidth_hz", "divisor", "order"),
    [(40_174.0, 1849.0, 10.0, 1, 4), (19_500.0, 5200.0, 2.0, 2, 2), (40_174.0, 300.0, 50.0, 1, 8)],
)
def test_step_response_agrees_with_lsim(
    f0_hz: float, q: float, bandwidth_hz: float, divisor: int, order: int
) -> None:
    """The state-space step (expm of the augmented matrix) is lsim's response to a unit step
    to 1e-6 of the step, and the 63 % rise time is the one read from lsim's samples."""
    d = design_pll(f0_hz, q, bandwidth_hz=bandwidth_hz, divisor=divisor, order=order)
    t = np.linspace(0.0, 20.0 / (2 * math.pi * bandwidth_hz), 20001)
    num, den = d._closed_loop()
    _, y_ref, _ = lsim((num, den), np.ones_like(t), t)
    y = d.step_response(t)
    assert np.max(np.abs(y - y_ref)) < 1e-6
    assert y[-1] == pytest.approx(1.0, abs=1e-3)  # a type-1 loop follows a frequency step
    t63_ref = float(t[np.flatnonzero(y_ref >= 1.0 - math.exp(-1.0))[0]])
    assert d.step_t63_s() == t63_ref
    # a loop of bandwidth BW rises to 63 % in about 1/(2π BW)
    assert 0.5 < d.step_t63_s() * 2 * math.pi * bandwidth_hz < 2.0
