"""Run every benchmark, print the figures, and rewrite ``benchmarks/RESULTS.md``.

``python -m benchmarks`` (about 10 minutes on a quiet 2-core machine; the total is measured,
printed and written to RESULTS.md, and each section's own time and load beside its rows).
Figures, not assertions: each is printed with the machine it ran on and, where one exists,
as a ratio against an anchor measured in the same run. The formulas of the physical limits
are in the docstrings of :mod:`benchmarks.precision` and :mod:`benchmarks.overhead`.

Sections: 0 where the scientist waits (issue 19: start-up, every procedure's lab s per wall
s at its default and thesis-faithful settings, report time, test-suite time), 1 simulation
speed and peak memory, 2 estimation precision against the physical limit, 3 analysis speed,
4 data throughput, 5 controller overhead.

``python -m benchmarks --only speed [--quick] [--suite FILE]`` measures section 0 alone
(``--quick``: the slowest paths only, shortened; ``--suite``: the test-suite record to read,
default ``.suite-time.json`` written by the last whole test session) and writes
``benchmarks/RESULTS-speed.md``, leaving the full run's ``RESULTS.md`` as it is.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmarks import (
    _campaign,
    _hf2_client,
    analysis,
    overhead,
    precision,
    simulation,
    speed,
    throughput,
    zero_rate,
)
from benchmarks._machine import machine

RESULTS = Path(__file__).with_name("RESULTS.md")

#: Monte-Carlo seeds of the sweep precision figure.
MC_SEEDS = 40
#: Lab seconds of the tracked-frequency record.
TRACK_S = 60.0


@dataclass
class Row:
    """One figure of the table."""

    section: str
    figure: str
    value: str
    anchor: str = ""
    ratio: str = ""
    notes: str = ""


def _g(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}g}"


class Suite:
    """Collects rows, prints each with the machine, survives a failing benchmark."""

    def __init__(self) -> None:
        self.rows: list[Row] = []
        self.machine = machine()
        self.cpu_short = self.machine.split(",")[0] + f", {self.machine.split(',')[1].strip()}"
        self._t0 = time.perf_counter()
        #: per section: (the time its last row was added, the 1-min load averages seen)
        self._sections: dict[str, tuple[float, list[float]]] = {}

    def add(self, row: Row) -> None:
        self.rows.append(row)
        _, loads = self._sections.get(row.section, (0.0, []))
        self._sections[row.section] = (time.perf_counter(), [*loads, os.getloadavg()[0]])
        extra = f" | anchor: {row.anchor}" if row.anchor else ""
        extra += f" | ratio: {row.ratio}" if row.ratio else ""
        print(f"[{row.section}] {row.figure}: {row.value}{extra}  ({self.cpu_short})", flush=True)

    def guard(self, section: str, figure: str, fn: Callable[[], None]) -> None:
        """Run ``fn``; on an exception record the figure as an error and go on."""
        try:
            fn()
        except Exception as exc:
            traceback.print_exc(file=sys.stderr)
            self.add(Row(section, figure, f"error: {type(exc).__name__}: {exc}"))

    def _section_conditions(self) -> dict[str, str]:
        """Per section one line: how long it took and the machine's load meanwhile (CPU
        figures are the fair ones under load; wall figures grow with it)."""
        out: dict[str, str] = {}
        start = self._t0
        cores = os.cpu_count() or 1
        for name, (end, loads) in self._sections.items():
            out[name] = (
                f"Measured in {end - start:.0f} s; 1-min load average {min(loads):.1f}–"
                f"{max(loads):.1f} on {cores} cores as its rows were written."
            )
            start = end
        return out

    def write(self, total_s: float, path: Path = RESULTS) -> None:
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
        lines = [
            "# Benchmark results",
            "",
            f"Measured by `python -m benchmarks` on {stamp}.",
            f"Machine: {self.machine}.",
            f"Total runtime of the suite: {total_s:.0f} s ({total_s / 60:.1f} min).",
            "",
            "Figures, not assertions. *Anchor* is measured in the same run; *ratio* is "
            "value / anchor (for precision and overhead the anchor is the physical limit, "
            "1.0 is the best possible). Formulas: the docstrings of `benchmarks/precision.py`, "
            "`benchmarks/overhead.py`, `benchmarks/throughput.py`, `benchmarks/analysis.py`.",
        ]
        section = ""
        conditions = self._section_conditions()
        for r in self.rows:
            if r.section != section:
                section = r.section
                lines += [
                    "",
                    f"## {section}",
                    "",
                    conditions[section],
                    "",
                    "| figure | value | anchor (same run) | ratio | notes |",
                    "|---|---|---|---|---|",
                ]
            cells = [r.figure, r.value, r.anchor, r.ratio, r.notes]
            lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
        lines.append("")
        path.write_text("\n".join(lines), encoding="utf-8")
        print(f"wrote {path}")


# ---------------------------------------------------------------------- 0 issue 19
S0 = "0. Where the scientist waits (issue 19)"


def _speed_startup(suite: Suite) -> None:
    for r in speed.startup():
        suite.add(
            Row(
                S0,
                f"start-up: `{r['command']}` (fresh process, best of 5)",
                f"{r['wall_s']:.3f} s" + ("" if r["rc"] == 0 else f" (exit code {r['rc']})"),
                f"bare `python -c pass` {r['bare_s']:.3f} s",
                f"{r['ratio']:.1f}",
                "target <= 0.3 s wall",
            )
        )


def _speed_sim_startup(suite: Suite) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        r = speed.sim_startup(out_dir=Path(tmp))
    floor = speed.import_floor_cpu()
    unused = ", ".join(r["imported_at_end"]) or "none"
    suite.add(
        Row(
            S0,
            f"start-up share of `{r['command']}` (CPU to the first simulated step: imports, "
            "station, bench)",
            f"{r['first_step_cpu_s']:.2f} s CPU of {r['end_cpu_s']:.2f} s "
            f"(share {r['share']:.2f}): "
            f"third-party modules {r['third_party_cpu_s']:.2f} s, the simulator and CLI packages "
            f"{r['before_main_cpu_s'] - r['third_party_cpu_s']:.2f} s, the command to its first "
            f"step {r['first_step_cpu_s'] - r['before_main_cpu_s']:.2f} s",
            f"importing only {', '.join(speed.NEEDED_THIRD_PARTY)}: {floor:.2f} s CPU",
            f"{r['first_step_cpu_s'] / floor:.2f}",
            f"target < 0.8 s CPU to the first step; the child imports the third-party modules "
            f"first, then the simulator and the CLI, then runs the command (its run module, the "
            f"procedures, station, bench, run file); {r['modules_at_first_step']} modules by "
            f"then; unused heavy modules imported ({', '.join(speed.HEAVY_UNUSED)}): {unused}",
        )
    )


def _speed_start_up_parts(suite: Suite, su: dict[str, float]) -> None:
    """The start-up of a ``--sim`` process in its two parts: imports, numba's load."""
    suite.add(
        Row(
            S0,
            "start-up of a `labgyro run --sim` process, in parts (a child: the imports of the "
            "CLI, procedures and simulator, then every compiled kernel called once; least of 3)",
            f"{su['total_cpu_s']:.2f} s CPU: imports {su['imports_cpu_s']:.2f} s + numba's load "
            f"of the compiled kernels {su['numba_load_cpu_s']:.2f} s",
            "",
            f"numba's share {su['numba_load_cpu_s'] / su['total_cpu_s']:.2f}",
            "numba's load: its target and the kernels' cached machine code (cache=True), paid "
            "at a process's first compiled call; the whole commands' rows subtract the total "
            "for their 'without the start-up' ratio, the in-process rows exclude both",
        )
    )


