"""Temperature protocol on the simulated bench: Table 6.4 reproduced on devices 1 and 2 at
once, the settling criterion, the hot plate lost mid-run, a plateau never reached, every
refusal before anything is touched, resume, and the station / bench pieces it rests on."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from drivers.ika import HotPlateError
from labgyro import InterlockError
from labgyro.catalog import device
from labgyro.core import StationConfigError
from labgyro.run import read_run
from labgyro.station import Station, parse_station_config
from procedures import (
    DEFAULT_PLATEAUS_C,
    PlateauNotReachedError,
    ThermalConfig,
    ThermalOutcome,
    analyze_thermal_run,
    run_thermal,
)
from procedures.blocks import DieDrive, pure_ac_drive
from sim_backend import simulated_station, truth_at
from sim_backend._bench import FOLLOW_STEP_S

PAIR = ("cantilever-1", "crab-leg-2")
#: Fine-sweep points of the tests of the protocol's mechanics (settling, faults, the plate
#: suspender, resume, the probe); the full protocol keeps the default 121 (the excursion
#: during the sweeps still spoils one 41-point sweep, which is redone). Measured (seeds 5-7,
#: two plateaus): the cantilever's f0 sits 0.50-0.59 Hz from the truth plus the predicted 3w
#: peak bias at 121 and at 41 points (the limit of `_on_truth`: 2.04 Hz), its f0_err
#: 0.04 -> 0.065 Hz; the crab leg's within 0.003 Hz of its 0.2 Hz limit at both. A sweep of
#: 41 points costs a third of the CPU.
POINTS = 41


def _truth(out: ThermalOutcome, dev: str) -> dict[str, np.ndarray]:
    """The simulator's truth at the end of each of a die's sweeps (its recorder's table)."""
    t = truth_at(out.path, dev, f"sweep_{dev}", out.devices[dev]["time_s"])
    assert t is not None, "the simulated station records its truth beside the sweeps"
    return t


def _row_truth(path: Path, row: dict[str, Any]) -> dict[str, float]:
    t = truth_at(path, row["device"], f"sweep_{row['device']}", [row["time"]])
    assert t is not None
    return {k: float(v[0]) for k, v in t.items()}


def _peak_bias_hz(path: Path, dev: str) -> float:
    """The 3w peak's predicted offset from the truth's resonance (a plate's x^2 capacitance
    term, ``settings/drive/<die>``; 0 on a comb)."""
    return float(read_run(path).settings["drive"][dev]["predicted_detection_bias_hz"])


def _on_truth(path: Path, dev: str, f_hz: Any, truth_hz: Any) -> bool:
    """Fitted f0 on the truth: within 0.2 Hz of it plus the predicted 3w peak bias (5 %)."""
    bias = _peak_bias_hz(path, dev)
    off = np.asarray(f_hz, dtype=float) - np.asarray(truth_hz, dtype=float) - bias
    return bool(np.all(np.abs(off) < 0.2 + 0.05 * abs(bias)))


def _station(**kw: Any) -> Station:
    return simulated_station(
        list(PAIR), seed=kw.pop("seed", 0), q_state="aged", hotplate=True, **kw
    )


def _wait_for(cond: Any, timeout_s: float = 3.0) -> bool:
    """NAMUR writes are not acknowledged: the simulated plate acts on them in its thread."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return bool(cond())


def _stopped(st: Station) -> bool:
    hp = st.bench.hotplate
    return (not hp.heating) and any(b"STOP_1" in raw for _, raw in hp.received)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[ThermalOutcome, float]]:
    """The thesis protocol: 22..110 °C, 25 min dwell, devices 1 and 2 together."""
    path = tmp_path_factory.mktemp("thermal") / "full.h5"
    st = _station(seed=4)
    t0 = time.perf_counter()
    out = run_thermal(st, ThermalConfig(devices=PAIR), path)
    wall = time.perf_counter() - t0
    assert _wait_for(lambda: _stopped(st))
    st.bench.close()
    yield out, wall


# --------------------------------------------------------------------------------------
# Table 6.4
# --------------------------------------------------------------------------------------


def test_full_protocol_reproduces_table_6_4(full_run: tuple[ThermalOutcome, float]) -> None:
    out, _wall = full_run
    assert tuple(out.devices) == PAIR
    drives = read_run(out.path).settings["drive"]
    for dev in PAIR:
        e = out.devices[dev]
        assert e["setpoint_c"] == list(DEFAULT_PLATEAUS_C)
        # the thesis's drive: 10 V pk pure AC at f0/2, 3w detection, no bias, no warning
        assert drives[dev]["scheme"] == "3w" and e["drive_vac_pk_v"] == 10.0
        assert drives[dev]["vdc_v"] == 0.0 and e["drive_warning"] == ""
        truth = _truth(out, dev)
        assert np.all(truth["vac_at_die_pk_v"] == 10.0) and np.all(truth["vdc_at_die_v"] == 0.0)
        # the truth under the drive: the plate's <V^2> softening as the block predicts it
        # (-147 Hz on the cantilever at 22 degC), none on the comb
        soft = truth["f0_hz"] - truth["f0_mechanical_hz"]
        assert soft[0] == pytest.approx(drives[dev]["predicted_softening_hz"], rel=0.03, abs=0.01)
        f, sim_f = np.array(e["f0_hz"]), truth["f0_hz"]
        q, sim_q = np.array(e["q"]), truth["q"]
        # the fitted 3w peak sits the plate's predicted detection bias (-(X/g)(f0/Q)/4, its
        # x^2 capacitance term; 0 on a comb) from the truth, within 0.2 Hz + 5 % of it, at
        # every plateau; Q within 5 %
        bias = drives[dev]["predicted_detection_bias_hz"]
        assert (bias < -30.0) if dev == "cantilever-1" else (bias == 0.0)
        assert np.max(np.abs(f - sim_f - bias)) < 0.2 + 0.05 * abs(bias), (dev, f - sim_f)
        assert np.max(np.abs(q / sim_q - 1)) < 0.05, (dev, q / sim_q)
        # ... the bias is the same at every plateau (X ∝ Q, f0/Q ∝ 1/Q): honestly within the
        # fits' uncertainty about its mean (4 sigma + the drive's small bending)
        off = f - sim_f
        assert np.all(np.abs(off - off.mean()) < 4 * np.array(e["f0_err_hz"]) + 0.05), off
        # after 25 min the die sits at the setpoint
        assert np.max(np.abs(truth["temp_c"] - np.array(e["setpoint_c"]))) < 0.05
        # TCF within 10 % of the catalog's (Table 6.4, least squares over 22..110 °C)
        spec = device(dev)
        assert spec.thermal is not None
        tcf = e["tcf_ppm_per_c"]
        assert abs(tcf / spec.thermal.tcf_ppm_per_c - 1) < 0.10, (dev, tcf)
        # its error: the plateaus' own where the line fits them, widened by the excess scatter
        # where f(T) is curved beyond them (issue 16: the crab leg's chi2/dof ~ 5e4)
        lof = bool(e["linear_lack_of_fit"])
        assert 0 < e["tcf_err_ppm_per_c"] < (0.1 if lof else 0.05) * abs(tcf)
        # the shape of Table 6.4: Q(T)/Q(22) follows the table's ratios (f(T) is checked
        # against the truth above)
        table_q = np.array([spec.thermal.q_ratio(t) for t in e["setpoint_c"]])
        assert np.max(np.abs(q / q[0] - table_q)) < 0.01
    # the cantilever drifts far less than the crab leg (the thesis's point)
    c, k = (out.devices[d]["tcf_ppm_per_c"] for d in PAIR)
    assert -2.0 < c < -1.3 and -8.0 < k < -6.3
    # five-odd hours of lab time (its wall time is a benchmark figure, not a test's)
    assert 4.5 * 3600 < out.lab_time_s < 8 * 3600
    assert out.time_saved_s == 0.0


def test_run_file_layout_and_reanalysis(full_run: tuple[ThermalOutcome, float]) -> None:
    out, _ = full_run
    rf = read_run(out.path)
    assert rf.procedure == "thermal" and rf.status == "completed"
    assert rf.all_safe is True and rf.safe_state["hotplate"] == "ok"
    table = rf.data["plateaus"]
    assert len(table["f0_hz"]) == 2 * len(DEFAULT_PLATEAUS_C)
    assert rf.units["plateaus"]["f0_hz"] == "Hz" and rf.units["plateaus"]["temp_c"] == "degC"
    assert rf.signals["plateaus"] == "f0_hz" and rf.axes["plateaus"] == ["temp_c"]
    for dev in PAIR:
        sweeps = rf.data[f"sweep_{dev}"]
        assert set(np.unique(sweeps["plateau"])) == set(range(len(DEFAULT_PLATEAUS_C)))
        r = rf.results[f"{dev}.tcf_ppm_per_c"]
        assert r.units == "ppm/degC"
        assert r.value == pytest.approx(out.devices[dev]["tcf_ppm_per_c"])
    assert "plate_temp" in rf.logs and rf.logs["plate_temp"]["units"] == "degC"
    assert max(rf.logs["plate_temp"]["value"]) > 109.0
    assert rf.results["cooled"].value is True
    assert rf.results["final_plate_temp_c"].value <= 30.0
    with h5py.File(out.path, "r") as f:
        assert f["entry/plateaus"].attrs["NX_class"] == "NXdata"
        assert "hotplate" in f["entry/instrument"]
        assert f["entry/instrument/hotplate/identity"][()].decode() == "C-MAG HS7"
    again = analyze_thermal_run(rf)
    assert again["plateaus_done"] == len(DEFAULT_PLATEAUS_C)
    for dev in PAIR:
        for key in ("tcf_ppm_per_c", "tcf_err_ppm_per_c", "tcq_pct_per_c"):
            assert again["devices"][dev][key] == pytest.approx(out.devices[dev][key], rel=1e-9)


# --------------------------------------------------------------------------------------
# Settling
# --------------------------------------------------------------------------------------


def test_settle_ends_the_dwell_early_and_reports_the_time_saved(tmp_path: Path) -> None:
    st = _station(seed=2)
    cfg = ThermalConfig(devices=PAIR, temps_c=(22, 50), settle=True, points=POINTS)
    out = run_thermal(st, cfg, tmp_path / "settle.h5")
    st.bench.close()
    rows = [r for r in out.plateaus if r["device"] == "crab-leg-2"]
    dwell = [r["dwell_s"] for r in rows]
    assert all(d < cfg.dwell_s / 2 for d in dwell), dwell
    assert out.time_saved_s == pytest.approx(sum(cfg.dwell_s - d for d in dwell))
    assert out.time_saved_s > 2 * 600
    for r in out.plateaus:  # settled enough: still on the truth, die within 0.1 °C
        truth = _row_truth(out.path, r)
        assert _on_truth(out.path, r["device"], r["f0_hz"], truth["f0_hz"])
        assert abs(truth["temp_c"] - r["setpoint_c"]) < 0.1
    rf = read_run(out.path)
    est = rf.data["settling"]
    assert len(est["f0_hz"]) >= 2 * 2 * (cfg.settle_consecutive + 1)
    assert set(est["device"]) == set(PAIR)
    assert rf.results["time_saved_s"].value == pytest.approx(out.time_saved_s)


# --------------------------------------------------------------------------------------
# Faults and refusals
# --------------------------------------------------------------------------------------


def test_lost_plate_mid_run_stops_heating_and_fails(tmp_path: Path) -> None:
    st = _station()
    hp = st.bench.hotplate

    def progress(frac: float, msg: str) -> None:
        if msg.startswith("plateau 2/3") and "dwelling" in msg:
            hp.inject_fault("no_reply")

    path = tmp_path / "lost.h5"
    cfg = ThermalConfig(devices=PAIR, temps_c=(22, 40, 60), dwell_s=300.0, points=POINTS)
    with pytest.raises(HotPlateError, match="no reply"):
        run_thermal(st, cfg, path, progress=progress)
    assert _wait_for(lambda: _stopped(st)), "heating was not stopped"
    st.bench.close()
    rf = read_run(path)
    assert rf.status == "failed"
    assert "hotplate" in rf.abort_reason and "no reply" in rf.abort_reason
    assert "no reply" in str(rf.results["plate_fault"].value)
    assert rf.safe_state["hotplate"] == "ok"  # STOP_1 written (NAMUR writes get no reply)
    # the first plateau was kept
    assert sorted(set(rf.data["plateaus"]["plateau"])) == [0]


def test_plateau_never_reached_times_out_with_a_clear_error(tmp_path: Path) -> None:
    st = _station(hotplate_options={"max_rate_k_per_min": 0.1})  # a failing heater
    cfg = ThermalConfig(
        devices=PAIR, temps_c=(22, 40), dwell_s=60.0, reach_timeout_s=600.0, points=POINTS
    )
    with pytest.raises(PlateauNotReachedError) as info:
        run_thermal(st, cfg, tmp_path / "slow.h5")
    msg = str(info.value)
    assert "plateau 40 °C" in msg and "not reached within 600 s" in msg
    assert "°C/min" in msg and "safety dial 150" in msg
    assert _wait_for(lambda: _stopped(st))
    st.bench.close()
    rf = read_run(tmp_path / "slow.h5")
    assert rf.status == "failed" and "PlateauNotReachedError" in rf.abort_reason


def test_setpoint_above_the_station_limit_is_refused_before_anything(tmp_path: Path) -> None:
    st = _station()
    conn = st.bench.hf2_connection()
    conn.calls.clear()
    with pytest.raises(InterlockError, match=r"130 °C outside 0\.\.120 °C"):
        run_thermal(st, ThermalConfig(devices=PAIR, temps_c=(22, 130)), tmp_path / "no.h5")
    assert st.bench.hotplate.received == []
    assert [c for c in conn.calls if c[0] in ("set", "syncSet")] == []
    assert not (tmp_path / "no.h5").exists()
    with pytest.raises(ValueError, match="integers"):
        run_thermal(st, ThermalConfig(devices=PAIR, temps_c=(22, 40.5)), tmp_path / "no.h5")
    assert st.bench.hotplate.received == []
    st.bench.close()


def test_safety_dial_below_a_plateau_is_refused_before_any_write(tmp_path: Path) -> None:
    st = _station()
    st.bench.thermal.set_safety_temp(100.0)
    with pytest.raises(InterlockError, match="safety temperature"):
        run_thermal(st, ThermalConfig(devices=PAIR), tmp_path / "no.h5")
    sent = [raw for _, raw in st.bench.hotplate.received]
    assert sent and all(raw.startswith(b"IN_") for raw in sent)  # queries only
    assert not (tmp_path / "no.h5").exists()
    st.bench.close()


def test_a_station_without_hot_plate_is_refused() -> None:
    st = simulated_station(list(PAIR), seed=0)
    assert st.plate is None
    with pytest.raises(StationConfigError, match=r"instruments\.hotplate"):
        run_thermal(st, ThermalConfig(devices=PAIR), "never.h5")


def test_bad_configs_are_refused() -> None:
    for kw in (
        {"devices": ("cantilever-1", "cantilever-1")},
        {"devices": ()},
        {"temps_c": ()},
        {"temps_c": (22, math.nan)},
        {"dwell_s": -1.0},
        {"vdc_fraction": 0.9},
        {"temperature_source": "ir"},
        {"scheme": "2w"},
        {"drive_vpk": 0.0},
        {"drive_vpk": math.inf},
    ):
        with pytest.raises(ValueError):
            ThermalConfig(**kw)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------
# The plateau probe: the thesis's drive
# --------------------------------------------------------------------------------------


#: the thermal defaults' drive (3w, the catalog's amplitude, 0.1 gap / half a comb's travel)
_DRIVE = DieDrive("aged", 0.25, 0.002, 0.1, None, 1.0)


def _hf2_writes(st: Station) -> list[tuple[str, Any]]:
    """Every node written on the simulated HF2, in order: (path, value)."""
    out: list[tuple[str, Any]] = []
    for name, args in st.bench.hf2_connection().calls:
        if name == "syncSet":
            out.append((str(args[0]), args[1]))
        elif name == "set":
            pairs = args[0] if isinstance(args[0], list) else [args]
            out += [(str(p), v) for p, v in pairs]
    return out


def test_the_plateau_probe_is_pure_ac_at_half_frequency_with_3w_detection(
    tmp_path: Path,
) -> None:
    """Table 6.4's scheme (thesis 5.4): each die driven by the catalog's thermal
    ``drive_v_peak`` (10 V pk) pure AC, its oscillator at f0/2, no DC offset, the motion read
    on harmonic 3 — as the HF2 was told, and as the die felt it (the truth)."""
    st = _station()
    path = tmp_path / "probe.h5"
    out = run_thermal(
        st,
        ThermalConfig(devices=PAIR, temps_c=(22,), dwell_s=0.0, cool_down=False, points=POINTS),
        path,
    )
    writes = _hf2_writes(st)
    rf = read_run(path)
    for dev in PAIR:
        spec = device(dev)
        assert spec.thermal is not None and spec.thermal.drive_v_peak == 10.0
        w = st.wiring(dev)
        mine = [(p, v) for p, v in writes if f"/sigouts/{w.drive_output}/" in p]
        assert all(float(v) == 0.0 for p, v in mine if p.endswith("/offset"))  # no DC bias
        osc = [float(v) for p, v in writes if p.endswith(f"/oscs/{w.drive_output}/freq")]
        f0 = spec.mode("drive").f0_hz
        assert osc[0] == pytest.approx(f0 / 2)  # the drive at half the mode's frequency
        # ... and every later setting half a mechanical frequency of the sweeps (the aged
        # cantilever's coarse search spans f0 ± 5 linewidths), never near f0 itself
        assert max(osc) < 0.75 * f0
        demod = 3 * w.sense_input
        harm = [v for p, v in writes if p.endswith(f"/demods/{demod}/harmonic")]
        assert harm and set(harm) == {3}  # the 3rd harmonic of the drive oscillator
        d = rf.settings["drive"][dev]
        assert (d["scheme"], d["harmonic"], d["divisor"]) == ("3w", 3, 2)
        assert d["requested_vac_pk_v"] == d["vac_pk_v"] == 10.0 and d["drive_warning"] == ""
        assert d["predicted_motion_m"] < d["motion_limit_m"]
        # located at an amplitude safe at the die's highest catalog Q (the new die's), then
        # the thesis's 10 V pk once the fit has measured the (aged) Q
        q_new = spec.mode("drive").q_initial
        assert d["search_vac_pk_v"] == pure_ac_drive(spec, q_new, _DRIVE).vac_pk_v < 10.0
        e = out.devices[dev]
        assert e["drive_vac_pk_v"] == 10.0 and e["drive_scheme"] == "3w"
        assert 0.5 < e["drive_measured_motion_m"] / d["predicted_motion_m"] < 2.0
        truth = _truth(out, dev)
        assert truth["vac_at_die_pk_v"][0] == 10.0 and truth["vdc_at_die_v"][0] == 0.0
        # the sweep's axis is mechanical (the oscillator x 2), across the resonance
        fq = rf.data[f"sweep_{dev}"]["frequency"]
        assert fq.min() < out.devices[dev]["f0_hz"][0] < fq.max()
        row = rf.data["plateaus"]
        k = [str(x) for x in row["device"]].index(dev)
        assert row["vac_pk_v"][k] == 10.0 and row["vdc_v"][k] == 0.0
    assert "driven at" not in str(rf.results.get("warnings", ""))
    st.bench.close()


def test_an_unsafe_thesis_drive_is_lowered_to_the_safe_cap_with_its_warning(
    tmp_path: Path,
) -> None:
    """At the new die's Q (3000) the comb's 10 V pk would move crab-leg-2 past its travel
    (the model: 24.5 um of 15): the block lowers it to the largest amplitude that keeps
    half the travel, and the run says so."""
    spec = device("crab-leg-2")
    drive = _DRIVE
    ac = pure_ac_drive(spec, spec.mode("drive").q_initial, drive)
    travel = spec.electrode("bottom").travel_m
    assert travel is not None and ac.requested_pk_v == 10.0
    assert ac.limit_m == pytest.approx(0.5 * travel)
    assert ac.vac_pk_v < 10.0 and ac.motion_m <= ac.limit_m
    # motion ∝ A²: the cap is the largest amplitude on a 10 mV grid below the limit
    assert ac.vac_pk_v == pytest.approx(round(ac.vac_pk_v, 2))
    assert (ac.vac_pk_v + 0.01) ** 2 / ac.vac_pk_v**2 * ac.motion_m > ac.limit_m
    assert ac.warning is not None and f"driven at {ac.vac_pk_v:g} V pk" in ac.warning
    # the aged die (Q 315.6) at the same 10 V pk: 2.6 um, no cap (the thesis's drive)
    aged = pure_ac_drive(spec, spec.mode("drive").q_aged, drive)
    assert aged.vac_pk_v == 10.0 and aged.warning is None
    assert aged.motion_m == pytest.approx(2.58e-6, rel=0.01)
    # a plate die: the cantilever's 10 V pk at Q 14.7 is 0.054 gap (below 0.1), at Q 1850 not
    cant = device("cantilever-1")
    gap = cant.geometry["gap_m"]
    assert pure_ac_drive(cant, 14.7, drive).motion_m / gap == pytest.approx(0.054, abs=0.002)
    assert pure_ac_drive(cant, 1850.0, drive).vac_pk_v < 1.5
    # the run: the capped drive at the die, the warning in its results
    st = simulated_station(["crab-leg-2"], seed=0, q_state="initial", hotplate=True)
    path = tmp_path / "capped.h5"
    cfg = ThermalConfig(
        devices=("crab-leg-2",), q_state="initial", temps_c=(22,), dwell_s=0.0, cool_down=False
    )
    out = run_thermal(st, cfg, path)
    rf = read_run(path)
    assert out.devices["crab-leg-2"]["drive_vac_pk_v"] == ac.vac_pk_v
    assert _truth(out, "crab-leg-2")["vac_at_die_pk_v"][0] == pytest.approx(ac.vac_pk_v)
    assert not _truth(out, "crab-leg-2")["contact"][0]
    # the warning: the measured motion (its 3w current at the search amplitude) agrees
    # with the model's, and names the amplitude used
    said = str(rf.results["warnings"].value)
    assert "crab-leg-2: 10 V pk pure AC would move its drive mode" in said
    assert f"driven at {ac.vac_pk_v:g} V pk instead" in said
    measured = out.devices["crab-leg-2"]["drive_measured_motion_m"]
    assert measured == pytest.approx(ac.motion_m, rel=0.1) and measured <= ac.limit_m * 1.1
    st.bench.close()


def test_a_thermal_drive_above_the_die_limit_is_refused_not_lowered(tmp_path: Path) -> None:
    """The interlock judges the amplitude asked for (crab-leg-2: 12 V), before any write."""
    st = _station()
    n = len(st.bench.hf2_connection().calls)
    with pytest.raises(InterlockError, match="exceeds its limit 12 V"):
        run_thermal(st, ThermalConfig(devices=PAIR, drive_vpk=12.5), tmp_path / "no.h5")
    assert st.bench.hf2_connection().calls[n:] == []
    assert not (tmp_path / "no.h5").exists()
    st.bench.close()


# --------------------------------------------------------------------------------------
# Plate suspender
# --------------------------------------------------------------------------------------


def _heater_failure(
    st: Station, monkeypatch: pytest.MonkeyPatch, phase: str, lasts_s: float | None
) -> tuple[dict[str, float], Any]:
    """A progress hook cutting the heater (in the plate's thermal model: the regulator off)
    when plateau 2/2 starts ``phase``; the clock's sleeps switch it on ``lasts_s`` later."""
    thermal = st.bench.thermal
    clock = st.clock
    at: dict[str, float] = {}
    sleep = clock.sleep

    def sleep_then_repair(duration_s: float) -> None:
        sleep(duration_s)
        due = lasts_s is not None and "off" in at and clock.now() >= at["off"] + lasts_s
        if due and "on" not in at:
            thermal.heater_on()
            at["on"] = clock.now()

    monkeypatch.setattr(clock, "sleep", sleep_then_repair)

    def progress(frac: float, msg: str) -> None:
        at.setdefault("t0", clock.now())  # the run's time origin (its first report)
        if msg.startswith("plateau 2/2") and phase in msg and "off" not in at:
            thermal.heater_off()
            at["off"] = clock.now()

    return at, progress


@pytest.mark.parametrize(
    ("dev", "phase"), [("crab-leg-2", "dwelling"), ("cantilever-1", "sweeping")]
)
def test_plate_excursion_suspends_the_plateau_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, dev: str, phase: str
) -> None:
    """The heater fails for 150 s at the start of plateau 2's dwell (or sweeps): the plate
    drifts out of its ±1.5 °C band, the run waits until it has been back for 60 s, then goes
    on (the dwell not shortened; the sweeps the excursion spoilt redone)."""
    from labgyro.run import read_suspensions

    st = simulated_station([dev], seed=0, q_state="aged", hotplate=True)
    at, progress = _heater_failure(st, monkeypatch, phase, 150.0)
    cfg = ThermalConfig(devices=(dev,), temps_c=(22, 40), dwell_s=300.0, points=POINTS)
    out = run_thermal(st, cfg, tmp_path / "exc.h5", progress=progress)
    assert _wait_for(lambda: _stopped(st))
    st.bench.close()
    assert "on" in at
    rf = read_run(tmp_path / "exc.h5")
    assert rf.status == "completed"
    (s,) = read_suspensions(tmp_path / "exc.h5")
    assert s.name == "plate temperature" and s.outcome == "resumed"
    assert abs(s.value - 40.0) > cfg.plate_band_c  # the reading that started it
    assert (
        "hotplate: plate at" in s.message and "from the 40 °C plateau (band ±1.5 °C)" in s.message
    )
    # out of band from the failure (seen at a poll, or after the sweep it spoilt) until
    # the heater was back, then in band for plate_resume_after_s
    assert s.start_s > at["off"] - at["t0"]
    if phase == "dwelling":
        assert s.start_s < at["on"] - at["t0"]
    assert s.end_s >= at["on"] - at["t0"] + cfg.plate_resume_after_s
    assert s.duration_s > cfg.plate_resume_after_s
    assert rf.results["suspensions"].value == 1
    assert rf.results["suspended_s"].value == pytest.approx(s.duration_s)
    assert rf.results["sweeps_redone"].value == (1 if phase == "sweeping" else 0)
    (row,) = [r for r in out.plateaus if r["plateau"] == 1]
    assert row["dwell_s"] == cfg.dwell_s
    # the sweep kept is one taken with the plate back: the die near the plateau, f0 on truth
    truth = _row_truth(out.path, row)
    # (the die lags the plate: 39.50 °C after the 3w scheme's timing, within the ±1.5 band)
    assert abs(truth["temp_c"] - 40.0) < 0.75 and abs(row["plate_c"] - 40.0) <= 1.5
    assert _on_truth(out.path, row["device"], row["f0_hz"], truth["f0_hz"])
    assert row["time"] > s.end_s
    plate = rf.logs["plate_temp"]
    during = (plate["time"] >= s.start_s) & (plate["time"] <= s.end_s)
    assert during.sum() >= s.duration_s / cfg.poll_s - 1  # polled (and logged) meanwhile
    assert np.min(plate["value"][during]) < 40.0 - cfg.plate_band_c


def test_plate_that_never_comes_back_fails_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from labgyro.run import SuspendTimeout, read_suspensions

    dev = "crab-leg-2"
    st = simulated_station([dev], seed=0, q_state="aged", hotplate=True)
    _, progress = _heater_failure(st, monkeypatch, "dwelling", None)
    cfg = ThermalConfig(devices=(dev,), temps_c=(22, 40), dwell_s=300.0, points=POINTS,
                        plate_suspend_timeout_s=600.0)  # fmt: skip
    with pytest.raises(SuspendTimeout) as info:
        run_thermal(st, cfg, tmp_path / "cold.h5", progress=progress)
    assert "'plate temperature'" in str(info.value) and "timeout 600 s" in str(info.value)
    assert "from the 40 °C plateau (band ±1.5 °C)" in str(info.value)
    assert _wait_for(lambda: _stopped(st))
    st.bench.close()
    rf = read_run(tmp_path / "cold.h5")
    assert rf.status == "failed" and rf.abort_reason.startswith("SuspendTimeout: ")
    assert rf.safe_state["hotplate"] == "ok"
    (s,) = read_suspensions(tmp_path / "cold.h5")
    assert s.outcome == "timeout" and s.duration_s >= 600.0
    assert sorted(set(rf.data["plateaus"]["plateau"])) == [0]


def test_plate_band_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="reach_tol_c"):
        ThermalConfig(plate_band_c=0.2)
    with pytest.raises(ValueError, match="plate_suspend_timeout_s"):
        ThermalConfig(plate_resume_after_s=60.0, plate_suspend_timeout_s=30.0)
    assert ThermalConfig(plate_band_c=None).plate_band_c is None


