"""Kinematics of the simulated rate table: piecewise-constant acceleration, integrated exactly.

The motion is a list of segments, each with a constant acceleration from its start time to
the next segment's; the last segment always has zero acceleration (rest or constant
velocity). A command at time ``t`` cuts the plan at ``t`` and appends the new one, so the
whole time line — past and planned — is a deterministic function of time: velocity is
piecewise linear, angle piecewise quadratic.

On top of the profile, while the table moves, the true rate carries a sinusoidal ripple
``A sin(2π f t + φ)`` (cogging, servo); its integral is added to the angle analytically.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast, overload

import numpy as np
from numpy.typing import NDArray

__all__ = ["TableProfile"]

_T_START = -1.0e9  # the initial rest segment starts long before any simulated time

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class _Segment:
    t0: float  # s
    theta0_deg: float  # profile angle at t0 (ripple not included)
    v0_dps: float
    a_dps2: float
    moving: bool  # ripple present
    ripple0_deg: float  # integral of the ripple from the start to t0


class TableProfile:
    """Velocity profile of the table, with ripple, as a function of time.

    Parameters
    ----------
    ripple_amplitude_dps : float
        Amplitude A of the rate ripple while moving (°/s).
    ripple_freq_hz : float
        Its frequency f (> 0).
    ripple_phase_rad : float
        Its phase φ at t = 0.
    """

    def __init__(
        self,
        ripple_amplitude_dps: float = 0.0,
        ripple_freq_hz: float = 1.0,
        ripple_phase_rad: float = 0.0,
    ) -> None:
        self.set_ripple(ripple_amplitude_dps, ripple_freq_hz, ripple_phase_rad)
        self._segs: list[_Segment] = [_Segment(_T_START, 0.0, 0.0, 0.0, False, 0.0)]
        self._arrays: tuple[FloatArray, ...] | None = None
        self._starts: list[float] = []  # the segments' t0, with the arrays

    def set_ripple(self, amplitude_dps: float, freq_hz: float, phase_rad: float = 0.0) -> None:
        """Set the ripple (applies to the whole time line, past included)."""
        if not (math.isfinite(amplitude_dps) and amplitude_dps >= 0):
            raise ValueError(f"ripple amplitude must be finite and >= 0, got {amplitude_dps}")
        if not (math.isfinite(freq_hz) and freq_hz > 0):
            raise ValueError(f"ripple frequency must be finite and > 0, got {freq_hz}")
        self.ripple_amplitude_dps = float(amplitude_dps)
        self.ripple_freq_hz = float(freq_hz)
        self.ripple_phase_rad = float(phase_rad)
        if hasattr(self, "_segs"):  # recompute the ripple integrals of the existing plan
            segs = self._segs
            self._segs = segs[:1]
            for prev, seg in itertools.pairwise(segs):
                r0 = self._segs[-1].ripple0_deg + self._ripple_int(prev, seg.t0)
                self._segs.append(
                    _Segment(seg.t0, seg.theta0_deg, seg.v0_dps, seg.a_dps2, seg.moving, r0)
                )
            self._arrays = None

    # ------------------------------------------------------------------ evaluation
    def _ripple_int(self, seg: _Segment, t: float) -> float:
        """Integral of the ripple over [seg.t0, t] (zero when the segment is at rest)."""
        if not seg.moving or self.ripple_amplitude_dps == 0.0:
            return 0.0
        w = 2 * math.pi * self.ripple_freq_hz
        p = self.ripple_phase_rad
        return self.ripple_amplitude_dps / w * (math.cos(w * seg.t0 + p) - math.cos(w * t + p))

    def _table(self) -> tuple[FloatArray, ...]:
        if self._arrays is None:
            s = self._segs
            self._starts = [x.t0 for x in s]
            self._arrays = (
                np.array([x.t0 for x in s]),
                np.array([x.theta0_deg for x in s]),
                np.array([x.v0_dps for x in s]),
                np.array([x.a_dps2 for x in s]),
                np.array([1.0 if x.moving else 0.0 for x in s]),
                np.array([x.ripple0_deg for x in s]),
            )
        return self._arrays

    def _segment_of(self, t: FloatArray) -> int | None:
        """The one segment every time of ``t`` falls in, or None (several, or none)."""
        starts = self._starts
        if t.size == 1:
            lo = hi = float(t.reshape(-1)[0])
        elif t.size > 1:
            lo, hi = float(t.min()), float(t.max())
        else:
            return None
        k = bisect.bisect_right(starts, lo) - 1
        if k < 0 or not (k + 1 == len(starts) or hi < starts[k + 1]):
            return None
        return k

    def _eval(self, t_s: float | FloatArray) -> tuple[FloatArray, ...]:
        t = np.asarray(t_s, dtype=float)
        t0, th0, v0, a, mov, r0 = self._table()
        k = self._segment_of(t)
        if k is not None:  # the usual query: all in one segment
            return self._eval_in(t, k)
        idx = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, len(t0) - 1)
        dt = t - t0[idx]
        v = v0[idx] + a[idx] * dt
        theta = th0[idx] + v0[idx] * dt + 0.5 * a[idx] * dt * dt
        w = 2 * np.pi * self.ripple_freq_hz
        p = self.ripple_phase_rad
        amp = self.ripple_amplitude_dps * mov[idx]
        ripple = amp * np.sin(w * t + p)
        ripple_int = r0[idx] + amp / w * (np.cos(w * t0[idx] + p) - np.cos(w * t + p))
        return t, v, a[idx], theta, ripple, ripple_int

    def _eval_in(self, t: FloatArray, k: int) -> tuple[FloatArray, ...]:
        """:meth:`_eval` for times all in segment ``k``: the same operations on the same
        float64 values, without the search and the gathers (bit for bit the same)."""
        seg = self._segs[k]
        t0, th0, v0, a = seg.t0, seg.theta0_deg, seg.v0_dps, seg.a_dps2
        mov, r0 = 1.0 if seg.moving else 0.0, seg.ripple0_deg
        dt = t - t0
        v = v0 + a * dt
        theta = th0 + v0 * dt + 0.5 * a * dt * dt
        w = 2 * np.pi * self.ripple_freq_hz
        p = self.ripple_phase_rad
        amp = self.ripple_amplitude_dps * mov
        ripple = amp * np.sin(w * t + p)
        ripple_int = r0 + amp / w * (np.cos(w * t0 + p) - np.cos(w * t + p))
        a_t = cast(FloatArray, np.float64(a)) if t.ndim == 0 else np.full(t.shape, a)
        return t, v, a_t, theta, ripple, ripple_int

    @overload
    def profile_rate(self, t_s: float) -> float: ...
    @overload
    def profile_rate(self, t_s: FloatArray) -> FloatArray: ...
    def profile_rate(self, t_s: float | FloatArray) -> float | FloatArray:
        """Deterministic profile velocity (°/s), without ripple."""
        t, v, *_ = self._eval(t_s)
        return float(v) if t.ndim == 0 else v

    @overload
    def rate(self, t_s: float) -> float: ...
    @overload
    def rate(self, t_s: FloatArray) -> FloatArray: ...
    def rate(self, t_s: float | FloatArray) -> float | FloatArray:
        """True table rate (°/s): profile plus ripple while moving."""
        t = np.asarray(t_s, dtype=float)
        self._table()
        k = self._segment_of(t)
        if k is None:
            _, v, _, _, ripple, _ = self._eval(t)
        else:  # the HF2's rate source, every chunk: no angle, no ripple integral
            seg = self._segs[k]
            v = seg.v0_dps + seg.a_dps2 * (t - seg.t0)
            amp = self.ripple_amplitude_dps * (1.0 if seg.moving else 0.0)
            ripple = amp * np.sin(2 * np.pi * self.ripple_freq_hz * t + self.ripple_phase_rad)
        out = v + ripple
        return float(out) if t.ndim == 0 else out

    @overload
    def position(self, t_s: float) -> float: ...
    @overload
    def position(self, t_s: FloatArray) -> FloatArray: ...
    def position(self, t_s: float | FloatArray) -> float | FloatArray:
        """True table angle (deg): exact integral of :meth:`rate` since the start."""
        t, _, _, theta, _, rint = self._eval(t_s)
        out = theta + rint
        return float(out) if t.ndim == 0 else out

    def state(self, t_s: float) -> tuple[float, float, float]:
        """Profile angle (deg, without ripple), velocity (°/s) and acceleration at ``t_s``."""
        _, v, a, theta, _, _ = self._eval(float(t_s))
        return float(theta), float(v), float(a)

    def moving(self, t_s: float) -> bool:
        """True when the profile has a velocity or an acceleration at ``t_s``."""
        _, v, a = self.state(t_s)
        return v != 0.0 or a != 0.0

    # ------------------------------------------------------------------ planning
    def replan(
        self, t_s: float, pieces: Sequence[tuple[float, float]], v_final_dps: float
    ) -> float:
        """Replace the plan from ``t_s`` by ``pieces`` (duration s, acceleration °/s²).

        The last segment holds ``v_final_dps`` (set exactly, so no rounding residue of the
        pieces survives). Returns the time the pieces end.
        """
        t = float(t_s)
        theta, v, _ = self.state(t)
        rip = float(self._eval(t)[5])
        segs = [s for s in self._segs if s.t0 < t]
        tc, th, vc, rc = t, theta, v, rip
        for dur, acc in pieces:
            if dur <= 0:
                continue
            seg = _Segment(tc, th, vc, float(acc), not (vc == 0.0 and acc == 0.0), rc)
            segs.append(seg)
            th = th + vc * dur + 0.5 * acc * dur * dur
            rc = rc + self._ripple_int(seg, tc + dur)
            vc = vc + acc * dur
            tc = tc + dur
        segs.append(_Segment(tc, th, float(v_final_dps), 0.0, v_final_dps != 0.0, rc))
        self._segs = segs
        self._arrays = None
        return tc

    def ramp_to(self, t_s: float, v_target_dps: float, accel_dps2: float) -> float:
        """Trapezoid: from the velocity at ``t_s`` to ``v_target_dps`` at ``accel_dps2``.

        Returns the time the target velocity is reached.
        """
        if not accel_dps2 > 0:
            raise ValueError(f"acceleration must be > 0, got {accel_dps2}")
        _, v, _ = self.state(t_s)
        dv = float(v_target_dps) - v
        pieces = [] if dv == 0.0 else [(abs(dv) / accel_dps2, math.copysign(accel_dps2, dv))]
        return self.replan(t_s, pieces, v_target_dps)

    def move_by(
        self, t_s: float, distance_deg: float, speed_dps: float, accel_dps2: float
    ) -> float:
        """Point-to-point move from rest (trapezoid, or triangle when short); returns its end."""
        if not (speed_dps > 0 and accel_dps2 > 0):
            raise ValueError("speed and acceleration must be > 0")
        if self.moving(t_s):
            raise ValueError("a point-to-point move starts from rest")
        d = abs(float(distance_deg))
        s = math.copysign(1.0, distance_deg)
        if d == 0.0:
            return self.replan(t_s, [], 0.0)
        if d <= speed_dps**2 / accel_dps2:
            ta = math.sqrt(d / accel_dps2)
            pieces = [(ta, s * accel_dps2), (ta, -s * accel_dps2)]
        else:
            ta = speed_dps / accel_dps2
            tc = (d - speed_dps**2 / accel_dps2) / speed_dps
            pieces = [(ta, s * accel_dps2), (tc, 0.0), (ta, -s * accel_dps2)]
        return self.replan(t_s, pieces, 0.0)
