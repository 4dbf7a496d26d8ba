"""Probe blocks: how a mode is excited and read (electrode, output, input, demodulator,
harmonic) and the detection chain (HF2TA gain, HF2 input) set up for it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.zurich import SweepResult
from labgyro.analysis import (
    feedthrough_capacitance_f,
)
from labgyro.catalog import DeviceSpec
from labgyro.core import StationConfigError
from labgyro.run import Field
from labgyro.station import Station

__all__ = [
    "MODE_ELECTRODES",
    "SWEEP_FIELDS",
    "Probe",
    "capacitance_from_1w",
    "comb_3w_drive",
    "configure_detection",
    "dc_bias_probe",
    "default_bias_v",
    "feedthrough_input_range_v",
    "gap_fraction_3w",
    "mech_freq",
    "wiring_probe",
]


SWEEP_FIELDS = [
    Field("frequency", "Hz", long_name="mechanical frequency (drive × divisor)"),
    Field("r", "V", long_name="demodulator magnitude R (rms)"),
    Field("x", "V", long_name="demodulator X (rms)"),
    Field("y", "V", long_name="demodulator Y (rms)"),
    Field("phase", "rad", long_name="demodulator phase"),
    Field("x_std", "V", long_name="std of X samples per point"),
    Field("y_std", "V", long_name="std of Y samples per point"),
    Field("count", "1", dtype="i8", long_name="samples averaged per point"),
]


@dataclass(frozen=True)
class Probe:
    """How one mode is excited and detected.

    ``demod`` reads the motion at ``harmonic`` × the oscillator; ``feedthrough_demod`` (if
    any) reads the 1ω current at the same points, from which the port capacitance follows.
    """

    output: int
    input: int
    demod: int
    harmonic: int = 1
    divisor: int = 1
    order: int = 4
    feedthrough_demod: int | None = None

    @property
    def osc(self) -> int:
        """An HF2LI without MF drives output ``o`` from oscillator ``o``."""
        return self.output


def mech_freq(res: SweepResult, probe: Probe) -> np.ndarray:
    """Mechanical frequency of each point (the oscillator grid × divisor)."""
    return res.grid_hz * probe.divisor


def capacitance_from_1w(
    z_1w_v: complex, f_drive_hz: float, vac_pk_v: float, transimpedance_v_per_a: float
) -> float:
    """Port capacitance from the 1ω current: |Z| / (2π f · Vac_rms · G)."""
    return feedthrough_capacitance_f(
        z_1w_v, f_drive_hz, vac_pk_v / math.sqrt(2.0), transimpedance_v_per_a
    )


def wiring_probe(
    station: Station,
    device: str,
    electrode: str,
    *,
    harmonic: int,
    divisor: int,
    feedthrough: bool,
    order: int = 4,
) -> Probe | None:
    """The probe for ``electrode`` (``bottom``: drive mode, ``side``: sense mode) of a die.

    None when that electrode is not wired on the station.
    """
    w = station.wiring(device)
    out = w.drive_output if electrode == "bottom" else w.sense_output
    if out is None:
        return None
    # the drive mode's probe reads on demod 3·input (PLL n's detector when n = input); the
    # sense mode's on the next one, so that both can be swept while the other is tracked
    demod = 3 * w.sense_input + (0 if electrode == "bottom" else 1)
    return Probe(
        output=out,
        input=w.sense_input,
        demod=demod,
        harmonic=harmonic,
        divisor=divisor,
        order=order,
        feedthrough_demod=demod + 1 if feedthrough else None,
    )


def configure_detection(
    station: Station, probe: Probe, current_gain_v_per_a: float, input_range_v: float = 1.0
) -> float:
    """HF2TA channel and HF2 input of a probe; returns the transimpedance (V/A, 1 without TA)."""
    gain = 1.0
    if station.hf2ta is not None:
        gain = station.hf2ta.configure(
            probe.input, current_gain_v_per_a=current_gain_v_per_a
        ).transimpedance_v_per_a
    station.hf2.configure_input(probe.input, range_v=input_range_v)
    return gain


def dc_bias_probe(
    station: Station,
    device_id: str,
    electrode: str,
    *,
    vdc_v: float,
    vac_pk_v: float,
    order: int = 4,
) -> Probe:
    """The 1ω DC-bias probe of an electrode, after the interlock accepted the drive.

    Raises before anything is touched: InterlockError for a drive above the die's limit,
    StationConfigError when the electrode has no HF2 output on this station.
    """
    station.check_drive(device_id, vdc_v=vdc_v, vac_pk_v=vac_pk_v, electrode=electrode)
    probe = wiring_probe(
        station, device_id, electrode, harmonic=1, divisor=1, feedthrough=False, order=order
    )
    if probe is None:
        raise StationConfigError(
            station.source, "wiring", f"{device_id}: no HF2 output on its {electrode} electrode"
        )
    return probe


def half_frequency_probe(
    station: Station, device_id: str, electrode: str, *, vac_pk_v: float, order: int = 4
) -> Probe:
    """The pure-AC 3ω probe (drive at f0/2, harmonic 3) of an electrode, after the interlock.

    The thesis's single-port scheme: no DC bias, the motion at f0 = 2 ω_a, the 3ω current
    free of feedthrough. Raises before anything is touched, as :func:`dc_bias_probe`.
    """
    station.check_drive(device_id, vdc_v=0.0, vac_pk_v=vac_pk_v, electrode=electrode)
    probe = wiring_probe(
        station, device_id, electrode, harmonic=3, divisor=2, feedthrough=False, order=order
    )
    if probe is None:
        raise StationConfigError(
            station.source, "wiring", f"{device_id}: no HF2 output on its {electrode} electrode"
        )
    return probe


#: a comb's DC bias does not soften its mode and its 1ω motional current goes as Vdc²: the
#: default bias of a 1ω (DC-bias) probe on a comb electrode is this fraction of the
#: catalog's voltage limit (9 V on crab-leg-2, 75 % of its 12 V interlock limit)
COMB_BIAS_FRACTION = 0.6


def default_bias_v(spec: DeviceSpec, plate_fraction: float, electrode: str = "bottom") -> float:
    """A procedure's default DC bias: ``plate_fraction`` of the catalog pull-in on a
    parallel plate (whose softening and pull-in set it), :data:`COMB_BIAS_FRACTION` of the
    voltage limit on a comb (crab-leg-2's 1ω motional current is 32 % of the feedthrough at
    9 V and Q 3000, 0.4 % at 0.75 V)."""
    frac = COMB_BIAS_FRACTION if spec.electrode(electrode).is_comb else plate_fraction
    return frac * spec.pull_in_v


def comb_3w_drive(station: Station, device: str) -> tuple[float, Probe] | None:
    """A comb drive electrode's single-mode tracking drive: pure AC at f0/2 at the catalog's
    operating point with 3ω detection, ``(vac_pk_v, probe)`` (the interlock checked), or None
    for a plate or a die with no operating point. A comb's 1ω motional current is a fraction
    of the feedthrough (crab-leg-2: 32 % at 9 V, Q 3000): the detected phase then has its
    extremum at the resonance and a PLL locked there loses it once the mode moves (seen at
    1000 °/s); at 3ω there is no feedthrough."""
    spec = station.device_spec(device)
    vac = (spec.noise or {}).get("operating_drive_v_peak")
    if not spec.electrode("bottom").is_comb or vac is None:
        return None
    station.check_drive(device, vdc_v=0.0, vac_pk_v=float(vac))
    probe = wiring_probe(station, device, "bottom", harmonic=3, divisor=2, feedthrough=False)
    assert probe is not None  # the bottom electrode is always wired
    return float(vac), probe


def feedthrough_input_range_v(
    spec: DeviceSpec, vac_pk_v: float, freq_hz: float, current_gain_v_per_a: float
) -> float:
    """The HF2 input range (1 V, else its 2 V maximum) that holds the AC drive's
    feedthrough ``G · A · 2π f · Cp`` (the catalog's port capacitance) with 10 % to spare:
    crab-leg-2's comb at its 5 V pk operating point puts 1.5 V there at 1 MV/A."""
    peak = current_gain_v_per_a * vac_pk_v * 2 * math.pi * freq_hz * spec.parasitic_capacitance_f
    return 1.0 if 1.1 * peak <= 1.0 else 2.0


#: The electrode each mode is excited and read on.
MODE_ELECTRODES = {"drive": "bottom", "sense": "side"}


def gap_fraction_3w(
    z3_v: complex, a_pk: float, f_a: float, spec: DeviceSpec, electrode: str, gain: float
) -> float:
    """Motion amplitude / gap from the 3ω current (small-motion formula).

    The bottom electrode's area is the effective one (the one whose pull-in is the
    catalog's, as the simulator's), not the full plate (which under-stated the motion by
    0.63, 3.1 % reported for 4.9 %). A comb's current is ``(3/2) A ω_a (dC/dx) X``: its
    ``dC/dx`` (catalog) stands for ``C0/g``.
    """
    geo = spec.geometry
    gap = geo["gap_m"]
    if spec.electrode(electrode).is_comb:
        c1 = spec.electrode_slope_f_per_m(electrode)
        i3 = abs(z3_v) * math.sqrt(2.0) / gain
        return i3 / (1.5 * a_pk * 2 * math.pi * f_a * c1 * gap)
    if electrode == "bottom":
        area = spec.effective_electrode_area_m2  # the area the die couples with, not the plate
    else:
        area = geo["thickness_m"] * geo["plate_length_m"]
    c0 = 8.8541878128e-12 * area / gap
    i3_amp = abs(z3_v) * math.sqrt(2.0) / gain  # peak current at 3ω
    return i3_amp / (1.5 * a_pk * 2 * math.pi * f_a * c0)