# --------------------------------------------------------------------------------------
# Resume
# --------------------------------------------------------------------------------------


def test_resume_continues_after_the_last_completed_plateau(tmp_path: Path) -> None:
    path = tmp_path / "resume.h5"
    cfg = ThermalConfig(devices=PAIR, temps_c=(22, 40, 60), dwell_s=600.0, points=POINTS)

    class CrashError(RuntimeError):
        pass

    def crash(frac: float, msg: str) -> None:
        if msg.startswith("plateau 3/3") and "heating" in msg:
            raise CrashError("power cut")

    from tests.h5_content import assert_kept, content

    st = _station(seed=5)
    with pytest.raises(CrashError):
        run_thermal(st, cfg, path, progress=crash)
    st.bench.close()
    first = read_run(path)
    assert first.status == "failed"
    before = content(path)

    st2 = _station(seed=6)  # the bench comes back at room temperature
    with pytest.raises(StationConfigError, match="temps_c differ"):
        run_thermal(st2, ThermalConfig(devices=PAIR, temps_c=(22, 50, 60)), path, resume=True)
    out = run_thermal(st2, cfg, path, resume=True)
    st2.bench.close()
    assert out.resumed_from == 2
    rf = read_run(path)
    assert rf.status == "completed" and rf.settings["resumed_from_plateau"] == 2
    table = rf.data["plateaus"]
    assert list(table["plateau"]) == [0, 0, 1, 1, 2, 2]
    assert assert_kept(before, path) > 0 and rf.start_time == first.start_time
    np.testing.assert_array_equal(table["time"][:4], first.data["plateaus"]["time"])
    assert table["time"][4] > first.data["plateaus"]["time"][-1]
    for dev in PAIR:
        e = out.devices[dev]
        assert e["setpoint_c"] == [22.0, 40.0, 60.0]
        assert _on_truth(path, dev, e["f0_hz"], _truth(out, dev)["f0_hz"])
        assert math.isfinite(e["tcf_ppm_per_c"])
        assert set(np.unique(rf.data[f"sweep_{dev}"]["plateau"])) == {0, 1, 2}
    assert not Path(str(path) + ".orig").exists()
    with pytest.raises(StationConfigError, match="already complete"):
        run_thermal(_station(), cfg, path, resume=True)


