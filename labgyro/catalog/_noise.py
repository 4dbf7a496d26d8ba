"""The die's frequency noise, calibrated so that the *total* at the operating point is the thesis's.

The thesis quotes the Allan minimum of the whole chain (σ_min 30 °/h at 100 s, 69 °/h at 27 s).
Its white part is shared by three sources: the readout chain and the thermomechanical force
(both computed from the physics at the catalog's operating point, ``noise.operating_drive_v_peak``
pure AC at f0/2, 3ω detection, HF2TA at 1 MV/A) and the die's own white FM, which keeps what is
left (:func:`labgyro.analysis.calibrated_die_noise`). Flicker and random-walk FM are the die's
alone. The simulated bench uses exactly these levels; the zero-rate budget reports them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from labgyro.analysis import (
    DieFrequencyNoise,
    NoiseBudget,
    ReadoutChain,
    calibrated_die_noise,
    half_frequency_drive,
    noise_budget,
)
from labgyro.catalog._catalog import DeviceSpec

__all__ = [
    "OPERATING_CURRENT_GAIN_V_PER_A",
    "DieNoiseCalibration",
    "die_noise_calibration",
    "operating_point_budget",
]

#: HF2TA current gain of the operating point (V/A): the project's default decade
OPERATING_CURRENT_GAIN_V_PER_A = 1e6
#: flicker share of the Allan variance at the minimum (docs/physics.md, φ)
FLICKER_FRACTION = 0.5
_ROOM_K = 295.15


@dataclass(frozen=True)
class DieNoiseCalibration:
    """The die's calibrated noise on one mode and what it was calibrated against."""

    die: DieFrequencyNoise
    reachable: bool
    chain_white_fm_h0: float
    budget: NoiseBudget


def operating_point_budget(
    spec: DeviceSpec,
    *,
    mode: str = "drive",
    die: DieFrequencyNoise | None = None,
    scale_factor_hz_per_dps: float | None = None,
    bandwidth_hz: float = 10.0,
) -> NoiseBudget:
    """The budget at the catalog's operating point (small-motion model, initial Q)."""
    noise = spec.noise or {}
    if "operating_drive_v_peak" not in noise:
        raise ValueError(f"{spec.id}: the catalog gives no noise operating point")
    m = spec.mode(mode)
    gap = spec.geometry["gap_m"]
    area = spec.effective_electrode_area_m2
    if mode == "sense":
        area = spec.geometry["thickness_m"] * spec.geometry["plate_length_m"]
    electrode = spec.electrode("side" if mode == "sense" else "bottom")
    drive = half_frequency_drive(
        vac_pk_v=float(noise["operating_drive_v_peak"]),
        mass_kg=spec.modal_mass_kg,
        f0_hz=m.f0_hz,
        q=m.q_initial,
        gap_m=gap,
        area_m2=area,
        dcdx_f_per_m=electrode.dcdx_f_per_m if electrode.is_comb else None,
    )
    chain = ReadoutChain(
        current_gain_v_per_a=OPERATING_CURRENT_GAIN_V_PER_A,
        port_capacitance_f=2.0 * spec.parasitic_capacitance_f,
        drive_capacitance_f=spec.parasitic_capacitance_f,
    )
    sf = scale_factor_hz_per_dps or float(spec.gyro.get("angular_gain", 1.0)) / 360.0
    return noise_budget(
        f0_hz=m.f0_hz,
        q=m.q_initial,
        mass_kg=spec.modal_mass_kg,
        motion_m=drive.motion_m,
        signal_rms_a=drive.current_3w_rms_a,
        detect_hz=drive.detect_hz,
        chain=chain,
        scale_factor_hz_per_dps=sf,
        die=die,
        temp_k=_ROOM_K,
        bandwidth_hz=bandwidth_hz,
    )


def die_noise_calibration(
    spec: DeviceSpec, *, mode: str = "drive", scale_factor_hz_per_dps: float | None = None
) -> DieNoiseCalibration:
    """The die's levels on ``mode`` for the thesis's σ_min and τ of the total (see module docs).

    The levels are of ``y = δf/f0``; the sense mode shares the drive mode's (the thesis's
    zero-rate records track the drive mode, driven through the bottom electrode). Without an
    operating point in the catalog the chain is taken as noiseless (the die then carries the
    whole thesis curve).
    """
    noise = spec.noise
    if noise is None:
        raise ValueError(f"{spec.id}: the catalog has no noise figures")
    sf = scale_factor_hz_per_dps or float(spec.gyro.get("angular_gain", 1.0)) / 360.0
    if mode == "sense":
        # the thesis recorded the drive mode: the sense mode gets the same fractional levels
        return die_noise_calibration(spec, mode="drive", scale_factor_hz_per_dps=sf)
    f0 = spec.mode(mode).f0_hz
    sigma_y = noise["bias_instability_deg_per_h"] / 3600.0 * sf / f0
    tau = noise["bias_instability_tau_s"]
    chain_h0 = 0.0
    if "operating_drive_v_peak" in noise:
        chain = operating_point_budget(spec, mode=mode, scale_factor_hz_per_dps=sf)
        chain_h0 = float(sum(chain.conditions["white_fm_h0"].values()))
    die, ok = calibrated_die_noise(
        sigma_min_y=sigma_y,
        tau_min_s=tau,
        chain_white_fm_h0=chain_h0,
        flicker_fraction=FLICKER_FRACTION,
    )
    budget = (
        operating_point_budget(spec, mode=mode, die=die, scale_factor_hz_per_dps=sf)
        if ("operating_drive_v_peak" in noise)
        else chain_free_budget(die, f0, sf)
    )
    return DieNoiseCalibration(die, ok, chain_h0, budget)


def chain_free_budget(die: DieFrequencyNoise, f0_hz: float, sf: float) -> NoiseBudget:
    """A budget of the die's noise alone (no operating point: a noiseless chain)."""
    return noise_budget(
        f0_hz=f0_hz,
        q=1.0,
        mass_kg=1.0,
        motion_m=1.0,
        signal_rms_a=math.inf,
        detect_hz=f0_hz,
        chain=ReadoutChain(current_gain_v_per_a=1.0, port_capacitance_f=0.0),
        scale_factor_hz_per_dps=sf,
        die=die,
        thermomechanical=False,
    )
