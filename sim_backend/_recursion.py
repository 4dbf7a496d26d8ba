"""First-order linear recursions of the simulator, compiled (what ``scipy.signal.lfilter`` did).

The simulator's filters are all of first order — the HF2 demodulator's RC stages, the
Ornstein–Uhlenbeck components of the frequency noise, the resonator envelopes of long
blocks — so one loop does their job: the direct form II transposed of ``lfilter(b, a, x,
zi)`` with ``b = [b0, b1]`` and ``a = [1, a1]``::

    y[n] = b0 x[n] + z
    z    = b1 x[n] - a1 y[n]

the same operations in the same order as SciPy's: the results are bit for bit SciPy's
(``tests/sim_backend/test_recursion.py`` compares them). Importing ``scipy.signal`` cost a
simulated run ~0.7 s of CPU (it imports ``scipy.stats``) before its first step; numba is
already imported by the compiled stepper and the kernels are cached on disk.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["first_order_filter"]


@njit(cache=True, fastmath=False)
def _filter_real(b0: float, b1: float, a1: float, x: np.ndarray, z: float) -> tuple:
    y = np.empty(x.size)
    for n in range(x.size):
        yn = b0 * x[n] + z
        z = b1 * x[n] - a1 * yn
        y[n] = yn
    return y, z


@njit(cache=True, fastmath=False)
def _filter_complex(b0: float, b1: float, a1: complex, x: np.ndarray, z: complex) -> tuple:
    y = np.empty(x.size, dtype=np.complex128)
    for n in range(x.size):
        yn = b0 * x[n] + z
        z = b1 * x[n] - a1 * yn
        y[n] = yn
    return y, z


def first_order_filter(
    b0: float, b1: float, a1: complex, x: np.ndarray, z0: complex = 0.0
) -> tuple[np.ndarray, complex]:
    """``lfilter([b0, b1], [1, a1], x, zi=[z0])`` for one-dimensional ``x``.

    Parameters
    ----------
    b0, b1 : float
        Numerator coefficients (``b1 = 0`` for a one-tap numerator).
    a1 : complex
        Denominator coefficient (``y[n] = -a1 y[n-1] + ...``); complex for an envelope's decay.
    x : numpy.ndarray
        Input, float or complex, one-dimensional.
    z0 : complex
        Initial state (``zi[0]`` of ``lfilter``).

    Returns
    -------
    y : numpy.ndarray
        The output, float when ``x``, ``a1`` and ``z0`` are real, complex otherwise.
    zf : complex
        The final state (``zf[0]`` of ``lfilter``), to continue the recursion.
    """
    if np.iscomplexobj(x) or isinstance(a1, complex) or isinstance(z0, complex):
        xc = np.ascontiguousarray(x, dtype=np.complex128)
        yc, zc = _filter_complex(float(b0), float(b1), complex(a1), xc, complex(z0))
        return yc, complex(zc)
    xr = np.ascontiguousarray(x, dtype=np.float64)
    yr, zr = _filter_real(float(b0), float(b1), float(a1.real), xr, float(z0.real))
    return yr, float(zr)