# --------------------------------------------------------------------------------------
# Station file, station, simulated bench
# --------------------------------------------------------------------------------------

_BASE = {
    "name": "b",
    "instruments": {"hf2li": {"host": "localhost", "serial": "dev1"}},
    "wiring": [{"device": "cantilever-1", "drive_output": 0, "sense_input": 0}],
}


def _with_plate(**hp: Any) -> dict[str, Any]:
    d = copy.deepcopy(_BASE)
    d["instruments"]["hotplate"] = hp
    return d


def test_station_file_hotplate_section() -> None:
    cfg = parse_station_config(_with_plate(url="/dev/ttyUSB0"), "bench.yaml")
    hp = cfg.instruments.hotplate
    assert hp is not None
    assert (hp.baudrate, hp.bytesize, hp.parity, hp.stopbits) == (9600, 7, "E", 1)
    assert (hp.max_temp_c, hp.safe_temp_c) == (120.0, 30.0)
    bad = [
        ({"url": "a b"}, "instruments.hotplate.url: must be a port name"),
        ({"url": "x", "parity": "X"}, "instruments.hotplate.parity: must be"),
        ({"url": "x", "stopbits": 3}, "instruments.hotplate.stopbits: must be 1, 1.5 or 2"),
        ({"url": "x", "max_temp_c": -5}, "instruments.hotplate.max_temp_c: must be greater"),
        ({"url": "x", "safe_temp_c": 130}, "instruments.hotplate: safe_temp_c (130 °C) must"),
        ({"urll": "x"}, "instruments.hotplate.urll: unknown key (did you mean 'url'?)"),
        ({}, "instruments.hotplate.url: required key is missing"),
    ]
    for section, text in bad:
        with pytest.raises(StationConfigError) as info:
            parse_station_config(_with_plate(**section), "bench.yaml")
        assert f"bench.yaml: {text}" in str(info.value)


