"""HF2LI and HF2TA drivers: the exact node writes each call produces, over a simulated bench.

``expected_protocol``-style: clear the connection's call log, call one driver method, compare
the writes with the exact list expected (paths exact, values to float precision) and how they
were grouped into calls (a transaction is ONE ``set([...])``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from zhinst.toolkit import Session

from drivers.zurich import HF2LI, HF2TA, SweepResult, SweepSettings
from labgyro.core import InstrumentError
from sim_backend import SimBench

if TYPE_CHECKING:
    from conftest import DriverRig


def same_writes(got: list[tuple[str, Any]], expected: list[tuple[str, Any]]) -> bool:
    """Same paths in the same order, values equal to float precision."""
    return len(got) == len(expected) and all(
        gp == ep and gv == pytest.approx(ev, rel=1e-12, abs=1e-15)
        for (gp, gv), (ep, ev) in zip(got, expected, strict=True)
    )


def sigout(o: int, ch: int, rng: float, offset: float, amp: float, on: int) -> list[Any]:
    p = f"/dev1234/sigouts/{o}/"
    return [
        (p + "range", rng),
        (p + "offset", offset),
        (p + f"amplitudes/{ch}", amp),
        (p + f"enables/{ch}", 1 if amp > 0 else 0),
        (p + "add", 0),
        (p + "on", on),
    ]


def off(o: int, ch: int) -> list[Any]:
    p = f"/dev1234/sigouts/{o}/"
    return [
        (p + f"amplitudes/{ch}", 0.0),
        (p + f"enables/{ch}", 0),
        (p + "offset", 0.0),
        (p + "on", 0),
    ]


# ------------------------------------------------------------------ outputs
def test_configure_output_is_one_transaction(drv: DriverRig) -> None:
    drv.clear()
    got = drv.hf2.configure_output(0, amplitude_vpk=0.05, offset_v=0.02)
    tx = drv.transactions()
    assert len(tx) == 1  # ONE set([...]) call
    assert same_writes(tx[0], sigout(0, 6, 0.1, 0.2, 0.5, 1))
    assert got.range_v == 0.1
    assert got.offset_v == pytest.approx(0.02)
    assert got.amplitude_vpk == pytest.approx(0.05)
    assert (got.on, got.mixer_channel) == (True, 6)
    # the die sees it through the Tabor (×50)
    truth = drv.bench.truth("cantilever-1")
    assert (truth["vdc_at_die_v"], truth["vac_at_die_pk_v"]) == pytest.approx((1.0, 2.5))


def test_output_1_uses_mixer_channel_7(drv: DriverRig) -> None:
    drv.clear()
    got = drv.hf2.configure_output(1, amplitude_vpk=0.5, offset_v=-0.3)
    tx = drv.transactions()
    assert len(tx) == 1
    assert same_writes(tx[0], sigout(1, 7, 1.0, -0.3, 0.5, 1))
    assert got.mixer_channel == 7
    assert got.offset_v == pytest.approx(-0.3)


@pytest.mark.parametrize(
    ("amplitude", "offset", "rng", "frac_amp", "frac_off"),
    [
        (0.0, 0.005, 0.01, 0.0, 0.5),  # no AC: channel disabled
        (0.1, 0.0, 0.1, 1.0, 0.0),  # exactly full scale stays on the 0.1 V range
        (6.0, 4.0, 10.0, 0.6, 0.4),  # 10 V: the largest range, full scale
    ],
)
def test_output_range_is_the_smallest_that_holds_the_peak(
    drv: DriverRig, amplitude: float, offset: float, rng: float, frac_amp: float, frac_off: float
) -> None:
    drv.clear()
    drv.hf2.configure_output(0, amplitude_vpk=amplitude, offset_v=offset, on=False)
    assert same_writes(drv.transactions()[0], sigout(0, 6, rng, frac_off, frac_amp, 0))


def test_output_off(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.05, offset_v=0.02)
    drv.clear()
    drv.hf2.output_off(0)
    tx = drv.transactions()
    assert len(tx) == 1
    assert same_writes(tx[0], off(0, 6))
    assert drv.bench.truth("cantilever-1")["vac_at_die_pk_v"] == 0.0
    drv.clear()
    drv.hf2.output_off(1)
    assert same_writes(drv.transactions()[0], off(1, 7))


def test_output_range_is_read_as_a_double(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.05)
    assert drv.hf2.device.sigouts[0].range() == 0  # the toolkit read truncates 0.1
    drv.clear()
    assert drv.hf2.output_range_v(0) == pytest.approx(0.1)
    assert drv.conn.calls == [("getDouble", ("/dev1234/sigouts/0/range",))]
    assert drv.hf2.output_settings(0).amplitude_vpk == pytest.approx(0.05)


# ------------------------------------------------------------------ demodulators, oscillators
def test_configure_demod(drv: DriverRig) -> None:
    drv.clear()
    got = drv.hf2.configure_demod(
        2, input=1, osc=1, tc_s=1e-3, rate_hz=1000.0, harmonic=3, order=2, phase_deg=10.0
    )
    p = "/dev1234/demods/2/"
    expected = [
        (p + "adcselect", 1),
        (p + "oscselect", 1),
        (p + "harmonic", 3),
        (p + "order", 2),
        (p + "timeconstant", 1e-3),
        (p + "rate", 1000.0),
        (p + "phaseshift", 10.0),
        (p + "sinc", 0),
        (p + "enable", 1),
    ]
    tx = drv.transactions()
    assert len(tx) == 1
    assert same_writes(tx[0], expected)
    assert (got.input, got.osc, got.harmonic, got.order, got.enable) == (1, 1, 3, 2, True)
    assert (got.tc_s, got.rate_hz, got.phase_deg) == pytest.approx((1e-3, 1000.0, 10.0))


def test_set_oscillator_is_a_deep_set(drv: DriverRig) -> None:
    drv.clear()
    assert drv.hf2.set_oscillator(1, 40189.0) == pytest.approx(40189.0)
    # one read of the PLL that could own the oscillator, then the deep set
    assert drv.conn.calls == [
        ("getInt", ("/dev1234/plls/1/enable",)),
        ("syncSet", ("/dev1234/oscs/1/freq", 40189.0)),
    ]
    assert drv.hf2.oscillator_freq_hz(1) == pytest.approx(40189.0)


def test_demod_sample(drv: DriverRig) -> None:
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=1000.0)
    drv.bench.clock.sleep(0.25)
    s = drv.hf2.demod_sample(0)
    assert s.timestamp_s == pytest.approx(0.25)
    assert s.freq_hz == pytest.approx(100e3)
    assert s.r_v == pytest.approx(math.hypot(s.x_v, s.y_v))


def test_record_streams_and_unsubscribes(drv: DriverRig) -> None:
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=1000.0)
    drv.hf2.configure_demod(3, input=1, osc=1, tc_s=1e-3, rate_hz=500.0)
    streams = drv.hf2.record([0, 3], 0.5, poll_s=0.1)
    assert streams[0].x_v.size == 500
    assert streams[3].x_v.size == 250
    np.testing.assert_allclose(np.diff(streams[0].time_s), 1e-3, atol=1e-8)
    assert all(not d.listeners for d in drv.bench.hf2.demods)


# ------------------------------------------------------------------ HF2TA
def test_hf2ta_configure_is_one_transaction(drv: DriverRig) -> None:
    ta = HF2TA(drv.hf2, zctrl=0)
    drv.clear()
    got = ta.configure(1, current_gain_v_per_a=1e6, voltage_gain=10, dc=True, offset_v=0.1)
    p = "/dev1234/zctrls/0/tamp/1/"
    tx = drv.transactions()
    assert len(tx) == 1
    assert same_writes(
        tx[0],
        [
            (p + "currentgain", 1_000_000),
            (p + "voltagegain", 10),
            (p + "dc", 1),
            (p + "offset", 0.1),
        ],
    )
    assert isinstance(tx[0][0][1], int)  # an enumerated integer node gets an integer
    assert got.transimpedance_v_per_a == pytest.approx(1e7)
    assert drv.bench.hf2.transimpedance_v_per_a(1) == pytest.approx(1e7)


def test_hf2ta_must_be_present(drv: DriverRig) -> None:
    drv.clear()
    with pytest.raises(InstrumentError, match="no HF2TA"):
        HF2TA(drv.hf2, zctrl=1)
    with pytest.raises(ValueError, match="ZCtrl"):
        HF2TA(drv.hf2, zctrl=2)
    assert drv.set_calls() == []


# ------------------------------------------------------------------ safe state
def test_safe_state_turns_everything_off(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.05, offset_v=0.02)
    drv.hf2.configure_output(1, amplitude_vpk=0.5)
    drv.hf2.device.plls[1].enable(1)
    drv.hf2.device.pids[2].enable(1)
    drv.clear()
    drv.hf2.safe_state()
    expected_tx = [
        off(0, 6),
        off(1, 7),
        *([(f"/dev1234/plls/{i}/enable", 0)] for i in range(2)),
        *([(f"/dev1234/pids/{i}/enable", 0)] for i in range(4)),
    ]
    tx = drv.transactions()
    assert len(tx) == len(expected_tx)
    for got, exp in zip(tx, expected_tx, strict=True):
        assert same_writes(got, exp)
    v = drv.bench.hf2.nodes.values
    assert v["plls/1/enable"] == 0 and v["pids/2/enable"] == 0
    assert v["sigouts/0/on"] == 0 and v["sigouts/1/on"] == 0


# ------------------------------------------------------------------ invalid requests
INVALID: list[tuple[str, Callable[[HF2LI], Any], type[Exception], str]] = [
    (
        "over 10 V",
        lambda h: h.configure_output(0, amplitude_vpk=6.0, offset_v=5.0),
        ValueError,
        "largest output range",
    ),
    (
        "over 10 V, negative offset",
        lambda h: h.configure_output(0, amplitude_vpk=6.0, offset_v=-5.0),
        ValueError,
        "largest output range",
    ),
    ("negative amplitude", lambda h: h.configure_output(0, amplitude_vpk=-0.1), ValueError, ">= 0"),
    (
        "NaN offset",
        lambda h: h.configure_output(0, amplitude_vpk=0.1, offset_v=math.nan),
        ValueError,
        "finite",
    ),
    (
        "over the given range",
        lambda h: h.configure_output(0, amplitude_vpk=0.5, range_v=0.1),
        ValueError,
        "exceeds the 0.1 V range",
    ),
    (
        "not a range",
        lambda h: h.configure_output(0, amplitude_vpk=0.1, range_v=0.2),
        ValueError,
        "one of",
    ),
    (
        "bad output",
        lambda h: h.configure_output(2, amplitude_vpk=0.1),
        ValueError,
        "signal output index",
    ),
    ("bad output off", lambda h: h.output_off(2), ValueError, "signal output index"),
    (
        "bad demod",
        lambda h: h.configure_demod(6, input=0, osc=0, tc_s=1e-3, rate_hz=1e3),
        ValueError,
        "demodulator index",
    ),
    (
        "negative demod",
        lambda h: h.configure_demod(-1, input=0, osc=0, tc_s=1e-3, rate_hz=1e3),
        ValueError,
        "demodulator index",
    ),
    (
        "bad input",
        lambda h: h.configure_demod(0, input=2, osc=0, tc_s=1e-3, rate_hz=1e3),
        ValueError,
        "signal input index",
    ),
    (
        "bad oscillator",
        lambda h: h.configure_demod(0, input=0, osc=2, tc_s=1e-3, rate_hz=1e3),
        ValueError,
        "oscillator index",
    ),
    (
        "bad order",
        lambda h: h.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=1e3, order=9),
        ValueError,
        "order",
    ),
    (
        "bad harmonic",
        lambda h: h.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=1e3, harmonic=0),
        ValueError,
        "harmonic",
    ),
    (
        "zero time constant",
        lambda h: h.configure_demod(0, input=0, osc=0, tc_s=0.0, rate_hz=1e3),
        ValueError,
        "time constant",
    ),
    ("oscillator above 50 MHz", lambda h: h.set_oscillator(0, 60e6), ValueError, "0..5e"),
    ("bad oscillator index", lambda h: h.set_oscillator(2, 1e3), ValueError, "oscillator index"),
    ("input range", lambda h: h.configure_input(0, range_v=3.0), ValueError, "input range"),
    ("record length", lambda h: h.record([0], 0.0), ValueError, "duration"),
    (
        "sweep above 50 MHz",
        lambda h: h.sweep(SweepSettings(1e6, 60e6, 11)),
        ValueError,
        "exceeds",
    ),
]


@pytest.mark.parametrize(
    ("call", "exc", "match"), [i[1:] for i in INVALID], ids=[i[0] for i in INVALID]
)
def test_invalid_request_writes_nothing(
    drv: DriverRig, call: Callable[[HF2LI], Any], exc: type[Exception], match: str
) -> None:
    drv.clear()
    with pytest.raises(exc, match=match):
        call(drv.hf2)
    assert drv.set_calls() == []
    assert not any(c[0] in ("subscribe", "sweep") for c in drv.conn.calls)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"current_gain_v_per_a": 5e5}, "current gain must be one of"),
        ({"current_gain_v_per_a": 1e9}, "current gain must be one of"),
        ({"current_gain_v_per_a": 1e6, "voltage_gain": 5}, "voltage gain"),
        ({"current_gain_v_per_a": 1e6, "offset_v": 2.0}, "offset"),
    ],
)
def test_invalid_hf2ta_request_writes_nothing(
    drv: DriverRig, kwargs: dict[str, Any], match: str
) -> None:
    ta = HF2TA(drv.hf2, zctrl=0)
    drv.clear()
    with pytest.raises(ValueError, match=match):
        ta.configure(0, **kwargs)
    with pytest.raises(ValueError, match="channel"):
        ta.configure(2, current_gain_v_per_a=1e6)
    assert drv.set_calls() == []


def test_missing_option_at_connect() -> None:
    bench = SimBench(seed=0)
    conn = bench.hf2_connection()
    session = Session("localhost", connection=conn)
    with pytest.raises(InstrumentError, match="missing option") as info:
        HF2LI(session, bench.hf2_serial, clock=bench.clock, required_options=("PID", "MF"))
    assert "MF" in info.value.reason and "PLL, PID" in info.value.reason
    with pytest.raises(InstrumentError, match="dev9999"):
        HF2LI(session, "dev9999", clock=bench.clock)
    assert not [c for c in conn.calls if c[0] in ("set", "syncSet")]


# ------------------------------------------------------------------ sweeper
def _sweep_ready(drv: DriverRig) -> SweepSettings:
    drv.hf2.configure_output(0, amplitude_vpk=0.002, offset_v=0.2, range_v=1.0)
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=2000.0)
    return SweepSettings(39800.0, 40000.0, 21, settle_s=0.02, avg_samples=8, loops=2)


def _sweeper_idle(drv: DriverRig) -> bool:
    raw = drv.session.modules.sweeper.raw_module
    listeners = [k for d in drv.bench.hf2.demods for k in d.listeners]
    return not raw._running and raw._subs == [] and listeners == []


def test_sweep_returns_one_result_per_loop(drv: DriverRig) -> None:
    settings = _sweep_ready(drv)
    progress: list[float] = []
    results = drv.hf2.sweep(settings, poll_s=0.1, progress=progress.append)
    assert len(results) == 2
    for r in results:
        assert isinstance(r, SweepResult)
        for arr in (r.grid_hz, r.freq_hz, r.x_v, r.y_v, r.r_v, r.phase_rad, r.x_std_v, r.count):
            assert arr.shape == (21,)
        np.testing.assert_allclose(r.grid_hz, np.linspace(39800.0, 40000.0, 21))
        assert list(r.count) == [8] * 21
        assert np.all(r.settle_s >= 0.02)
        assert r.z_v.dtype == complex
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert _sweeper_idle(drv)


def test_sweep_cleans_up_when_the_progress_callback_raises(drv: DriverRig) -> None:
    settings = _sweep_ready(drv)

    class StopError(Exception):
        pass

    def stop(_: float) -> None:
        raise StopError

    with pytest.raises(StopError):
        drv.hf2.sweep(settings, poll_s=0.1, progress=stop)
    assert _sweeper_idle(drv)  # finished and unsubscribed
    # the sweeper is usable again
    assert len(drv.hf2.sweep(settings, poll_s=0.5)) == 2


def test_sweep_timeout_is_an_instrument_error(drv: DriverRig) -> None:
    settings = _sweep_ready(drv)
    with pytest.raises(InstrumentError, match="timed out"):
        drv.hf2.sweep(settings, poll_s=0.05, timeout_s=0.1)
    assert _sweeper_idle(drv)


# ------------------------------------------------------------------ snapshot
def _configured(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.05, offset_v=0.02)  # the 0.1 V range
    drv.hf2.configure_output(1, amplitude_vpk=0.0, on=False)
    drv.hf2.configure_demod(2, input=1, osc=1, tc_s=2e-3, rate_hz=1674.0, harmonic=3, order=8)
    drv.hf2.configure_input(0, range_v=0.3, ac=True)
    drv.hf2.set_oscillator(1, 40189.5)


def test_snapshot_is_one_get_and_what_the_read_backs_read(drv: DriverRig) -> None:
    _configured(drv)
    drv.clear()
    snap = drv.hf2.snapshot()
    assert [name for name, _ in drv.conn.calls] == ["get"]
    (paths,) = drv.conn.calls[0][1]
    assert len(paths.split(",")) == 2 + 2 * 5 + 6 * 8 + 2 * 3
    assert drv.set_calls() == []
    assert snap == drv.hf2.snapshot_per_node()
    assert snap["sigouts"]["0"]["range_v"] == pytest.approx(0.1)  # a double, not truncated
    assert snap["sigouts"]["0"]["amplitude_vpk"] == pytest.approx(0.05)
    assert snap["sigouts"]["0"]["offset_v"] == pytest.approx(0.02)
    assert snap["sigouts"]["1"]["on"] is False and snap["sigouts"]["1"]["amplitude_vpk"] == 0.0
    assert snap["demods"]["2"] == {
        "demod": 2, "input": 1, "osc": 1, "harmonic": 3, "order": 8, "tc_s": pytest.approx(2e-3),
        "rate_hz": pytest.approx(1674.0), "enable": True, "phase_deg": 0.0,
    }  # fmt: skip
    assert snap["sigins"]["0"] == {"range_v": pytest.approx(0.3), "ac": True, "imp50": False}
    assert snap["oscs"]["1"]["freq_hz"] == pytest.approx(40189.5)


def test_snapshot_with_mf_reads_the_mf_mixer_channels() -> None:
    bench = SimBench(("cantilever-1",), seed=0, hf2_options=("PLL", "PID", "MF"))
    conn: Any = bench.hf2_connection()
    hf2 = HF2LI(
        Session("localhost", connection=conn),
        bench.hf2_serial,
        clock=bench.clock,
        required_options=("MF",),
    )
    hf2.configure_output(1, amplitude_vpk=0.4)
    snap = hf2.snapshot()
    assert snap == hf2.snapshot_per_node()
    assert snap["sigouts"]["1"]["mixer_channel"] == 5
    assert snap["sigouts"]["1"]["amplitude_vpk"] == pytest.approx(0.4)


def test_snapshot_reads_a_newer_servers_timestamped_answer(
    drv: DriverRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """API level >= 4 answers ``{"timestamp": [...], "value": [...]}`` per node."""
    _configured(drv)
    server = drv.hf2.session.daq_server
    real_get = server.get

    def stamped(paths: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        flat = real_get(paths, *args, **kwargs)
        return {p: {"timestamp": np.array([7]), "value": v} for p, v in flat.items()}

    monkeypatch.setattr(server, "get", stamped)
    assert drv.hf2.snapshot() == drv.hf2.snapshot_per_node()


def test_snapshot_falls_back_to_node_reads_when_the_server_refuses_or_omits(
    drv: DriverRig, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    _configured(drv)
    expected = drv.hf2.snapshot_per_node()
    server = drv.hf2.session.daq_server
    real_get = server.get

    def refuse(paths: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        raise RuntimeError("ZIAPIException: comma-separated paths not supported")

    monkeypatch.setattr(server, "get", refuse)
    assert drv.hf2.snapshot() == expected
    assert "reading node by node" in caplog.text

    def omit(paths: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        flat = real_get(paths, *args, **kwargs)
        flat.pop(next(iter(flat)))
        return flat

    monkeypatch.setattr(server, "get", omit)
    drv.clear()
    assert drv.hf2.snapshot() == expected
    assert len(drv.conn.calls) > 50  # node by node


def test_snapshot_on_a_lost_link_raises_without_node_reads(drv: DriverRig) -> None:
    drv.clear()
    drv.conn.inject_fault("timeout", count=3)
    with pytest.raises(InstrumentError, match="gave up after 3 attempts") as exc:
        drv.hf2.snapshot()
    assert exc.value.command == "snapshot"
    assert [name for name, _ in drv.conn.calls] == ["get"] * 3


def test_hf2ta_snapshot_is_one_get_and_what_the_read_backs_read(
    drv: DriverRig, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Both channels' eight nodes in one ``get``, converted as ``settings`` converts them
    (after a non-default configuration); node by node when the server refuses or omits; a
    lost link raises naming the HF2TA."""
    ta = HF2TA(drv.hf2, zctrl=0)
    ta.configure(1, current_gain_v_per_a=1e6, voltage_gain=10, dc=True, offset_v=0.1)
    drv.clear()
    snap = ta.snapshot()
    assert [name for name, _ in drv.conn.calls] == ["get"]
    (paths,) = drv.conn.calls[0][1]
    assert len(paths.split(",")) == 8 and drv.set_calls() == []
    assert snap == ta.snapshot_per_node()
    assert snap["channels"]["1"] == {
        "channel": 1, "current_gain_v_per_a": 1e6, "voltage_gain": 10, "dc": True,
        "offset_v": pytest.approx(0.1),
    }  # fmt: skip
    server = drv.hf2.session.daq_server
    real_get = server.get

    def omit(p: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        flat = real_get(p, *args, **kwargs)
        flat.pop(next(iter(flat)))
        return flat

    monkeypatch.setattr(server, "get", omit)
    assert ta.snapshot() == snap

    def refuse(p: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        raise RuntimeError("ZIAPIException: comma-separated paths not supported")

    monkeypatch.setattr(server, "get", refuse)
    assert ta.snapshot() == snap
    assert "reading node by node" in caplog.text
    monkeypatch.setattr(server, "get", real_get)
    drv.clear()
    drv.conn.inject_fault("timeout", count=3)
    with pytest.raises(InstrumentError, match="gave up after 3 attempts") as exc:
        ta.snapshot()
    assert exc.value.instrument == "hf2ta"


def test_read_backs_are_one_get_and_what_the_node_reads_read(
    drv: DriverRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each read-back (an output, a demodulator, an input, an HF2TA channel) is one ``get``
    of its nodes, equal to the same read node by node through the toolkit (what a server
    that refuses the call gets), after non-default settings; a lost link raises at once."""
    _configured(drv)
    ta = HF2TA(drv.hf2, zctrl=0)
    ta.configure(1, current_gain_v_per_a=1e6, voltage_gain=10, dc=True, offset_v=0.1)
    hf2 = drv.hf2

    def read_all() -> list[Any]:
        return [
            *(hf2.output_settings(o) for o in range(2)),
            *(hf2.demod_settings(d) for d in range(6)),
            *(hf2.input_settings(i) for i in range(2)),
            *(ta.settings(c) for c in range(2)),
        ]

    drv.clear()
    one_call = read_all()
    assert [name for name, _ in drv.conn.calls] == ["get"] * 12 and drv.set_calls() == []
    assert [len(args[0].split(",")) for _, args in drv.conn.calls] == [5] * 2 + [8] * 6 + [4] * 4
    server = hf2.session.daq_server

    def refuse(p: str, *args: Any, **kwargs: Any) -> dict[str, Any]:
        raise RuntimeError("ZIAPIException: comma-separated paths not supported")

    real_get = server.get
    monkeypatch.setattr(server, "get", refuse)
    drv.clear()
    assert read_all() == one_call  # node by node
    assert len(drv.conn.calls) > 12 * 3
    assert one_call[0].range_v == pytest.approx(0.1) and one_call[0].offset_v == pytest.approx(0.02)
    assert one_call[4].harmonic == 3 and one_call[8].ac is True
    assert one_call[11].current_gain_v_per_a == 1e6
    monkeypatch.setattr(server, "get", real_get)
    drv.conn.inject_fault("timeout", count=3)
    with pytest.raises(InstrumentError, match="gave up after 3 attempts") as exc:
        hf2.demod_settings(2)
    assert exc.value.command == "demods/2"


def test_configure_calls_resolve_no_node_info(
    drv: DriverRig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The configure calls and the safe state write their ``set`` lists (or single sets)
    and read back with one ``get``: the toolkit resolves no node's info for them (each
    first use of a node in a session ran ``fnmatch`` over the whole node tree); their writes
    are the byte-exact tests' above."""
    root = drv.hf2.device.root
    resolved: list[Any] = []
    real = root.get_node_info_raw

    def counted(node: Any) -> Any:
        resolved.append(node)
        return real(node)

    monkeypatch.setattr(root, "get_node_info_raw", counted)
    ta = HF2TA(drv.hf2, zctrl=0)  # its availability check reads a node: before the count
    resolved.clear()
    drv.hf2.configure_output(1, amplitude_vpk=0.5, offset_v=-0.3)
    drv.hf2.configure_demod(4, input=1, osc=1, tc_s=1e-3, rate_hz=1000.0, harmonic=2)
    drv.hf2.configure_input(1, range_v=0.5, ac=True)
    ta.configure(1, current_gain_v_per_a=1e5)
    drv.hf2.safe_state()  # outputs off, PLLs and PIDs off: the same writes (test above)
    assert resolved == []
    assert drv.hf2.demod_settings(4).harmonic == 2 and drv.hf2.input_settings(1).ac is True