def _speed_cold_compile(suite: Suite, su: dict[str, float]) -> None:
    """Every kernel compiled on an empty numba cache: a fresh checkout's first ``--sim``."""
    r = speed.cold_compile_cpu()
    top = sorted(r["per_kernel"].items(), key=lambda kv: -kv[1])[:3]
    suite.add(
        Row(
            S0,
            "numba's compile of every simulator kernel on an empty cache (a child, "
            "`NUMBA_CACHE_DIR` a new folder: what a fresh checkout's first `--sim` command "
            "pays once)",
            f"{r['total_cpu_s']:.1f} s CPU; the largest: "
            + ", ".join(f"{name} {cpu_s:.1f} s" for name, cpu_s in top),
            f"numba's load from the cache {su['numba_load_cpu_s']:.2f} s",
            f"{r['total_cpu_s'] / su['numba_load_cpu_s']:.0f}",
            "paid once per checkout (cache=True; `.ci/run` fills the cache before the suite); "
            "every later process loads the machine code instead (the row above)",
        )
    )


def _speed_procedures(
    suite: Suite, quick: bool, out_dir: Path, su: dict[str, float]
) -> Path | None:
    """One row per procedure run; the first completed run file (for the report row)."""
    first: Path | None = None
    base_cpu = su["total_cpu_s"]
    for run in speed.QUICK_RUNS if quick else speed.RUNS:
        cmd = "" if run.procedure == "characterize" else "run "
        label = f"`labgyro {cmd}{run.procedure} --sim {' '.join(run.args)}` ({run.settings})"
        r = speed.procedure_speed(run, out_dir)
        if "error" in r:
            suite.add(Row(S0, label, f"error: {r['error']}"))
            continue
        if first is None and r["status"] == "completed":
            first = r["file"]
        suite.add(
            Row(
                S0,
                label,
                f"{r['lab_s']:.0f} s lab in {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU "
                f"(status {r['status']})",
                "wall clock (1x)",
                f"{_g(r['ratio'], 3)}x wall, {_g(r['cpu_ratio'], 3)}x CPU",
                f"target >= 200x; whole command, start-up included; without the start-up's "
                f"{base_cpu:.2f} s CPU (imports {su['imports_cpu_s']:.2f} s, numba's load "
                f"{su['numba_load_cpu_s']:.2f} s): "
                f"{_g(r['lab_s'] / max(r['cpu_s'] - base_cpu, 1e-9), 3)}x CPU; "
                f"{run.note or 'full run'}",
            )
        )
    return first


