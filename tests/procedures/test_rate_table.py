"""Rate table on the simulated bench: station section, rate source, procedure, faults, refusal."""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from drivers.aerotech import AxisStatus
from labgyro.core import InterlockError, StationConfigError
from labgyro.run import read_run, results_json
from labgyro.station import Station, parse_station_config
from procedures import (
    DEFAULT_RATES_DPS,
    RateTableConfig,
    RateTableError,
    cyclic_rates,
    operating_biases,
    run_rate_table,
    warnings_list,
)
from sim_backend import SimBench, simulated_station
from tests.procedures.conftest import on_dwell_poll

DEV = "cantilever-1"


@pytest.fixture
def station() -> Iterator[Station]:
    st = simulated_station([DEV], seed=4, table=True)
    yield st
    st.bench.close()


def _base() -> dict[str, Any]:
    return {
        "name": "b",
        "instruments": {"hf2li": {"host": "10.0.0.2", "serial": "dev1"}},
        "wiring": [{"device": DEV, "drive_output": 0, "sense_input": 0}],
    }


# ---------------------------------------------------------------------------- station file
@pytest.mark.parametrize(
    ("section", "key", "reason"),
    [
        ({}, "instruments.soloist", "give either 'host'"),
        ({"host": "a", "serial_url": "/dev/ttyS0"}, "instruments.soloist", "not both"),
        ({"host": "http://a"}, "instruments.soloist.host", "not a URL"),
        ({"host": "a", "port": 0}, "instruments.soloist.port", "at least 1"),
        ({"host": "a", "max_rate_dps": 0.0}, "instruments.soloist.max_rate_dps", "greater"),
        ({"host": "a", "accel_dps2": 5e3}, "instruments.soloist.accel_dps2", "max_accel"),
        ({"host": "a", "speed": 1}, "instruments.soloist.speed", "unknown key"),
        (
            {"host": "a", "commands": {"frerun": "X"}},
            "instruments.soloist.commands.frerun",
            "did you mean 'freerun'",
        ),
        (
            {"host": "a", "commands": {"freerun": "FREERUN {v}"}},
            "instruments.soloist.commands",
            "is not one of",
        ),
    ],
)
def test_soloist_section_errors_name_file_key_and_reason(
    section: dict[str, Any], key: str, reason: str
) -> None:
    data = _base()
    data["instruments"]["soloist"] = section
    with pytest.raises(StationConfigError) as err:
        parse_station_config(data, "bench.yaml")
    assert err.value.key == key
    assert str(err.value).startswith(f"bench.yaml: {key}: ")
    assert reason in str(err.value)


def test_soloist_section_defaults_and_commands() -> None:
    data = _base()
    data["instruments"]["soloist"] = {
        "serial_url": "/dev/ttyUSB0",
        "commands": {"freerun": "FREERUN X {rate:.4f}", "acknowledge": "FAULTACK"},
    }
    s = parse_station_config(copy.deepcopy(data)).instruments.soloist
    assert s is not None
    assert s.address == "/dev/ttyUSB0"
    assert (s.max_rate_dps, s.max_accel_dps2, s.accel_dps2, s.timeout_s) == (
        1500.0,
        1000.0,
        None,
        2.0,
    )
    assert s.commands.given() == {"freerun": "FREERUN X {rate:.4f}", "acknowledge": "FAULTACK"}


# ---------------------------------------------------------------------------- bench, station
def test_bench_without_table_is_unchanged() -> None:
    b = SimBench([DEV], seed=0)
    assert b.table is None and b.hf2.rate_source is None
    assert "soloist" not in b.station_config()["instruments"]
    b.set_rate(DEV, 100.0)
    assert b.truth(DEV)["rate_dps"] == 100.0


def test_table_rate_with_ripple_is_the_dies_rate_input(station: Station) -> None:
    bench = station.bench
    sim = bench.table
    cfg = station.config.instruments.soloist
    assert cfg is not None and cfg.port == sim.address[1]
    with pytest.raises(RuntimeError, match="rate table"):
        bench.set_rate(DEV, 10.0)
    table = station.table
    assert table is not None
    table.enable()
    table.run_velocity(300.0)
    station.clock.sleep(3.0)  # ramp (500 °/s²) done
    for _ in range(5):
        station.clock.sleep(0.0137)
        truth = bench.truth(DEV)  # advances the physics to now
        t = station.clock.now()
        # the last piece's midpoint is at most 5 ms back: rate there (ripple 0.01 °/s at 10 Hz)
        assert abs(truth["rate_dps"] - sim.rate_dps(t)) < 2 * math.pi * 10 * 0.01 * 6e-3
        assert truth["rate_dps"] != 300.0  # the ripple is in
    assert table.velocity_dps() == pytest.approx(300.0, abs=0.05)
    snap = station.snapshot()["soloist"]
    assert snap["readings"]["velocity_dps"] == pytest.approx(300.0, abs=0.05)
    outcome = station.safe_state()
    assert outcome["soloist"] is None
    assert not sim.enabled and sim.rate_dps(station.clock.now()) == 0.0


