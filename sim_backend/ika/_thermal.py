"""Thermal physics of a hot plate with a die on it, in closed form on a clock.

Every state is a function of clock time. The inputs (heater on/off, setpoint, safety dial,
faults) are piecewise constant; each change starts a *segment* at ``clock.now()`` whose plate
trajectory is known in closed form, made of at most two *phases* of the form

    P(s) = c + b·s + a·exp(-s/τ)            (s = time since the phase began)

and the die, which follows the plate through its own first-order lag
``dD/dt = (P − D)/τ_die``, is then closed form as well:

    D(s) = c + b·(s − τ_die) + (D0 − c + b·τ_die)·exp(-s/τ_die) + a·ψ(s),
    ψ(s) = τ/(τ − τ_die)·(exp(-s/τ) − exp(-s/τ_die))   (→ s/τ_die·exp(-s/τ_die) when τ = τ_die).

Plate laws (r = heating-rate limit in K/s, τ_h heating lag, τ_c cooling constant):

* **heating towards a setpoint S above the plate** — ``dP/dt = min(r, (S − P)/τ_h)``: a linear
  ramp at ``r`` until ``P = S − r·τ_h``, then ``P = S − r·τ_h·exp(-s/τ_h)`` (slope continuous);
  when the gap is already below ``r·τ_h``, only the exponential.
* **heating with the plate above the setpoint** — the regulator cannot cool: the plate cools
  passively (law below) until it reaches ``S`` (when ``S`` is above ambient) and holds there.
* **heater off** — Newton cooling ``P = T_amb + (P0 − T_amb)·exp(-s/τ_c)``.

The effective setpoint is capped at the safety-temperature dial. Events inside a segment are
found in closed form and start a new segment at their exact time: the **heater cut-off**
(a watchdog deadline, :meth:`HotPlateThermal.schedule_heater_off`) and the **safety circuit**
tripping when the plate crosses the safety temperature (only reachable with the
over-temperature fault, a stuck heater that drives the plate up at the rate limit towards
``safety + runaway_margin_k``, or by turning the dial below the plate's temperature). A tripped
safety circuit disconnects the heater until :meth:`HotPlateThermal.reset_safety_circuit`.

Evaluation never integrates: the state at 5 h is a handful of exponentials.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import threading
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from labgyro.core import Clock

__all__ = ["HotPlateThermal"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class _Phase:
    """``P(s) = c + b s + a exp(-s/tau)`` from absolute time ``t0``; die starts at ``die0``."""

    t0: float
    c: float
    b: float
    a: float
    tau: float
    die0: float

    def plate(self, s: FloatArray) -> FloatArray:
        out = self.c + self.b * s
        if self.a != 0.0:
            out = out + self.a * np.exp(-s / self.tau)
        return np.asarray(out, dtype=float)

    def die(self, s: FloatArray, tau_d: float) -> FloatArray:
        c, b = self.c, self.b
        out = c + b * (s - tau_d) + (self.die0 - c + b * tau_d) * np.exp(-s / tau_d)
        if self.a != 0.0:
            out = out + self.a * _psi(s, self.tau, tau_d)
        return np.asarray(out, dtype=float)

    def crossing(self, level: float, duration: float) -> float | None:
        """First ``s`` in ``(0, duration]`` where the plate rises through ``level``."""
        if self.a == 0.0:
            if self.b <= 0.0:
                return None
            s = (level - self.c) / self.b
        else:
            if self.a >= 0.0:  # decaying from above: never rises
                return None
            ratio = (level - self.c) / self.a  # exp(-s/tau) at the crossing
            if not (0.0 < ratio <= 1.0):
                return None
            s = -self.tau * math.log(ratio)
        return s if 0.0 <= s <= duration else None


def _psi(s: FloatArray, tau: float, tau_d: float) -> FloatArray:
    """Die response to a unit ``exp(-s/tau)`` plate term, zero initial value."""
    if abs(tau - tau_d) <= 1e-6 * tau_d:
        k = (tau - tau_d) / (tau * tau_d)
        return np.asarray(s / tau_d * np.exp(-s / tau_d) * (1.0 + 0.5 * k * s), dtype=float)
    return np.asarray(tau / (tau - tau_d) * (np.exp(-s / tau) - np.exp(-s / tau_d)), dtype=float)


@dataclass(frozen=True)
class _State:
    """Inputs and latches; everything a segment's trajectory depends on."""

    heating: bool  # regulator switched on (as commanded)
    setpoint_c: float  # as requested (before the safety cap)
    safety_c: float
    runaway: bool  # over-temperature fault: heater stuck on
    cutoff_at_s: float | None
    cutoff_fired_at_s: float | None
    safety_tripped_at_s: float | None

    @property
    def heater_connected(self) -> bool:
        return self.safety_tripped_at_s is None

    @property
    def regulating(self) -> bool:
        return self.heating and self.heater_connected and not self.runaway

    @property
    def running_away(self) -> bool:
        return self.runaway and self.heater_connected