def _speed_in_process_runs(suite: Suite, quick: bool, out_dir: Path) -> None:
    """One row per procedure and settings run in process (issue 19): the command timed
    after its start-up and numba's load (:func:`benchmarks.speed.in_process_speed`)."""
    runs = speed.QUICK_RUNS if quick else speed.IN_PROCESS_RUNS
    for run in runs:
        cmd = "" if run.procedure == "characterize" else "run "
        label = (
            f"in process: `labgyro {cmd}{run.procedure} --sim {' '.join(run.args)}` "
            f"({run.settings})"
        )
        r = speed.in_process_median(run, out_dir)
        if "error" in r:
            suite.add(Row(S0, label, f"error: {r['error']}"))
            continue
        target = ">= 500x (streaming)" if run.procedure == "zero-rate" else ">= 200x"
        steps = f"; by step: {speed.steps_text(r['steps'])}" if r.get("steps") else ""
        runs_s = r.get("cpu_runs_s") or []
        if len(runs_s) > 1:
            steps += (
                f"; the median of {len(runs_s)} children (a fresh one each; CPU "
                f"{runs_s[0]:.2f}–{runs_s[-1]:.2f} s: "
                f"{r['lab_s'] / runs_s[-1]:.0f}–{r['lab_s'] / runs_s[0]:.0f}x)"
            )
        suite.add(
            Row(
                S0,
                label,
                f"{r['lab_s']:.0f} s lab in {r['cpu_s']:.2f} s CPU, {r['wall_s']:.2f} s wall "
                f"(status {r['status']})",
                "wall clock (1x)",
                f"{_g(r['cpu_ratio'], 3)}x CPU, {_g(r['ratio'], 3)}x wall",
                f"target {target}; {speed.in_process_note(r)}; {run.note or 'full run'}{steps}",
            )
        )


def _speed_fixed_cost(suite: Suite, out_dir: Path) -> None:
    """One row per short run (:data:`benchmarks.speed.FIXED_COST_RUNS`): what it pays
    besides simulating, in parts (:func:`benchmarks.speed.fixed_cost`)."""
    for run in speed.FIXED_COST_RUNS:
        label = (
            f"a run's fixed cost: `labgyro run {run.procedure} --sim {' '.join(run.args)}` "
            "in process, in parts"
        )
        r = speed.fixed_cost(run, out_dir)
        if "error" in r:
            suite.add(Row(S0, label, f"error: {r['error']}"))
            continue
        suite.add(
            Row(
                S0,
                label,
                f"{r['fixed_s']:.3f} s CPU not simulating, of {r['cpu_s']:.3f} s "
                f"({r['lab_s']:.0f} s lab): {speed.fixed_cost_text(r)}",
                "the command's CPU",
                f"{r['fixed_s'] / r['cpu_s']:.2f}",
                "a child as the in-process rows' (start-up and numba's load excluded); each part "
                "exclusive of the others inside it; 'other': the parser, the procedure's own "
                "code, drivers and toolkit, fits, JSON (issue 19: at 200x a 37 s ring-down has "
                "0.185 s of CPU in all)",
            )
        )