def test_operating_mismatch_is_set_from_the_biases() -> None:
    b = SimBench([DEV], seed=0)
    info = b.set_operating_mismatch(DEV, 40.0, bottom_vdc_v=9.0, side_vdc_v=27.0)
    from sim_backend import ElectrodeDrive

    m = b.dies[DEV].model
    f_z, f_x = m.mode_frequencies_hz(
        {"bottom": ElectrodeDrive(vdc_v=9.0), "side": ElectrodeDrive(vdc_v=27.0)}, 0.0
    )
    assert f_x - f_z == pytest.approx(40.0, abs=1e-6)
    assert info["f_sense_mechanical_hz"] == m.params.sense.f0_hz
    assert m.params.drive.f0_hz == 40189.0  # the drive mode is untouched


def test_config_defaults_and_validation() -> None:
    assert DEFAULT_RATES_DPS[:8] == (0, 250, 500, 750, 1000, 1250, 1500, 1250)
    assert len(DEFAULT_RATES_DPS) == 25 and DEFAULT_RATES_DPS[-1] == 0.0
    assert min(DEFAULT_RATES_DPS) == -1500.0
    assert cyclic_rates(500, 1000) == (0, 500, 1000, 500, 0, -500, -1000, -500, 0)
    cfg = RateTableConfig(DEV, rates_dps=(0, 500, 1000, 500, 0, -500, 0))
    assert cfg.directions() == (1, 1, 1, -1, -1, -1, 1)
    with pytest.raises(ValueError, match="3 distinct"):
        RateTableConfig(DEV, rates_dps=(0, 100, 0))
    with pytest.raises(ValueError, match="finite"):
        RateTableConfig(DEV, rates_dps=(0, math.nan, 100))


# ---------------------------------------------------------------------------- refusal
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"rates_dps": (0.0, 750.0, 1600.0)}, "max_rate_dps"),
        ({"rates_dps": (0.0, 750.0, -1500.1)}, "max_rate_dps"),
        ({"rates_dps": (0.0, 500.0, 1000.0), "accel_dps2": 2000.0}, "max_accel_dps2"),
    ],
)
def test_limits_refused_before_any_instrument_is_touched(
    station: Station, tmp_path: Path, kwargs: dict[str, Any], match: str
) -> None:
    sim = station.bench.table
    log_before = list(sim.log)
    nodes_before = dict(station.bench.hf2.nodes.values)
    with pytest.raises(InterlockError, match=match):
        run_rate_table(station, RateTableConfig(DEV, **kwargs), tmp_path / "r.h5")
    assert sim.log == log_before  # nothing sent to the table
    assert dict(station.bench.hf2.nodes.values) == nodes_before  # nor to the HF2
    assert not (tmp_path / "r.h5").exists()


def test_station_without_table_is_refused(tmp_path: Path) -> None:
    st = simulated_station([DEV], seed=0)
    with pytest.raises(StationConfigError, match="no rate table"):
        run_rate_table(st, RateTableConfig(DEV), tmp_path / "r.h5")


