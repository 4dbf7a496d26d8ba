"""The simulated HF2's per-settings caches and the sweeper's grid (issue 19, ``gridsweep``).

Each cached piece is compared with the code it replaced, after writes that would leave a
stale cache wrong: the drives (``SimHF2LI.die_drives`` against ``_read_drives``, also after
a direct write to the node store that bypasses ``set``), the statics and line gains under a
new temperature, the input's peak after a frequency-only step, the plan's frequency-free
part against the per-tone plan it came from, and the sweeper's averaged samples against the
per-sample timestamp mask.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from sim_backend import SimBench
from sim_backend._gyro import ElectrodeDrive, dominant_amplitudes
from sim_backend._gyrodie import THERMAL_TONE_LINEWIDTHS, _Stacked, _stacked
from sim_backend._stepping import plan_tones
from sim_backend.zi._demod import SampleBuffer
from sim_backend.zi._hf2 import SimHF2LI

if TYPE_CHECKING:
    from conftest import Rig


def _fresh_drives(bench: SimBench) -> dict[str, ElectrodeDrive]:
    drives, _ = bench.hf2._read_drives(bench.hf2.attachments[0])
    return drives


def _driven_bottom(amplitude_v: float) -> tuple[SimBench, SimHF2LI, Any, int, int]:
    """cantilever-1's bench with its bottom electrode driven (0.1 V offset, ``amplitude_v``
    on its mixer channel): (bench, HF2, attachment, output, mixer channel)."""
    bench = SimBench(("cantilever-1",), seed=0)
    hf2 = bench.hf2
    att = hf2.attachments[0]
    o = att.electrodes["bottom"]
    m = hf2.mixer_channel(o)
    for path, value in ((f"sigouts/{o}/on", 1), (f"sigouts/{o}/enables/{m}", 1)):
        hf2.set(path, value)
    hf2.set(f"sigouts/{o}/offset", 0.1)
    hf2.set(f"sigouts/{o}/amplitudes/{m}", amplitude_v)
    return bench, hf2, att, o, m


def test_the_drives_follow_every_write_whoever_writes_it() -> None:
    """After each write (through ``set`` or straight into the node store, as the loops do),
    the cached drives are the uncached computation's; a stale cache fails at the first."""
    bench = SimBench(("cantilever-1",), seed=0, hf2_options=("PLL", "PID", "MF"))
    hf2 = bench.hf2
    att = hf2.attachments[0]
    o = att.electrodes["bottom"]
    m = hf2.mixer_channel(o)
    writes: list[tuple[str, float, bool]] = [
        (f"sigouts/{o}/on", 1, True),
        (f"sigouts/{o}/enables/{m}", 1, True),
        (f"sigouts/{o}/amplitudes/{m}", 0.01, True),
        (f"sigouts/{o}/offset", 0.02, False),  # a direct write: no set(), no version bump
        ("oscs/0/freq", 40e3, True),
        ("oscs/0/freq", 40.1e3, False),  # only the frequency: the fast branch
        (f"sigouts/{o}/range", 10.0, True),
        (f"demods/{m}/phaseshift", 30.0, False),  # MF: the channel's phase
        (f"demods/{m}/oscselect", 1, True),  # MF: the channel's oscillator
        ("oscs/1/freq", 20e3, False),
        (f"sigouts/{o}/amplitudes/{m}", 0.0, False),
        (f"sigouts/{o}/on", 0, True),
    ]
    before, changed = hf2.die_drives(att), 0
    for path, value, via_set in writes:
        if via_set:
            hf2.set(path, value)
        else:
            hf2.nodes.values[path] = value
        now = hf2.die_drives(att)
        assert now == _fresh_drives(bench), path
        changed += now != before
        before = now
    assert changed >= 9  # (the first enables change nothing while the amplitude is 0)
    # a caller's copy does not reach the cache
    mine = hf2.die_drives(att)
    mine.clear()
    assert hf2.die_drives(att) == _fresh_drives(bench)