def _speed_report(suite: Suite, quick: bool, out_dir: Path) -> None:
    """One row per :data:`speed.REPORT_RUNS` entry (the sweep's only with ``--quick``)."""
    runs = speed.REPORT_RUNS[:1] if quick else speed.REPORT_RUNS
    for r in speed.report_times(out_dir, runs):
        label = f"`labgyro report` of a {r['procedure']} run file"
        if "error" in r:
            suite.add(Row(S0, label, f"error: {r['error']}"))
            continue
        if r["reports"] > 1:
            label = f"`labgyro report DIR` of a {r['procedure']} folder ({r['reports']} run files)"
        per_file = r["wall_s"] / max(r["reports"], 1)
        suite.add(
            Row(
                S0,
                f"{label}, {r['size_mb']:.1f} MB, fresh process, best of 3",
                f"{r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU, {r['plots']} plots"
                + ("" if r["rc"] == 0 else f" (exit code {r['rc']})"),
                "target 2 s per run file",
                f"{per_file / 2.0:.2f}",
                r["note"] or "default settings",
            )
        )


def _speed_suite(suite: Suite, path: Path) -> None:
    r = speed.suite_time(path)
    if r is None:
        suite.add(
            Row(S0, "test suite", f"not measured: no {path.name} (run `python -m pytest -q`)")
        )
        return
    suite.add(
        Row(
            S0,
            f"test suite `python -m pytest -q` ({r['tests']} tests, {r['workers']} xdist workers "
            f"on {r['cpus']} CPUs, {r['finished']})",
            f"{r['duration_s']:.0f} s ({r['duration_s'] / 60:.1f} min); {r['failed']} failed",
            "target 300 s",
            f"{r['duration_s'] / 300.0:.2f}",
            "read from the suite's own record, not measured in this run",
        )
    )


def section_speed(suite: Suite, quick: bool = False, suite_file: Path = speed.SUITE_FILE) -> None:
    suite.guard(S0, "start-up", lambda: _speed_startup(suite))
    suite.guard(S0, "start-up of a --sim run", lambda: _speed_sim_startup(suite))
    with tempfile.TemporaryDirectory() as tmp:
        files: list[Path | None] = [None]

        nan = float("nan")  # the start-up's parts, n/a when their child failed
        su = {"imports_cpu_s": nan, "numba_load_cpu_s": nan, "total_cpu_s": nan}

        def start_up_parts() -> None:
            su.update(speed.start_up_cpu())
            _speed_start_up_parts(suite, su)
            if not quick:
                _speed_cold_compile(suite, su)

        suite.guard(S0, "start-up in parts", start_up_parts)

        def procedures() -> None:
            files[0] = _speed_procedures(suite, quick, Path(tmp), su)

        suite.guard(S0, "procedures", procedures)
        suite.guard(S0, "in process", lambda: _speed_in_process_runs(suite, quick, Path(tmp)))
        if not quick:
            suite.guard(S0, "fixed cost", lambda: _speed_fixed_cost(suite, Path(tmp)))
        suite.guard(S0, "report", lambda: _speed_report(suite, quick, Path(tmp)))
    suite.guard(S0, "test suite", lambda: _speed_suite(suite, suite_file))


# ---------------------------------------------------------------------- 1 simulation speed
S1 = "1. Simulation speed and peak memory"


def _speed_row(suite: Suite, label: str, fig: dict[str, Any], base_mb: float | None) -> None:
    if "skipped" in fig:
        print(f"skipped {label}: {fig['skipped']}", flush=True)
        suite.add(Row(S1, label, f"skipped: {fig['skipped']}"))
        return
    if "error" in fig:
        suite.add(Row(S1, label, f"error: {fig['error']}"))
        return
    mem = f"peak RSS {fig['peak_rss_mb']:.0f} MB"
    if base_mb:
        mem += f" (+{fig['peak_rss_mb'] - base_mb:.0f} MB over the baseline)"
    suite.add(
        Row(
            S1,
            label,
            f"{fig['lab_s']:.0f} s lab in {fig['wall_s']:.1f} s wall; {mem}",
            "wall clock (1x)",
            f"{fig['ratio']:.0f}x",
            f"run file {fig.get('file_mb', 0):.2g} MB",
        )
    )


