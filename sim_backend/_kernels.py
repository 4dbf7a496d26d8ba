"""The simulator's compiled (numba) kernels: a warm-up of each, and what each has compiled.

Every kernel is ``@njit(cache=True)``: its first call in a process loads numba's target and
the kernel's cached machine code (~0.35 s of CPU for the first kernel on the development
machine, less for the next ones; seconds when no cache exists yet). A benchmark that gives a
procedure's own lab s per CPU s calls :func:`warm_kernels` first, untimed, so that this load
is counted with the start-up and not in the procedure's ratio; :func:`kernel_signatures`
then tells whether the run still compiled or loaded a kernel for argument types the warm-up
did not give (its count grew), which the benchmark reports rather than hides.

The warm-up's arguments have the types of the call sites (``sim_backend._fnoise``,
``zi._demod``, ``zi._hf2``, ``zi._sweeper``, ``_gyrodie``, ``zi._fastloop``: float64/int64 scalars,
C-contiguous arrays)
and sizes that make each call do (almost) nothing: no grid step at all for the two
steppers. ``tests/sim_backend/test_kernels.py`` checks that a sweep and a PLL-locked run
compile nothing after it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["kernel_signatures", "warm_kernels"]

_DTYPES = {"f": np.float64, "c": np.complex128, "i": np.int64, "b": np.bool_}

#: ``run_kernel``'s arguments after ``n`` and ``dt``: dtype letter and number of dimensions
#: (see :mod:`sim_backend.zi._fastkernel` for what each is).
_RUN_KERNEL_ARRAYS = (
    "c1 f1 i1 f1 c1 i1 f1 c1 c2 c2 i1 c2 f1 i1 c3 c3 i1 c2 i1 i1 f1 f1 f1 i1 i1 i1 b1 b1 c1 "
    "i1 f1 f2 i1 f1 c2 c2 f1 f1 f1 f1 f1 i2 f2 f2 i2 f2 f2 c2 f2 f1 i1"
)


def _zeros(code: str) -> np.ndarray:
    """A C-contiguous array of zeros, dtype ``code[0]``, ``int(code[1])`` dimensions of 2."""
    return np.zeros((2,) * int(code[1]), dtype=_DTYPES[code[0]])


def _kernels() -> dict[str, Any]:
    """Name -> numba dispatcher of every compiled kernel of the simulator."""
    from sim_backend import _stepping as st
    from sim_backend import _sweepkernel as sk
    from sim_backend._fnoise import _interval_means
    from sim_backend._recursion import _filter_complex, _filter_real
    from sim_backend.zi import run_kernel

    return {
        "_recursion._filter_real": _filter_real,
        "_recursion._filter_complex": _filter_complex,
        "_fnoise._interval_means": _interval_means,
        "_stepping.rc_cascade": st.rc_cascade,
        "_stepping.evolve_tone": st.evolve_tone,
        "_stepping.plan_tones": st.plan_tones,
        "_stepping.evolve_block": st.evolve_block,
        "_stepping.baseband_lines": st.baseband_lines,
        "_stepping.port_peak": st.port_peak,
        "_stepping.sample_block": st.sample_block,
        "_stepping.point_stats": st.point_stats,
        "_stepping.noise_gather": st.noise_gather,
        "zi._fastkernel.run_kernel": run_kernel,
        "_sweepkernel.sweep_points": sk.sweep_points,
        "_sweepkernel.thermal_counts": sk.thermal_counts,
    }


def _warm_calls() -> dict[str, Callable[[], object]]:
    """Name -> a tiny call of that kernel with its call site's argument types."""
    k = _kernels()
    z2 = np.zeros(2, dtype=np.complex128)
    m2 = np.zeros((2, 2), dtype=np.complex128)
    f2 = np.zeros(2)
    # x0, xss, lam, vec, vinv, dt_s, n (no step), ys (no noise rows), w_axes, kicks, kick_sd
    no_kicks = np.zeros((0, 2, 0), dtype=np.complex128)
    tone_args = (
        z2,
        z2,
        z2 - 1.0,
        m2,
        m2,
        1e-3,
        0,
        np.zeros((2, 0)),
        f2,
        no_kicks,
        np.zeros((0, 2)),
    )
    return {
        "_recursion._filter_real": lambda: k["_recursion._filter_real"](0.0, 1.0, 0.5, f2, 0.0),
        "_recursion._filter_complex": lambda: k["_recursion._filter_complex"](
            0.0, 1.0, 0.5 + 0j, z2.copy(), 0j
        ),
        "_fnoise._interval_means": lambda: k["_fnoise._interval_means"](
            np.zeros((0, 2)), f2, f2, f2, f2, f2.copy(), 0.0, 0.0, True, 0.0, True
        ),
        "_stepping.rc_cascade": lambda: k["_stepping.rc_cascade"](z2.copy(), 0.5, z2.copy(), 1),
        "_stepping.evolve_tone": lambda: k["_stepping.evolve_tone"](*tone_args),
        **_open_loop_calls(k, z2, m2, f2, no_kicks),
        **_sweep_batch_calls(k),
        "zi._fastkernel.run_kernel": lambda: k["zi._fastkernel.run_kernel"](
            0, 1e-3, *(_zeros(c) for c in _RUN_KERNEL_ARRAYS.split())
        ),
    }