# ---------------------------------------------------------------------------- the procedure
def test_scale_factor_and_layout_match_the_bench_truth(
    station: Station, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Catalog mismatch (~250 Hz once the drive is biased): the drive mode's frequency bends
    quadratically with rate, (kΩ/360)²/Δf; a positive-only cycle gives it a clear
    least-squares slope. The truth is read from the bench at every step's dwell."""
    rates = (0.0, 500.0, 1000.0, 1500.0, 1000.0, 500.0, 0.0)
    truth_at: dict[int, dict[str, Any]] = {}

    def during(step: int, rate: float, t: float) -> None:
        if step not in truth_at:
            truth_at[step] = station.bench.truth(DEV)

    cfg = RateTableConfig(DEV, rates_dps=rates, dwell_s=1.0)
    on_dwell_poll(station, cfg.poll_s, during, monkeypatch)
    out = run_rate_table(station, cfg, tmp_path / "r.h5")
    r = results_json(out.results)
    assert r["locked"] is True
    exp = np.array([truth_at[i]["f_drive_bent_hz"] for i in range(len(rates))])
    assert np.allclose([truth_at[i]["rate_dps"] for i in range(len(rates))], rates, atol=0.05)
    # per step: the tracked mean follows the simulator's eigenfrequency (offset removed)
    d_meas = out.f_drive_hz - out.f_drive_hz.mean()
    d_true = exp - exp.mean()
    assert np.all(np.abs(d_meas - d_true) < 4 * out.f_drive_err_hz + 0.01), d_meas - d_true
    # the scale factor of the truth, by the same least squares
    k_true = float(np.polyfit(rates, exp, 1)[0])
    assert k_true < -2e-5  # a real, negative slope (−69 mHz at 1500 °/s)
    k = r["scale_factor_hz_per_dps"]
    assert abs(k - k_true) < 3 * r["scale_factor_hz_per_dps_err"] + 3e-6, (k, k_true)
    assert r["max_rate_dps"] == 1500.0
    assert r["shift_at_max_rate_hz"] == pytest.approx(k * 1500.0)
    for key in ("nonlinearity_ppm_fs", "nonlinearity_pct_output", "hysteresis_hz"):
        assert r[key] is not None and math.isfinite(r[key])
    assert math.isnan(r["asymmetry_ppm"]) and math.isnan(r["angular_gain"])  # one sign; no sense
    # the file: steps, series with units, one time base, analysis with the residuals
    rf = read_run(tmp_path / "r.h5")
    assert rf.status == "completed" and rf.procedure == "rate-table"
    steps = rf.data["steps"]
    assert np.array_equal(steps["rate"], rates)
    assert np.array_equal(steps["direction"], [1, 1, 1, 1, -1, -1, -1])
    assert np.allclose(steps["frequency"], out.f_drive_hz)
    assert np.allclose(steps["velocity"], rates, atol=0.05)
    assert rf.units["steps"]["frequency_err"] == "Hz"
    assert rf.units["steps"]["velocity"] == "deg/s"
    samples, table = rf.data["rate_table"], rf.data["table"]
    assert rf.units["rate_table"]["frequency"] == "Hz" and rf.units["rate_table"]["time"] == "s"
    assert rf.units["table"]["velocity"] == "deg/s"
    assert np.all(np.diff(samples["time"]) > 0) and np.all(np.diff(table["time"]) >= 0)
    for i in range(len(rates)):
        ts = samples["time"][samples["step"] == i]
        assert ts.size > 1000
        assert steps["t_start"][i] - 0.01 <= ts[0] and ts[-1] <= steps["t_end"][i] + 1e-9
        dwell = (table["step"] == i) & (table["phase"] == 2)
        assert np.allclose(table["velocity"][dwell], rates[i], atol=0.05)
    assert np.allclose(rf.data["analysis"]["residual"], out.analysis.drive.residuals_hz)
    with h5py.File(tmp_path / "r.h5") as f:
        assert f["entry/steps"].attrs["NX_class"] == "NXdata"
        assert f["entry/results/scale_factor_hz_per_dps"].attrs["units"] == "Hz/(deg/s)"
        assert f["entry/safe_state"].attrs["all_safe"]
    # at the end: table at rest and disabled, loops off
    sim = station.bench.table
    now = station.clock.now()
    assert not sim.enabled and sim.rate_dps(now) == 0.0
    assert station.table is not None
    assert AxisStatus.ENABLED not in station.table.axis_status()
    v = station.bench.hf2.nodes.values
    assert v["plls/0/enable"] == 0 and v["pids/0/enable"] == 0


def _assert_stopped_and_off(station: Station) -> None:
    sim = station.bench.table
    assert not sim.enabled
    assert sim.rate_dps(station.clock.now()) == 0.0  # decelerated to rest
    v = station.bench.hf2.nodes.values
    for o in (0, 1):
        assert v[f"sigouts/{o}/on"] == 0
        assert v[f"sigouts/{o}/amplitudes/{6 + o}"] == 0.0
    assert v["plls/0/enable"] == 0 and v["pids/0/enable"] == 0


def test_dual_split_model_recovers_catalog_mismatch_and_angular_gain(
    station: Station, tmp_path: Path
) -> None:
    """Issue 5: with the catalog mismatch (an operating split of ~296 Hz under the dual-mode
    biases) the split model sqrt(df0² + (kΩ/180)²) recovers the simulated mismatch and the
    angular gain within 5 % — the rate enters only as a 0.117 Hz growth of the split."""
    from sim_backend._gyro import ElectrodeDrive

    cfg = RateTableConfig(DEV, dual=True, dwell_s=1.0)  # the default cycle, 25 steps
    vdc, vdc_s = operating_biases(station, cfg)
    die = station.bench.dies[DEV]
    f_d, f_s = die.model.mode_frequencies_hz(
        {"bottom": ElectrodeDrive(vdc_v=vdc), "side": ElectrodeDrive(vdc_v=vdc_s)}, 0.0
    )
    out = run_rate_table(station, cfg, tmp_path / "d.h5")
    r = results_json(out.results)
    k = die.params.angular_gain
    assert r["locked"] is True
    assert abs(r["mismatch_hz"]) == pytest.approx(abs(f_s - f_d), rel=0.002)
    assert r["angular_gain"] == pytest.approx(k, rel=0.05)
    # the steps scatter about the split model far beyond their errors (issue 16: chi2 = 4497
    # on 23 dof): the fit says so and its errors are scaled by sqrt(chi2/dof), not +-0.008
    assert any("split model does not fit" in w for w in warnings_list(r)), r["warnings"]
    assert 0.03 < r["angular_gain_err"] < 0.15
    # the split's growth at full rate: 2(kΩ/360)²/Δ to first order
    grow = 2 * (k * 1500 / 360) ** 2 / abs(f_s - f_d)
    assert r["split_shift_at_max_rate_hz"] == pytest.approx(grow, rel=0.1)


@pytest.mark.parametrize(
    ("fault", "kind", "flags"),
    [
        ("position_error", "SoloistFaultError", "POSITION_ERROR"),
        ("drop_connection", "SoloistLinkError", ""),
    ],
)
def test_table_fault_mid_run_stops_table_turns_drive_off_and_fails(
    station: Station,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    fault: str,
    kind: str,
    flags: str,
) -> None:
    sim = station.bench.table

    injected_at: list[float] = []  # since the dwell started

    def during(step: int, rate: float, t: float) -> None:
        if step == 1 and 0.3 <= t < 0.4:
            # a dropped link lasting past the driver's query retries (3 attempts)
            sim.inject_fault(fault, **({"count": 3} if fault == "drop_connection" else {}))
            injected_at.append(t)

    # 0.1 s table polls (the default is 0.5 s): the fault lands mid-dwell of a 0.6 s step,
    # between two reads of the HF2 (every 1 s by default: here once, at the dwell's end)
    cfg = RateTableConfig(DEV, rates_dps=(0.0, 1500.0, 750.0), dwell_s=0.6, poll_s=0.1)
    assert cfg.dwell_hf2_poll_s() == 1.0
    on_dwell_poll(station, cfg.poll_s, during, monkeypatch)
    with pytest.raises(RateTableError) as err:
        run_rate_table(station, cfg, tmp_path / "f.h5")
    msg = str(err.value)
    assert "step 2/3 (+1500 °/s)" in msg
    assert "the table was stopped and disabled" in msg
    assert "the drive outputs were turned off" in msg
    _assert_stopped_and_off(station)
    rf = read_run(tmp_path / "f.h5")
    assert rf.status == "failed"
    assert "RateTableError" in rf.abort_reason and "step 2/3" in rf.abort_reason
    res = {k: v.value for k, v in rf.results.items()}
    assert res["table_fault_kind"] == kind
    assert res["table_fault_flags"] == flags
    assert res["failure_step"] == 1 and res["failure_rate_dps"] == 1500.0
    assert res["safe_state_table"] == "ok"
    assert rf.data["steps"]["rate"].tolist() == [0.0]  # the failed step left no mean
    # seen at the table poll after it, before the HF2's first read of the step (at 0.6 s)
    (t_in,) = injected_at
    table = rf.data["table"]
    dwell_t = table["time"][(table["step"] == 1) & (table["phase"] == 2)]
    seen_s = float(dwell_t[-1] - dwell_t[0]) + cfg.poll_s  # the last row's time in the dwell
    if fault == "position_error":  # the faulted poll's row is written, then the fault raised
        assert t_in < seen_s <= t_in + cfg.poll_s + 1e-9
    else:  # the dropped link's poll writes no row: the one before it is the injecting poll
        assert seen_s == pytest.approx(t_in)
    assert not (rf.data["rate_table"]["step"] == 1).any()  # the HF2 was not read yet
    with h5py.File(tmp_path / "f.h5") as f:
        assert f["entry/safe_state/soloist"][()] == b"ok"
    if fault == "position_error":  # latched: the next run is refused until acknowledged
        with pytest.raises(RateTableError, match="acknowledge"):
            run_rate_table(station, cfg, tmp_path / "g.h5")


def test_a_dwell_reads_the_table_every_poll_s_and_the_hf2_every_hf2_poll_s(
    station: Station, tmp_path: Path
) -> None:
    """The table's fault watch and rows keep ``poll_s`` in a dwell while the HF2 is read
    every ``hf2_poll_s`` (default 1 s): 4 table polls and 2 HF2 reads per 2 s dwell, the
    stream's samples continuous across the table polls between two reads. The rows of the
    ramps', settles' and dwells' polls are held and appended together, none more than
    ``hf2_poll_s`` after its poll, each once, in order."""
    reads: dict[int, list[float]] = {}
    table_appends: list[tuple[float, np.ndarray, np.ndarray]] = []  # (append time, rows)

    def hook(event: Any) -> None:
        if event.kind == "close":
            station.run_subscribers.remove(hook)
        elif event.kind == "append" and event.name == "rate_table":
            reads.setdefault(int(event.data["step"][0]), []).append(event.run.elapsed_s())
        elif event.kind == "append" and event.name == "table":
            table_appends.append(
                (
                    event.run.elapsed_s(),
                    np.asarray(event.data["time"], dtype=float),
                    np.asarray(event.data["phase"]),
                )
            )

    station.run_subscribers.append(hook)
    cfg = RateTableConfig(DEV, rates_dps=(0.0, 750.0, -750.0), dwell_s=2.0)  # 0.5 s polls
    run_rate_table(station, cfg, tmp_path / "p.h5")
    rf = read_run(tmp_path / "p.h5")
    assert rf.status == "completed" and rf.settings["hf2_poll_s"] == 1.0
    table, steps, samples = rf.data["table"], rf.data["steps"], rf.data["rate_table"]
    for i in range(3):
        dwell = (table["step"] == i) & (table["phase"] == 2)
        t = table["time"][dwell]
        assert t.size == 4  # dwell_s / poll_s
        gaps = np.diff(np.concatenate([[steps["t_start"][i]], t]))
        np.testing.assert_allclose(gaps, cfg.poll_s, atol=1e-9)  # never less often
        assert t[-1] == pytest.approx(steps["t_end"][i], abs=1e-9)
        assert steps["velocity"][i] == pytest.approx(np.mean(table["velocity"][dwell]))
        assert len(reads[i]) == 2  # dwell_s / hf2_poll_s
        ts = samples["time"][samples["step"] == i]
        dt = np.diff(ts)
        assert dt.max() < 1.01 * np.median(dt)  # no gap at the polls between two reads
        assert ts.size * np.median(dt) == pytest.approx(cfg.dwell_s, rel=0.01)
    # every row appended once, in order, at most hf2_poll_s after its poll
    np.testing.assert_array_equal(np.concatenate([t for _, t, _ in table_appends]), table["time"])
    ages = [now - t.min() for now, t, _ in table_appends]
    assert max(ages) <= rf.settings["hf2_poll_s"] + 1e-9
    # the steps' polls held (30 rows here): a ramp's first poll, right after the command,
    # appended at once, the others together (half as many appends as rows, or fewer)
    in_steps = [(t, ph) for _, t, ph in table_appends if ph.max() < 3]
    assert sum(ph.size for _, ph in in_steps) == np.count_nonzero(table["phase"] < 3) == 30
    assert len(in_steps) <= 15
    for i in range(3):
        first = table["time"][(table["step"] == i) & (table["phase"] == 0)][0]
        assert [ph.size for t, ph in in_steps if t[0] == first] == [1]
    assert all(ph.size == 1 for _, _, ph in table_appends if ph[0] == 3)  # back to rest: not
    # each HF2 read of a dwell appends the rows held since the last, its own poll's last
    for read_s in (t for i in range(3) for t in reads[i]):
        (at_read,) = [(t, ph) for now, t, ph in table_appends if now == read_s and ph[-1] == 2]
        assert at_read[0][-1] == pytest.approx(read_s, abs=1e-9)
    with pytest.raises(ValueError, match="hf2_poll_s must be"):
        RateTableConfig(DEV, poll_s=0.5, hf2_poll_s=0.4)
    assert RateTableConfig(DEV, poll_s=2.0).dwell_hf2_poll_s() == 2.0


@pytest.mark.parametrize(
    ("fault", "kind"),
    [("position_error", "SoloistFaultError"), ("drop_connection", "SoloistLinkError")],
)
def test_a_fault_in_a_ramp_is_seen_at_the_next_table_poll_its_held_rows_on_file(
    station: Station,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    fault: str,
    kind: str,
) -> None:
    """The ramp's polls after its first hold their rows (appended together, at most
    ``hf2_poll_s`` later) but each still reads the fault word: a fault in a ramp is seen at
    the next table poll, within ``poll_s``, the rows held before it are written, the table
    stopped and the drive off."""
    from procedures.blocks import PHASE_RAMP, TableMotion

    sim = station.bench.table
    poll = TableMotion.poll
    injected: list[float] = []  # run time of the injection
    seen: list[float] = []  # run time of the poll that raised
    ramp_polls: list[bool] = []  # whether each of step 2's ramp polls held its row

    def hooked(self: TableMotion, phase: int, step: int, *, hold: bool = False) -> float:
        t = self.clock.now() - self.t0_s
        try:
            v = poll(self, phase, step, hold=hold)
        except Exception:
            seen.append(t)
            raise
        if phase == PHASE_RAMP and step == 1 and not injected:
            ramp_polls.append(hold)
            if len(ramp_polls) == 2:  # after the ramp's second poll, whose row is held
                sim.inject_fault(fault, **({"count": 3} if fault == "drop_connection" else {}))
                injected.append(t)
        return v

    monkeypatch.setattr(TableMotion, "poll", hooked)
    cfg = RateTableConfig(DEV, rates_dps=(0.0, 1500.0, 750.0), dwell_s=0.6)  # 0.5 s polls
    with pytest.raises(RateTableError) as err:
        run_rate_table(station, cfg, tmp_path / "r.h5")
    assert "step 2/3 (+1500 °/s), ramping the table" in str(err.value)
    assert "the table was stopped and disabled" in str(err.value)
    _assert_stopped_and_off(station)
    assert ramp_polls == [False, True]  # the first poll appends at once, the second holds
    assert seen[0] - injected[0] == pytest.approx(cfg.poll_s, abs=1e-9)  # the next poll
    rf = read_run(tmp_path / "r.h5")
    assert rf.status == "failed"
    res = {k: v.value for k, v in rf.results.items()}
    assert res["table_fault_kind"] == kind and res["failure_phase"] == "ramping the table"
    table = rf.data["table"]
    ramp_t = table["time"][(table["step"] == 1) & (table["phase"] == PHASE_RAMP)]
    # the held row of the injecting poll is on file; a position error's poll writes its own
    # row too, a dropped link's poll none
    assert ramp_t[1] == pytest.approx(injected[0], abs=1e-9)
    assert ramp_t.size == (3 if fault == "position_error" else 2)
    assert ramp_t[-1] == pytest.approx(seen[0] if fault == "position_error" else injected[0])


def test_controller_gone_is_recorded_as_not_safe(
    station: Station, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sim = station.bench.table

    def during(step: int, rate: float, t: float) -> None:
        if step == 1 and t >= 0.2:
            sim.close()  # the controller is gone: no reconnect possible

    cfg = RateTableConfig(DEV, rates_dps=(0.0, 500.0, 1000.0), dwell_s=0.5)
    on_dwell_poll(station, cfg.poll_s, during, monkeypatch)
    with pytest.raises(RateTableError) as err:
        run_rate_table(station, cfg, tmp_path / "x.h5")
    assert "could NOT be confirmed safe" in str(err.value)
    assert "the drive outputs were turned off" in str(err.value)
    rf = read_run(tmp_path / "x.h5")
    assert rf.status == "failed"
    assert rf.results["safe_state_table"].value != "ok"
    with h5py.File(tmp_path / "x.h5") as f:
        assert not f["entry/safe_state"].attrs["all_safe"]
        assert f["entry/safe_state/hf2li"][()] == b"ok"


def test_dual_biases_follow_track_defaults(station: Station) -> None:
    vdc, vdc_s = operating_biases(station, RateTableConfig(DEV, dual=True))
    assert vdc == pytest.approx(0.2 * station.device_spec(DEV).pull_in_v)
    assert vdc_s == pytest.approx(0.75 * station.die_voltage_limit_v(DEV, "side"))
    assert operating_biases(station, RateTableConfig(DEV))[1] == 0.0


def test_ctrl_c_mid_run_stops_the_table_and_aborts(
    station: Station, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def during(step: int, rate: float, t: float) -> None:
        if step == 1 and t >= 0.2:
            raise KeyboardInterrupt

    cfg = RateTableConfig(DEV, rates_dps=(0.0, -1000.0, 500.0), dwell_s=0.5)
    on_dwell_poll(station, cfg.poll_s, during, monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        run_rate_table(station, cfg, tmp_path / "c.h5")
    _assert_stopped_and_off(station)
    rf = read_run(tmp_path / "c.h5")
    assert rf.status == "aborted"
    assert rf.results["failure_rate_dps"].value == -1000.0
    assert rf.results["safe_state_table"].value == "ok"


# ---------------------------------------------------------------------------------- suspenders
def _transient(
    station: Station, monkeypatch: pytest.MonkeyPatch, kind: str, step: int, lasts_s: float
) -> tuple[dict[str, float], Any]:
    """A ``during`` hook injecting ``kind`` 0.2 s into the dwell of ``step``, and the clock's
    sleeps (the suspended run waits on them) clearing it ``lasts_s`` later."""
    conn = station.bench.hf2_connection()
    clock = station.clock
    at: dict[str, float] = {}
    sleep = clock.sleep

    def sleep_then_clear(duration_s: float) -> None:
        sleep(duration_s)
        if "in" in at and "out" not in at and clock.now() >= at["in"] + lasts_s:
            conn.clear_faults()
            at["out"] = clock.now()

    monkeypatch.setattr(clock, "sleep", sleep_then_clear)

    def during(i: int, rate: float, t: float) -> None:
        if i == step and t >= 0.2 and "in" not in at:
            conn.inject_fault(kind)
            at["in"] = clock.now()

    return at, during


def test_transient_pll_unlock_suspends_the_dwell_and_resumes(
    station: Station, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The die's current is cut mid-dwell of step 2 (an open wire) for 3 s: the poll is
    written flagged, the run waits (the table keeps its rate), relocks once the signal is
    back, and records the step's dwell of good polls."""
    from labgyro.run import read_suspensions

    at, during = _transient(station, monkeypatch, "pll_unlock", 1, 3.0)

    rates = (0.0, 1000.0, -1000.0)
    # 6 polls a dwell, the HF2 (its lock watch) read at each (its default: every 1 s)
    cfg = RateTableConfig(DEV, rates_dps=rates, dwell_s=0.6, poll_s=0.1, hf2_poll_s=0.1)
    on_dwell_poll(station, cfg.poll_s, during, monkeypatch)
    out = run_rate_table(station, cfg, tmp_path / "s.h5")
    assert "out" in at
    r = results_json(out.results)
    assert r["suspensions"] == 1 and r["relocks"] >= 1 and r["locked"] is False
    rf = read_run(tmp_path / "s.h5")
    assert rf.status == "completed"
    (s,) = read_suspensions(tmp_path / "s.h5")
    assert s.name == "PLL 0 lock (drive mode)" and s.outcome == "resumed"
    assert s.duration_s > 3.0 - cfg.poll_s
    assert "step 2/3" not in s.message and "unlocked" in s.message
    steps = rf.data["steps"]
    assert steps["flagged_s"][1] == pytest.approx(cfg.poll_s) and steps["flagged_s"][0] == 0.0
    samples = rf.data["rate_table"]
    in_step = samples["step"] == 1
    assert (samples["locked"][in_step] == 0).sum() > 0  # written, flagged
    # the step's dwell of good polls after the resume; its mean is not the walk's
    good = in_step & (samples["locked"] == 1)
    assert good.sum() * np.median(np.diff(samples["time"][good])) == pytest.approx(
        cfg.dwell_s, rel=0.05
    )
    assert steps["t_end"][1] - steps["t_start"][1] > s.duration_s + cfg.dwell_s - 1e-6
    assert abs(steps["frequency"][1] - steps["frequency"][0]) < 0.5
    assert np.allclose(rf.data["table"]["velocity"][rf.data["table"]["step"] == 1][-3:], 1000.0,
                       atol=0.05)  # fmt: skip
    _assert_stopped_and_off(station)


def test_a_step_checkpoint_reads_the_lock_flags_in_one_round_trip(
    station: Station, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A step's checkpoint (before its ramp) evaluates the lock and overload suspenders on
    the flags of one multi-node read (``LockGuard.poll``), as a dwell's checkpoints do: no
    checkpoint of the run reads a single PLL leaf or input flag (three PLL leaves and an
    input flag a step before)."""
    from labgyro.run import Run
    from procedures.blocks import LockGuard

    loops, hf2 = station.hf2.loops, station.hf2
    leaf_reads = {"n": 0}
    for owner, name in ((loops, "pll_status"), (hf2, "input_overloaded")):
        real = getattr(owner, name)

        def counted(*a: Any, _real: Any = real, **k: Any) -> Any:
            leaf_reads["n"] += 1
            return _real(*a, **k)

        monkeypatch.setattr(owner, name, counted)
    in_checkpoints: list[int] = []
    checkpoint, guard_poll = Run.checkpoint, LockGuard.poll
    guard_polls: list[float] = []

    def counted_checkpoint(self: Run, where: str = "") -> None:
        before = leaf_reads["n"]
        checkpoint(self, where)
        in_checkpoints.append(leaf_reads["n"] - before)

    def counted_guard_poll(self: LockGuard) -> tuple[list[bool], bool]:
        guard_polls.append(station.clock.now())
        return guard_poll(self)

    monkeypatch.setattr(Run, "checkpoint", counted_checkpoint)
    monkeypatch.setattr(LockGuard, "poll", counted_guard_poll)
    cfg = RateTableConfig(DEV, rates_dps=(0.0, 750.0, -750.0), dwell_s=1.0)
    run_rate_table(station, cfg, tmp_path / "c.h5")
    assert read_run(tmp_path / "c.h5").status == "completed"
    # a step's checkpoint and a dwell's per HF2 read (1 s), each on one guard poll
    assert len(in_checkpoints) == len(guard_polls) == 3 * 2
    assert in_checkpoints == [0] * 6


def test_a_lock_that_never_comes_back_fails_the_rate_table(
    station: Station, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 16: a lost lock mid-dwell that does not recover fails the run (status failed,
    the PLL named, the table brought to rest), it is not averaged in with a warning."""
    from labgyro.run import SuspendTimeout

    at, during = _transient(station, monkeypatch, "pll_unlock", 1, math.inf)
    cfg = RateTableConfig(DEV, rates_dps=(0.0, 1000.0, -1000.0), dwell_s=0.6,
                          suspend_timeout_s=3.0)  # fmt: skip
    on_dwell_poll(station, cfg.poll_s, during, monkeypatch)
    with pytest.raises(SuspendTimeout, match="PLL 0 lock"):
        run_rate_table(station, cfg, tmp_path / "f.h5")
    assert "in" in at and "out" not in at
    rf = read_run(tmp_path / "f.h5")
    assert rf.status == "failed" and "PLL 0 lock (drive mode)" in rf.abort_reason
    assert rf.results["failure_rate_dps"].value == 1000.0
    _assert_stopped_and_off(station)


def test_resume_continues_from_the_first_missing_step(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run stopped (Ctrl-C) at step 3 after a suspension at step 1 is resumed in the
    same file: every step once, the earlier session's steps, samples, time axes and
    suspension kept bit for bit, the interrupted step's samples kept flagged partial, the
    new times after the earlier ones, the analysis over all steps."""
    from labgyro.run import read_suspensions
    from tests.h5_content import assert_kept, content

    path = tmp_path / "r.h5"
    rates = (0.0, 750.0, 1500.0, -1500.0)
    cfg = RateTableConfig(DEV, rates_dps=rates, dwell_s=0.5)
    st = simulated_station([DEV], seed=4, table=True)
    at, overload = _transient(st, monkeypatch, "input_overload", 1, 1.0)

    def during(step: int, rate: float, t: float) -> None:
        overload(step, rate, t)
        if step == 2 and t >= 0.2:
            raise KeyboardInterrupt

    on_dwell_poll(st, cfg.poll_s, during, monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        run_rate_table(st, cfg, path)
    st.bench.close()
    assert "out" in at
    first = read_run(path)
    assert first.status == "aborted" and list(first.data["steps"]["rate"]) == [0.0, 750.0]
    (s1,) = read_suspensions(path)
    assert s1.name == "HF2 input overload" and s1.outcome == "resumed"
    before = content(path)
    assert len(first.data["rate_table"]["step"]) and 2 in first.data["rate_table"]["step"]

    st2 = simulated_station([DEV], seed=4, table=True)
    with pytest.raises(StationConfigError, match="rates_dps differ"):
        run_rate_table(st2, RateTableConfig(DEV, rates_dps=(0.0, 750.0, 1000.0)), path,
                       resume=True)  # fmt: skip
    with pytest.raises(StationConfigError, match="vdc_v differs"):
        run_rate_table(st2, RateTableConfig(DEV, rates_dps=rates, vdc_v=5.0), path, resume=True)
    assert read_run(path).status == "aborted"  # refused before anything was written
    out = run_rate_table(st2, cfg, path, resume=True)
    st2.bench.close()
    assert out.resumed_from_step == 2 and results_json(out.results)["resumed_from_step"] == 2
    rf = read_run(path)
    assert rf.status == "completed" and rf.settings["resumed_from_step"] == 2
    assert rf.settings["resumed_status"] == "aborted"
    steps = rf.data["steps"]
    assert np.array_equal(steps["rate"], rates)
    assert steps["t_end"][1] == first.data["steps"]["t_end"][1]  # not shifted
    assert steps["t_start"][2] > first.data["rate_table"]["time"][-1] + 1.0 - 1e-9
    assert rf.start_time == first.start_time
    assert assert_kept(before, path) > 1000  # every earlier byte, the outcome aside
    partial = rf.partial["rate_table"]  # the interrupted step's samples, in place
    assert len(partial["step"]) > 0 and set(partial["step"]) == {2}
    np.testing.assert_array_equal(partial["time"], first.data["rate_table"]["time"][
        first.data["rate_table"]["step"] == 2])  # fmt: skip
    samples = rf.data["rate_table"]
    assert np.array_equal(np.unique(samples["step"]), [0, 1, 2, 3])
    assert np.all(np.diff(samples["time"]) > 0) and np.all(np.diff(rf.data["table"]["time"]) >= 0)
    assert np.allclose(out.rates_dps, rates) and len(out.analysis.drive.residuals_hz) == 4
    assert rf.results["n_steps"].value == 4
    (s,) = read_suspensions(path)  # the first session's, as it was
    assert (s.name, s.start_s, s.end_s) == (s1.name, s1.start_s, s1.end_s)
    assert rf.settings["resumed_sweep_rows"] == len(first.data["sweep"]["frequency"])
    assert len(rf.data["sweep"]["frequency"]) == 2 * rf.settings["resumed_sweep_rows"]
    assert not Path(str(path) + ".orig").exists()
    with pytest.raises(StationConfigError, match="nothing to resume"):
        run_rate_table(simulated_station([DEV], seed=4, table=True), cfg, path, resume=True)


def test_dual_sidewall_bias_keeps_the_biased_modes_apart() -> None:
    """Issue 16: the default pair leaves >= 10 linewidths and 150 Hz between the biased
    modes; the cantilever keeps 20 % / 75 %. crab-leg-2 drives and senses with combs: no bias
    moves either mode, its modes stay the catalog's 12 Hz apart whatever the pair (so
    characterize does not dual-track it), and the fallback pair is returned."""
    from procedures._rate_table import (
        MIN_BIASED_SPLIT_HZ,
        MIN_BIASED_SPLIT_LINEWIDTHS,
        biased_split_hz,
        operating_biases,
    )

    for dev in ("cantilever-1", "crab-leg-2"):
        st = simulated_station([dev], seed=0)
        spec = st.device_spec(dev)
        vb, vs = operating_biases(st, RateTableConfig(dev, dual=True))
        lim = st.die_voltage_limit_v(dev, "side")
        lw = spec.mode("sense").f0_hz / spec.mode("sense").q_initial
        split = abs(biased_split_hz(spec, vb, vs))
        assert vs == pytest.approx(0.75 * lim)
        if dev == "cantilever-1":
            assert split >= max(MIN_BIASED_SPLIT_LINEWIDTHS * lw, MIN_BIASED_SPLIT_HZ)
            assert vb == pytest.approx(0.2 * spec.pull_in_v)
        else:
            catalog = spec.mode("sense").f0_hz - spec.mode("drive").f0_hz
            for pair in ((vb, vs), (0.35 * spec.pull_in_v, vs), (0.0, 0.0)):
                assert biased_split_hz(spec, *pair) == pytest.approx(catalog, abs=1e-9)
            assert vb == pytest.approx(0.6 * spec.pull_in_v)  # a comb's 1ω default bias
        # explicit biases are kept
        cfg = RateTableConfig(dev, dual=True, vdc_v=1.0, sense_vdc_v=1.0)
        assert operating_biases(st, cfg) == (1.0, 1.0)
