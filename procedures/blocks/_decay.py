"""Free-decay blocks: the motion a DC-bias 1ω sweep implies, the demodulator set for a decay,
and one recorded ring-down (the AC drive switched off, the bias kept)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labgyro.analysis import ResonanceFit
from labgyro.catalog import EPSILON_0_F_PER_M, DeviceSpec
from labgyro.station import Station
from procedures.blocks._overload import overload_context
from procedures.blocks._probe import Probe

__all__ = [
    "Decay",
    "configure_decay_filter",
    "gap_fraction_1w",
    "record_free_decay",
]


def gap_fraction_1w(
    fit: ResonanceFit, spec: DeviceSpec, electrode: str, vdc_v: float, transimpedance_v_per_a: float
) -> float:
    """Motion amplitude / gap at resonance from a DC-bias 1ω fit: the motional current
    ``C' Vdc ẋ`` with the geometric plate's ``C' = ε0 A / g²`` (an over-estimate of C', so an
    under-estimate of the motion)."""
    geo = spec.geometry
    area = (
        spec.electrode_area_m2
        if electrode == "bottom"
        else geo["thickness_m"] * geo["plate_length_m"]
    )
    c1 = EPSILON_0_F_PER_M * area / geo["gap_m"] ** 2
    if spec.electrode(electrode).is_comb:  # a comb's C' is its dC/dx (catalog)
        c1 = spec.electrode_slope_f_per_m(electrode)
    x_pk = (
        abs(fit.amplitude)
        * math.sqrt(2.0)
        / (transimpedance_v_per_a * 2 * math.pi * fit.f0_hz * c1 * vdc_v)
    )
    return float(x_pk / geo["gap_m"])


def configure_decay_filter(station: Station, probe: Probe, f0_hz: float, q: float) -> float:
    """Demodulator of ``probe`` with a time constant of a thirtieth of the decay time
    ``τ = Q/(π f0)`` (4th order), oscillator at ``f0_hz``; returns the time constant (s)."""
    tau = q / (math.pi * f0_hz)
    tc = max(1e-6, tau / 30.0)
    station.hf2.configure_demod(
        probe.demod,
        input=probe.input,
        osc=probe.osc,
        tc_s=tc,
        rate_hz=min(230e3, max(1800.0, 20.0 / tc)),
        order=4,
    )
    station.hf2.set_oscillator(probe.osc, f0_hz)
    return tc


@dataclass(frozen=True)
class Decay:
    """One recorded ring-down: time since the AC drive went off, demodulator X and Y."""

    time_s: np.ndarray
    x_v: np.ndarray
    y_v: np.ndarray

    @property
    def z_v(self) -> np.ndarray:
        return np.asarray(self.x_v + 1j * self.y_v)


def record_free_decay(
    station: Station,
    device_id: str,
    probe: Probe,
    electrode: str,
    *,
    vdc_v: float,
    duration_s: float,
) -> Decay:
    """Switch the AC drive off (the bias stays: the motion keeps its 1ω current and the
    feedthrough vanishes) and record ``duration_s`` of the free decay."""
    t_off = station.clock.now()
    station.set_drive(device_id, vdc_v=vdc_v, vac_pk_v=0.0, electrode=electrode)
    with overload_context(station, probe.output, probe.input):
        rec = station.hf2.record([probe.demod], duration_s)[probe.demod]
    return Decay(rec.time_s - t_off, rec.x_v, rec.y_v)