def _simulation_stream(suite: Suite, state: dict[str, Any]) -> None:
    s = simulation.stream()
    suite.add(
        Row(
            S1,
            "1.8 kSa/s demodulator stream (cantilever-1, all noise on), in process",
            f"{s['ratio_median']:.0f}x median, {s['ratio_best']:.0f}x best of 5",
            "wall clock (1x)",
            f"{s['ratio_median']:.0f}x",
            "target >= 500",
        )
    )


def _simulation_recordings(suite: Suite, state: dict[str, Any]) -> None:
    figs = {}
    for dur in (600.0, 3 * 3600.0):
        z = zero_rate.recording("cantilever-1", dur)
        figs[dur] = z
        suite.add(
            Row(
                S1,
                f"zero-rate {dur / 3600:.2g} h at 1.8 kSa/s (cantilever-1, the default 3ω scheme, "
                "amplitude open loop)",
                f"{z['lab_s']:.0f} s lab in {z['wall_s']:.0f} s wall; peak RSS "
                f"{z['peak_rss_mb']:.0f} MB; {z['n_samples']:.3g} samples",
                "wall clock (1x)",
                f"{z['lab_s'] / z['wall_s']:.0f}x",
                f"run file {z['file_mb']:.0f} MB ({z['file_mb'] * 3600 / z['lab_s']:.0f} "
                "MB per lab hour)",
            )
        )
    short, long_ = figs[600.0], figs[3 * 3600.0]
    suite.add(
        Row(
            S1,
            "zero-rate peak memory, 3 h against 10 min",
            f"{long_['peak_rss_mb']:.0f} MB vs {short['peak_rss_mb']:.0f} MB",
            "the 10 min run",
            f"{long_['peak_rss_mb'] / short['peak_rss_mb']:.2f}",
            "1.00 = memory independent of duration",
        )
    )


def section_simulation(suite: Suite, state: dict[str, Any]) -> None:
    suite.guard(S1, "demodulator stream", lambda: _simulation_stream(suite, state))
    base = simulation.protocol("baseline")
    base_mb = base.get("peak_rss_mb")
    suite.add(
        Row(
            S1,
            "baseline: interpreter + imports + simulated bench, nothing run",
            f"peak RSS {_g(base_mb)} MB" if base_mb else f"error: {base.get('error')}",
            notes="the memory anchor of the rows below",
        )
    )
    runs: list[tuple[str, str, dict[str, Any]]] = [
        ("sweep", "sweep on cantilever-1", {"device": "cantilever-1"}),
        ("sweep", "sweep on crab-leg-2", {"device": "crab-leg-2"}),
        ("three-omega", "three-omega on cantilever-1", {"device": "cantilever-1"}),
        ("three-omega", "three-omega on crab-leg-2", {"device": "crab-leg-2"}),
        ("softening", "softening on cantilever-1", {"device": "cantilever-1"}),
        (
            "rate-table",
            "rate table, default 25-step cycle ±1500 °/s (cantilever-1, 1 mVpp: the track "
            "run's drive, for the precision row)",
            {"device": "cantilever-1", "seed": 4, "drive_vpp": 0.001},
        ),
        (
            "rate-table",
            "rate table, circular drive on matched modes, default cycle (cantilever-1)",
            {"device": "cantilever-1", "seed": 4, "circular": True},
        ),
        (
            "thermal",
            "thermal 22–110 °C, 10 plateaus × 25 min, both devices",
            {"devices": ["cantilever-1", "crab-leg-2"], "seed": 5},
        ),
    ]
    for proto, label, spec in runs:
        fig = simulation.protocol(proto, **spec)
        if proto == "rate-table" and not spec.get("circular"):
            state["rate_table"] = fig
        _speed_row(suite, label, fig, base_mb)

    suite.guard(S1, "zero-rate recordings", lambda: _simulation_recordings(suite, state))
    suite.guard(S1, "raw-toolkit sweep", lambda: _hf2_client.add_rows(suite, Row, S1))


# ---------------------------------------------------------------------- 2 precision
S2 = "2. Estimation precision against the physical limit"


