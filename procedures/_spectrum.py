"""Harmonics of the single-port current on the spectrum analyzer (thesis 2.4.2.1, eqs. 2.26-2.34).

Physics. A pure AC voltage ``V = Vac cos(ωt)`` on an electrode pulls with ``V²``, i.e. at DC
and at ``2ω``: with ``ω = ω0/2`` the force — and so the motion ``x`` — is at ``2ω = ω0``. The
port current ``i = d/dt[C(x) V]`` multiplies the voltage line (``ω``) by the capacitance:
``C0`` gives the **1ω** feedthrough, ``C1 x`` (x at ``2ω``) mixes to **1ω and 3ω**, ``C2 x²``
(``x²`` at 0 and ``4ω``) to **1ω, 3ω and 5ω**. Every line is an odd multiple of ω: the **2ω**
force frequency (and 4ω) carries motion but no current, so the analyzer sees only the noise
floor there — its reading is reported as an upper bound. ``|i(3ω)| ≈ (3/2) ω Vac C0 D`` for
a motion ``D`` of the gap and ``|i(5ω)/i(3ω)| ~ D``.

Procedure.

1. Locate the mode as the 3ω method does (HF2 sweeper at harmonic 3 of a half-frequency
   drive): a coarse search at a probe amplitude, the motion estimated from the 3ω current,
   the working amplitude chosen for ``target_gap_fraction`` of the gap — never above the
   catalog test voltage nor the interlock limit (checked before anything is touched) — and
   a fine sweep at that amplitude (the electrostatic spring of ``⟨V²⟩`` moves f0 with it).
2. Drive at ``f0/2`` and wait for the motion to settle.
3. Read the 1ω, 3ω and 5ω lines with three HF2 demodulators (an independent readout of the
   same current, kept in the results as ``hf2_*``).
4. On the spectrum analyzer: one overview trace from 0.5ω to (n+0.5)ω, then one zoom per
   harmonic (span ``span_rbw`` × RBW around ``kω``, single sweep, marker to peak). Each zoom
   gives the line power (the RBW shape fitted to the points within 1 RBW of the line, floor
   removed: :func:`line_reading`), the floor (mean power beyond 4 RBW) and whether the
   line's peak stands ``detect_db`` above it; the marker reading is kept beside.

Units. The analyzer sees the HF2TA output as power into 50 Ω: a line of current amplitude
``I`` (peak) reads ``P = (G I / √2)² / 50 Ω`` with ``G`` the transimpedance; the results give
both (``*_power_dbm``, ``*_current_pk_a``). Traces go to NXdata ``spectrum`` (overview) and
``line_<k>w`` (frequency in Hz, power in dBm).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivers.keysight import N9010A, SpectrumTrace
from labgyro.core import StationConfigError
from labgyro.run import DataStream, Field, Result, RunFile
from labgyro.station import Station
from procedures._registry import param
from procedures.blocks import (
    MODE_ELECTRODES,
    Probe,
    Progress,
    append_sweep,
    coarse_search,
    configure_detection,
    fine_sweep,
    gap_fraction_3w,
    mech_freq,
    open_run,
    plain_results,
    sweep_stream,
    timing,
    wiring_probe,
)

__all__ = [
    "SPECTRUM_FIELDS",
    "LineReading",
    "SpectrumConfig",
    "SpectrumOutcome",
    "analyze_spectrum",
    "dbm_to_w",
    "line_reading",
    "run_spectrum",
    "w_to_dbm",
]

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
class SpectrumConfig:
    """Settings of a spectrum run (voltages at the die).

    Attributes
    ----------
    device : str
        Catalog id of the die.
    mode : {"drive", "sense"}
        Which mode is driven (bottom or sidewall electrode).
    drive_vpp : float or None
        Largest AC drive, peak to peak; None takes the catalog's test voltage.
    probe_fraction : float
        The search runs at this fraction of the largest amplitude.
    target_gap_fraction : float
        Motion amplitude (fraction of the gap) the working drive aims at.
    f0_hz : float or None
        Mechanical resonance to drive at half of; None locates it (search + fine sweep).
    harmonics : tuple of int
        Lines measured on the analyzer, in multiples of the drive frequency.
    rbw_hz : float
        Resolution bandwidth of the line zooms.
    span_rbw : float
        Span of a line zoom, in RBWs (the line then sits on the flat top of the filter:
        with 1001 points the nearest point is within RBW/100 of it, < 0.001 dB off).
    points : int
        Points of a line zoom.
    overview_points : int
        Points of the overview trace (its RBW is four point spacings, snapped by the
        analyzer).
    detect_db : float
        A line counts as detected when its peak stands this far above the floor.
    current_gain_v_per_a : float
        HF2TA transimpedance requested.
    input_range_v : float
        HF2 input range.
    settle_taus : float
        Wait after setting the working drive, in mode decay times ``Q / (π f0)``.
    hf2_tcs : float
        HF2 readout: recording length in demodulator time constants.
    """

    device: str = field(metadata=param("--device", "", "catalog device id (see 'labgyro devices')"))
    mode: str = field(
        default="drive", metadata=param("--mode", "", "mode to drive", choices=("drive", "sense"))
    )
    drive_vpp: float | None = field(
        default=None,
        metadata=param(
            "--drive-vpp",
            "V",
            "largest AC drive at the die, peak-to-peak (default the catalog test voltage)",
            metavar="V",
        ),
    )
    probe_fraction: float = field(
        default=0.1,
        metadata=param(
            "--probe-fraction", "", "the search runs at this fraction of the largest amplitude"
        ),
    )
    target_gap_fraction: float = field(
        default=0.03,
        metadata=param(
            "--target-gap-fraction",
            "",
            "motion amplitude the working drive aims at (fraction of the gap)",
        ),
    )
    f0_hz: float | None = field(
        default=None,
        metadata=param(
            "--f0-hz",
            "Hz",
            "mechanical resonance to drive at half of (default: located by a 3ω sweep)",
        ),
    )
    q_guess: float | None = field(
        default=None,
        metadata=param(
            "--q-guess", "", "expected Q (default: the catalog's initial Q; give it for aged dies)"
        ),
    )
    harmonics: tuple[int, ...] = field(
        default=(1, 2, 3, 4, 5),
        metadata=param(
            "--harmonics", "", "lines to measure, in multiples of the drive frequency", metavar="K"
        ),
    )
    rbw_hz: float = field(default=10.0, metadata=param("--rbw-hz", "Hz", "RBW of the line zooms"))
    span_rbw: float = field(
        default=20.0, metadata=param("--span-rbw", "", "span of a line zoom, in RBWs")
    )
    points: int = field(default=1001, metadata=param("--points", "", "points of a line zoom"))
    overview_points: int = field(
        default=4001, metadata=param("--overview-points", "", "points of the overview trace")
    )
    detect_db: float = field(
        default=10.0,
        metadata=param("--detect-db", "dB", "a line is detected this far above the floor"),
    )
    current_gain_v_per_a: float = field(
        default=1e6, metadata=param("--current-gain", "V/A", "HF2TA gain", metavar="V_PER_A")
    )
    input_range_v: float = field(
        default=1.0, metadata=param("--input-range-v", "V", "HF2 signal input range")
    )
    settle_taus: float = field(
        default=12.0,
        metadata=param(
            "--settle-taus", "", "wait after setting the working drive, in mode decay times"
        ),
    )
    hf2_tcs: float = field(
        default=300.0,
        metadata=param(
            "--hf2-tcs", "", "HF2 readout: recording length in demodulator time constants"
        ),
    )

    def __post_init__(self) -> None:
        if self.mode not in MODE_ELECTRODES:
            raise ValueError(f"mode must be one of {sorted(MODE_ELECTRODES)}, got {self.mode!r}")
        if self.drive_vpp is not None and not (
            math.isfinite(self.drive_vpp) and self.drive_vpp > 0
        ):
            raise ValueError(f"drive_vpp must be finite and > 0, got {self.drive_vpp}")
        if not 0 < self.probe_fraction <= 1:
            raise ValueError(f"probe_fraction must be in (0, 1], got {self.probe_fraction}")
        if not 0 < self.target_gap_fraction <= 0.1:
            raise ValueError(
                f"target_gap_fraction must be in (0, 0.1] (linear regime), "
                f"got {self.target_gap_fraction}"
            )
        if self.f0_hz is not None and not (math.isfinite(self.f0_hz) and self.f0_hz > 0):
            raise ValueError(f"f0_hz must be finite and > 0, got {self.f0_hz}")
        if not self.harmonics or any(
            isinstance(k, bool) or int(k) != k or not 1 <= k <= 20 for k in self.harmonics
        ):
            raise ValueError(f"harmonics must be integers 1..20, got {self.harmonics}")
        if len(set(self.harmonics)) != len(self.harmonics):
            raise ValueError(f"harmonics listed twice: {self.harmonics}")
        for label, value in (
            ("rbw_hz", self.rbw_hz),
            ("span_rbw", self.span_rbw),
            ("settle_taus", self.settle_taus),
            ("hf2_tcs", self.hf2_tcs),
            ("current_gain_v_per_a", self.current_gain_v_per_a),
            ("input_range_v", self.input_range_v),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be finite and > 0, got {value}")
        if self.span_rbw < 10:
            raise ValueError(
                f"span_rbw must be >= 10 (a floor beside the line), got {self.span_rbw}"
            )
        if not math.isfinite(self.detect_db) or self.detect_db < 0:
            raise ValueError(f"detect_db must be finite and >= 0, got {self.detect_db}")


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
        center = float(f[i])
        top = np.abs(f - f[i]) <= 0.5 * rbw_hz
        if top.sum() >= 5:
            a, b, _ = np.polyfit(f[top] - f[i], p[top], 2)
            if a < 0:
                center += float(np.clip(-b / (2 * a), -0.5 * rbw_hz, 0.5 * rbw_hz))
        body = np.abs(f - center) <= rbw_hz
        g = np.exp(-4.0 * math.log(2.0) * ((f[body] - center) / rbw_hz) ** 2)
        excess = 1e-3 * 10.0 ** (p[body] / 10.0) - floor_w
        power_w = float(np.dot(g, excess) / np.dot(g, g))
    return LineReading(
        harmonic=harmonic,
        freq_hz=float(f[i]),
        peak_dbm=peak,
        floor_dbm=w_to_dbm(floor_w),
        power_dbm=w_to_dbm(power_w) if power_w > 0 else -math.inf,
        detected=bool(detected),
    )


@dataclass(frozen=True)
class SpectrumOutcome:
    """Results, the traces and the file."""

    path: Path
    results: dict[str, Any]
    overview: SpectrumTrace
    lines: dict[int, SpectrumTrace]
    readings: dict[int, LineReading]


def _analyzer(station: Station, probe: Probe, device: str) -> N9010A:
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
            f"the analyzer sees HF2 input {tapped}, but {device} is sensed on input {probe.input}",
        )
    return sa


def _third_demod(probe: Probe) -> int:
    """A demodulator of the probe's input bank not used by the probe (for 5ω)."""
    base = 3 * probe.input
    used = {probe.demod, probe.feedthrough_demod}
    return next(base + i for i in range(3) if base + i not in used)


