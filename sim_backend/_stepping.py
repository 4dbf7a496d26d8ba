"""Compiled recursions of the open-loop (stepwise) simulation path.

The open-loop path advances the dies and the demodulators a block at a time with their
settings held (a sweep point, a recorded poll). Its two recursions — the modal noise input
of each tone's envelope and the demodulator's cascade of first-order low-passes — ran as
numpy/scipy calls per row and per filter stage (``lfilter``), whose per-call overhead
dominated the short blocks of a sweep (100–400 grid steps). Both are written out here as
plain loops compiled by numba (``cache=True``, like the closed-loop kernel): the same
recursions, term for term. The first compiled call of a process loads numba's target
(~0.35 s of CPU on the development machine), which the closed-loop kernel pays too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["first_order_rows", "rc_cascade"]


@njit(cache=True, fastmath=False)
def first_order_rows(a: np.ndarray, u: np.ndarray) -> np.ndarray:  # pragma: no cover - jit
    """``w[:, k] = a w[:, k-1] + u[:, k]`` from ``w[:, -1] = 0``, for each row (complex).

    Parameters
    ----------
    a : ndarray of complex, shape (rows,)
        Per-row step factor (``e^{λ dt}``).
    u : ndarray of complex, shape (rows, n)
        Inputs.

    Returns
    -------
    ndarray of complex, shape (rows, n)
    """
    rows, n = u.shape
    out = np.empty((rows, n), dtype=np.complex128)
    for r in range(rows):
        acc = 0j
        ar = a[r]
        for k in range(n):
            acc = ar * acc + u[r, k]
            out[r, k] = acc
    return out


@njit(cache=True, fastmath=False)
def rc_cascade(
    z_in: np.ndarray, a: float, stages: np.ndarray, n_ord: int
) -> np.ndarray:  # pragma: no cover - jit
    """``n_ord`` cascaded first-order low-passes ``y[k] = (1 − a) x[k] + a y[k−1]``.

    Stage ``s`` starts from ``stages[s]`` (its output before the block) and leaves its last
    output there; the last stage's outputs are returned (the HF2's demodulator filter, as
    ``lfilter([1 − a], [1, −a], x, zi=[a·stages[s]])`` stage after stage).

    Parameters
    ----------
    z_in : ndarray of complex, shape (n,)
        Input samples on the grid.
    a : float
        ``e^{−dt/tc}``.
    stages : ndarray of complex, shape (>= n_ord,)
        Filter state, updated in place.
    n_ord : int
        Filter order (stages used).

    Returns
    -------
    ndarray of complex, shape (n,)
    """
    n = z_in.size
    out = np.empty(n, dtype=np.complex128)
    b = 1.0 - a
    st = stages[:n_ord].copy()
    for k in range(n):
        x = z_in[k]
        for s in range(n_ord):
            x = b * x + a * st[s]
            st[s] = x
        out[k] = x
    if n:
        stages[:n_ord] = st
    return out