def _precision_monte_carlo(suite: Suite, state: dict[str, Any]) -> None:
    r = precision.sweep_monte_carlo("cantilever-1", seeds=MC_SEEDS)
    lo, hi = r["ratio_ci"]
    common = (
        f"{r['seeds']} seeds, {r['points']} points over {r['span_hz']:.0f} Hz, "
        f"σ = {r['sigma_v'] * 1e9:.0f} nVrms per quadrature per point (ensemble); "
        f"noise within a linewidth of f0 / at the edges: {r['noise_near_over_edges']:.2f}; "
        f"numerical vs analytic CRB {r['crb_numeric_vs_analytic']:.0e}"
    )
    for key, name, unit, scale, std, crb in (
        ("f0", "f0", "mHz", 1e3, r["std_f0_hz"], r["crb_f0_hz"]),
        ("q", "Q", "", 1.0, r["std_q"], r["crb_q"]),
    ):
        ratio = r[f"ratio_{key}"]
        suite.add(
            Row(
                S2,
                f"{name} from a sweep (run_sweep, cantilever-1): Monte-Carlo std vs CRB",
                f"std {std * scale:.3g} {unit}".rstrip(),
                f"Cramér–Rao bound {crb * scale:.3g} {unit}".rstrip(),
                f"{ratio:.2f} (68 % CI {ratio * lo:.2f}–{ratio * hi:.2f})",
                f"bias {r[f'bias_{key}_crb']:+.2f} CRB; the fit's own error "
                f"{r[f'fit_err_{key}_over_crb']:.2f} CRB; " + common,
            )
        )


def _precision_adev(suite: Suite, state: dict[str, Any]) -> None:
    r = precision.track_adev("cantilever-1", duration_s=TRACK_S)
    state["track"] = r
    lo, hi = r["ratio_1s_ci"]
    per_tau = ", ".join(
        f"{t:.1f} s: {x:.2f}" for t, x in zip(r["taus_s"], r["ratios"], strict=True)
    )
    i1 = r["taus_s"].index(min(r["taus_s"], key=lambda t: abs(t - 1.0)))
    suite.add(
        Row(
            S2,
            f"tracked-frequency Allan deviation at τ = 1 s (run_track {TRACK_S:.0f} s, "
            "BW 10 Hz, cantilever-1)",
            f"σ_y = {r['adev'][i1]:.3g} (σ_f = {r['sigma_f_1s_hz'] * 1e3:.2f} mHz)",
            f"thermomechanical + detection limit {r['limit'][i1]:.3g} "
            f"(h0: detection {r['h0_det']:.2g}, thermomechanical {r['h0_th']:.2g} /Hz)",
            f"{r['ratio_1s']:.2f} (68 % CI {lo:.2f}–{hi:.2f})",
            f"ratio at {per_tau}; phase detection of Z = a + b with this feedthrough "
            f"projects the noise by cos θ = {r['cos_theta']:.2f}: expected "
            f"{r['expected_pll_ratio']:.2f}; motional a = {r['motional_v'] * 1e6:.0f} "
            f"µVrms, X_rms = {r['x_rms_m'] * 1e9:.2f} nm, S_n = "
            f"{math.sqrt(r['s_n_v2_per_hz']) * 1e9:.0f} nV/√Hz; the die's own "
            f"frequency noise σ_y(1 s) = {_g(r['die_adev_1s'])}",
        )
    )


