"""The compiled first-order recursion against ``scipy.signal.lfilter`` (what it replaced)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from sim_backend._recursion import first_order_filter


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(19)


def test_ou_form_with_state_equals_lfilter(rng: np.random.Generator) -> None:
    """``b = [0, 1]``: the frequency noise's OU components (x_k = a x_{k-1} + e_{k-1})."""
    e = rng.standard_normal(5000)
    decay, z0 = 0.99731, 0.37
    want, want_zf = lfilter([0.0, 1.0], [1.0, -decay], e, zi=[z0])
    got, got_zf = first_order_filter(0.0, 1.0, -decay, e, z0)
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, want)  # bit for bit
    assert got_zf == want_zf[0]
    assert got[0] == z0  # y_0 is the state handed in


def test_rc_stage_on_complex_baseband_equals_lfilter(rng: np.random.Generator) -> None:
    """``b = [1 - a]``, complex input and state: one HF2 demodulator RC stage."""
    z = rng.standard_normal(4000) + 1j * rng.standard_normal(4000)
    a = float(np.exp(-1e-6 / 1e-4))
    stage = 0.2 - 0.7j
    want, _ = lfilter([1.0 - a], [1.0, -a], z, zi=[a * stage])
    got, _ = first_order_filter(1.0 - a, 0.0, -a, z, a * stage)
    assert got.dtype == np.complex128
    np.testing.assert_array_equal(got, want)


def test_complex_decay_envelope_equals_lfilter(rng: np.random.Generator) -> None:
    """Complex ``a1`` from rest: a resonator envelope of a long block."""
    u = rng.standard_normal(3000) + 1j * rng.standard_normal(3000)
    a = 0.9995 * np.exp(1j * 0.01)
    want = lfilter([1.0], [1.0, -a], u)
    got, zf = first_order_filter(1.0, 0.0, -a, u)
    np.testing.assert_array_equal(got, want)
    assert zf == pytest.approx(a * got[-1], rel=1e-15)


def test_chunks_continue_exactly(rng: np.random.Generator) -> None:
    """Cut in two with the final state handed on, the same output as in one piece."""
    e = rng.standard_normal(1001)
    whole, zf = first_order_filter(0.0, 1.0, -0.9, e, 0.1)
    head, z_mid = first_order_filter(0.0, 1.0, -0.9, e[:400], 0.1)
    tail, z_end = first_order_filter(0.0, 1.0, -0.9, e[400:], z_mid)
    np.testing.assert_array_equal(np.concatenate([head, tail]), whole)
    assert z_end == zf


def test_empty_input_keeps_the_state() -> None:
    y, zf = first_order_filter(0.5, 0.0, -0.5, np.zeros(0, dtype=complex), 1 + 2j)
    assert y.size == 0
    assert zf == 1 + 2j