def _open_loop_calls(
    k: dict[str, Any], z2: np.ndarray, m2: np.ndarray, f2: np.ndarray, no_kicks: np.ndarray
) -> dict[str, Callable[[], object]]:
    """Tiny calls of the open-loop path's point kernels (``_gyrodie``, ``zi._hf2``,
    ``zi._demod``, ``zi._sweeper``), with their call sites' types: one line, one tone."""
    i1 = np.zeros(1, dtype=np.int64)
    pv = np.zeros((1, 2), dtype=np.int64)
    c1 = np.zeros(1, dtype=np.complex128)
    x = np.zeros((1, 2), dtype=np.complex128)
    phasors = np.ones((1, 4), dtype=np.complex128)
    # x, tone_idx, w_tone, lam, vec, vinv, xss, thermal, dt_s, n (one step: a block ends
    # on its last step), ys, w_axes, kicks, c_diag, kt_j, m_kg, negligible, peak_points
    block_args = (
        x, i1, np.ones(1), x - 1.0, m2[None], m2[None], x.copy(), np.zeros((1, 2), np.bool_),
        1e-3, 1, np.zeros((0, 0)), f2, no_kicks, f2, 1.0, 1.0, 1e-6, 64,
    )  # fmt: skip
    return {
        "_stepping.plan_tones": lambda: k["_stepping.plan_tones"](
            np.eye(2), np.eye(2), 1.0, np.ones(1), x.copy()
        ),
        "_stepping.evolve_block": lambda: k["_stepping.evolve_block"](*block_args),
        "_stepping.baseband_lines": lambda: k["_stepping.baseband_lines"](
            pv,
            c1,
            i1,
            i1,
            f2,
            np.zeros(2, np.int64),
            f2,
            f2,
            1.0,
            1.0,
            np.zeros((1, 2, 0), np.complex128),
            np.zeros(0),
        ),
        "_stepping.port_peak": lambda: k["_stepping.port_peak"](pv, c1, i1, i1, f2, x, phasors),
        "_stepping.sample_block": lambda: k["_stepping.sample_block"](
            z2, 0.0, 1e-3, 1.0, 1.0, 0, 1.0
        ),
        "_stepping.point_stats": lambda: k["_stepping.point_stats"](f2, f2, f2),
        "_stepping.noise_gather": lambda: k["_stepping.noise_gather"](
            f2, 0.0, 0.0, 1e-3, 1e-3, np.zeros((2, 2))[0]
        ),
    }


#: ``sweep_points``' arguments (``sim_backend/zi/_sweepbatch.py``'s call): dtype letter and
#: dimensions; ``t`` the noise buffers' pair, ``s`` a float; the per-point ones empty.
_SWEEP_POINTS_ARRAYS = (
    "c2 e1 e1i e1 e2 e2 e2 e2 e2 e2 e2 e1i f1 f1 i1 i1 i1 c2 f2 f1 f2 f1 f1 f1 f2 t f2 i1 f1 "
    "f1 i2 c1 i1 i1 c2 i2 f2 i2 c2 f2 f1 s s f3 i2 f1 c3 i1"
)


def _sweep_batch_calls(k: dict[str, Any]) -> dict[str, Callable[[], object]]:
    """A batch of no points (``sweep_points`` returns at once) and its thermal counts."""

    def arg(code: str) -> Any:
        if code == "t":
            return (np.zeros(0), np.zeros(0))
        if code == "s":
            return 0.0
        if code[0] == "e":  # a per-point array: none
            dtype = np.int64 if code.endswith("i") else np.float64
            return np.zeros((0,) + (2,) * (int(code[1]) - 1), dtype=dtype)
        return _zeros(code)

    args = [arg(c) for c in _SWEEP_POINTS_ARRAYS.split()]
    return {
        "_sweepkernel.sweep_points": lambda: k["_sweepkernel.sweep_points"](*args),
        "_sweepkernel.thermal_counts": lambda: k["_sweepkernel.thermal_counts"](
            np.zeros((0, 2)), np.zeros(2), np.zeros(2)
        ),
    }


def warm_kernels() -> dict[str, float]:
    """Call every compiled kernel once with tiny arguments of its call site's types.

    Returns
    -------
    dict
        Kernel name -> CPU s of its call (``time.process_time``: numba's target and the
        cached code loaded, or compiled when there is no cache), in the order called.
    """
    cpu_s: dict[str, float] = {}
    for name, call in _warm_calls().items():
        c0 = time.process_time()
        call()
        cpu_s[name] = time.process_time() - c0
    return cpu_s


def kernel_signatures() -> dict[str, int]:
    """Kernel name -> how many argument-type signatures it has compiled or loaded so far."""
    return {name: len(d.signatures) for name, d in _kernels().items()}