def test_the_statics_and_gains_follow_the_temperature_and_contact() -> None:
    """The statics and line gains are cached per settings, die model and contact: a new
    temperature (a new model) and a contact re-evaluate them."""
    bench, hf2, att, _o, _m = _driven_bottom(0.01)
    die = att.die
    for step in ("cold", "hot", "contact"):
        if step == "hot":
            die.set_temperature(110.0)
        elif step == "contact":
            die.stick("test")
        ent = hf2._derived_state(att)
        drives = _fresh_drives(bench)
        u, _ = die.model.static_state(drives, contact=die.contact)
        assert ent.u == u, step
        gains = die.model.line_gains(drives, u, len(hf2.oscs))
        assert gains is not None and ent.gains is not None
        for a, b in zip(ent.gains, gains, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ent.f_osc, die.model.osc_freqs(drives, len(hf2.oscs)))


def test_the_input_peak_follows_a_frequency_only_step() -> None:
    """The peak's cache is keyed by the oscillators' frequencies: with the motion held, a
    0.5 % step changes the peak (the lines' currents go as their frequency) exactly as a
    fresh HF2 computes it."""
    _bench, hf2, att, _o, _m = _driven_bottom(0.02)
    hf2.nodes.values["oscs/0/freq"] = 40e3
    att.die.x[:] = 0.0
    att.die.x[0, 0] = 1e-9  # a motion, held
    p1 = hf2.input_peak_v(0)
    hf2.nodes.values["oscs/0/freq"] = 40.2e3
    p2 = hf2.input_peak_v(0)
    hf2._derived.clear()
    hf2._forget_peaks()
    assert p2 == hf2.input_peak_v(0)
    assert p2 != p1
    assert p2 / p1 == pytest.approx(40.2 / 40.0, rel=2e-3)  # the feedthrough goes as ω


def _reference_plan(die, drives, u, a_now):  # type: ignore[no-untyped-def]
    """The per-tone plan of main at d35479c (its loop, its keys), for the cross-check."""
    model = die.model
    dk = model.amplitude_springs(drives, u, a_now)
    res = die._consts()[2]
    dk_q = tuple(round(d / r) for d, r in zip(dk, res, strict=True))
    dk_used = (dk_q[0] * res[0], dk_q[1] * res[1])
    K, C, G = model.matrices(drives, u, die.rate_dps, amplitude_springs=dk_used)
    p = model.params
    w_axes = (p.drive.omega0_rad_s, p.sense.omega0_rad_s)
    lws = (w_axes[0] / p.drive.q, w_axes[1] / p.sense.q)
    driven = [
        (ti, tone, 2 * math.pi * tone.harmonic * d.freq_hz)
        for ti, tone in enumerate(die.tones)
        if (d := drives.get(tone.electrode)) is not None and d.freq_hz > 0
    ]
    nearest: dict[int, tuple[float, int]] = {}
    for ti, _, w in driven:
        for ai in range(2):
            off = abs(w - w_axes[ai])
            if off <= THERMAL_TONE_LINEWIDTHS * lws[ai] and off < nearest.get(ai, (1e300, -1))[0]:
                nearest[ai] = (off, ti)
    w_all = np.array([w for _, _, w in driven])
    force = np.array([model.tone_force(tone, drives, u) for _, tone, _ in driven])
    lam, vec, vinv, xss = plan_tones(K, C + G, model.m, w_all, force)
    plan = []
    for k, (ti, _, w) in enumerate(driven):
        thermal = tuple(ai for ai in range(2) if nearest.get(ai, (0.0, -1))[1] == ti)
        plan.append((ti, w, lam[k], vec[k], vinv[k], xss[k], thermal))
    return plan, np.diag(C).copy()


