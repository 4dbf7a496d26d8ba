"""Rate table with the circular (quadrature-FM) drive on matched modes (issue 5).

Matched cantilever-1 (the sidewall mode moved onto the drive mode under the run's pure-AC
drive), the HF2 with the MF option: the procedure balances the two electrodes by
measurement, drives one orbit, and its PLL follows f0 ± k·Ω/360 — 4.17 Hz at 1500 °/s with
the catalog's angular gain 1. The refusals come before anything moves.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro.catalog import device
from labgyro.core import InterlockError, StationConfigError
from labgyro.run import read_run, results_json
from labgyro.station import Station
from procedures import CircularDriveError, RateTableConfig, run_rate_table
from sim_backend import simulated_station

DEV = "cantilever-1"
MF = ("PLL", "PID", "MF")
A_B = 0.8


def matched(seed: int) -> Station:
    st = simulated_station([DEV], seed=seed, table=True, hf2_options=MF)
    st.bench.set_circular_mismatch(DEV, 0.0, bottom_vpk=A_B)
    return st


@pytest.fixture
def station() -> Iterator[Station]:
    st = matched(3)
    yield st
    st.bench.close()


@pytest.mark.parametrize(("orbit", "sign"), [("ccw", 1.0), ("cw", -1.0)])
def test_circular_orbit_tracks_k_omega_over_360(
    station: Station, tmp_path: Path, orbit: str, sign: float
) -> None:
    rates = (0.0, 1500.0, -1500.0, 0.0)
    cfg = RateTableConfig(DEV, rates_dps=rates, dwell_s=2.0, drive="circular", orbit=orbit)
    out = run_rate_table(station, cfg, tmp_path / "c.h5")
    r = results_json(out.results)
    k = device(DEV).gyro["angular_gain"]
    # the headline: k·Ω/360 = 4.1667 Hz at 1500 °/s, angular gain 1, both within 1 %
    assert r["shift_at_max_rate_hz"] == pytest.approx(sign * k * 1500 / 360, rel=0.01)
    assert r["angular_gain"] == pytest.approx(k, rel=0.01)
    assert r["angular_gain_err"] < 0.005
    assert r["scale_factor_hz_per_dps"] == pytest.approx(sign * k / 360, rel=0.01)
    # the orbit as set up: balanced by measurement to well under 1e-3, modes found matched
    assert r["circular_balance_rel_err"] < 1e-3
    truth_ratio = station.bench.circular_side_vpk(DEV, A_B) / A_B
    assert r["circular_side_vpk"] / r["circular_bottom_vpk"] == pytest.approx(truth_ratio, rel=2e-3)
    assert abs(r["circular_located_mismatch_hz"]) < 0.05
    assert r["circular_phase_deg"] == 45.0 * sign
    assert r["drive"] == "circular" and r["agc"] is False and r["locked"] is True
    # both rests agree (no drift, no hysteresis of the orbit)
    rest = out.f_drive_hz[out.rates_dps == 0.0]
    assert abs(rest[0] - rest[1]) < 0.01
    # the file: the locating sweeps of both modes and of the orbit, tracked mode frequency
    rf = read_run(tmp_path / "c.h5")
    assert rf.status == "completed"
    with h5py.File(tmp_path / "c.h5", "r") as f:
        for name in ("sweep", "sweep_sense", "sweep_circular"):
            assert f[f"entry/{name}/frequency"].shape[0] > 50
        fr = f["entry/rate_table/frequency"][...]
    f0 = r["f0_sweep_hz"]
    assert np.all(np.abs(fr - f0) < 6.0)  # the mode's frequency, not the 3ω detector's


def test_circular_needs_mf_and_refuses_before_touching(tmp_path: Path) -> None:
    st = simulated_station([DEV], seed=0, table=True)  # no MF option
    try:
        nodes = dict(st.bench.hf2.nodes.values)
        log = list(st.bench.table.log)
        with pytest.raises(StationConfigError, match="MF option"):
            run_rate_table(st, RateTableConfig(DEV, drive="circular"), tmp_path / "c.h5")
        with pytest.raises(InterlockError):
            run_rate_table(
                st, RateTableConfig(DEV, drive="circular", circular_vpk=40.0), tmp_path / "c.h5"
            )
        assert dict(st.bench.hf2.nodes.values) == nodes
        assert st.bench.table.log == log
        assert not (tmp_path / "c.h5").exists()
    finally:
        st.bench.close()
    with pytest.raises(ValueError, match="dual does not apply"):
        RateTableConfig(DEV, drive="circular", dual=True)
    with pytest.raises(ValueError, match="orbit"):
        RateTableConfig(DEV, drive="circular", orbit="left")


def test_circular_on_unmatched_modes_fails_clearly_and_safely(tmp_path: Path) -> None:
    """The catalog's 9 Hz mismatch (0.4 linewidth): the orbit would not be circular."""
    st = simulated_station([DEV], seed=0, table=True, hf2_options=MF)
    try:
        cfg = RateTableConfig(DEV, rates_dps=(0.0, 500.0, 1000.0), drive="circular")
        with pytest.raises(CircularDriveError, match=r"modes are .* apart"):
            run_rate_table(st, cfg, tmp_path / "c.h5")
        rf = read_run(tmp_path / "c.h5")
        assert rf.status == "failed"
        v = st.bench.hf2.nodes.values
        assert all(int(v[f"sigouts/{o}/on"]) == 0 for o in (0, 1))  # safe state
        assert abs(st.bench.table.rate_dps(np.array([st.clock.now()]))[0]) < 1e-9
    finally:
        st.bench.close()


