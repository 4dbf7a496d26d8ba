"""Fault matrix: every HF2-side fault injected into every procedure, mid-run, on the
simulated bench; and every procedure refusing a drive above the die's limit.

Each case runs the procedure with short settings on ``cantilever-1``; a progress hook
injects the fault (``SimHF2Connection.inject_fault``) when the run reaches its middle phase
(after the data of a first phase are in the file), a few connection calls later. Then:

* the procedure raised a clear error whose text names the fault, which is also the file's
  ``abort_reason``, status ``failed`` — or, where a PLL runs and loses its signal, it
  completed with the loss of lock recorded (``locked`` false, ``unlocked_s`` > 0);
* the file opens (:func:`labgyro.run.read_run`) and holds the data taken before the fault;
* the HF2 ended safe (outputs off with zero offset and amplitude, PLLs and PIDs off: read
  from ``bench.hf2.nodes.values``) and the file says so — except for a dropped link, where
  the file says the HF2 (and the Tabor behind it) could *not* be made safe, and the outputs
  are indeed still on until the link is back and the station is made safe again.

Outcomes (checked by :func:`test_fault_matrix`):

===========  ============  ============  ============  ============  ===============
procedure    drop          timeout ×3    pll_unlock    overload      pull_in
===========  ============  ============  ============  ============  ===============
sweep        F-: link      F: timeout    n/a           F: overload   F: no resonance
three_omega  F-: link      F: timeout    n/a           F: overload   F: no resonance
softening    F-: link      F: timeout    n/a           F: overload   F: no resonance
ringdown     F-: link      F: timeout    n/a           F: overload   F: no decay
track        F-: link      F: timeout    F: suspended  F: overload   F: suspended
zero_rate    F-: link      F: timeout    F: suspended  F: overload   F: suspended
===========  ============  ============  ============  ============  ===============

* ``F: x`` — the procedure raised, status ``failed``, the error (and ``abort_reason``) names
  ``hf2li`` and x: *link* "connection to the data server lost", *timeout*
  "ZIAPITimeoutException" (a read gave up after 3 attempts, or a write failed, not retried),
  *overload* "input overload (status/flags/adcclip/0 = 1)", *no resonance* "no resonance
  found", *no decay* "no decay in the record"; HF2 safe, the file's ``all_safe`` true.
* ``F-`` — as F, but the HF2 could not be made safe and the file says so: ``all_safe``
  false, ``safe_state/hf2li`` "... not done (... connection to the data server lost)",
  ``safe_state/tabor`` "its HF2 output could not be confirmed at zero" (the outputs are
  indeed still on; once the link is back, ``Station.safe_state`` makes them safe).
* ``F: suspended`` — track and zero-rate suspend their recording while the PLL is unlocked
  (the polls are written, flagged), try to relock, and fail with ``SuspendTimeout`` naming
  the condition ("PLL 0 lock") when the lock never comes back; HF2 safe (issue 16: a lost
  lock fails or suspends the run, it no longer completes with a warning).
* ``timeout ×3``: three consecutive calls time out (the driver's read attempts).
* ``n/a``: no PLL runs in that procedure.

A pull-in is seen through its symptom only (no resonance, no decay, loss of lock): nothing on
the HF2 tells a stuck plate from a vanished signal, so the message cannot name it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from labgyro import InterlockError
from labgyro.run import RunFile, read_run
from labgyro.station import Station
from procedures import (
    RateTableConfig,
    RingdownConfig,
    SofteningConfig,
    SweepConfig,
    ThermalConfig,
    ThreeOmegaConfig,
    TrackConfig,
    ZeroRateConfig,
    run_rate_table,
    run_ringdown,
    run_softening,
    run_sweep,
    run_thermal,
    run_three_omega,
    run_track,
    run_zero_rate,
)
from sim_backend import simulated_station

DEV = "cantilever-1"
Progress = Callable[[float, str], None]
Runner = Callable[[Station, Path, Progress], Any]


@dataclass(frozen=True)
class Proc:
    """A procedure with short settings, where to inject, what must be in the file by then."""

    run: Runner
    inject_at: float  # first progress fraction at or past which the fault is injected
    data_before: str  # NXdata group filled before that point
    pll: bool = False  # a PLL runs while the fault hits
    #: server calls from the injection to the PLL fault: a few polls into the recording (a
    #: tracking poll is two calls, the held subscription's poll and one get of the flags)
    unlock_after_calls: int = 20


PROCEDURES: dict[str, Proc] = {
    "sweep": Proc(
        lambda st, p, cb: run_sweep(st, SweepConfig(DEV, points=41, avg_tc=3.0), p, progress=cb),
        0.3,
        "coarse_sweep",
    ),
    "three_omega": Proc(
        lambda st, p, cb: run_three_omega(
            st, ThreeOmegaConfig(DEV, modes=("drive",), points=41, avg_tc=5.0), p, progress=cb
        ),
        0.3,
        "drive_search",
    ),
    "softening": Proc(
        lambda st, p, cb: run_softening(
            st, SofteningConfig(DEV, steps=3, points=41, avg_tc=3.0), p, progress=cb
        ),
        0.3,  # the second bias step
        "sweeps",
    ),
    "ringdown": Proc(
        lambda st, p, cb: run_ringdown(
            st, RingdownConfig(DEV, repeats=2, points=41), p, progress=cb
        ),
        0.8,  # the second ring-down
        "ringdown",
    ),
    "track": Proc(
        lambda st, p, cb: run_track(
            # 0.1 s polls (the default is 0.5 s): the fault lands in the recording's third
            st,
            TrackConfig(DEV, duration_s=1.0, poll_s=0.1, suspend_timeout_s=3.0),
            p,
            progress=cb,
        ),
        0.5,  # locked, tracking starts
        "sweep",
        pll=True,
        unlock_after_calls=20,  # the guard's set-up (15 calls), then the third poll
    ),
    "zero_rate": Proc(
        lambda st, p, cb: run_zero_rate(
            st,
            ZeroRateConfig(DEV, duration_s=2.0, poll_s=0.25, scheme="1w", suspend_timeout_s=3.0),
            p,
            progress=cb,
        ),
        0.01,  # the first poll of the recording
        "zero_rate",
        pll=True,
        unlock_after_calls=5,  # the fourth of its eight 0.25 s polls
    ),
}
FAULTS = ("drop", "timeout", "pll_unlock", "input_overload", "pull_in")
#: What the error text says, per fault.
NAMES = {
    "drop": "connection to the data server lost",
    "timeout": "ZIAPITimeoutException",
    "input_overload": "input overload",
    "pull_in": ("no resonance found", "no decay in the record"),
}
CASES = [(p, f) for p, proc in PROCEDURES.items() for f in FAULTS if f != "pll_unlock" or proc.pll]


@dataclass
class Outcome:
    station: Station
    file: RunFile
    error: BaseException | None
    injected_at: str


def run_with_fault(procedure: str, fault: str, tmp_path: Path) -> Outcome:
    proc = PROCEDURES[procedure]
    st = simulated_station([DEV], seed=1)
    conn = st.bench.hf2_connection()
    injected: list[str] = []

    def hook(frac: float, msg: str) -> None:
        if not injected and frac >= proc.inject_at:
            injected.append(msg)
            # a few calls on: inside the phase, not at its boundary; the PLL faults later
            # still, so that some tracking is recorded before the lock goes
            conn.inject_fault(
                fault,
                after_calls=proc.unlock_after_calls if fault == "pll_unlock" else 5,
                count=3 if fault == "timeout" else 1,  # 3 = the driver's read attempts
            )

    path = tmp_path / f"{procedure}-{fault}.h5"
    error: BaseException | None = None
    try:
        proc.run(st, path, hook)
    except Exception as exc:
        error = exc
    assert injected, f"{procedure}: the fault was never injected"
    assert conn.faults.log, f"{procedure}: the fault never hit"
    return Outcome(st, read_run(path), error, injected[0])


def hf2_is_safe(st: Station) -> bool:
    v = st.bench.hf2.nodes.values
    outputs = all(
        int(v[f"sigouts/{o}/on"]) == 0
        and float(v[f"sigouts/{o}/offset"]) == 0.0
        and float(v[f"sigouts/{o}/amplitudes/{6 + o}"]) == 0.0
        for o in (0, 1)
    )
    loops = all(int(v[f"plls/{p}/enable"]) == 0 for p in (0, 1))
    return outputs and loops and all(int(v[f"pids/{q}/enable"]) == 0 for q in range(4))


def rows(rf: RunFile, group: str) -> int:
    return len(next(iter(rf.data[group].values())))


@pytest.mark.parametrize(("procedure", "fault"), CASES, ids=[f"{p}-{f}" for p, f in CASES])
def test_fault_matrix(procedure: str, fault: str, tmp_path: Path) -> None:
    out = run_with_fault(procedure, fault, tmp_path)
    rf, st = out.file, out.station
    assert not rf.interrupted
    assert rows(rf, PROCEDURES[procedure].data_before) > 0  # the data taken before the fault
    lock_lost = fault == "pull_in" or fault == "pll_unlock"
    suspended = lock_lost and procedure in ("zero_rate", "track")
    lock_lost = lock_lost and PROCEDURES[procedure].pll and not suspended
    if suspended:
        assert out.error is not None and rf.status == "failed"
        assert "SuspendTimeout" in rf.abort_reason and "PLL 0 lock" in rf.abort_reason
        locked = rf.data["track" if procedure == "track" else "zero_rate"]["locked"]
        assert locked[-1] == 0  # lost: it is in the data
        if fault == "pll_unlock":  # (a stuck die may already be lost at the first poll)
            assert locked[0] == 1  # locked, then lost
    elif lock_lost:
        assert out.error is None, f"{out.error!r}"
        assert rf.status == "completed"
        assert rf.results["locked"].value is False
        assert float(rf.results["unlocked_s"].value) > 0
        locked = rf.data["zero_rate"]["locked"]
        assert locked[0] == 1 and locked[-1] == 0  # locked, then lost: it is in the data
    else:
        assert out.error is not None
        assert rf.status == "failed"
        assert rf.abort_reason == f"{type(out.error).__name__}: {out.error}"
    if not suspended and not lock_lost:
        names = NAMES[fault]
        assert any(n in rf.abort_reason for n in ((names,) if isinstance(names, str) else names))
        if fault != "pull_in":
            assert "hf2li" in rf.abort_reason  # the instrument is named
    if fault == "pull_in":
        assert st.bench.dies[DEV].contact
    if fault == "drop":
        assert rf.all_safe is False
        assert "not done" in rf.safe_state["hf2li"]
        assert "connection to the data server lost" in rf.safe_state["hf2li"]
        assert rf.safe_state["tabor"] == "its HF2 output could not be confirmed at zero"
        assert not hf2_is_safe(st)  # the record is right: the outputs are still on
        st.bench.hf2_connection().reconnect()
        assert all(v is None for v in st.safe_state().values())  # once the link is back
    else:
        assert rf.all_safe is True
        assert set(rf.safe_state.values()) == {"ok"}
    assert hf2_is_safe(st)


# ------------------------------------------------------------------ interlock refusals
def _limit(st: Station, electrode: str = "bottom") -> float:
    return st.die_voltage_limit_v(DEV, electrode)


REFUSALS: dict[str, tuple[dict[str, Any], Callable[[Station, Path], Any]]] = {
    "sweep": ({}, lambda st, p: run_sweep(st, SweepConfig(DEV, vdc_v=1.01 * _limit(st)), p)),
    "sweep-sense": (
        {},
        lambda st, p: run_sweep(
            st, SweepConfig(DEV, mode="sense", vdc_v=1.01 * _limit(st, "side")), p
        ),
    ),
    "three_omega": (
        {},
        lambda st, p: run_three_omega(st, ThreeOmegaConfig(DEV, drive_vpp=2.02 * _limit(st)), p),
    ),
    "softening": ({}, lambda st, p: run_softening(st, SofteningConfig(DEV, max_fraction=0.9), p)),
    "ringdown": (
        {},
        lambda st, p: run_ringdown(st, RingdownConfig(DEV, vdc_v=-1.01 * _limit(st)), p),
    ),
    "track": (
        {},
        lambda st, p: run_track(
            st, TrackConfig(DEV, vdc_v=0.9 * _limit(st), drive_vpp=0.4 * _limit(st)), p
        ),
    ),
    "track-dual-sense": (
        {},
        lambda st, p: run_track(
            st, TrackConfig(DEV, dual=True, sense_vdc_v=1.01 * _limit(st, "side")), p
        ),
    ),
    "zero_rate": (
        {},
        lambda st, p: run_zero_rate(st, ZeroRateConfig(DEV, vdc_v=1.01 * _limit(st)), p),
    ),
    "rate_table": (
        {"table": True},
        lambda st, p: run_rate_table(st, RateTableConfig(DEV, vdc_v=1.01 * _limit(st)), p),
    ),
    "thermal": (  # the pure-AC amplitude asked for is judged, not lowered to a safe one
        {"hotplate": True},
        lambda st, p: run_thermal(
            st, ThermalConfig(devices=(DEV,), drive_vpk=1.01 * _limit(st)), p
        ),
    ),
    "thermal-1w": (  # its config refuses a bias above 80 % of pull-in; the AC pushes it over
        {"hotplate": True},
        lambda st, p: run_thermal(
            st,
            ThermalConfig(
                devices=(DEV,),
                scheme="1w",
                vdc_fraction=0.79,
                motion_gap_fraction=0.05,
                max_vac_pk_v=5.0,
            ),
            p,
        ),
    ),
}


@pytest.mark.parametrize("name", list(REFUSALS))
def test_a_drive_above_the_limit_is_refused_before_anything_is_sent(
    name: str, tmp_path: Path
) -> None:
    opts, run = REFUSALS[name]
    st = simulated_station([DEV], seed=0, **opts)
    bench = st.bench
    try:
        conn = bench.hf2_connection()
        n_hf2 = len(conn.calls)
        n_table = len(bench.table.log) if bench.table is not None else 0
        n_plate = len(bench.hotplate.received) if bench.hotplate is not None else 0
        with pytest.raises(InterlockError, match="limit"):
            run(st, tmp_path / "refused.h5")
        assert conn.calls[n_hf2:] == []  # not a read, not a write
        if bench.table is not None:
            assert bench.table.log[n_table:] == []
        if bench.hotplate is not None:
            assert bench.hotplate.received[n_plate:] == []
        assert not (tmp_path / "refused.h5").exists()
        assert list(tmp_path.iterdir()) == []
    finally:
        bench.close()