@pytest.mark.parametrize("device", ["cantilever-1", "crab-leg-2"])
def test_the_plan_is_the_per_tone_plan(device: str) -> None:
    """``GyroDie._plan`` (its frequency-free part and matrices cached apart) against the
    per-tone plan it replaced: a sweep's frequencies across both resonances and the
    thermal windows' edges, two electrodes, both harmonics, a strong motion (a new
    spring per piece), a rate; every value bit for bit."""
    bench = SimBench((device,), seed=0)
    die = bench.dies[device]
    p = die.model.params
    f_d, f_s = p.drive.f0_hz, p.sense.f0_hz
    edge = THERMAL_TONE_LINEWIDTHS * f_d / p.drive.q
    freqs = [f_d, f_d * 1.0005, f_s, f_d / 2, f_d + edge * 0.999, f_d + edge * 1.001, 1e3]
    cases = []
    for f in freqs:
        cases.append({"bottom": ElectrodeDrive(vdc_v=3.0, vac_pk_v=0.5, freq_hz=f, osc=0)})
        cases.append(
            {
                "bottom": ElectrodeDrive(vdc_v=2.0, vac_pk_v=1.0, freq_hz=f, osc=0),
                "side": ElectrodeDrive(vdc_v=0.0, vac_pk_v=2.0, freq_hz=f, osc=0, phase_rad=0.7),
            }
        )
    for rate in (0.0, 900.0):
        die.rate_dps = rate
        for drives in cases:
            u, _ = die.model.static_state(drives)
            for a_now in ((0.0, 0.0), (0.2 * p.electrode("bottom").gap_m, 0.0)):
                plan, c_diag = die._plan(drives, u, a_now)
                ref, ref_c = _reference_plan(die, drives, u, a_now)
                np.testing.assert_array_equal(c_diag, ref_c)
                assert len(plan) == len(ref)
                for got, want in zip(plan, ref, strict=True):
                    assert got[0] == want[0] and got[1] == want[1] and got[6] == want[6]
                    for a, b in zip(got[2:6], want[2:6], strict=True):
                        np.testing.assert_array_equal(a, b)
                st, st_ref = _stacked(plan), _Stacked(list(plan))
                for name in ("tone_idx", "w_tone", "lam", "vec", "vinv", "xss", "thermal"):
                    np.testing.assert_array_equal(getattr(st, name), getattr(st_ref, name))
                assert st.n_thermal == st_ref.n_thermal
                np.testing.assert_array_equal(st.forced, st_ref.forced)
    # the plan a block uses is the one for its present motion
    drives = cases[0]
    u, _ = die.model.static_state(drives)
    a_now = dominant_amplitudes(die.x, die.model.phasor_frames(drives))
    assert die._plan(drives, u) is die._plan(drives, u, a_now)


def test_the_sweepers_averaged_samples_are_the_timestamp_mask(rig: Rig) -> None:
    """Every point's record against the same demodulator's samples polled beside the sweep:
    the samples whose tick is at or after the averaging's start, by the float comparison
    the sweeper made before it searched the sorted timestamps."""
    rig.demod(0, tc_s=0.002, order=4, rate_hz=1800.0)
    rig.drive(0, vdc_die_v=2.0, vac_die_pk_v=0.05)
    f0 = rig.params().drive.f0_hz
    sample = rig.path("demods/0/sample")
    rig.conn.subscribe(sample)
    rig.conn.poll(0.01, 10, 0, True)  # from here on
    sw = rig.conn.sweep()
    for k, v in (
        ("device", rig.bench.hf2_serial),
        ("gridnode", "oscs/0/freq"),
        ("start", f0 * 0.999),
        ("stop", f0 * 1.001),
        ("samplecount", 12),
        ("settling/inaccuracy", 1e-3),
        ("averaging/sample", 15),
    ):
        sw.set(k, v)
    sw.subscribe(sample)
    sw.execute()
    t_exec = rig.bench.clock.now()
    chunks = []
    while not sw.finished():
        chunks.append(rig.conn.poll(0.05, 10, 0, True).get(sample))
    chunks.append(rig.conn.poll(0.0, 10, 0, True).get(sample))
    polled = {
        k: np.concatenate([c[k] for c in chunks if c is not None]) for k in ("timestamp", "x")
    }
    rec = sw.read()[sample][0][0]
    t_start = t_exec
    for i in range(12):
        t_end = float(rec["timestamp"][i]) / 210e6
        ts = polled["timestamp"]
        keep = (ts.astype(float) >= (t_start + float(rec["settling"][i])) * 210e6 - 0.5) & (
            ts.astype(float) <= t_end * 210e6 + 0.5
        )
        assert int(keep.sum()) == int(rec["count"][i]) >= 15
        assert float(polled["x"][keep].mean()) == pytest.approx(float(rec["x"][i]), rel=1e-12)
        t_start = t_end
    # the record's columns (one row per point, transposed at the loop's end) in their places
    assert rec["timestamp"].dtype == np.uint64 and rec["count"].dtype == np.int64
    assert {k: rec[k].shape for k in ("grid", "frequency", "r", "phase", "bandwidth")} == {
        k: (12,) for k in ("grid", "frequency", "r", "phase", "bandwidth")
    }
    np.testing.assert_allclose(rec["frequency"], rec["grid"], rtol=1e-12)  # oscs/0/freq, h 1
    np.testing.assert_allclose(rec["phase"], np.arctan2(rec["y"], rec["x"]), rtol=1e-14)
    assert np.all(rec["r"] >= np.hypot(rec["x"], rec["y"]) * (1 - 1e-12))  # the mean of |z|