def _precision_scale_factor(suite: Suite, state: dict[str, Any]) -> None:
    fig = state.get("rate_table")
    tr = state.get("track")
    label = "drive-mode scale-factor uncertainty per minute of rate-table time"
    if fig is None or "results" not in fig:
        why = (fig or {}).get("skipped") or (fig or {}).get("error") or "no rate-table run"
        print(f"skipped {label}: {why}", flush=True)
        suite.add(Row(S2, label, f"skipped: {why}"))
        return
    if tr is None:
        suite.add(Row(S2, label, "skipped: no tracked-frequency floor (track failed)"))
        return
    h0 = tr["h0_det"] + tr["h0_th"]
    r = precision.rate_table_scale_factor(fig, h0, tr["f0_hz"])
    if "err_per_min_hz_per_dps" not in r:
        suite.add(Row(S2, label, "error: the rate-table run reported no SF uncertainty"))
        return
    suite.add(
        Row(
            S2,
            label + " (cantilever-1, default cycle, dwell 2 s)",
            f"σ_SF·√(T/1 min) = {r['err_per_min_hz_per_dps']:.2g} Hz/(°/s) "
            f"= {r['err_per_min_ppm_nominal']:.0f} ppm of κ/360",
            f"regression limit of the same steps at the white-FM floor: "
            f"{r['limit_hz_per_dps']:.2g} Hz/(°/s)",
            f"{r['ratio']:.2f}",
            f"SF = {_g(r['sf_hz_per_dps'])} ± {_g(r['sf_err_hz_per_dps'])} Hz/(°/s) in "
            f"{r['lab_min']:.1f} lab min, {r['steps']} steps (drive mode alone: mismatched "
            "modes, so almost no linear rate response; the split of a dual run carries κ); "
            f"the PLL's feedthrough factor 1/cos θ = {tr['expected_pll_ratio']:.2f} of the "
            "track run applies to these steps too",
        )
    )


def section_precision(suite: Suite, state: dict[str, Any]) -> None:
    suite.guard(S2, "sweep Monte-Carlo", lambda: _precision_monte_carlo(suite, state))

    suite.guard(S2, "tracked-frequency Allan deviation", lambda: _precision_adev(suite, state))

    suite.guard(S2, "scale factor", lambda: _precision_scale_factor(suite, state))


# ---------------------------------------------------------------------- 3 analysis speed
S3 = "3. Analysis speed"


def section_analysis(suite: Suite) -> None:
    for n in (1_000_000, 10_000_000):

        def bare(n: int = n) -> None:
            a = analysis.oadev_vs_allantools(n)
            suite.add(
                Row(
                    S3,
                    f"overlapping ADEV, {n:.0e} samples, octave τ",
                    f"{a['labgyro_s']:.2f} s",
                    f"allantools {a['allantools_s']:.2f} s",
                    f"{a['allantools_s'] / a['labgyro_s']:.1f}x faster",
                    f"max rel diff of σ {a['max_rel_diff']:.1e}",
                )
            )

        suite.guard(S3, f"oadev {n:.0e}", bare)

        def with_ci(n: int = n) -> None:
            a = analysis.allan_ci_vs_allantools(n)
            suite.add(
                Row(
                    S3,
                    f"overlapping ADEV with 68 % CIs (noise ID + Greenhall EDF), {n:.0e} samples",
                    f"{a['labgyro_s']:.2f} s (labgyro.analysis.allan, fit and read-offs too)",
                    f"allantools oadev + autocorr_noise_id + edf_greenhall + "
                    f"confidence_interval {a['allantools_s']:.2f} s",
                    f"{a['allantools_s'] / a['labgyro_s']:.1f}x faster",
                    f"max rel diff of σ {a['max_rel_diff_dev']:.1e}; CI widths differ by up to "
                    f"{a['max_rel_diff_ci_width_same_id']:.0%} where both identify the same noise "
                    f"(EDF convention, see analysis.py); noise ID differs at "
                    f"{a['n_noise_id_differ']} of {a['n_taus']} τ",
                )
            )

        suite.guard(S3, f"allan with CI {n:.0e}", with_ci)

    def fit() -> None:
        f = analysis.fit_time("cantilever-1")
        suite.add(
            Row(
                S3,
                f"resonance fit per sweep (fit_resonance, {f['points']} points, cantilever-1)",
                f"{f['fit_s'] * 1e3:.1f} ms (best {f['fit_best_s'] * 1e3:.1f} ms)",
                f"the sweep's own lab time {f['sweep_lab_s']:.0f} s",
                f"{f['fraction_of_sweep']:.1e}",
            )
        )

    suite.guard(S3, "resonance fit", fit)


# ---------------------------------------------------------------------- 4 throughput
S4 = "4. Data throughput"