def _watch_declines(hf2: Any) -> list[str]:
    """Record why the compiled loop declined, each time it does."""
    declined: list[str] = []
    advance = hf2.fastloop.advance

    def watch(*a: Any, **k: Any) -> bool:
        ok = bool(advance(*a, **k))
        if not ok:
            declined.append(hf2.fastloop.last_decline)
        return ok

    hf2.fastloop.advance = watch
    return declined


def test_fast_and_open_loop_paths_agree_on_the_orbit(tmp_path: Path) -> None:
    """The 3ω current of an orbit has a line with two displacement factors (C2·X²·V*, ~1 %
    of the signal); the compiled loop linearises it about the plan's steady state, the
    open-loop path evaluates it exactly. Same bench, same protocol, same seed: the same lock
    points at every rate. The set-up (balance sweeps, locating, the lock at rest: ~540 lab s
    that the open-loop path needs ~150 CPU s for) runs compiled in both runs; the second
    steps every rate dwell on the open-loop path (switched when the first step starts), which
    is where the two-factor line acts on the tracked orbit."""
    shifts = {}
    for fast in (True, False):
        st = matched(5)
        hf2 = st.bench.hf2
        declined = _watch_declines(hf2)

        def switch(_fraction: float, message: str, hf2: Any = hf2, fast: bool = fast) -> None:
            if not fast and message.startswith("step 1/"):
                hf2.fast_loops = False

        try:
            cfg = RateTableConfig(
                DEV, rates_dps=(0.0, 1500.0, -1500.0), dwell_s=0.5, drive="circular"
            )
            out = run_rate_table(st, cfg, tmp_path / f"f{int(fast)}.h5", progress=switch)
        finally:
            st.bench.close()
        if fast:
            assert declined == []  # the compiled loop ran the whole protocol
        else:
            assert hf2.fast_loops is False  # the dwells ran on the open-loop path
        d = out.f_drive_hz - out.f_drive_hz[0]
        shifts[fast] = (d, out.f_drive_err_hz)
    (d1, e1), (d0, e0) = shifts[True], shifts[False]
    err = np.hypot(np.hypot(e1, e1[0]), np.hypot(e0, e0[0]))
    assert np.all(np.abs(d1 - d0) < 4 * err + 1e-3), (d1 - d0, err)
    assert d1[1] == pytest.approx(1500 / 360, rel=0.01)
    assert d0[1] == pytest.approx(1500 / 360, rel=0.01)


def test_the_orbit_is_locked_at_the_modes_centre_not_at_its_own_fits_f0(tmp_path: Path) -> None:
    """The orbit's own 3ω locating fit sits ~0.43 Hz below the modes (the readout's bias),
    where the line bends ~390 ppm FS against ~110 at the centre; the lock point is the
    modes' centre as a bench measures it: each mode's fit alone corrected by
    +(X/g)(f0/Q)/4 with X/g from its own 3ω current, the PLL holding the orbit's phase
    recorded there. Checked against the simulator's modes (with the springs of the orbit's
    motion) at rest, seed 0, every noise source on: lock point and tracked rest within a
    few mHz of the centre."""
    st: Any = matched(0)  # a simulated station: its bench's truth is read below
    seen: dict[str, Any] = {}

    def at_rest(_fraction: float, message: str) -> None:
        if message.startswith("step 1/") and "truth" not in seen:
            seen["truth"] = st.bench.truth(DEV)

    try:
        cfg = RateTableConfig(DEV, rates_dps=(0.0, 1500.0, -1500.0), dwell_s=0.5, drive="circular")
        out = run_rate_table(st, cfg, tmp_path / "c.h5", progress=at_rest)
    finally:
        st.bench.close()
    t = seen["truth"]
    centre = 0.5 * (t.f_drive_bent_hz + t.f_sense_bent_hz)
    r = results_json(out.results)
    # the orbit's fit is biased low by far more than its error: locking at it was the bend
    assert centre - r["circular_orbit_fit_f0_hz"] > 0.3
    # each mode moves ~4 % of its gap (0.8 V pk): the correction's input, measured
    assert 0.03 < r["circular_gap_fraction_bottom"] < 0.06
    assert r["circular_gap_fraction_side"] == pytest.approx(
        r["circular_gap_fraction_bottom"], rel=0.05
    )
    # the lock point at the centre within 3 mHz (0.0001 linewidth), the tracked rest too
    assert abs(r["circular_lock_hz"] - centre) < 0.003
    assert abs(out.f_drive_hz[0] - centre) < 0.003 + 3.0 * out.f_drive_err_hz[0]
    # the setpoint is a measured phase: its error is recorded, < 1 mHz (5.3 deg/Hz of slope)
    assert 0.0 < r["circular_setpoint_err_deg"] < 0.005
