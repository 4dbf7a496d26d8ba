"""The Allan-deviation family of a rate series, and the averaging times it is taken at.

Input series ``y`` are rate (or fractional-frequency) samples at ``rate_hz``, each the mean
over its sample interval ``τ0 = 1/rate_hz``. The phase (angle) is their cumulative sum taken
**after subtracting the mean** (analysis.md: without it, 10⁷ samples of 20 kHz data lose
3e-3 relative accuracy at long τ); the Allan family does not depend on the mean. Averaging
times are integer multiples ``τ = m τ0`` (:func:`taus_for`: octave, decade or log spacing
with Stable32's stop ratio).

Statistics (NIST SP1065; identical to allantools' ``oadev``, ``mdev``, ``tdev``, ``totdev``
with ``data_type="freq"``), each one vectorised pass per τ over the cumulative sum,
processed in cache-sized blocks:

* :func:`overlapping_adev` — overlapping Allan deviation (SP1065 eq. 11),
  ``m <= (n - 1) / 2``;
* :func:`modified_adev` (eq. 14) and :func:`time_dev` (eq. 15, ``τ · mod σ / √3``) —
  ``m <= n / 3``;
* :func:`total_adev` — total deviation (eq. 25, phase reflected at both ends),
  ``m <= n - 1``.
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = [
    "Deviation",
    "FloatArray",
    "IntArray",
    "as_series",
    "factors",
    "mdev_from_sums",
    "modified_adev",
    "oadev_from_sums",
    "overlapping_adev",
    "phase_sums",
    "taus_for",
    "time_dev",
    "total_adev",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_BLOCK = 8192  # samples per block of the per-τ passes (fits the L1/L2 caches)


def as_series(y: npt.ArrayLike, rate_hz: float, min_len: int = 3) -> tuple[FloatArray, float]:
    """Check a rate series and its sample rate.

    Parameters
    ----------
    y : array_like
        The samples: 1-D, finite, at least ``min_len`` of them.
    rate_hz : float
        Sample rate (Hz), finite and > 0.
    min_len : int, optional
        Fewest samples accepted.

    Returns
    -------
    y : numpy.ndarray
        The samples as float64.
    rate_hz : float
        The rate as a float.

    Raises
    ------
    ValueError
        A series of the wrong shape, too short or not finite; a bad rate.
    """
    arr = np.asarray(y, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"the series must be 1-D, got shape {arr.shape}")
    if arr.size < min_len:
        raise ValueError(f"the series is too short: {arr.size} samples (need >= {min_len})")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"the series contains {bad} non-finite value(s) (NaN or inf)")
    rate = float(rate_hz)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
    return arr, rate


def phase_sums(y: FloatArray) -> FloatArray:
    """``S_k = Σ_{i<k} (y_i − ȳ)``, ``k = 0..n`` (phase in units of ``y · τ0``)."""
    s = np.zeros(y.size + 1)
    np.cumsum(y - np.mean(y), out=s[1:])
    return s


def factors(taus: npt.ArrayLike | None, rate_hz: float, n: int, max_m: int, what: str) -> IntArray:
    """Integer averaging factors ``m = round(τ · rate)``: unique, sorted, checked.

    Parameters
    ----------
    taus : array_like or None
        Averaging times (s); None for the octave factors of :func:`taus_for`.
    rate_hz : float
        Sample rate (Hz).
    n : int
        Number of rate samples.
    max_m : int
        Largest factor the statistic allows for ``n`` samples.
    what : str
        Name of the statistic, for the error message.

    Returns
    -------
    numpy.ndarray
        The factors ``m`` (int64), sorted and unique.

    Raises
    ------
    ValueError
        Empty or non-finite taus, τ below ``1/rate_hz`` or above ``max_m / rate_hz``.
    """
    if taus is None:
        return np.rint(taus_for(n, rate_hz) * rate_hz).astype(np.int64)
    t = np.atleast_1d(np.asarray(taus, dtype=np.float64))
    if t.ndim != 1 or t.size == 0:
        raise ValueError("taus must be a non-empty 1-D sequence of averaging times (s)")
    if not np.all(np.isfinite(t)):
        raise ValueError("taus must be finite")
    m = np.unique(np.rint(t * rate_hz)).astype(np.int64)
    if m[0] < 1:
        raise ValueError(f"tau must be >= 1/rate_hz = {1.0 / rate_hz:g} s, got {t.min():g} s")
    if max_m < 1 or m[-1] > max_m:
        raise ValueError(
            f"{what}: tau = {m[-1] / rate_hz:g} s (m = {m[-1]}) needs more data: "
            f"{n} samples allow m <= {max_m} (tau <= {max_m / rate_hz:g} s)"
        )
    return m


def _sum_sq_second_diff(a: FloatArray, m: int, start: int, count: int) -> float:
    """``Σ_{i<count} (a[s+i+2m] − 2 a[s+i+m] + a[s+i])²``, ``s = start``, in cache blocks.

    Each term is formed as ``(a[j+2m] − a[j+m]) − (a[j+m] − a[j])``: differences of the
    cumulative sum (m-sample sums) first, so the rounding error stays at the size of an
    m-sample sum, not of the cumulative sum.
    """
    block = min(_BLOCK, count)
    b1 = np.empty(block)
    b2 = np.empty(block)
    total = 0.0
    for lo in range(0, count, block):
        k = min(block, count - lo)
        i = start + lo
        u = b1[:k]
        v = b2[:k]
        np.subtract(a[i + 2 * m : i + 2 * m + k], a[i + m : i + m + k], out=u)
        np.subtract(a[i + m : i + m + k], a[i : i + k], out=v)
        np.subtract(u, v, out=u)
        total += float(np.dot(u, u))
    return total


def _sum_sq_mod(s: FloatArray, m: int) -> float:
    """``Σ_j (Σ_{i=j}^{j+m−1} D_i)²`` with ``D_i = s[i+2m] − 2 s[i+m] + s[i]`` (SP1065 eq. 14).

    The inner sums are run as ``w_{j+1} = w_j + E_j`` with the third difference
    ``E_j = D_{j+m} − D_j = (s[j+3m] − s[j]) − 3 (s[j+2m] − s[j+m])`` (block sums first, then
    their combination; a cumulative sum of bounded terms carried across blocks), so the
    rounding error does not grow with the size of ``s``.
    """
    count = s.size - 3 * m + 1  # number of inner sums
    n_steps = count - 1
    w = float(np.sum((s[2 * m : 3 * m] - s[m : 2 * m]) - (s[m : 2 * m] - s[0:m])))
    total = w * w
    if n_steps <= 0:
        return total
    block = min(_BLOCK, n_steps)
    e = np.empty(block)
    tmp = np.empty(block)
    for lo in range(0, n_steps, block):
        k = min(block, n_steps - lo)
        ek = e[:k]
        tk = tmp[:k]
        np.subtract(s[lo + 3 * m : lo + 3 * m + k], s[lo : lo + k], out=ek)
        np.subtract(s[lo + 2 * m : lo + 2 * m + k], s[lo + m : lo + m + k], out=tk)
        tk *= 3.0
        ek -= tk
        np.cumsum(ek, out=ek)
        ek += w
        w = float(ek[-1])
        total += float(np.dot(ek, ek))
    return total


class Deviation(NamedTuple):
    """One Allan-family curve: averaging times, deviations and number of terms averaged."""

    taus: FloatArray
    """Averaging times ``m / rate_hz`` (s), sorted, unique."""
    dev: FloatArray
    """Deviation at each τ, in the units of the input (``time_dev``: those × s)."""
    n: IntArray
    """Number of squared terms averaged at each τ (allantools' ``ns``)."""


def taus_for(
    n: int,
    rate_hz: float,
    spacing: Literal["octave", "decade", "log"] = "octave",
    points_per_decade: int = 10,
    *,
    stop_ratio: int = 4,
) -> FloatArray:
    """Averaging times ``τ = m / rate_hz`` with integer factors ``m`` valid for ``n`` samples.

    Parameters
    ----------
    n
        Number of rate samples.
    rate_hz
        Sample rate (Hz).
    spacing
        ``"octave"``: ``m = 1, 2, 4, 8, …``; ``"decade"``: ``m = 1, 2, 4, 10, 20, 40, …``
        (Stable32/allantools); ``"log"``: ``points_per_decade`` log-spaced factors per decade,
        rounded to integers and de-duplicated.
    points_per_decade
        Density of the ``"log"`` spacing.
    stop_ratio
        Largest factor ``m <= n // stop_ratio`` (Stable32's stop ratio 4 for the overlapping
        and modified Allan deviations; every statistic of this module accepts these τ).

    Returns
    -------
    numpy.ndarray
        Sorted averaging times (s); multiply by ``rate_hz`` and round to get ``m``.

    Raises
    ------
    ValueError
        ``n // stop_ratio < 1``, a bad spacing, rate or density.
    """
    n = int(n)
    rate = float(rate_hz)
    if not (math.isfinite(rate) and rate > 0.0):
        raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
    if int(stop_ratio) < 3:
        raise ValueError(f"stop_ratio must be >= 3, got {stop_ratio!r}")
    m_max = n // int(stop_ratio)
    if m_max < 1:
        raise ValueError(
            f"{n} samples are too few for any averaging time (stop ratio {stop_ratio})"
        )
    if spacing == "octave":
        m = 2 ** np.arange(math.floor(math.log2(m_max)) + 1, dtype=np.int64)
    elif spacing == "decade":
        dec = 10 ** np.arange(math.floor(math.log10(m_max)) + 1, dtype=np.int64)
        m = np.sort(np.concatenate([dec, 2 * dec, 4 * dec]))
    elif spacing == "log":
        ppd = int(points_per_decade)
        if ppd < 1:
            raise ValueError(f"points_per_decade must be >= 1, got {points_per_decade!r}")
        k = math.floor(ppd * math.log10(m_max)) + 1
        m = np.unique(np.rint(10.0 ** (np.arange(k) / ppd)).astype(np.int64))
    else:
        raise ValueError(f"spacing must be 'octave', 'decade' or 'log', got {spacing!r}")
    m = m[(m >= 1) & (m <= m_max)]
    return np.asarray(m / rate, dtype=np.float64)


def overlapping_adev(
    y: npt.ArrayLike, rate_hz: float, taus: npt.ArrayLike | None = None
) -> Deviation:
    """Overlapping Allan deviation of a rate (or fractional-frequency) series.

    ``σ²(mτ0) = Σ_{i=0}^{n−2m} (x_{i+2m} − 2x_{i+m} + x_i)² / (2 (n + 1 − 2m) (mτ0)²)`` with
    the phase ``x`` the cumulative sum of ``(y − ȳ) τ0`` starting at 0 (NIST SP1065 eq. 11).

    Parameters
    ----------
    y
        Samples (1-D, finite, >= 3), each the mean over its interval ``1/rate_hz``.
    rate_hz
        Sample rate (Hz).
    taus
        Averaging times (s); rounded to the nearest ``m / rate_hz``, sorted, de-duplicated.
        Default :func:`taus_for` (octaves). ``m`` must satisfy ``1 <= m <= (n − 1) / 2``.

    Returns
    -------
    Deviation
        ``taus``, ``dev`` (units of ``y``), ``n`` (number of second differences).

    Raises
    ------
    ValueError
        Bad series, rate or averaging times.
    """
    arr, rate = as_series(y, rate_hz)
    m_all = factors(taus, rate, arr.size, (arr.size - 1) // 2, "overlapping ADEV")
    dev, cnt = oadev_from_sums(phase_sums(arr), m_all)
    return Deviation(m_all / rate, dev, cnt)


def oadev_from_sums(s: FloatArray, m_all: IntArray) -> tuple[FloatArray, IntArray]:
    """Overlapping ADEV (SP1065 eq. 11) from the phase sums ``s`` of :func:`phase_sums`.

    Parameters
    ----------
    s : numpy.ndarray
        Cumulative sums of the mean-removed series (``n + 1`` points).
    m_all : numpy.ndarray
        Averaging factors, each ``<= (n - 1) / 2``.

    Returns
    -------
    dev : numpy.ndarray
        Deviation per factor, in units of the series.
    count : numpy.ndarray
        Number of second differences averaged per factor.
    """
    dev = np.empty(m_all.size)
    cnt = np.empty(m_all.size, dtype=np.int64)
    for j, m in enumerate(m_all.tolist()):
        count = s.size - 2 * m
        dev[j] = math.sqrt(_sum_sq_second_diff(s, m, 0, count) / (2.0 * count * float(m) ** 2))
        cnt[j] = count
    return dev, cnt


def mdev_from_sums(s: FloatArray, m_all: IntArray) -> tuple[FloatArray, IntArray]:
    """Modified ADEV (SP1065 eq. 14) from the phase sums ``s`` of :func:`phase_sums`.

    Parameters
    ----------
    s : numpy.ndarray
        Cumulative sums of the mean-removed series (``n + 1`` points).
    m_all : numpy.ndarray
        Averaging factors, each ``<= n / 3``.

    Returns
    -------
    dev : numpy.ndarray
        Deviation per factor, in units of the series.
    count : numpy.ndarray
        Number of inner sums averaged per factor.
    """
    dev = np.empty(m_all.size)
    cnt = np.empty(m_all.size, dtype=np.int64)
    for j, m in enumerate(m_all.tolist()):
        count = s.size - 3 * m + 1
        dev[j] = math.sqrt(_sum_sq_mod(s, m) / (2.0 * count * float(m) ** 4))
        cnt[j] = count
    return dev, cnt


def modified_adev(y: npt.ArrayLike, rate_hz: float, taus: npt.ArrayLike | None = None) -> Deviation:
    """Modified Allan deviation (NIST SP1065 eq. 14) of a rate or fractional-frequency series.

    ``mod σ²(mτ0) = Σ_j [Σ_{i=j}^{j+m−1} (x_{i+2m} − 2x_{i+m} + x_i)]² / (2 m² (mτ0)² n_j)``
    over the ``n_j = n + 2 − 3m`` windows of the phase ``x`` (see :func:`overlapping_adev`).

    Parameters
    ----------
    y, rate_hz
        As in :func:`overlapping_adev`.
    taus
        Averaging times (s), ``1 <= m <= n / 3``; default :func:`taus_for`.

    Returns
    -------
    Deviation
    """
    arr, rate = as_series(y, rate_hz)
    m_all = factors(taus, rate, arr.size, arr.size // 3, "modified ADEV")
    dev, cnt = mdev_from_sums(phase_sums(arr), m_all)
    return Deviation(m_all / rate, dev, cnt)


def time_dev(y: npt.ArrayLike, rate_hz: float, taus: npt.ArrayLike | None = None) -> Deviation:
    """Time deviation ``σ_x(τ) = τ · mod σ(τ) / √3`` (NIST SP1065 eq. 15).

    For a rate series in °/s this is an angle (°); for fractional frequency, a time (s).

    Parameters
    ----------
    y, rate_hz, taus
        As in :func:`modified_adev`.

    Returns
    -------
    Deviation
    """
    md = modified_adev(y, rate_hz, taus)
    return Deviation(md.taus, md.taus * md.dev / math.sqrt(3.0), md.n)


def total_adev(y: npt.ArrayLike, rate_hz: float, taus: npt.ArrayLike | None = None) -> Deviation:
    """Total deviation (NIST SP1065 eq. 25): the Allan variance of the phase reflected at ends.

    With ``L = n + 1`` phase points, ``x*`` extends ``x`` by ``x*_{−j} = 2x_0 − x_j`` and
    ``x*_{L−1+j} = 2x_{L−1} − x_{L−1−j}`` (``j = 1..L−2``) and
    ``totvar(mτ0) = Σ_{i=1}^{L−2} (x*_{i−m} − 2x*_i + x*_{i+m})² / (2 (mτ0)² (L − 2))``.

    Parameters
    ----------
    y, rate_hz
        As in :func:`overlapping_adev`.
    taus
        Averaging times (s), ``1 <= m <= n − 1``; default :func:`taus_for`.

    Returns
    -------
    Deviation
    """
    arr, rate = as_series(y, rate_hz)
    m_all = factors(taus, rate, arr.size, arr.size - 1, "total deviation")
    s = phase_sums(arr)
    length = s.size
    inner = s[1:-1]
    ext = np.concatenate([2.0 * s[0] - inner[::-1], s, 2.0 * s[-1] - inner[::-1]])
    mid = length - 2
    dev = np.empty(m_all.size)
    for j, m in enumerate(m_all.tolist()):
        total = _sum_sq_second_diff(ext, m, mid + 1 - m, mid)
        dev[j] = math.sqrt(total / (2.0 * float(m) ** 2 * mid))
    return Deviation(m_all / rate, dev, np.full(m_all.size, mid, dtype=np.int64))
