"""The PLL design's step response: its partial fractions against scipy.signal's."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from labgyro.analysis import design_pll


@pytest.mark.parametrize(
    ("f0_hz", "q", "bw_hz", "order"),
    [(39_945.8, 700.0, 10.0, 4), (40_198.0, 90.0, 5.0, 2), (12_000.0, 3000.0, 50.0, 8)],
)
def test_the_step_t63_is_scipys_step_response(
    f0_hz: float, q: float, bw_hz: float, order: int
) -> None:
    from scipy.signal import lti

    d = design_pll(f0_hz, q, bandwidth_hz=bw_hz, order=order)
    num, den = d._closed_loop()
    t = np.linspace(0.0, 20.0 / (2 * math.pi * bw_hz), 20001)
    _, y = lti(num, den).step(T=t)
    want = float(t[np.flatnonzero(y >= 1.0 - math.exp(-1.0))[0]])
    assert d.step_t63_s() == pytest.approx(want, abs=t[1])  # the same grid point, or the next
    assert 0.1 / bw_hz < d.step_t63_s() < 1.0 / bw_hz  # of the order of 1 / (2π bandwidth)


def test_the_step_t63_imports_no_scipy_signal() -> None:
    import subprocess

    code = (
        "import sys; from labgyro.analysis import design_pll; "
        "design_pll(39945.8, 700.0, bandwidth_hz=10.0).step_t63_s(); "
        "print('scipy.signal' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