def test_a_sweep_points_fault_does_not_fail_another_clients_write(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A fault the sweeper's points meet while another call moves the HF2 on (its advance
    hook) is the sweeper's to report, at its own next call; the other call — here a run's
    safe state switching the output off — goes through. (A SIGTERM mid-sweep once left
    ``sigouts/0/on`` unconfirmed: "sweeper: no samples" raised inside that write.)"""
    rig.demod(0, tc_s=0.002, order=4, rate_hz=1800.0)
    rig.drive(0, vdc_die_v=2.0, vac_die_pk_v=0.05)
    f0 = rig.params().drive.f0_hz
    sample = rig.path("demods/0/sample")
    sw = rig.conn.sweep()
    for k, v in (
        ("device", rig.bench.hf2_serial),
        ("gridnode", "oscs/0/freq"),
        ("start", f0 * 0.999),
        ("stop", f0 * 1.001),
        ("samplecount", 12),
    ):
        sw.set(k, v)
    sw.subscribe(sample)
    sw.execute()
    # the points from here on get no samples (the sweeper's sample buffer gives none)
    (buffer,) = rig.bench.hf2.demods[0].listeners.values()
    monkeypatch.setattr(buffer, "take", lambda: None)
    rig.bench.clock.sleep(5.0)
    rig.set("sigouts/0/on", 0)  # advances the HF2 through the points: must not raise
    assert rig.get("sigouts/0/on") == 0.0
    with pytest.raises(RuntimeError, match="no samples"):
        while not sw.finished():
            rig.bench.clock.sleep(0.5)


def test_each_hf2_gets_its_own_power_up_node_store() -> None:
    """The node document is parsed once per process (a station's set-up): every store is
    a copy — equal to one made from freshly parsed specs, and a write to one HF2 (or to a
    store's specs dict) is not seen by the next."""
    from sim_backend.zi._nodes import NodeStore, _hf2_specs, hf2_node_specs, hf2_node_store

    fresh = NodeStore(_hf2_specs.__wrapped__())  # the document parsed anew
    a, b = hf2_node_store(), hf2_node_store()
    assert a.values == fresh.values and a.specs == fresh.specs
    assert list(a.values) == list(fresh.values)  # the same order (listings)
    assert len(a.values) > 400 and a.values["demods/0/rate"] == 0.0
    a.values["demods/0/rate"] = 1.0e3
    del a.specs["demods/0/rate"]
    assert b.values["demods/0/rate"] == 0.0 and "demods/0/rate" in b.specs
    assert "demods/0/rate" in hf2_node_specs() and hf2_node_store().values["demods/0/rate"] == 0.0


def _open_setup_written_out(hf2: SimHF2LI) -> tuple[list[int], float, float, bool]:
    """``SimHF2LI._advance_open``'s set-up as it was before :meth:`_open_setup` kept it."""
    v = hf2.nodes.values
    active = [d for d in range(6) if int(v[f"demods/{d}/enable"]) == 1 or hf2.demods[d].listeners]
    if not active:
        return active, math.inf, 0.0, False
    tcs = [float(v[f"demods/{d}/timeconstant"]) for d in active]
    rates = [float(v[f"demods/{d}/rate"]) for d in active]
    dt = min(min((1.0 / r for r in rates if r > 0), default=math.inf), min(tcs) / 4.0)
    wants = any(
        hf2.demods[d].listeners and int(v[f"demods/{d}/enable"]) == 1 for d in active
    ) or any(name.startswith("sweeper") for d in active for name in hf2.demods[d].listeners)
    return active, dt, 40.0 * max(tcs), wants


def test_the_open_advance_setup_follows_its_nodes_and_listeners() -> None:
    """The kept set-up of an open-loop advance (active demodulators, step, settling, whether
    samples are wanted) is the written-out one after every change it depends on: enables,
    time constants and rates written straight into the node store, listeners added, renamed
    and removed (issue 19, ``pointcuts``)."""
    bench = SimBench(("cantilever-1",), seed=0)
    hf2 = bench.hf2
    v = hf2.nodes.values
    eng0, eng3 = hf2.demods[0], hf2.demods[3]
    steps: list[tuple[str, Callable[[], object]]] = [
        ("nothing active", lambda: None),
        ("enable 0", lambda: v.__setitem__("demods/0/enable", 1)),
        ("tc 0", lambda: v.__setitem__("demods/0/timeconstant", 3e-3)),
        ("rate 0", lambda: v.__setitem__("demods/0/rate", 225.0)),
        ("rate 0 off", lambda: v.__setitem__("demods/0/rate", 0.0)),
        ("listener on 3", lambda: eng3.listeners.__setitem__("sub", SampleBuffer())),
        ("enable 3", lambda: v.__setitem__("demods/3/enable", 1.0)),
        ("tc 3", lambda: v.__setitem__("demods/3/timeconstant", 1e-4)),
        ("disable 0", lambda: v.__setitem__("demods/0/enable", 0)),
        ("sweeper on 0", lambda: eng0.listeners.__setitem__("sweeper7", SampleBuffer())),
        ("listener off 3", lambda: eng3.listeners.pop("sub")),
        (
            "sweeper renamed",
            lambda: eng0.listeners.__setitem__("x", eng0.listeners.pop("sweeper7")),
        ),
        ("disable 3", lambda: v.__setitem__("demods/3/enable", 0)),
        ("back to the start", lambda: eng0.listeners.clear()),
    ]
    seen = set()
    for name, change in steps:
        change()
        got = hf2._open_setup()
        assert got == _open_setup_written_out(hf2), name
        seen.add((tuple(got[0]), got[1], got[2], got[3]))
    assert len(seen) >= 9  # the changes did change the set-up (some come back)


def test_an_advance_holds_its_settings_only_while_no_loop_runs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The settings entry and HF2TA gains are held (read once) inside an open-loop advance
    only: a PLL's advance, whose loop writes the oscillator between its steps, reads them
    anew at every step, and nothing is held once an advance returns or fails."""
    bench = SimBench(("cantilever-1",), seed=0)
    hf2 = bench.hf2
    hf2.fast_loops = False  # the stepwise loop: _advance_open per loop step
    o = hf2.attachments[0].electrodes["bottom"]
    for path, value in (
        (f"sigouts/{o}/on", 1),
        (f"sigouts/{o}/enables/{hf2.mixer_channel(o)}", 1),
        (f"sigouts/{o}/amplitudes/{hf2.mixer_channel(o)}", 0.01),
        ("demods/0/enable", 1),
    ):
        hf2.set(path, value)
    held: list[bool] = []
    grid = hf2._grid

    def spy(*args: Any) -> None:
        held.append(hf2._held is not None)
        grid(*args)

    monkeypatch.setattr(hf2, "_grid", spy)
    bench.clock.sleep(0.01)
    hf2.advance()
    assert held and all(held)
    assert hf2._held is None and hf2._held_gain is None
    held.clear()
    hf2.set("plls/0/freqcenter", 40e3)
    hf2.set("plls/0/enable", 1)
    bench.clock.sleep(0.01)
    hf2.advance()
    assert held and not any(held)

    def fail(*args: Any) -> None:
        raise RuntimeError("grid failed")

    hf2.set("plls/0/enable", 0)
    monkeypatch.setattr(hf2, "_grid", fail)
    bench.clock.sleep(0.01)
    with pytest.raises(RuntimeError, match="grid failed"):
        hf2.advance()
    assert hf2._held is None and hf2._held_gain is None


def test_a_drive_at_a_new_frequency_is_the_constructed_one() -> None:
    """The settings entry's frequency-only step copies a drive with a new frequency: equal
    (and hashing equal) to the dataclass constructed with those fields, the original kept."""
    from sim_backend.zi._hf2 import _with_freq

    d = ElectrodeDrive(vdc_v=1.5, vac_pk_v=0.02, freq_hz=40e3, osc=1, phase_rad=0.3)
    got = _with_freq(d, 40.1e3)
    want = ElectrodeDrive(vdc_v=1.5, vac_pk_v=0.02, freq_hz=40.1e3, osc=1, phase_rad=0.3)
    assert type(got) is ElectrodeDrive and got == want and hash(got) == hash(want)
    assert got.mean_square_v2 == want.mean_square_v2
    assert d.freq_hz == 40e3 and got != d
    with pytest.raises(AttributeError):  # still frozen
        got.freq_hz = 1.0  # type: ignore[misc]


def test_the_noise_density_keeps_its_port_capacitance_per_model() -> None:
    """The input noise density with the port capacitances kept per attachment and model is
    the written-out sum over the wired electrodes, bit for bit, also after a new
    temperature (a new model) and on an input no die is wired to."""
    from sim_backend._gyro_params import BOLTZMANN_J_PER_K

    bench = SimBench(("cantilever-1",), seed=0)
    hf2 = bench.hf2

    def written_out(inp: int, freq_hz: float) -> float:
        g = hf2.transimpedance_v_per_a(inp)
        c_port = sum(
            a.die.params.electrode(e).port_capacitance_f
            for a in hf2.attachments
            if a.input == inp
            for e in a.electrodes
        )
        i2 = 0.0
        if g > 0:
            r_fb = float(hf2.nodes.values[f"zctrls/0/tamp/{inp}/currentgain"])
            i2 = 4 * BOLTZMANN_J_PER_K * hf2.noise.temp_k / r_fb
            i2 += (hf2.noise.ta_voltage_noise_v_per_rthz * 2 * math.pi * freq_hz * c_port) ** 2
        return g * g * i2 + hf2.noise.hf2_input_noise_v_per_rthz**2

    die = hf2.attachments[0].die
    seen = set()
    for temp_c in (None, 80.0):
        if temp_c is not None:
            die.set_temperature(temp_c)
        for inp in (0, 1):
            for f in (0.0, 40e3, 1e6):
                got = hf2._noise_psd_v2_per_hz(inp, f)
                assert got == written_out(inp, f), (temp_c, inp, f)
                seen.add(got)
    assert len(seen) >= 3  # (the frequency moves the wired input's; nothing else does)


def test_the_input_peak_cache_returns_what_the_key_level_dict_returned() -> None:
    """The input peaks' cache (a key's first pair pending until the key comes back) returns,
    call for call, what the (key, level) -> peak dict of at most 512 pairs returned: keys
    seen once, keys back at the same level (a reuse) and at another, and past 512 pairs."""
    _bench, hf2, att, _o, _m = _driven_bottom(0.02)
    ent = hf2._derived_state(att)
    rng = np.random.default_rng(5)
    base = np.zeros_like(att.die.x)
    base[0, 0], base[-1, 1] = 2e-9, 1e-9j
    old: dict[tuple[object, bytes], float] = {}
    reused = fresh = 0
    for _ in range(2000):
        key = ("settings", int(rng.integers(0, 700)))
        x = base * (1.0 + 0.03 * rng.random())  # sometimes the same level, sometimes not
        level = np.round(np.log2(np.abs(x) + 1e-30) * 100.0).astype(np.int64).tobytes()
        want = old.get((key, level))
        if want is None:
            want = SimHF2LI._port_peak(ent, x)
            if len(old) > 512:
                old.clear()
            old[(key, level)] = want
            fresh += 1
        else:
            reused += 1
        assert hf2._cached_peak(ent, key, x) == want
    assert reused > 100 and fresh > 600  # both branches, and the 512-pair restart, taken