def _hf2_readout(
    station: Station, probe: Probe, f_mech: float, q: float, tcs: float
) -> dict[int, complex]:
    """Mean demodulator output (rms, V) at harmonics 1, 3 and 5 of the drive oscillator."""
    tc, _, rate = timing(f_mech, q, 1e-3)
    assert probe.feedthrough_demod is not None
    demods = {1: probe.feedthrough_demod, 3: probe.demod, 5: _third_demod(probe)}
    for h, d in demods.items():
        station.hf2.configure_demod(
            d, input=probe.input, osc=probe.osc, tc_s=tc, rate_hz=rate, harmonic=h
        )
    station.clock.sleep(15.0 * tc)  # filters settled (4th order: < 1e-4 after 15 tc)
    streams = station.hf2.record(list(demods.values()), tcs * tc)
    out: dict[int, complex] = {}
    for h, d in demods.items():
        s = streams[d]
        if s.x_v.size == 0:
            raise RuntimeError(f"HF2 demodulator {d} returned no samples")
        out[h] = complex(float(np.mean(s.x_v)), float(np.mean(s.y_v)))
    return out


def _append_trace(stream: DataStream, trace: SpectrumTrace) -> None:
    stream.append(frequency=trace.frequency_hz, power=trace.power_dbm)


def _line_results(r: LineReading, gain: float, ref_1w_dbm: float | None) -> dict[str, Result]:
    k = r.harmonic
    out = {
        f"{k}w_freq_hz": Result(r.freq_hz, "Hz"),
        f"{k}w_peak_dbm": Result(r.peak_dbm, "dBm"),
        f"{k}w_floor_dbm": Result(r.floor_dbm, "dBm"),
        f"{k}w_detected": Result(r.detected, None),
    }
    if r.detected:
        out[f"{k}w_power_dbm"] = Result(r.power_dbm, "dBm")
        out[f"{k}w_current_pk_a"] = Result(r.current_pk_a(gain), "A")
        if ref_1w_dbm is not None:
            out[f"{k}w_dbc"] = Result(r.power_dbm - ref_1w_dbm, "dB")
    return out


