"""The 3ω drive-amplitude search: locate a mode at a probe amplitude, estimate its motion from
the 3ω current and choose the working amplitude for a target fraction of the gap.

A high-Q die driven at its catalog test voltage could swing through half its gap: the search
runs at ``probe_fraction`` of the largest amplitude, the motion follows from the 3ω current
(small-motion formula ``|i(3ω)| = (3/2) A ω_a C0 D`` with the geometric plate capacitance — an
upper bound on C0, so D is under-estimated and the target is set well below the limit) and the
motion grows as A², so the working amplitude is ``A_probe · sqrt(target / D_probe)``, never
above the largest amplitude (the catalog test voltage or the requested drive, which the
interlock accepted before anything was touched).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.zurich import SweepResult
from labgyro.catalog import DeviceSpec
from labgyro.station import Station
from procedures.blocks._overload import overload_context
from procedures.blocks._probe import Probe, gap_fraction_3w, mech_freq
from procedures.blocks._sweeps import coarse_search, timing

__all__ = [
    "DriveTarget",
    "Search3w",
    "read_3w",
    "search_3w",
    "working_amplitude",
]


@dataclass(frozen=True)
class DriveTarget:
    """The amplitude rule of a pure-AC (3ω) drive.

    Attributes
    ----------
    max_pk_v : float
        Largest AC amplitude at the die (peak), already accepted by the interlock.
    probe_fraction : float
        The search runs at this fraction of ``max_pk_v``.
    target_gap_fraction : float
        Motion amplitude (fraction of the gap) the working drive aims at.
    """

    max_pk_v: float
    probe_fraction: float
    target_gap_fraction: float

    @property
    def probe_pk_v(self) -> float:
        """The amplitude of the search."""
        return self.max_pk_v * self.probe_fraction


@dataclass(frozen=True)
class Search3w:
    """A coarse 3ω search: the sweep, the mechanical frequency of its peak and the 3ω
    demodulator output (rms, V) there."""

    sweep: dict[int, SweepResult]
    center_hz: float
    z3_v: complex


def search_3w(
    station: Station,
    probe: Probe,
    lo_hz: float,
    hi_hz: float,
    q_guess: float,
    *,
    progress: Callable[[float], None] | None = None,
) -> Search3w:
    """Coarse search over ``[lo_hz, hi_hz]`` (mechanical) under the present drive."""
    res, center = coarse_search(station, probe, lo_hz, hi_hz, q_guess, progress=progress)
    main = res[probe.demod]
    i_pk = int(np.argmin(np.abs(mech_freq(main, probe) - center)))
    return Search3w(res, center, main.z_v[i_pk])


def read_3w(
    station: Station, probe: Probe, f_mech_hz: float, q: float, settle_taus: float
) -> complex:
    """The mean 3ω demodulator output at a known resonance, after ``settle_taus`` decay
    times (the oscillator must already be at ``f_mech_hz / 2``, the drive on)."""
    tau = q / (math.pi * f_mech_hz)
    tc, _, rate = timing(f_mech_hz, q, 1e-3)
    station.hf2.configure_demod(
        probe.demod,
        input=probe.input,
        osc=probe.osc,
        tc_s=tc,
        rate_hz=rate,
        harmonic=probe.harmonic,
    )
    station.clock.sleep(settle_taus * tau + 15 * tc)
    with overload_context(station, probe.output, probe.input):
        s = station.hf2.record([probe.demod], 20 * tc)[probe.demod]
    return complex(float(np.mean(s.x_v)), float(np.mean(s.y_v)))


def working_amplitude(
    z3_v: complex,
    f_mech_hz: float,
    spec: DeviceSpec,
    electrode: str,
    transimpedance_v_per_a: float,
    target: DriveTarget,
) -> float:
    """The AC amplitude (peak) giving ``target.target_gap_fraction`` of motion, from the 3ω
    reading ``z3_v`` taken at ``target.probe_pk_v``; never above ``target.max_pk_v``."""
    a_probe = target.probe_pk_v
    d_probe = gap_fraction_3w(z3_v, a_probe, f_mech_hz / 2, spec, electrode, transimpedance_v_per_a)
    scale = math.sqrt(target.target_gap_fraction / max(d_probe, 1e-12))
    return float(min(target.max_pk_v, a_probe * scale))
