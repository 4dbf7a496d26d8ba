"""Harmonic-reading blocks: the lines of a port current on the N9010A spectrum analyzer
(overview, one zoom per harmonic, the line power fitted to the RBW shape) and the same lines
read by HF2 demodulators at harmonics of the drive oscillator.

Units. The analyzer sees the HF2TA output as power into 50 Ω: a line of current amplitude
``I`` (peak) reads ``P = (G I / √2)² / 50 Ω`` with ``G`` the transimpedance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.keysight import N9010A, SpectrumTrace
from labgyro.core import StationConfigError
from labgyro.run import DataStream, Field
from labgyro.station import Station
from procedures.blocks._overload import overload_context
from procedures.blocks._probe import Probe
from procedures.blocks._sweeps import timing

__all__ = [
    "LOAD_OHM",
    "SPECTRUM_FIELDS",
    "LineReading",
    "LineZoom",
    "ZoomSettings",
    "append_trace",
    "dbm_to_w",
    "hf2_harmonic_readout",
    "line_reading",
    "measure_line",
    "measure_overview",
    "spectrum_analyzer",
    "w_to_dbm",
]

#: The analyzer's input impedance (power of a line into it).
LOAD_OHM = 50.0

SPECTRUM_FIELDS = [
    Field("frequency", "Hz", long_name="frequency"),
    Field("power", "dBm", long_name="power into 50 ohm (HF2TA output)"),
]


def dbm_to_w(p_dbm: float) -> float:
    """dBm → W."""
    return 1e-3 * 10.0 ** (p_dbm / 10.0)


def w_to_dbm(p_w: float) -> float:
    """W → dBm (−inf for 0)."""
    return 10.0 * math.log10(p_w / 1e-3) if p_w > 0 else -math.inf


@dataclass(frozen=True)
class LineReading:
    """One harmonic on the analyzer."""

    harmonic: int
    freq_hz: float  # frequency of the highest point
    peak_dbm: float  # highest point
    floor_dbm: float  # mean power of the points > 4 RBW from the line
    power_dbm: float  # fitted line power, floor removed; -inf when not above it
    detected: bool

    def current_pk_a(self, transimpedance_v_per_a: float) -> float:
        """Peak current amplitude of the line (A): √2 · sqrt(50 Ω · P) / G."""
        p = dbm_to_w(self.power_dbm) if math.isfinite(self.power_dbm) else 0.0
        return math.sqrt(2.0 * LOAD_OHM * p) / transimpedance_v_per_a


def _fitted_power_w(
    f: np.ndarray, p: np.ndarray, i_peak: int, rbw_hz: float, floor_w: float
) -> float:
    """Least-squares amplitude of the RBW shape around the peak, floor removed."""
    center = float(f[i_peak])
    top = np.abs(f - f[i_peak]) <= 0.5 * rbw_hz
    if top.sum() >= 5:
        a, b, _ = np.polyfit(f[top] - f[i_peak], p[top], 2)
        if a < 0:
            center += float(np.clip(-b / (2 * a), -0.5 * rbw_hz, 0.5 * rbw_hz))
    body = np.abs(f - center) <= rbw_hz
    g = np.exp(-4.0 * math.log(2.0) * ((f[body] - center) / rbw_hz) ** 2)
    excess = 1e-3 * 10.0 ** (p[body] / 10.0) - floor_w
    return float(np.dot(g, excess) / np.dot(g, g))


def line_reading(
    freq_hz: np.ndarray,
    power_dbm: np.ndarray,
    f_line_hz: float,
    rbw_hz: float,
    harmonic: int,
    detect_db: float,
) -> LineReading:
    """The line at ``f_line_hz`` in a zoom trace.

    * floor: mean power (linear: the RMS detector's power is unbiased) of the points more
      than 4 RBW from the line, where a Gaussian RBW filter has fallen by > 190 dB;
    * peak: the highest point within 2 RBW of the line; detected when it stands
      ``detect_db`` above the floor;
    * power: the line's centre is the vertex of the parabola through the dB points within
      RBW/2 of the peak (a Gaussian is a parabola in dB), then the least-squares amplitude of
      the RBW shape ``exp(−4 ln2 Δf²/RBW²)`` over the points within 1 RBW of it, floor
      removed — many points instead of the single highest one, whose noise (and the
      maximum's bias) would otherwise dominate a weak line.
    """
    f = np.asarray(freq_hz, dtype=float)
    p = np.asarray(power_dbm, dtype=float)
    off = np.abs(f - f_line_hz)
    near = off <= 2.0 * rbw_hz
    far = off > 4.0 * rbw_hz
    if not near.any() or far.sum() < 5:
        raise ValueError(
            f"trace around {f_line_hz:.3f} Hz too narrow for RBW {rbw_hz:g} Hz (need points "
            "within 2 RBW of the line and beyond 4 RBW)"
        )
    i = int(np.flatnonzero(near)[np.argmax(p[near])])
    floor_w = float(np.mean(1e-3 * 10.0 ** (p[far] / 10.0)))
    peak = float(p[i])
    detected = peak - w_to_dbm(floor_w) >= detect_db
    power_w = dbm_to_w(peak) - floor_w
    if detected:
        power_w = _fitted_power_w(f, p, i, rbw_hz, floor_w)
    return LineReading(
        harmonic=harmonic,
        freq_hz=float(f[i]),
        peak_dbm=peak,
        floor_dbm=w_to_dbm(floor_w),
        power_dbm=w_to_dbm(power_w) if power_w > 0 else -math.inf,
        detected=bool(detected),
    )


def spectrum_analyzer(station: Station, probe: Probe, device_id: str) -> N9010A:
    """The station's analyzer, checked to see the HF2 input ``probe`` reads.

    Raises StationConfigError (no analyzer, or one tapped on another input) before anything
    is touched.
    """
    sa = station.spectrum
    if sa is None:
        raise StationConfigError(
            station.source,
            "instruments.spectrum_analyzer",
            "the spectrum procedure needs a spectrum analyzer (station file section "
            "instruments.spectrum_analyzer; on the simulated bench spectrum=True)",
        )
    sec = station.config.instruments.spectrum_analyzer
    tapped = None if sec is None else sec.hf2_input
    if tapped is not None and tapped != probe.input:
        raise StationConfigError(
            station.source,
            "instruments.spectrum_analyzer.hf2_input",
            f"the analyzer sees HF2 input {tapped}, but {device_id} is sensed on input "
            f"{probe.input}",
        )
    return sa


def append_trace(stream: DataStream, trace: SpectrumTrace) -> None:
    """Append an analyzer trace to an NXdata stream of :data:`SPECTRUM_FIELDS`."""
    stream.append(frequency=trace.frequency_hz, power=trace.power_dbm)


def measure_overview(
    sa: N9010A, f_drive_hz: float, top_harmonic: int, points: int
) -> SpectrumTrace:
    """One trace from 0.5ω to (n + 0.5)ω, its RBW four point spacings (within range)."""
    span = top_harmonic * f_drive_hz
    lo, hi = sa.rbw_range_hz
    rbw = min(hi, max(lo, 4 * span / points))
    trace, _ = sa.measure(
        center_hz=0.5 * (top_harmonic + 1) * f_drive_hz, span_hz=span, rbw_hz=rbw, points=points
    )
    return trace


@dataclass(frozen=True)
class ZoomSettings:
    """How each line is zoomed on: RBW, span in RBWs, points, detection threshold."""

    rbw_hz: float
    span_rbw: float
    points: int
    detect_db: float


@dataclass(frozen=True)
class LineZoom:
    """One harmonic's zoom: the trace, the marker-to-peak reading and the fitted line."""

    trace: SpectrumTrace
    marker_hz: float
    marker_dbm: float
    reading: LineReading


def measure_line(sa: N9010A, harmonic: int, f_drive_hz: float, zoom: ZoomSettings) -> LineZoom:
    """Zoom on ``harmonic`` × ``f_drive_hz`` (single sweep, marker to peak) and read the line."""
    f_line = harmonic * f_drive_hz
    trace, marker = sa.measure(
        center_hz=f_line,
        span_hz=zoom.span_rbw * zoom.rbw_hz,
        rbw_hz=zoom.rbw_hz,
        points=zoom.points,
    )
    reading = line_reading(
        trace.frequency_hz,
        trace.power_dbm,
        f_line,
        trace.settings.rbw_hz,
        harmonic,
        zoom.detect_db,
    )
    return LineZoom(trace, marker.freq_hz, marker.power_dbm, reading)


def _third_demod(probe: Probe) -> int:
    """A demodulator of the probe's input bank not used by the probe (for 5ω)."""
    base = 3 * probe.input
    used = {probe.demod, probe.feedthrough_demod}
    return next(base + i for i in range(3) if base + i not in used)


def hf2_harmonic_readout(
    station: Station, probe: Probe, f_mech_hz: float, q: float, tcs: float
) -> dict[int, complex]:
    """Mean demodulator output (rms, V) at harmonics 1, 3 and 5 of the drive oscillator.

    ``probe`` is a 3ω probe with a feedthrough demodulator; the 5ω line is read on the third
    demodulator of its input bank; ``tcs`` is the recording length in filter time constants.
    """
    tc, _, rate = timing(f_mech_hz, q, 1e-3)
    assert probe.feedthrough_demod is not None
    demods = {1: probe.feedthrough_demod, 3: probe.demod, 5: _third_demod(probe)}
    for h, d in demods.items():
        station.hf2.configure_demod(
            d, input=probe.input, osc=probe.osc, tc_s=tc, rate_hz=rate, harmonic=h
        )
    station.clock.sleep(15.0 * tc)  # filters settled (4th order: < 1e-4 after 15 tc)
    with overload_context(station, probe.output, probe.input):
        streams = station.hf2.record(list(demods.values()), tcs * tc)
    out: dict[int, complex] = {}
    for h, d in demods.items():
        s = streams[d]
        if s.x_v.size == 0:
            raise RuntimeError(f"HF2 demodulator {d} returned no samples")
        out[h] = complex(float(np.mean(s.x_v)), float(np.mean(s.y_v)))
    return out