def test_station_plate_safe_state_and_snapshot() -> None:
    st = _station()
    assert st.plate is not None and st.plate.is_open
    st.plate.heat_to(40)
    st.clock.sleep(120.0)
    snap = st.snapshot()
    assert snap["hotplate"]["setpoint_c"] == 40.0 and snap["hotplate"]["max_temp_c"] == 120.0
    assert st.safe_state()["hotplate"] is None
    assert _wait_for(lambda: not st.bench.hotplate.heating)
    # a plate that no longer answers: the snapshot says so instead of failing the run
    st.bench.hotplate.inject_fault("no_reply")
    assert "no reply" in st.snapshot()["hotplate"]["error"]
    st.bench.close()


def test_dies_follow_the_plate_model_die_temperature() -> None:
    st = _station()
    bench = st.bench
    with pytest.raises(RuntimeError, match="hot plate"):
        bench.set_die_temperature(None, 50.0)
    assert bench.sync_temperature() == pytest.approx(22.0)
    st.plate.heat_to(80)
    st.set_drive("crab-leg-2", vdc_v=3.0, vac_pk_v=0.002)  # driven: followed piecewise
    for _ in range(6):
        st.clock.sleep(97.0)
        truth = st.bench.truth("crab-leg-2")
        die_c = bench.thermal.die_temp_c()
        # the last piece runs at its mid temperature: within half a FOLLOW_STEP_S of ramp
        before = bench.thermal.die_temp_c(st.clock.now() - FOLLOW_STEP_S)
        assert min(before, die_c) - 2e-3 <= truth["temp_c"] <= max(before, die_c) + 2e-3
        spec = device("crab-leg-2")
        assert spec.thermal is not None
        ratio = bench.dies["crab-leg-2"].params.drive.f0_hz / (
            bench.dies["crab-leg-2"].params_ref.drive.f0_hz
        )
        assert ratio == pytest.approx(spec.thermal.f_ratio(truth["temp_c"]), abs=1e-12)
    assert bench.thermal.die_temp_c() > 40.0
    bench.close()


