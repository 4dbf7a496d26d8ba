"""Circular (quadrature-FM) drive: one oscillator on both electrodes, one circular orbit tracked.

With matched modes a rate Ω splits the degenerate pair into two counter-rotating (circular)
modes at ``f0 ± k·Ω/360`` (Ω in °/s, k the angular gain). A single electrode excites both
equally; their sum crosses the PLL's phase at the centre and a PLL on it does not follow
either (``docs/decisions.md``). Driving both electrodes from one oscillator with the forces
90° apart excites only the circular mode of that sense of rotation, whose response is a
single Lorentzian shifted by exactly ``k·Ω/360``: the PLL then tracks the rate linearly.

The drive is the thesis's pure-AC single-port scheme (2.4.2.1): AC at ``f0/2`` on each
electrode pulls with V² at ``f0``, so the voltages are 45° apart for forces 90° apart, and
the motion is read feedthrough-free at ``3·f0/2`` (the DC-bias 1ω current's feedthrough
would dominate the sum of both electrodes' currents and flatten the phase). The HF2's MF
option routes output 2 to oscillator 1 at that phase (:meth:`drivers.zurich.HF2LI.route_output`).

The amplitudes are balanced by measurement, not taken from the catalog: each mode is
located alone with the same AC amplitude ``A`` on its electrode; the 3ω current of a mode
goes as ``C1² A³ Q`` and its motion as ``C1 A² Q`` (C1 the electrode's capacitance slope), so
equal motion on both axes needs ``A_side / A_bottom = (r · Q_b / Q_s)^(1/4)`` with ``r`` the
ratio of the fitted 3ω amplitudes (bottom over side).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from labgyro.analysis import ResonanceFit
from labgyro.catalog import DeviceSpec
from labgyro.core import InstrumentError, StationConfigError
from labgyro.run import DataStream
from labgyro.station import Station
from procedures.blocks._lock import TrackedMode, locate, lock_mode
from procedures.blocks._probe import Probe, configure_detection, gap_fraction_3w, wiring_probe
from procedures.blocks._recording import Progress

__all__ = [
    "ORBITS",
    "CircularDrive",
    "CircularDriveError",
    "balance_ratio",
    "centre_hz",
    "circular_probes",
    "circular_results",
    "lock_circular",
    "readout_bias_hz",
]

#: HF2 input range of the circular drive's port, V (the HF2's largest).
CIRCULAR_INPUT_RANGE_V = 2.0


class CircularDriveError(InstrumentError):
    """The circular drive cannot be set up on this die (modes not matched)."""


#: orbit name → sign of the side electrode's phase lead (force lead ±90°, voltage ±45°)
ORBITS = {"ccw": 1, "cw": -1}


@dataclass(frozen=True)
class CircularDrive:
    """How the orbit was set up (recorded in the results)."""

    bottom_vpk: float
    side_vpk: float
    phase_deg: float
    f0_bottom_hz: float
    f0_side_hz: float
    q_bottom: float
    q_side: float
    ratio_3w: float
    balance_rel_err: float
    #: each mode's motion alone, fraction of its gap (from its 3ω current)
    gap_fraction_bottom: float = math.nan
    gap_fraction_side: float = math.nan
    #: the orbit's lock point at rest (Hz): the modes' centre, their fits' 3ω bias corrected
    f_lock_hz: float = math.nan
    #: the orbit's own fitted f0 (Hz), for comparison (biased low by its 3ω readout)
    f0_orbit_fit_hz: float = math.nan
    #: 1σ of the measured setpoint phase (deg)
    setpoint_err_deg: float = math.nan

    @property
    def mismatch_hz(self) -> float:
        """Located side-mode frequency minus bottom-mode frequency (Hz)."""
        return self.f0_side_hz - self.f0_bottom_hz


def balance_ratio(
    fit_bottom: ResonanceFit,
    fit_side: ResonanceFit,
    *,
    bottom_vpk: float = 1.0,
    side_vpk: float = 1.0,
) -> tuple[float, float, float]:
    """(A_side/A_bottom for equal motion on both axes, its relative 1σ error, the 3ω
    amplitude ratio r at equal amplitude).

    ``fit_bottom`` and ``fit_side`` come from each mode alone at ``bottom_vpk`` and
    ``side_vpk`` on its electrode; the 3ω amplitudes are brought to equal drive by the
    ``A³`` law (module docs). The error propagates the fits' amplitude and Q errors.
    """
    ab, as_ = abs(fit_bottom.amplitude), abs(fit_side.amplitude)
    r = (ab / bottom_vpk**3) / (as_ / side_vpk**3)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"3ω amplitude ratio must be finite and > 0, got {r}")

    def rel_amp(fit: ResonanceFit) -> float:
        c = fit.covariance
        a = fit.amplitude
        u = np.array([a.real, a.imag]) / abs(a)  # d|a| / d(Re a, Im a)
        var = float(u @ c[2:4, 2:4] @ u)
        return math.sqrt(max(var, 0.0)) / abs(a)

    rel = 0.25 * math.sqrt(
        rel_amp(fit_bottom) ** 2
        + rel_amp(fit_side) ** 2
        + (fit_bottom.q_err / fit_bottom.q) ** 2
        + (fit_side.q_err / fit_side.q) ** 2
    )
    return (r * fit_bottom.q / fit_side.q) ** 0.25, rel, r


def readout_bias_hz(fit: ResonanceFit, gap_fraction: float, spec: DeviceSpec, el: str) -> float:
    """How far a 3ω fit's f0 sits below its mode (Hz; add it to the fit's f0).

    A plate's capacitance ``C0·g/(g − x)`` has an ``x²/g²`` term that adds ``(X/2g)·L²``
    (phase 2φ) to the 3ω line ``L``, which shifts a Lorentzian fit by ``−(X/g)(f0/Q)/4``
    (docs/physics.md; the correction ``match-modes`` applies to its untuned mode). A comb's
    capacitance is linear in x: no such term, no bias.
    """
    if spec.electrode(el).is_comb:
        return 0.0
    return 0.25 * gap_fraction * fit.f0_hz / fit.q


def centre_hz(
    spec: DeviceSpec,
    fit_bottom: ResonanceFit,
    fit_side: ResonanceFit,
    bottom_vpk: float,
    side_vpk: float,
    current_gain_v_per_a: float,
) -> tuple[float, float, float]:
    """(the modes' centre, Hz; each mode's motion, fraction of its gap) from the two 3ω
    fits of each mode alone (at ``bottom_vpk`` / ``side_vpk`` on its electrode): the mean
    of their f0, each corrected by :func:`readout_bias_hz` for the motion its 3ω current
    gives (:func:`procedures.blocks.gap_fraction_3w`)."""
    gain = current_gain_v_per_a
    fb, fs = fit_bottom, fit_side
    g_b = gap_fraction_3w(fb.amplitude, bottom_vpk, fb.f0_hz / 2, spec, "bottom", gain)
    g_s = gap_fraction_3w(fs.amplitude, side_vpk, fs.f0_hz / 2, spec, "side", gain)
    f_b = fb.f0_hz + readout_bias_hz(fb, g_b, spec, "bottom")
    f_s = fs.f0_hz + readout_bias_hz(fs, g_s, spec, "side")
    return 0.5 * (f_b + f_s), g_b, g_s


def _check_matched(
    station: Station,
    dev: str,
    fit_b: ResonanceFit,
    fit_s: ResonanceFit,
    max_linewidths: float,
    bottom_vdc_v: float,
) -> None:
    """CircularDriveError (the bottom AC off) when the located modes are too far apart."""
    lw = fit_b.f0_hz / fit_b.q
    if abs(fit_s.f0_hz - fit_b.f0_hz) > max_linewidths * lw:
        station.set_drive(dev, vdc_v=bottom_vdc_v, vac_pk_v=0.0)
        raise CircularDriveError(
            station.hf2.name,
            "circular drive",
            f"{dev}: the modes are {fit_s.f0_hz - fit_b.f0_hz:+.3g} Hz apart, more than "
            f"{max_linewidths:g} linewidth ({max_linewidths * lw:.3g} Hz): "
            "a circular orbit needs matched modes (match them, or use the linear drive "
            "with dual tracking and the split model)",
        )


def _locate_side(
    station: Station,
    spec: DeviceSpec,
    side: Probe,
    fit_b: ResonanceFit,
    bottom_vpk: float,
    side_vdc_v: float,
    sweep: DataStream,
    avg_tc: float,
) -> tuple[ResonanceFit, float, tuple[float, float, float]]:
    """The sidewall mode alone: a first pass at the bottom's amplitude, then one at the
    balanced amplitude (equal motion on both axes, so the side's weaker 3ω current is read
    as well as it can be). (its fit, the amplitude it was fitted at, :func:`balance_ratio`)."""
    dev, hf2 = spec.id, station.hf2
    side_probe_vpk = side_fit_vpk = bottom_vpk
    bal = (math.nan, math.nan, math.nan)
    hf2.set_oscillator(side.osc, fit_b.f0_hz / side.divisor)
    for k in range(2):
        station.check_drive(dev, vdc_v=side_vdc_v, vac_pk_v=side_probe_vpk, electrode="side")
        station.set_drive(dev, vdc_v=side_vdc_v, vac_pk_v=side_probe_vpk, electrode="side")
        fit_s = locate(station, side, spec, "sense", sweep=sweep, avg_tc=avg_tc)
        station.set_drive(dev, vdc_v=side_vdc_v, vac_pk_v=0.0, electrode="side")
        bal = balance_ratio(fit_b, fit_s, bottom_vpk=bottom_vpk, side_vpk=side_probe_vpk)
        side_fit_vpk, side_probe_vpk = side_probe_vpk, bottom_vpk * bal[0]
        if k == 0:
            hf2.set_oscillator(side.osc, fit_s.f0_hz / side.divisor)
    return fit_s, side_fit_vpk, bal


def circular_probes(station: Station, device_id: str) -> tuple[Probe, Probe]:
    """The 3ω probes (harmonic 3, divisor 2) of the bottom and side electrodes.

    Raises StationConfigError (before anything is touched) when the sidewall has no output
    or the HF2 has no MF option.
    """
    bottom = wiring_probe(station, device_id, "bottom", harmonic=3, divisor=2, feedthrough=False)
    side = wiring_probe(station, device_id, "side", harmonic=3, divisor=2, feedthrough=False)
    if bottom is None or side is None:
        raise StationConfigError(
            station.source,
            "wiring",
            f"{device_id}: a circular drive needs both the bottom and the sidewall electrode "
            "on HF2 outputs (drive_output and sense_output)",
        )
    if not station.hf2.has_mf:
        raise StationConfigError(
            station.source,
            "instruments.hf2.options",
            "a circular drive needs the HF2 MF option (both outputs on one oscillator); "
            f"installed: {', '.join(station.hf2.options) or 'none'}",
        )
    return bottom, side


def lock_circular(
    station: Station,
    spec: DeviceSpec,
    bottom: Probe,
    side: Probe,
    *,
    bottom_vpk: float,
    orbit: str,
    current_gain_v_per_a: float,
    bandwidth_hz: float,
    range_linewidths: float,
    lock_timeout_s: float | None,
    sweeps: dict[str, DataStream],
    report: Progress,
    avg_tc: float = 400.0,
    max_mismatch_linewidths: float = 0.1,
    bottom_vdc_v: float = 0.0,
    side_vdc_v: float = 0.0,
    setpoint_record_s: float = 20.0,
) -> tuple[TrackedMode, CircularDrive]:
    """Locate both modes alone, balance the amplitudes, drive the orbit, lock PLL 1 on it.

    The interlock must already have accepted ``bottom_vpk`` on both electrodes; the side
    amplitude found by the balance is checked again before it is applied. The balance
    sweeps average ``avg_tc`` filter time constants per point (400: a balance error of
    1e-4 already bends the line by ~1 mHz at full scale). Raises
    :class:`CircularDriveError` when the located modes are more than
    ``max_mismatch_linewidths`` linewidths apart (an orbit of unmatched modes is not
    circular: its frequency does not follow k·Ω/360). ``bottom_vdc_v`` and ``side_vdc_v``
    are DC tuning biases held on each electrode throughout (a measured mode matching,
    ``procedures.run_match_modes``; the interlock must have accepted them with the AC): they
    soften the higher mode onto the lower one; the forces at f0 stay the AC's ``C1·A²/4``.

    The PLL holds the orbit's phase recorded (``setpoint_record_s``) at the modes' centre
    as measured, :func:`centre_hz` (not the orbit fit's phase at its own, biased, f0).
    """
    dev = spec.id
    # both electrodes' feedthrough and the orbit's current share the port: at 0.8 Vpk and
    # 1 MV/A their sum peaks above the HF2's 1 V range near resonance (it clips): the 2 V range
    configure_detection(station, bottom, current_gain_v_per_a, input_range_v=CIRCULAR_INPUT_RANGE_V)
    hf2 = station.hf2
    sign = ORBITS[orbit]
    # -- each mode alone, same amplitude, its own oscillator
    hf2.route_output(side.output, osc=side.osc, phase_deg=0.0)
    station.set_drive(dev, vdc_v=side_vdc_v, vac_pk_v=0.0, electrode="side")  # the tuning bias
    report(0.02, "circular drive: locating the bottom (drive) mode alone")
    hf2.set_oscillator(bottom.osc, spec.mode("drive").f0_hz / bottom.divisor)
    station.set_drive(dev, vdc_v=bottom_vdc_v, vac_pk_v=bottom_vpk)
    fit_b = locate(station, bottom, spec, "drive", sweep=sweeps["sweep"], avg_tc=avg_tc)
    station.set_drive(dev, vdc_v=bottom_vdc_v, vac_pk_v=0.0)
    report(0.1, "circular drive: locating the sidewall (sense) mode alone")
    fit_s, side_fit_vpk, (ratio, rel, r3) = _locate_side(
        station, spec, side, fit_b, bottom_vpk, side_vdc_v, sweeps["sweep_sense"], avg_tc
    )
    side_vpk = bottom_vpk * ratio
    _check_matched(station, dev, fit_b, fit_s, max_mismatch_linewidths, bottom_vdc_v)
    station.check_drive(dev, vdc_v=side_vdc_v, vac_pk_v=side_vpk, electrode="side")
    # -- the orbit: side output on oscillator 1, voltage 45° (force 90°) ahead or behind
    phase = 45.0 * sign
    hf2.route_output(side.output, osc=bottom.osc, phase_deg=phase)
    hf2.set_oscillator(bottom.osc, 0.5 * (fit_b.f0_hz + fit_s.f0_hz) / bottom.divisor)
    station.set_drive(dev, vdc_v=bottom_vdc_v, vac_pk_v=bottom_vpk)
    station.set_drive(dev, vdc_v=side_vdc_v, vac_pk_v=side_vpk, electrode="side")
    report(0.2, f"circular drive ({orbit}): locating the orbit's mode")
    fit_c = locate(station, bottom, spec, "drive", sweep=sweeps["sweep_circular"])  # 40 tc
    # the lock point: the modes' centre as measured (the orbit's own fit sat 0.43 Hz low on
    # cantilever-1, where the bend is ~390 ppm FS against ~110 at the centre); the PLL holds
    # the orbit's phase measured there (docs/decisions.md, engineer "lockpoint")
    f_lock, g_b, g_s = centre_hz(spec, fit_b, fit_s, bottom_vpk, side_fit_vpk, current_gain_v_per_a)
    lock = lock_mode(
        station,
        bottom,
        spec,
        f"circular ({orbit})",
        bandwidth_hz=bandwidth_hz,
        range_linewidths=range_linewidths,
        lock_timeout_s=lock_timeout_s,
        fit=fit_c,
        lock_at_hz=f_lock,
        setpoint_record_s=setpoint_record_s,
    )
    drive = CircularDrive(
        bottom_vpk=bottom_vpk,
        side_vpk=side_vpk,
        phase_deg=phase,
        f0_bottom_hz=fit_b.f0_hz,
        f0_side_hz=fit_s.f0_hz,
        q_bottom=fit_b.q,
        q_side=fit_s.q,
        ratio_3w=r3,
        balance_rel_err=rel,
        gap_fraction_bottom=g_b,
        gap_fraction_side=g_s,
        f_lock_hz=f_lock,
        f0_orbit_fit_hz=fit_c.f0_hz,
        setpoint_err_deg=lock.setpoint_err_deg,
    )
    return TrackedMode(lock, fit_c, "drive", "bottom", bottom_vdc_v, bottom_vpk, None), drive


def circular_results(drive: CircularDrive) -> dict[str, Any]:
    """Result rows describing the orbit (values, units)."""
    return {
        "circular_bottom_vpk": (drive.bottom_vpk, "V"),
        "circular_side_vpk": (drive.side_vpk, "V"),
        "circular_phase_deg": (drive.phase_deg, "deg"),
        "circular_located_mismatch_hz": (drive.mismatch_hz, "Hz"),
        "circular_q_bottom": (drive.q_bottom, None),
        "circular_q_side": (drive.q_side, None),
        "circular_ratio_3w": (drive.ratio_3w, None),
        "circular_balance_rel_err": (drive.balance_rel_err, None),
        "circular_gap_fraction_bottom": (drive.gap_fraction_bottom, None),
        "circular_gap_fraction_side": (drive.gap_fraction_side, None),
        "circular_lock_hz": (drive.f_lock_hz, "Hz"),
        "circular_orbit_fit_f0_hz": (drive.f0_orbit_fit_hz, "Hz"),
        "circular_setpoint_err_deg": (drive.setpoint_err_deg, "deg"),
    }