def run_spectrum(
    station: Station,
    cfg: SpectrumConfig,
    out_path: str | Path,
    *,
    progress: Progress | None = None,
    overwrite: bool = False,
) -> SpectrumOutcome:
    """Drive ``cfg.device`` at half its resonance and measure the current's harmonics.

    Raises before anything is touched: StationConfigError (no analyzer, analyzer on another
    input, electrode not wired), InterlockError (drive above the die's limit), ValueError
    (analyzer settings outside its range).
    """
    spec = station.device_spec(cfg.device)
    report = progress or (lambda frac, msg: None)
    electrode = MODE_ELECTRODES[cfg.mode]
    probe = wiring_probe(station, cfg.device, electrode, harmonic=3, divisor=2, feedthrough=True)
    if probe is None:
        raise StationConfigError(
            station.source,
            "wiring",
            f"{cfg.device}: the {cfg.mode} mode needs its {electrode} electrode wired",
        )
    sa = _analyzer(station, probe, cfg.device)
    sa.check_rbw_hz(cfg.rbw_hz)
    sa.check_points(cfg.points)
    sa.check_points(cfg.overview_points)
    vmax_pk = (spec.test_drive_vpp if cfg.drive_vpp is None else cfg.drive_vpp) / 2.0
    station.check_drive(cfg.device, vdc_v=0.0, vac_pk_v=vmax_pk, electrode=electrode)
    m = spec.mode(cfg.mode)
    f_guess = m.f0_hz if cfg.f0_hz is None else cfg.f0_hz
    top = max(cfg.harmonics)
    sa.check_center_hz(0.5 * (top + 1) * f_guess / 2)  # overview: 0.5ω .. (n + 0.5)ω
    sa.check_span_hz(top * f_guess / 2)
    settings = {**asdict(cfg), "max_vac_pk_v": vmax_pk}
    readings: dict[int, LineReading] = {}
    line_traces: dict[int, SpectrumTrace] = {}
    with open_run(station, "spectrum", cfg.device, settings, out_path, overwrite) as run:
        overview_stream = run.create_data(
            "spectrum",
            SPECTRUM_FIELDS,
            signal="power",
            axes=["frequency"],
            title="port-current spectrum, half-frequency drive",
        )
        line_streams = {
            k: run.create_data(
                f"line_{k}w",
                SPECTRUM_FIELDS,
                signal="power",
                axes=["frequency"],
                title=f"{k}ω line zoom",
            )
            for k in cfg.harmonics
        }
        search_stream = sweep_stream(run, "search", f"{cfg.mode} mode, 3ω search (HF2)")
        fine_stream = sweep_stream(run, "fine", f"{cfg.mode} mode, 3ω fine sweep (HF2)")
        gain = configure_detection(station, probe, cfg.current_gain_v_per_a, cfg.input_range_v)
        q = m.q_initial if cfg.q_guess is None else cfg.q_guess
        a_probe = vmax_pk * cfg.probe_fraction
        hf2 = station.hf2
        # -- 1. the mode and the working amplitude (3ω method)
        hf2.set_oscillator(probe.osc, f_guess / 2)
        station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=a_probe, electrode=electrode)
        if cfg.f0_hz is None:
            lw = f_guess / q
            lo = max(1.0, min(spec.sweep_hz[0], f_guess - 5 * lw))
            hi = max(spec.sweep_hz[1], f_guess + 5 * lw)
            report(0.0, f"{cfg.mode} mode: 3ω search {lo:.0f}-{hi:.0f} Hz")
            res_c, center = coarse_search(station, probe, lo, hi, q)
            append_sweep(search_stream, res_c[probe.demod], probe)
            main = res_c[probe.demod]
            i_pk = int(np.argmin(np.abs(mech_freq(main, probe) - center)))
            z3_probe = main.z_v[i_pk]
        else:
            center = cfg.f0_hz
            tau = q / (math.pi * center)
            tc, _, rate = timing(center, q, 1e-3)
            hf2.configure_demod(
                probe.demod, input=probe.input, osc=probe.osc, tc_s=tc, rate_hz=rate, harmonic=3
            )
            station.clock.sleep(cfg.settle_taus * tau + 15 * tc)
            s = hf2.record([probe.demod], 20 * tc)[probe.demod]
            z3_probe = complex(float(np.mean(s.x_v)), float(np.mean(s.y_v)))
        d_probe = gap_fraction_3w(z3_probe, a_probe, center / 2, spec, electrode, gain)
        scale = math.sqrt(cfg.target_gap_fraction / max(d_probe, 1e-12))
        a_work = float(min(vmax_pk, a_probe * scale))
        station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=a_work, electrode=electrode)
        if cfg.f0_hz is None:
            report(0.2, f"{cfg.mode}: fine sweep at {2 * a_work:.3g} Vpp")
            fit, res = fine_sweep(
                station,
                probe,
                center,
                q,
                points=121,
                span_linewidths=10.0,
                inaccuracy=1e-3,
                avg_tc=10.0,
                max_refinements=2,
                where=f"{cfg.device} {cfg.mode} mode",
            )
            append_sweep(fine_stream, res[probe.demod], probe)
            f0, q = fit.f0_hz, fit.q
        else:
            f0 = cfg.f0_hz
        # -- 2. drive at f0/2 and settle
        f_a = hf2.set_oscillator(probe.osc, f0 / 2)
        station.clock.sleep(cfg.settle_taus * q / (math.pi * f0))
        run.checkpoint("drive settled")
        # -- 3. the HF2's own reading of the lines
        report(0.45, f"HF2 readout of 1ω, 3ω, 5ω at f = {f_a:.3f} Hz")
        hf2_z = _hf2_readout(station, probe, f0, q, cfg.hf2_tcs)
        d_work = gap_fraction_3w(hf2_z[3], a_work, f_a, spec, electrode, gain)
        # -- 4. the analyzer: overview, then one zoom per harmonic
        report(0.55, "spectrum analyzer: overview")
        ov_span = top * f_a
        ov_rbw = min(sa.rbw_range_hz[1], max(sa.rbw_range_hz[0], 4 * ov_span / cfg.overview_points))
        overview, _ = sa.measure(
            center_hz=0.5 * (top + 1) * f_a,
            span_hz=ov_span,
            rbw_hz=ov_rbw,
            points=cfg.overview_points,
        )
        _append_trace(overview_stream, overview)
        markers: dict[int, tuple[float, float]] = {}
        for j, k in enumerate(sorted(cfg.harmonics)):
            run.checkpoint(f"{k}ω zoom")
            report(
                0.6 + 0.35 * j / len(cfg.harmonics),
                f"spectrum analyzer: {k}ω line at {k * f_a:.2f} Hz, RBW {cfg.rbw_hz:g} Hz",
            )
            trace, marker = sa.measure(
                center_hz=k * f_a,
                span_hz=cfg.span_rbw * cfg.rbw_hz,
                rbw_hz=cfg.rbw_hz,
                points=cfg.points,
            )
            _append_trace(line_streams[k], trace)
            line_traces[k] = trace
            markers[k] = (marker.freq_hz, marker.power_dbm)
            readings[k] = line_reading(
                trace.frequency_hz,
                trace.power_dbm,
                k * f_a,
                trace.settings.rbw_hz,
                k,
                cfg.detect_db,
            )
        sa.continuous(True)
        station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, on=False, electrode=electrode)
        # -- results
        r1 = readings.get(1)
        ref = r1.power_dbm if r1 is not None and r1.detected else None
        out: dict[str, Result] = {
            "f_drive_hz": Result(f_a, "Hz"),
            "f0_hz": Result(2 * f_a, "Hz"),
            "q": Result(q, "1"),
            "drive_vpp": Result(2 * a_work, "V"),
            "motion_gap_fraction": Result(d_work, "1"),
            "transimpedance_v_per_a": Result(gain, "V/A"),
            "rbw_hz": Result(line_traces[sorted(cfg.harmonics)[0]].settings.rbw_hz, "Hz"),
            "overview_rbw_hz": Result(overview.settings.rbw_hz, "Hz"),
        }
        for k in sorted(cfg.harmonics):
            out.update(_line_results(readings[k], gain, ref))
            out[f"{k}w_marker_hz"] = Result(markers[k][0], "Hz")
            out[f"{k}w_marker_dbm"] = Result(markers[k][1], "dBm")
        for h, z in hf2_z.items():
            p_dbm = w_to_dbm(abs(z) ** 2 / LOAD_OHM)
            out[f"hf2_{h}w_dbm"] = Result(p_dbm, "dBm")
            out[f"hf2_{h}w_current_pk_a"] = Result(math.sqrt(2.0) * abs(z) / gain, "A")
            rd = readings.get(h)
            if rd is not None and rd.detected:
                out[f"{h}w_minus_hf2_db"] = Result(rd.power_dbm - p_dbm, "dB")
        run.write_results(out)
        results = plain_results(out)
        shown = ", ".join(
            f"{k}ω {readings[k].power_dbm:.1f} dBm"
            for k in sorted(readings)
            if readings[k].detected
        )
        report(1.0, f"done: {shown}")
    return SpectrumOutcome(
        path=Path(out_path),
        results=results,
        overview=overview,
        lines=line_traces,
        readings=readings,
    )


def analyze_spectrum(run_file: RunFile) -> dict[str, Any]:
    """Re-read the line zooms of a spectrum run file: the same line powers as the run."""
    res = run_file.results
    if "f_drive_hz" not in res or "rbw_hz" not in res:
        raise ValueError(f"{run_file.path}: no drive frequency / RBW in the results")
    f_a = float(res["f_drive_hz"].value)
    rbw = float(res["rbw_hz"].value)
    gain = float(res["transimpedance_v_per_a"].value)
    detect_db = float(run_file.settings.get("detect_db", 10.0))
    out: dict[str, Any] = {"f_drive_hz": f_a}
    readings: dict[int, LineReading] = {}
    for name, d in run_file.data.items():
        if not (name.startswith("line_") and name.endswith("w")):
            continue
        k = int(name[5:-1])
        if d["frequency"].size < 10:
            continue
        readings[k] = line_reading(d["frequency"], d["power"], k * f_a, rbw, k, detect_db)
    if not readings:
        raise ValueError(f"{run_file.path}: no complete line zoom in the file")
    r1 = readings.get(1)
    ref = r1.power_dbm if r1 is not None and r1.detected else None
    for k in sorted(readings):
        out.update(plain_results(_line_results(readings[k], gain, ref)))
    return out
