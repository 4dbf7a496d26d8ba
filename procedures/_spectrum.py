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
   removed: :func:`procedures.blocks.line_reading`), the floor (mean power beyond 4 RBW) and
   whether the line's peak stands ``detect_db`` above it; the marker reading is kept beside.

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

from drivers.keysight import N9010A, SpectrumTrace
from labgyro.catalog import DeviceSpec
from labgyro.core import StationConfigError
from labgyro.run import DataStream, Result, Run, RunFile
from labgyro.station import Station
from procedures._registry import param
from procedures._shared_options import shared
from procedures.blocks import (
    LOAD_OHM,
    MODE_ELECTRODES,
    SPECTRUM_FIELDS,
    DriveTarget,
    FineSweep,
    LineReading,
    LineZoom,
    Probe,
    Progress,
    ZoomSettings,
    append_sweep,
    append_trace,
    configure_detection,
    dbm_to_w,
    gap_fraction_3w,
    hf2_harmonic_readout,
    line_reading,
    measure_line,
    measure_overview,
    open_run,
    plain_results,
    progress_or_silent,
    read_3w,
    search_3w,
    search_range_hz,
    spectrum_analyzer,
    sweep_fit,
    sweep_stream,
    w_to_dbm,
    wiring_probe,
    working_amplitude,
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

    device: str = shared("--device")
    mode: str = shared("--mode", "drive", help="mode to drive")
    drive_vpp: float | None = shared(
        "--drive-vpp",
        None,
        help="largest AC drive at the die, peak-to-peak (default the catalog test voltage)",
    )
    probe_fraction: float = shared("--probe-fraction", 0.1)
    target_gap_fraction: float = shared(
        "--target-gap-fraction",
        0.03,
        help="motion amplitude the working drive aims at (fraction of the gap)",
    )
    f0_hz: float | None = field(
        default=None,
        metadata=param(
            "--f0-hz",
            "Hz",
            "mechanical resonance to drive at half of (default: located by a 3ω sweep)",
        ),
    )
    q_guess: float | None = shared("--q-guess", None)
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
    points: int = shared("--points", 1001, help="points of a line zoom")
    overview_points: int = field(
        default=4001, metadata=param("--overview-points", "", "points of the overview trace")
    )
    detect_db: float = field(
        default=10.0,
        metadata=param("--detect-db", "dB", "a line is detected this far above the floor"),
    )
    current_gain_v_per_a: float = shared(
        "--current-gain", 1e6, help="HF2TA gain", metavar="V_PER_A"
    )
    input_range_v: float = shared("--input-range-v", 1.0)
    settle_taus: float = shared(
        "--settle-taus", 12.0, help="wait after setting the working drive, in mode decay times"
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
class SpectrumOutcome:
    """Results, the traces and the file."""

    path: Path
    results: dict[str, Result]
    """Everything in the file's ``/entry/results``, as :func:`labgyro.run.read_run` gives it."""
    overview: SpectrumTrace
    lines: dict[int, SpectrumTrace]
    readings: dict[int, LineReading]


# ------------------------------------------------------------------------------- prepare
@dataclass(frozen=True)
class _Plan:
    """Everything decided (and checked) before anything is touched."""

    spec: DeviceSpec
    probe: Probe
    electrode: str
    analyzer: N9010A
    target: DriveTarget
    f_guess_hz: float
    q_guess: float
    zoom: ZoomSettings


def _prepare(station: Station, cfg: SpectrumConfig) -> _Plan:
    """Wiring, analyzer, interlock and analyzer ranges; raises before anything is touched."""
    spec = station.device_spec(cfg.device)
    electrode = MODE_ELECTRODES[cfg.mode]
    probe = wiring_probe(station, cfg.device, electrode, harmonic=3, divisor=2, feedthrough=True)
    if probe is None:
        raise StationConfigError(
            station.source,
            "wiring",
            f"{cfg.device}: the {cfg.mode} mode needs its {electrode} electrode wired",
        )
    sa = spectrum_analyzer(station, probe, cfg.device)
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
    return _Plan(
        spec=spec,
        probe=probe,
        electrode=electrode,
        analyzer=sa,
        target=DriveTarget(vmax_pk, cfg.probe_fraction, cfg.target_gap_fraction),
        f_guess_hz=f_guess,
        q_guess=m.q_initial if cfg.q_guess is None else cfg.q_guess,
        zoom=ZoomSettings(cfg.rbw_hz, cfg.span_rbw, cfg.points, cfg.detect_db),
    )


# ------------------------------------------------------------------------------- execute
@dataclass(frozen=True)
class _Streams:
    overview: DataStream
    lines: dict[int, DataStream]
    search: DataStream
    fine: DataStream

    @classmethod
    def create(cls, run: Run, cfg: SpectrumConfig) -> _Streams:
        def trace_stream(name: str, title: str) -> DataStream:
            return run.create_data(
                name, SPECTRUM_FIELDS, signal="power", axes=["frequency"], title=title
            )

        with run.flushes_deferred():  # eight groups made at once: one flush for them
            return cls(
                overview=trace_stream("spectrum", "port-current spectrum, half-frequency drive"),
                lines={k: trace_stream(f"line_{k}w", f"{k}ω line zoom") for k in cfg.harmonics},
                search=sweep_stream(run, "search", f"{cfg.mode} mode, 3ω search (HF2)"),
                fine=sweep_stream(run, "fine", f"{cfg.mode} mode, 3ω fine sweep (HF2)"),
            )


@dataclass(frozen=True)
class _Working:
    """The mode under the working drive."""

    f0_hz: float
    q: float
    a_work_pk_v: float


@dataclass(frozen=True)
class _Measured:
    """What the run measured, for the results."""

    f_drive_hz: float
    q: float
    a_work_pk_v: float
    motion_gap_fraction: float
    gain_v_per_a: float
    hf2_z_v: dict[int, complex]
    overview: SpectrumTrace
    zooms: dict[int, LineZoom]


def _working_point(
    station: Station,
    cfg: SpectrumConfig,
    plan: _Plan,
    streams: _Streams,
    gain: float,
    report: Progress,
) -> _Working:
    """Step 1 (the 3ω method): the mode and the working amplitude, the drive left on at it."""
    probe, electrode = plan.probe, plan.electrode
    q = plan.q_guess
    station.hf2.set_oscillator(probe.osc, plan.f_guess_hz / 2)
    station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=plan.target.probe_pk_v, electrode=electrode)
    if cfg.f0_hz is None:
        lo, hi = search_range_hz(plan.spec.sweep_hz, plan.f_guess_hz, q)
        report(0.0, f"{cfg.mode} mode: 3ω search {lo:.0f}-{hi:.0f} Hz")
        found = search_3w(station, probe, lo, hi, q)
        append_sweep(streams.search, found.sweep[probe.demod], probe)
        center, z3 = found.center_hz, found.z3_v
    else:
        center = cfg.f0_hz
        z3 = read_3w(station, probe, center, q, cfg.settle_taus)
    a_work = working_amplitude(z3, center, plan.spec, electrode, gain, plan.target)
    station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=a_work, electrode=electrode)
    if cfg.f0_hz is not None:
        return _Working(cfg.f0_hz, q, a_work)
    report(0.2, f"{cfg.mode}: fine sweep at {2 * a_work:.3g} Vpp")
    where = f"{cfg.device} {cfg.mode} mode"
    fit, res = sweep_fit(station, probe, center, q, FineSweep(), where=where)
    append_sweep(streams.fine, res[probe.demod], probe)
    return _Working(fit.f0_hz, fit.q, a_work)