@dataclass(frozen=True)
class _Segment:
    t0: float
    state: _State
    phases: tuple[_Phase, ...]

    def _phase_index(self, t: float) -> int:
        starts = [p.t0 for p in self.phases]
        return max(0, bisect.bisect_right(starts, t) - 1)

    def at(self, t: float, tau_d: float) -> tuple[float, float]:
        ph = self.phases[self._phase_index(t)]
        s = np.asarray(t - ph.t0, dtype=float)
        return float(ph.plate(s)), float(ph.die(s, tau_d))

    def fill(self, t: FloatArray, plate: FloatArray, die: FloatArray, tau_d: float) -> None:
        """Evaluate in place at times ``t`` (all within this segment)."""
        starts = np.array([p.t0 for p in self.phases])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
        for j, ph in enumerate(self.phases):
            m = idx == j
            if m.any():
                s = t[m] - ph.t0
                plate[m] = ph.plate(s)
                die[m] = ph.die(s, tau_d)


class HotPlateThermal:
    """Plate and die temperatures of a hot plate, as functions of clock time.

    Parameters
    ----------
    clock : Clock
        Shared clock; inputs change at ``clock.now()``, states are evaluated at any time.
    ambient_c : float
        Room temperature, °C (cooling target, initial temperature).
    max_rate_k_per_min : float
        Heating-rate limit of the plate, K/min.
    tau_heat_s : float
        First-order lag of the plate approaching its setpoint, s.
    tau_cool_s : float
        Newton cooling time constant of the plate with the heater off, s.
    tau_die_s : float
        Lag of the die (on the plate) behind the plate temperature, s.
    safety_temp_c : float
        Safety-temperature dial, °C: caps the setpoint; the safety circuit trips above it.
    runaway_margin_k : float
        With the over-temperature fault the stuck heater drives the plate towards
        ``safety_temp_c + runaway_margin_k`` (until the safety circuit trips at the dial).
    plate_noise_c, probe_noise_c : float
        Standard deviation of the plate sensor and of the external probe (on the die), K.
    ir_offset_c, ir_noise_c : float
        IR thermometer looking at the die: offset (emissivity error) and noise, K.
    seed : int
        Seed of the reading noise.
    initial_temp_c : float, optional
        Plate and die temperature at creation (default: ambient).
    """

    def __init__(
        self,
        clock: Clock,
        *,
        ambient_c: float = 22.0,
        max_rate_k_per_min: float = 5.0,
        tau_heat_s: float = 120.0,
        tau_cool_s: float = 600.0,
        tau_die_s: float = 60.0,
        safety_temp_c: float = 150.0,
        runaway_margin_k: float = 25.0,
        plate_noise_c: float = 0.02,
        probe_noise_c: float = 0.05,
        ir_offset_c: float = -0.8,
        ir_noise_c: float = 0.2,
        seed: int = 0,
        initial_temp_c: float | None = None,
    ) -> None:
        for key, val in (
            ("max_rate_k_per_min", max_rate_k_per_min),
            ("tau_heat_s", tau_heat_s),
            ("tau_cool_s", tau_cool_s),
            ("tau_die_s", tau_die_s),
            ("runaway_margin_k", runaway_margin_k),
        ):
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"{key} must be positive and finite, got {val}")
        self.clock = clock
        self.ambient_c = float(ambient_c)
        self.max_rate_k_per_s = float(max_rate_k_per_min) / 60.0
        self.tau_heat_s = float(tau_heat_s)
        self.tau_cool_s = float(tau_cool_s)
        self.tau_die_s = float(tau_die_s)
        self.runaway_margin_k = float(runaway_margin_k)
        self.plate_noise_c = float(plate_noise_c)
        self.probe_noise_c = float(probe_noise_c)
        self.ir_offset_c = float(ir_offset_c)
        self.ir_noise_c = float(ir_noise_c)
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        t0 = float(clock.now())
        temp0 = self.ambient_c if initial_temp_c is None else float(initial_temp_c)
        state = _State(
            heating=False,
            setpoint_c=0.0,
            safety_c=float(safety_temp_c),
            runaway=False,
            cutoff_at_s=None,
            cutoff_fired_at_s=None,
            safety_tripped_at_s=None,
        )
        seg, state = self._make_segment(t0, temp0, temp0, state)
        self._segments: list[_Segment] = [seg]
        self._starts: list[float] = [t0]
        self._state = state

    @property
    def max_rate_k_per_min(self) -> float:
        """Heating-rate limit, K/min."""
        return self.max_rate_k_per_s * 60.0

    # ------------------------------------------------------------------ trajectories
    def _heat_towards(self, t0: float, p0: float, d0: float, target: float) -> list[_Phase]:
        r, tau = self.max_rate_k_per_s, self.tau_heat_s
        gap = target - p0
        if gap <= r * tau:
            return [_Phase(t0, target, 0.0, -gap, tau, d0)]
        ramp = _Phase(t0, p0, r, 0.0, tau, d0)
        dur = (gap - r * tau) / r
        d1 = float(ramp.die(np.asarray(dur), self.tau_die_s))
        return [ramp, _Phase(t0 + dur, target, 0.0, -r * tau, tau, d1)]

    def _cool(self, t0: float, p0: float, d0: float, hold_c: float | None) -> list[_Phase]:
        amb, tau = self.ambient_c, self.tau_cool_s
        cool = _Phase(t0, amb, 0.0, p0 - amb, tau, d0)
        if hold_c is None or hold_c <= amb or p0 <= hold_c:
            return [cool]
        dur = tau * math.log((p0 - amb) / (hold_c - amb))
        d1 = float(cool.die(np.asarray(dur), self.tau_die_s))
        return [cool, _Phase(t0 + dur, hold_c, 0.0, 0.0, tau, d1)]

    def _make_segment(
        self, t0: float, p0: float, d0: float, state: _State
    ) -> tuple[_Segment, _State]:
        if state.heater_connected and p0 > state.safety_c + 1e-9:
            state = dataclasses.replace(state, safety_tripped_at_s=t0)  # trips at once
        if state.regulating and state.cutoff_at_s is not None and state.cutoff_at_s <= t0:
            state = dataclasses.replace(
                state, heating=False, cutoff_at_s=None, cutoff_fired_at_s=state.cutoff_at_s
            )
        if state.running_away:
            phases = self._heat_towards(t0, p0, d0, state.safety_c + self.runaway_margin_k)
        elif state.regulating:
            sp = min(state.setpoint_c, state.safety_c)
            if p0 < sp:
                phases = self._heat_towards(t0, p0, d0, sp)
            elif p0 > sp:
                phases = self._cool(t0, p0, d0, hold_c=sp)
            else:
                phases = [_Phase(t0, sp, 0.0, 0.0, self.tau_heat_s, d0)]
        else:
            phases = self._cool(t0, p0, d0, hold_c=None)
        return _Segment(t0, state, tuple(phases)), state

    def _next_event(self, seg: _Segment) -> tuple[float, str] | None:
        st = seg.state
        events: list[tuple[float, str]] = []
        if st.regulating and st.cutoff_at_s is not None and st.cutoff_at_s > seg.t0:
            events.append((st.cutoff_at_s, "cutoff"))
        if st.running_away:
            for j, ph in enumerate(seg.phases):
                end = seg.phases[j + 1].t0 if j + 1 < len(seg.phases) else math.inf
                s = ph.crossing(st.safety_c, end - ph.t0)
                if s is not None:
                    events.append((ph.t0 + s, "safety"))
                    break
        return min(events) if events else None

    def _apply_event(self, kind: str, t: float, st: _State) -> _State:
        if kind == "cutoff":
            return dataclasses.replace(st, heating=False, cutoff_at_s=None, cutoff_fired_at_s=t)
        return dataclasses.replace(st, safety_tripped_at_s=t)

    def _walk(self, t: float, commit: bool) -> list[_Segment]:
        """Segments from the last committed one up to time ``t`` (events applied)."""
        seg = self._segments[-1]
        out = [seg]
        while True:
            ev = self._next_event(seg)
            if ev is None or ev[0] > t:
                return out
            te, kind = ev
            p, d = seg.at(te, self.tau_die_s)
            seg, state = self._make_segment(te, p, d, self._apply_event(kind, te, seg.state))
            out.append(seg)
            if commit:
                self._segments.append(seg)
                self._starts.append(te)
                self._state = state

    def _sync(self) -> float:
        now = float(self.clock.now())
        self._walk(now, commit=True)
        return now

    def _segments_through(self, t_max: float) -> tuple[list[_Segment], list[float]]:
        now = self._sync()
        if t_max <= now:
            return self._segments, self._starts
        virtual = self._walk(t_max, commit=False)[1:]
        segs = self._segments + virtual
        return segs, [s.t0 for s in segs]

    def _change(self, **changes: object) -> None:
        """Apply input changes at ``clock.now()`` (a new segment starts there)."""
        with self._lock:
            now = self._sync()
            last = self._segments[-1]
            p, d = last.at(now, self.tau_die_s)
            state = dataclasses.replace(self._state, **changes)  # type: ignore[arg-type]
            seg, state = self._make_segment(now, p, d, state)
            if last.t0 == now:
                self._segments[-1] = seg
            else:
                self._segments.append(seg)
                self._starts.append(now)
            self._state = state
            self._walk(now, commit=True)  # an event at exactly now

    # ------------------------------------------------------------------ evaluation
    def trace(self, t_s: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """True plate and die temperatures at many times at once (vectorised).

        Parameters
        ----------
        t_s : array_like
            Clock times, s (any order; not before the model was made). Times after
            ``clock.now()`` are predictions with the inputs as they are now.

        Returns
        -------
        plate_c, die_c : ndarray
            Temperatures in °C, shaped like ``t_s``.
        """
        t = np.asarray(t_s, dtype=float)
        flat = t.ravel()
        plate = np.empty_like(flat)
        die = np.empty_like(flat)
        if flat.size == 0:
            return plate.reshape(t.shape), die.reshape(t.shape)
        with self._lock:
            segs, starts = self._segments_through(float(flat.max()))
            if flat.min() < starts[0]:
                raise ValueError(f"time {flat.min()} s is before the model began ({starts[0]} s)")
            idx = np.searchsorted(np.asarray(starts), flat, side="right") - 1
            for i in np.unique(idx):
                m = idx == i
                sub_p = np.empty(int(m.sum()))
                sub_d = np.empty_like(sub_p)
                segs[int(i)].fill(flat[m], sub_p, sub_d, self.tau_die_s)
                plate[m] = sub_p
                die[m] = sub_d
        return plate.reshape(t.shape), die.reshape(t.shape)

    def _at(self, t_s: float | None) -> tuple[float, float]:
        with self._lock:
            t = float(self.clock.now()) if t_s is None else float(t_s)
            segs, starts = self._segments_through(t)
            i = bisect.bisect_right(starts, t) - 1
            if i < 0:
                raise ValueError(f"time {t} s is before the model began ({starts[0]} s)")
            return segs[i].at(t, self.tau_die_s)

    def plate_temp_c(self, t_s: float | None = None) -> float:
        """True plate temperature, °C, at ``t_s`` (default: now)."""
        return self._at(t_s)[0]

    def die_temp_c(self, t_s: float | None = None) -> float:
        """True die temperature, °C, at ``t_s`` (default: now)."""
        return self._at(t_s)[1]

    def plate_reading_c(self) -> float:
        """What the plate's own sensor reads now (true + noise)."""
        return self.plate_temp_c() + self.plate_noise_c * float(self._rng.standard_normal())

    def probe_reading_c(self) -> float:
        """What the external probe (PT1000 at the die) reads now (true die + noise)."""
        return self.die_temp_c() + self.probe_noise_c * float(self._rng.standard_normal())

    def ir_temp_c(self) -> float:
        """What an IR thermometer aimed at the die reads now (die + offset + noise)."""
        return (
            self.die_temp_c()
            + self.ir_offset_c
            + self.ir_noise_c * float(self._rng.standard_normal())
        )

    # ------------------------------------------------------------------ inputs
    def _current(self) -> _State:
        with self._lock:
            self._sync()
            return self._state

    def set_setpoint(self, temp_c: float) -> None:
        """Set the regulator's setpoint, °C (capped at the safety dial when used)."""
        if not math.isfinite(temp_c):
            raise ValueError(f"setpoint must be finite, got {temp_c}")
        self._change(setpoint_c=float(temp_c))

    @property
    def setpoint_c(self) -> float:
        """The setpoint as requested (before the safety cap)."""
        return self._current().setpoint_c

    @property
    def effective_setpoint_c(self) -> float:
        """The setpoint the regulator uses: ``min(setpoint, safety dial)``."""
        st = self._current()
        return min(st.setpoint_c, st.safety_c)

    def heater_on(self) -> None:
        """Switch the regulator on (no effect on the plate while the safety circuit is open)."""
        self._change(heating=True)

    def heater_off(self) -> None:
        """Switch the regulator off."""
        self._change(heating=False)

    @property
    def heating(self) -> bool:
        """True when the heater is regulating (on, connected, no fault)."""
        return self._current().regulating

    @property
    def heating_commanded(self) -> bool:
        """The regulator's on/off switch, whatever the safety circuit does."""
        return self._current().heating

    def set_safety_temp(self, temp_c: float) -> None:
        """Turn the safety-temperature dial, °C (trips at once if the plate is above it)."""
        if not math.isfinite(temp_c):
            raise ValueError(f"safety temperature must be finite, got {temp_c}")
        self._change(safety_c=float(temp_c))

    @property
    def safety_temp_c(self) -> float:
        """The safety-temperature dial, °C."""
        return self._current().safety_c

    def schedule_heater_off(self, t_s: float | None) -> None:
        """Switch the regulator off at clock time ``t_s`` (a watchdog deadline); None cancels.

        A deadline that has already passed takes effect now.
        """
        self._change(cutoff_at_s=None if t_s is None else float(t_s))

    @property
    def heater_cutoff_at_s(self) -> float | None:
        """Pending cut-off time, if any."""
        return self._current().cutoff_at_s

    @property
    def cutoff_fired_at_s(self) -> float | None:
        """When a scheduled cut-off switched the heater off (None: never, or cleared)."""
        return self._current().cutoff_fired_at_s

    def clear_cutoff_record(self) -> None:
        """Forget that a cut-off fired."""
        self._change(cutoff_fired_at_s=None)

    def inject_over_temperature(self) -> None:
        """Fault: the heater sticks on at full power, whatever the regulator says."""
        self._change(runaway=True)

    def clear_over_temperature(self) -> None:
        """Repair the stuck heater (the safety circuit stays open until reset)."""
        self._change(runaway=False)

    @property
    def over_temperature_fault(self) -> bool:
        """True while the stuck-heater fault is injected."""
        return self._current().runaway

    @property
    def safety_tripped_at_s(self) -> float | None:
        """When the safety circuit opened (None while closed)."""
        return self._current().safety_tripped_at_s

    def reset_safety_circuit(self) -> None:
        """Close the safety circuit again (power cycle); re-trips at once if still too hot."""
        self._change(safety_tripped_at_s=None)
