"""The LabOne modules of the simulated HF2 data server, driven with the ``zhinst.core`` call
shapes (module ``set``/``get``/``execute``/``finished``/``read``) and through zhinst-toolkit."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np
import pytest
import zhinst.utils
from zhinst.toolkit import Session

from labgyro.analysis import design_pll
from sim_backend import SimBench
from sim_backend.zi._demod import tc_for_enbw_s

if TYPE_CHECKING:
    from conftest import Rig

F0_HZ = 40189.0  # cantilever-1 drive mode (catalog)


def wait(rig: Rig, module: object, step_s: float = 0.05, limit_s: float = 60.0) -> None:
    t0 = rig.bench.clock.now()
    while not module.finished():  # type: ignore[attr-defined]
        rig.bench.clock.sleep(step_s)
        assert rig.bench.clock.now() - t0 < limit_s, "module did not finish"


# ------------------------------------------------------------------ device settings
def test_device_settings_save_and_load_round_trip(rig: Rig, tmp_path: Path) -> None:
    rig.set("oscs/0/freq", 31234.5)
    rig.set("demods/1/timeconstant", 0.02)
    zhinst.utils.save_settings(rig.conn, "dev1234", str(tmp_path / "s.xml"))
    assert (tmp_path / "s.xml").is_file()
    rig.set("oscs/0/freq", 1000.0)
    rig.set("demods/1/timeconstant", 0.5)
    zhinst.utils.load_settings(rig.conn, "dev1234", str(tmp_path / "s.xml"))
    assert rig.get("oscs/0/freq") == pytest.approx(31234.5)
    assert rig.get("demods/1/timeconstant") == pytest.approx(0.02)
    ds = rig.conn.deviceSettings()
    ds.set("device", "dev1234")
    ds.set("path", str(tmp_path))
    ds.set("filename", "missing")
    ds.set("command", "load")
    ds.set("throwonerror", 1)
    with pytest.raises(RuntimeError, match="missing"):
        ds.execute()
    assert ds.get("path")["path"][0] == str(tmp_path)


# ------------------------------------------------------------------ data acquisition
def test_daq_continuous_segments_on_a_linear_grid(rig: Rig) -> None:
    rig.demod(0, tc_s=0.001, order=4, rate_hz=2000.0)
    daq = rig.conn.dataAcquisitionModule()
    daq.set("device", "dev1234")
    daq.set("type", 0)
    daq.set("grid/mode", 2)
    daq.set("count", 3)
    daq.set("duration", 0.1)
    daq.set("grid/cols", 50)
    path = "/dev1234/demods/0/sample.r"
    daq.subscribe(path)
    daq.execute()
    wait(rig, daq)
    assert daq.progress()[0] == 1.0
    segs = daq.read(True)[path]
    assert len(segs) == 3
    for k, seg in enumerate(segs):
        assert seg["value"].shape == (1, 50) and seg["timestamp"].shape == (1, 50)
        dt = np.diff(seg["timestamp"][0].astype(float)) / 210e6
        assert dt == pytest.approx(np.full(49, 0.1 / 50), rel=1e-6)
        if k:
            gap = float(seg["timestamp"][0, 0]) - float(segs[k - 1]["timestamp"][0, 0])
            assert gap / 210e6 == pytest.approx(0.1, rel=1e-6)  # back to back
        assert np.all(seg["value"] >= 0)
    assert daq.read(True) == {}  # read returns what finished since the last read


def test_daq_grid_rows_fill_one_grid_per_rows_segments(rig: Rig) -> None:
    """``grid/rows`` R > 1: R segments make one grid, delivered as (R, cols) with
    ``header/flags`` bit 0 (finished) and ``gridrows`` R; ``count`` counts grids; direction 1
    reverses every row; the rows are back to back (continuous trigger)."""
    rig.demod(0, tc_s=0.001, order=4, rate_hz=2000.0)
    for direction in (0, 1):
        daq = rig.conn.dataAcquisitionModule()
        for key, value in (("device", "dev1234"), ("type", 0), ("grid/mode", 2),
                           ("grid/cols", 20), ("grid/rows", 3), ("grid/direction", direction),
                           ("count", 2), ("duration", 0.05)):  # fmt: skip
            daq.set(key, value)
        path = "/dev1234/demods/0/sample.x"
        daq.subscribe(path)
        daq.execute()
        wait(rig, daq)
        got = daq.read(True)[path]
        assert len(got) == 2 and daq.progress()[0] == 1.0
        for g in got:
            assert g["value"].shape == (3, 20) and g["timestamp"].shape == (3, 20)
            assert int(g["header"]["flags"][0]) & 1 and int(g["header"]["gridrows"][0]) == 3
            starts = g["timestamp"][:, 0].astype(float) / 210e6
            assert np.diff(starts) == pytest.approx([0.05, 0.05], rel=1e-6)
    # direction on known rows (0..4, 5..9, 10..14): 1 reverses each row, 2 every second one
    daq = rig.conn.dataAcquisitionModule()
    parts = [(np.arange(5, dtype=np.uint64), np.arange(5.0) + 5 * r, 0.1) for r in range(3)]
    rows = [list(range(5 * r, 5 * r + 5)) for r in range(3)]
    reversed_rows = [r[::-1] for r in rows]
    expected = {1: reversed_rows, 2: [rows[0], reversed_rows[1], rows[2]]}
    for direction, expect in expected.items():
        daq.set("grid/direction", direction)
        daq._deliver("/dev1234/demods/0/sample.x", list(parts), 3, 1, 0.0)
        assert daq._done["/dev1234/demods/0/sample.x"][-1]["value"].tolist() == expect
    daq._deliver("/dev1234/demods/0/sample.x", list(parts) * 2, 3, 2, 0.0)  # 2 repetitions
    assert daq._done["/dev1234/demods/0/sample.x"][-1]["value"][0].tolist() == [0, 1, 2, 3, 4]


def test_daq_edge_trigger_finds_amplitude_steps(rig: Rig) -> None:
    rig.demod(0, tc_s=0.002, order=4, rate_hz=5000.0)
    rig.set("oscs/0/freq", 300e3)  # far off resonance: the feedthrough follows the drive
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=1.0)
    rig.bench.clock.sleep(0.1)
    low = abs(rig.mean_z(0, 0.05))
    daq = rig.conn.dataAcquisitionModule()
    daq.set("device", "dev1234")
    daq.set("type", 1)
    daq.set("triggernode", "/dev1234/demods/0/sample.r")
    daq.set("edge", 1)
    daq.set("level", 1.5 * low)
    daq.set("hysteresis", 0.1 * low)
    daq.set("count", 2)
    daq.set("holdoff/time", 0.05)
    daq.set("delay", -0.01)
    daq.set("duration", 0.05)
    daq.set("grid/mode", 4)
    daq.subscribe("/dev1234/demods/0/sample.r")
    daq.execute()
    steps = []
    for _ in range(3):
        rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=1.0)
        rig.bench.clock.sleep(0.1)
        steps.append(rig.bench.clock.now())
        rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=2.0)
        rig.bench.clock.sleep(0.1)
        daq.progress()
    wait(rig, daq)
    segs = daq.read(True)["/dev1234/demods/0/sample.r"]
    assert len(segs) == 2
    for seg, t_step in zip(segs, steps, strict=False):
        t = seg["timestamp"][0].astype(float) / 210e6
        v = seg["value"][0]
        assert t[0] - t_step == pytest.approx(-0.01, abs=0.01)  # delay before the trigger
        assert v[0] < 1.5 * low < v[-1]  # the rising edge is inside the segment


def test_daq_fft_of_x_plus_iy_and_its_filter_response(rig: Rig) -> None:
    rig.demod(0, tc_s=0.001, order=4, rate_hz=2000.0)
    daq = rig.conn.dataAcquisitionModule()
    daq.set("device", "dev1234")
    daq.set("type", 0)
    daq.set("duration", 0.512)
    daq.set("count", 1)
    sig, filt = (
        "/dev1234/demods/0/sample.xiy.fft.abs",
        "/dev1234/demods/0/sample.xiy.fft.abs.filter",
    )
    daq.subscribe(sig)
    daq.subscribe(filt)
    daq.execute()
    wait(rig, daq)
    data = daq.read(True)
    spec, resp = data[sig][0], data[filt][0]
    n = spec["value"].shape[1]
    assert n == resp["value"].shape[1] and n >= 1000
    assert spec["header"]["gridcoldelta"][0] == pytest.approx(2000.0 / n)
    assert resp["value"][0].max() == pytest.approx(1.0, abs=1e-3)  # the filter at 0 Hz
    assert np.all(spec["value"] >= 0)


def test_daq_refuses_unsimulated_trigger_types(rig: Rig) -> None:
    daq = rig.conn.dataAcquisitionModule()
    daq.set("device", "dev1234")
    daq.set("type", 6)
    with pytest.raises(RuntimeError, match="type 6 is not simulated"):
        daq.execute()


def test_daq_save_writes_hdf5_and_returns_to_zero(rig: Rig, tmp_path: Path) -> None:
    rig.demod(0, tc_s=0.001, order=4, rate_hz=1000.0)
    daq = rig.conn.dataAcquisitionModule()
    for k, v in (("device", "dev1234"), ("type", 0), ("count", 1), ("duration", 0.05)):
        daq.set(k, v)
    daq.set("save/directory", str(tmp_path))
    daq.set("save/filename", "run")
    daq.set("save/fileformat", "hdf5")
    daq.subscribe("/dev1234/demods/0/sample.x")
    daq.execute()
    wait(rig, daq)
    daq.set("save/save", 1)
    assert daq.getInt("save/save") == 0
    files = list(tmp_path.glob("run_000/run.h5"))
    assert files
    with h5py.File(files[0]) as h5:
        assert len(h5.keys()) == 1


# ------------------------------------------------------------------ sweeper
def test_sweeper_auto_bandwidth_follows_frequency_and_spacing(rig: Rig, tmp_path: Path) -> None:
    rig.demod(0, tc_s=0.01, order=4, rate_hz=2000.0)
    rig.set("oscs/0/freq", 1e3)
    sw = rig.conn.sweep()
    for k, v in (
        ("device", "dev1234"),
        ("gridnode", "oscs/0/freq"),
        ("start", 1e3),
        ("stop", 1e5),
        ("samplecount", 5),
        ("xmapping", 1),
        ("bandwidthcontrol", 2),
        ("save/directory", str(tmp_path)),
        ("save/fileformat", "csv"),
    ):
        sw.set(k, v)
    sw.subscribe("/dev1234/demods/0/sample")
    sw.execute()
    wait(rig, sw)
    rec = sw.read()["/dev1234/demods/0/sample"][0][0]
    grid, tc = rec["grid"], rec["tc"]
    gaps = np.diff(grid)
    neigh = np.minimum(np.r_[gaps, np.inf], np.r_[np.inf, gaps])
    assert np.all(tc >= np.array([tc_for_enbw_s(4, g) for g in neigh]) * (1 - 1e-9))
    assert np.all(rec["bandwidth"] <= neigh * (1 + 1e-9))
    omega_tc = np.sqrt(10 ** (40 / 40) - 1) / (4 * math.pi * grid)
    assert np.all(tc >= omega_tc * (1 - 1e-9))  # 40 dB of 2ω suppression
    assert tc[0] > tc[-1]  # narrower at the low end
    sw.set("save/save", 1)
    assert sw.getInt("save/save") == 0
    assert list(tmp_path.glob("sweep_000/sweep.csv"))


# ------------------------------------------------------------------ PID advisor
@pytest.fixture(scope="module")
def advice() -> tuple[SimBench, dict[str, list[object]]]:
    bench = SimBench(seed=2)
    conn = bench.hf2_connection()
    conn.connectDevice("dev1234", "USB")
    p = bench.dies["cantilever-1"].params.drive
    adv = conn.pidAdvisor()
    for k, v in (
        ("device", "dev1234"),
        ("index", 0),
        ("pid/type", "pll"),
        ("pid/mode", 3),
        ("pid/targetbw", 10.0),
        ("dut/source", 3),
        ("dut/fcenter", p.f0_hz),
        ("dut/q", p.q),
    ):
        adv.set(k, v)
    adv.execute()
    adv.set("calculate", 1)
    assert adv.getInt("calculate") == 0 and adv.progress()[0] == 1.0
    return bench, adv.get("*", True)


def test_pid_advisor_agrees_with_design_pll(advice: tuple[SimBench, dict]) -> None:
    bench, res = advice
    p = bench.dies["cantilever-1"].params.drive
    design = design_pll(p.f0_hz, p.q, bandwidth_hz=10.0)
    assert res["/pid/p"][0] == pytest.approx(design.p_hz_per_deg, rel=0.10)
    assert res["/pid/i"][0] == pytest.approx(design.i_hz2_per_deg, rel=0.10)
    assert res["/demod/timeconstant"][0] == pytest.approx(design.tc_s, rel=0.10)
    assert res["/pm"][0] == pytest.approx(60.0, abs=6.0)
    assert res["/pmfreq"][0] == pytest.approx(10.0, rel=0.02)
    assert res["/stable"][0] == 1
    assert res["/bw"][0] == pytest.approx(design.closed_loop_bandwidth_hz(), rel=0.10)
    bode, step = res["/bode"][0], res["/step"][0]
    assert abs(complex(bode["x"][0], bode["y"][0])) == pytest.approx(1.0, abs=0.01)
    assert step["x"][-1] == pytest.approx(1.0, abs=0.02)


def test_pid_advisor_todevice_gives_a_lock(advice: tuple[SimBench, dict]) -> None:
    bench, res = advice
    conn = bench.hf2_connection()
    dev = "/dev1234"
    g = bench.tabor.gain_v_per_v
    conn.set(
        [
            (f"{dev}/sigouts/0/range", 1.0),
            (f"{dev}/sigouts/0/offset", 10.0 / g),
            (f"{dev}/sigouts/0/amplitudes/6", 0.01 / g),
            (f"{dev}/sigouts/0/enables/6", 1),
            (f"{dev}/sigouts/0/on", 1),
            (f"{dev}/demods/0/enable", 1),
            (f"{dev}/demods/0/timeconstant", float(res["/demod/timeconstant"][0])),
        ]
    )
    truth = bench.truth("cantilever-1")  # the resonance softened by the 10 V bias
    f0, q = truth.f_drive_damped_hz, truth.q
    phases = []
    for f in (f0 - 1.0, f0 + 1.0, f0):  # the detected phase's slope and value at f0
        conn.set(f"{dev}/oscs/0/freq", f)
        bench.clock.sleep(0.3)
        z = conn.getSample(f"{dev}/demods/0/sample")
        phases.append(math.degrees(math.atan2(z["y"][0], z["x"][0])))
    slope_deg_per_hz = (phases[1] - phases[0]) / 2.0
    setpoint = phases[2]
    tau = q / (math.pi * f0)
    adv = conn.pidAdvisor()  # a second advice on the measured plant gain, then todevice
    for k, v in res.items():
        if k in ("/device", "/pid/type", "/pid/mode", "/pid/targetbw", "/dut/source"):
            adv.set(k, v[0])
    adv.set("dut/fcenter", f0)
    adv.set("dut/q", q)
    adv.set("dut/gain", -slope_deg_per_hz / (360.0 * tau))
    adv.set("calculate", 1)
    adv.set("todevice", 1)
    res = adv.get("*", True)
    assert conn.getDouble(f"{dev}/plls/0/p") == pytest.approx(res["/pid/p"][0])
    conn.set(
        [
            (f"{dev}/plls/0/freqcenter", f0 + 3.0),  # start 3 Hz off
            (f"{dev}/plls/0/freqrange", 50.0),
            (f"{dev}/plls/0/setpoint", setpoint),
            (f"{dev}/plls/0/adcselect", 0),
            (f"{dev}/plls/0/enable", 1),
        ]
    )
    bench.clock.sleep(1.0)
    assert conn.getInt(f"{dev}/plls/0/locked") == 1
    assert conn.getDouble(f"{dev}/oscs/0/freq") == pytest.approx(f0, abs=0.5)


def test_toolkit_module_wrappers_reach_the_simulated_modules() -> None:
    bench = SimBench(seed=0)
    session = Session("localhost", connection=bench.hf2_connection())
    session.connect_device("dev1234")
    daq = session.modules.daq
    daq.device("dev1234")
    daq.type(0)
    assert daq.type() == 0
    adv = session.modules.pid_advisor
    adv.pid.targetbw(5.0)
    assert adv.pid.targetbw() == pytest.approx(5.0)
    ds = session.modules.device_settings
    ds.command("save")
    assert ds.command() == "save"


def test_daq_edge_hysteresis_is_the_vendors() -> None:
    """A positive edge fires where the signal crosses ``level`` and re-arms only once it has
    been below ``level - hysteresis`` (the vendor's definition), not a band centred on the
    level: 0.8 after a trigger at 0.9 / 0.3 does not re-arm, 0.2 does."""
    import numpy as np

    from sim_backend.zi._daq import _edges

    v = np.array([0.0, 1.0, 0.8, 1.0, 0.2, 1.0])
    level, hyst = 0.9, 0.3
    assert _edges(v > level, v < level - hyst) == [1, 5]
    assert _edges(-v > -0.5, -v < -0.5 - hyst) == [4]  # a negative edge at 0.5, mirrored


def test_data_streaming_reads_flat_signals_on_one_grid(rig: Rig, tmp_path: Path) -> None:
    """The streaming module as the toolkit's example uses it: a list subscribed, no device
    set, a finite duration (partial reads while it streams, finished at the duration), the
    read flat — ``/<dev>/timestamp`` and one 1-D array per signal on that grid; an endless
    run with ``save/saveonly`` writes its file on ``finish``; ``disconnect`` ends the
    session."""
    rig.demod(0, tc_s=0.001, order=4, rate_hz=2000.0)
    mod = rig.conn.dataStreamingModule()
    paths = ["/dev1234/demods/0/sample.x", "/dev1234/demods/0/sample.r"]
    mod.subscribe(paths)
    assert mod._subs == paths
    mod.set("duration", 1.0)
    mod.execute()
    rig.bench.clock.sleep(0.45)
    part = mod.read(True)
    assert not mod.finished() and 0.3 < mod.progress()[0] < 0.6
    wait(rig, mod)
    rest = mod.read(True)
    ts = np.concatenate([part["/dev1234/timestamp"], rest["/dev1234/timestamp"]])
    assert ts.size == pytest.approx(2000, abs=2)  # 1 s at 2 kSa/s, nothing lost between
    assert np.all(np.diff(ts.astype(float)) / 210e6 == pytest.approx(1 / 2000.0, rel=1e-6))
    for p in paths:
        assert rest[p].shape == rest["/dev1234/timestamp"].shape
    x, r = rest[paths[0]], rest[paths[1]]
    assert np.all(r >= np.abs(x) - 1e-12)  # R = |X + iY| >= |X|, sample by sample
    mod2 = rig.conn.dataStreamingModule()
    mod2.subscribe(paths[0])
    mod2.set("save/directory", str(tmp_path))
    mod2.set("save/filename", "endless")
    mod2.set("save/saveonly", 1)
    mod2.execute()  # duration 0: endless
    rig.bench.clock.sleep(0.5)
    assert not mod2.finished() and mod2.progress()[0] == 0.0
    mod2.finish()
    assert any(tmp_path.rglob("endless*"))
    rig.conn.disconnect()
    with pytest.raises(RuntimeError, match="disconnected"):
        rig.conn.getDouble("/dev1234/oscs/0/freq")