def _analyzer_lines(
    run: Run,
    cfg: SpectrumConfig,
    plan: _Plan,
    streams: _Streams,
    f_drive_hz: float,
    report: Progress,
) -> tuple[SpectrumTrace, dict[int, LineZoom]]:
    """Step 4: the overview trace, then one zoom per harmonic."""
    sa = plan.analyzer
    report(0.55, "spectrum analyzer: overview")
    overview = measure_overview(sa, f_drive_hz, max(cfg.harmonics), cfg.overview_points)
    append_trace(streams.overview, overview)
    zooms: dict[int, LineZoom] = {}
    for j, k in enumerate(sorted(cfg.harmonics)):
        run.checkpoint(f"{k}ω zoom")
        report(
            0.6 + 0.35 * j / len(cfg.harmonics),
            f"spectrum analyzer: {k}ω line at {k * f_drive_hz:.2f} Hz, RBW {cfg.rbw_hz:g} Hz",
        )
        zooms[k] = measure_line(sa, k, f_drive_hz, plan.zoom)
        append_trace(streams.lines[k], zooms[k].trace)
    sa.continuous(True)
    return overview, zooms


def _execute(
    station: Station, run: Run, cfg: SpectrumConfig, plan: _Plan, report: Progress
) -> _Measured:
    """Steps 1-4: the measurements (the drive is off at the end)."""
    streams = _Streams.create(run, cfg)
    probe = plan.probe
    gain = configure_detection(station, probe, cfg.current_gain_v_per_a, cfg.input_range_v)
    work = _working_point(station, cfg, plan, streams, gain, report)
    # -- 2. drive at f0/2 and settle
    f_a = station.hf2.set_oscillator(probe.osc, work.f0_hz / 2)
    station.clock.sleep(cfg.settle_taus * work.q / (math.pi * work.f0_hz))
    run.checkpoint("drive settled")
    # -- 3. the HF2's own reading of the lines
    report(0.45, f"HF2 readout of 1ω, 3ω, 5ω at f = {f_a:.3f} Hz")
    hf2_z = hf2_harmonic_readout(station, probe, work.f0_hz, work.q, cfg.hf2_tcs)
    d_work = gap_fraction_3w(hf2_z[3], work.a_work_pk_v, f_a, plan.spec, plan.electrode, gain)
    # -- 4. the analyzer
    overview, zooms = _analyzer_lines(run, cfg, plan, streams, f_a, report)
    station.set_drive(cfg.device, vdc_v=0.0, vac_pk_v=0.0, on=False, electrode=plan.electrode)
    measured = _Measured(
        f_drive_hz=f_a,
        q=work.q,
        a_work_pk_v=work.a_work_pk_v,
        motion_gap_fraction=d_work,
        gain_v_per_a=gain,
        hf2_z_v=hf2_z,
        overview=overview,
        zooms=zooms,
    )
    return measured