def test_the_cool_down_is_counted_in_the_progress(tmp_path: Path) -> None:
    """The bar does not reach 100 % before the plate has cooled: the plateaus fill it up to
    1 - COOL_DOWN_SHARE, the cool-down the rest, 100 % only at its end."""
    from procedures._thermal import COOL_DOWN_SHARE

    seen: list[tuple[float, str]] = []
    st = simulated_station(["cantilever-1"], seed=5, hotplate=True, q_state="aged")
    cfg = ThermalConfig(devices=("cantilever-1",), temps_c=(22, 60), dwell_s=0.0, points=31)
    run_thermal(st, cfg, tmp_path / "cool.h5", progress=lambda f, m: seen.append((f, m)))
    st.bench.close()
    fracs = [f for f, _ in seen]
    assert fracs == sorted(fracs)  # never goes back
    start = next(i for i, (_, m) in enumerate(seen) if m.startswith("heater off; cooling"))
    assert max(fracs[:start]) == pytest.approx(1.0 - COOL_DOWN_SHARE)  # the last plateau
    assert all(f < 1.0 for f in fracs[:-1])
    assert len(seen) - start >= 3  # the cool-down reports as it goes
    assert fracs[-1] == 1.0 and seen[-1][1].startswith("cooled to")
    cooled = read_run(tmp_path / "cool.h5").results
    assert cooled["cooled"].value is True and cooled["cool_down_s"].value > 60