def section_throughput(suite: Suite) -> None:
    def logging() -> None:
        t = throughput.logging_rate()
        suite.add(
            Row(
                S4,
                "HDF5 logging, Run/DataStream, flush ≤ 1 s (zero-rate layout, 1 s polls)",
                f"{t['product_sps']:.3g} samples/s, {t['product_mbps']:.0f} MB/s",
                f"raw h5py appends, no flush: {t['raw_sps']:.3g} samples/s, "
                f"{t['raw_mbps']:.0f} MB/s",
                f"{t['ratio']:.2f}",
                f"{t['realtime_factor']:.0f}x the 1.8 kSa/s it must sustain; flush after "
                f"every poll: {t['flush_every_poll_sps']:.3g} samples/s "
                f"({t['ratio_flush_every_poll']:.2f} of raw); {t['row_bytes']} B per sample",
            )
        )
        suite.add(
            Row(
                S4,
                "file size per hour at 1.8 kSa/s (Run/DataStream, zero-rate layout)",
                f"{t['file_mb_per_hour']:.0f} MB/h",
                f"payload {t['payload_mb_per_hour']:.0f} MB/h",
                f"{t['file_mb_per_hour'] / t['payload_mb_per_hour']:.3f}",
                "uncompressed; the zero-rate rows above give the procedure's own file",
            )
        )

    suite.guard(S4, "HDF5 logging", logging)

    def resume() -> None:
        r = throughput.resume_cost()
        suite.add(
            Row(
                S4,
                f"resume of a killed {r['file_mb']:.0f} MB zero-rate file (10 lab min at "
                "1.8 kSa/s): rebuild + reopen, before the first new sample",
                f"{r['killed_cpu_s']:.3g} s CPU ({r['killed_wall_s']:.3g} s wall)",
                f"byte copy of the file (its .orig backup): {r['copy_cpu_s']:.3g} s CPU "
                f"({r['copy_wall_s']:.3g} s wall)",
                f"{r['killed_cpu_s'] / max(r['copy_cpu_s'], 1e-9):.1f}",
                f"a file closed by its run is appended to in place: "
                f"{r['closed_cpu_s']:.3g} s CPU to reopen",
            )
        )

    suite.guard(S4, "resume cost", resume)


# ---------------------------------------------------------------------- 5 overhead
S5 = "5. Controller overhead"


def section_overhead(suite: Suite) -> None:
    def realtime() -> None:
        o = overhead.realtime_sweep("cantilever-1", points=21)
        suite.add(
            Row(
                S5,
                f"real-time sweep ({o['points']} points, cantilever-1, "
                "simulated_station(realtime=True))",
                f"{o['wall_s']:.2f} s wall (median of 3)",
                f"settling + averaging it must wait {o['required_s']:.2f} s",
                f"{o['ratio']:.2f}",
                f"overhead {o['overhead_s']:.2f} s per run; fine sweep + fit alone "
                f"{o['sweep_wall_s']:.2f} s ({o['sweep_ratio']:.2f}); the driver polls the "
                "sweeper every 0.5 s",
            )
        )

    suite.guard(S5, "real-time sweep", realtime)


def _args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n")[0])
    p.add_argument("--only", choices=("all", "speed"), default="all", help="sections to run")
    p.add_argument("--quick", action="store_true", help="section 0: the slowest paths, shortened")
    p.add_argument("--suite", type=Path, default=speed.SUITE_FILE, help="test-suite record")
    p.add_argument("--results", type=Path, default=None, help="the results file to write")
    args = p.parse_args(argv)
    if args.results is None:  # a partial run does not overwrite the full run's figures
        args.results = RESULTS if args.only == "all" else RESULTS.with_name("RESULTS-speed.md")
    return args


def main(argv: list[str] | None = None) -> None:
    """Measure, print, write RESULTS.md."""
    args = _args(argv)
    t0 = time.perf_counter()
    suite = Suite()
    print(f"machine: {suite.machine}", flush=True)
    # the checkout's bytecode first, as an install and .ci/run write it: with
    # PYTHONDONTWRITEBYTECODE set, a module merged since its last compiled copy is compiled
    # again by every fresh process (the start-up and whole-command rows' figures otherwise)
    speed.compile_bytecode()
    state: dict[str, Any] = {}
    section_speed(suite, args.quick, args.suite)
    if args.only == "all":
        section_simulation(suite, state)
        section_precision(suite, state)
        section_analysis(suite)
        section_throughput(suite)
        section_overhead(suite)
        suite.guard("6. Campaigns", "campaign", lambda: _campaign.add_rows(suite.add, Row))
    total = time.perf_counter() - t0
    print(f"total runtime: {total:.0f} s ({total / 60:.1f} min)", flush=True)
    suite.write(total, args.results)


if __name__ == "__main__":
    main()