# ------------------------------------------------------------------------------- results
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


def _reference_1w(readings: dict[int, LineReading]) -> float | None:
    """The detected 1ω line's power, the reference of the dBc values."""
    r1 = readings.get(1)
    return r1.power_dbm if r1 is not None and r1.detected else None


def _results(m: _Measured) -> dict[str, Result]:
    gain = m.gain_v_per_a
    harmonics = sorted(m.zooms)
    readings = {k: z.reading for k, z in m.zooms.items()}
    ref = _reference_1w(readings)
    out: dict[str, Result] = {
        "f_drive_hz": Result(m.f_drive_hz, "Hz"),
        "f0_hz": Result(2 * m.f_drive_hz, "Hz"),
        "q": Result(m.q, "1"),
        "drive_vpp": Result(2 * m.a_work_pk_v, "V"),
        "motion_gap_fraction": Result(m.motion_gap_fraction, "1"),
        "transimpedance_v_per_a": Result(gain, "V/A"),
        "rbw_hz": Result(m.zooms[harmonics[0]].trace.settings.rbw_hz, "Hz"),
        "overview_rbw_hz": Result(m.overview.settings.rbw_hz, "Hz"),
    }
    for k in harmonics:
        out.update(_line_results(readings[k], gain, ref))
        out[f"{k}w_marker_hz"] = Result(m.zooms[k].marker_hz, "Hz")
        out[f"{k}w_marker_dbm"] = Result(m.zooms[k].marker_dbm, "dBm")
    for h, z in m.hf2_z_v.items():
        p_dbm = w_to_dbm(abs(z) ** 2 / LOAD_OHM)
        out[f"hf2_{h}w_dbm"] = Result(p_dbm, "dBm")
        out[f"hf2_{h}w_current_pk_a"] = Result(math.sqrt(2.0) * abs(z) / gain, "A")
        rd = readings.get(h)
        if rd is not None and rd.detected:
            out[f"{h}w_minus_hf2_db"] = Result(rd.power_dbm - p_dbm, "dB")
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
    plan = _prepare(station, cfg)
    report = progress_or_silent(progress)
    settings = {**asdict(cfg), "max_vac_pk_v": plan.target.max_pk_v}
    with open_run(station, "spectrum", cfg.device, settings, out_path, overwrite) as run:
        measured = _execute(station, run, cfg, plan, report)
        out = _results(measured)
        run.write_results(out)
        readings = {k: z.reading for k, z in measured.zooms.items()}
        shown = ", ".join(
            f"{k}ω {readings[k].power_dbm:.1f} dBm"
            for k in sorted(readings)
            if readings[k].detected
        )
        report(1.0, f"done: {shown}")
    return SpectrumOutcome(
        path=Path(out_path),
        results=run.results,
        overview=measured.overview,
        lines={k: z.trace for k, z in measured.zooms.items()},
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
    ref = _reference_1w(readings)
    for k in sorted(readings):
        out.update(plain_results(_line_results(readings[k], gain, ref)))
    return out
