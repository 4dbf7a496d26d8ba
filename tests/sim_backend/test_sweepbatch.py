"""The sweeper's due points in one compiled call (``sim_backend/zi/_sweepbatch.py``).

Every test runs the same sweep twice on fresh benches of one seed — the batch on and off
(``BATCH_POINTS``) — and compares the records and every state a later call could see
(the die's envelopes, noise buffers and truth integrals, the oscillators' phases, the
demodulators' filters and sampling lattice, the HF2's clock, nodes and input peaks, the
random stream) bit for bit, and checks that the batch did run (or fell back) as the case
says.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from sim_backend._gyrodie import GyroDie
from sim_backend._sweepkernel import pairwise_sum
from sim_backend.zi import _sweepbatch
from tests.sim_backend.conftest import Rig, RigFactory

Setup = Callable[[Rig], None]


def _state(rig: Rig) -> dict[str, Any]:
    """What a later call could see of the bench, as plain values and arrays."""
    hf2 = rig.bench.hf2
    die = rig.bench.dies["cantilever-1"]
    out: dict[str, Any] = {
        "x": die.x.copy(),
        "y_integral": die.y_integral_s.copy(),
        "y_time": die.y_time_s.copy(),
        "last_y": np.array(die.last_y).copy(),
        "t_s": hf2.t_s,
        "rate_dps": die.rate_dps,
        "phases": [o.phase_rad for o in hf2.oscs],
        "rng": hf2.rng.bit_generator.state,
        "last_peak": dict(hf2._last_peak_v),
        "pending": [(k[2], v[1], v[0].copy()) for k, v in hf2._peak_pending.items()],
        "pairs": hf2._peak_pairs,
        "nodes": {
            k: v
            for k, v in hf2.nodes.values.items()
            if k.startswith(("oscs/", "status/adc", "status/flags"))
        },
    }
    for axis, buf in die.noise.items():
        out[f"noise_{axis}"] = (buf.t_s, buf.t0_s, buf.skip_pending_s, buf.buf.copy())
    for d, eng in enumerate(hf2.demods):
        out[f"demod{d}"] = (eng.stages.copy(), eng.next_sample_t, dict(eng.last))
    return out


def _equal(a: Any, b: Any, where: str = "") -> None:
    """``a`` and ``b`` equal bit for bit (arrays element for element, NaN never)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _equal(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _equal(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b), where
    else:
        assert a == b, where


def _run(
    make_rig: RigFactory,
    monkeypatch: pytest.MonkeyPatch,
    batch: bool,
    setup: Setup,
    nodes: dict[str, Any],
    subs: tuple[int, ...] = (0,),
    during: Callable[[Rig, int], None] | None = None,
    bench: dict[str, Any] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any], dict[str, int]]:
    """One sweep on a fresh bench (``make_rig(**bench)``): its records, the state after it,
    the batch's counts."""
    monkeypatch.setattr(_sweepbatch, "BATCH_POINTS", batch)
    stats = _sweepbatch.STATS
    points0, stops0 = stats.points, dict(stats.stops)
    rig = make_rig(**(bench or {}))
    setup(rig)
    sw = rig.conn.sweep()
    sw.set("/device", rig.bench.hf2_serial)
    for key, value in nodes.items():
        sw.set(key, value)
    for d in subs:
        sw.subscribe(rig.path(f"demods/{d}/sample"))
    sw.execute()
    i = 0
    while not sw.finished():
        rig.bench.clock.sleep(0.4)
        if during is not None:
            during(rig, i)
        i += 1
    res = sw.read()
    recs = [res[rig.path(f"demods/{d}/sample")][0][0] for d in subs]
    counts = {k: v - stops0.get(k, 0) for k, v in stats.stops.items()}
    counts["points"] = stats.points - points0
    return recs, _state(rig), counts


def _both(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch, *args: Any, **kwargs: Any
) -> dict[str, int]:
    """The sweep batched and per point: equal records and states; the batch's counts."""
    recs_b, state_b, counts = _run(make_rig, monkeypatch, True, *args, **kwargs)
    recs_p, state_p, counts_p = _run(make_rig, monkeypatch, False, *args, **kwargs)
    assert counts_p["points"] == 0
    _equal(recs_b, recs_p, "records")
    _equal(state_b, state_p, "state")
    return counts


def _one_w(rig: Rig) -> None:
    """The DC-bias (1ω) probe of the drive mode: 2 V bias, 50 mV AC, demodulator 0."""
    rig.demod(0, tc_s=0.002, order=4, rate_hz=1800.0)
    rig.drive(0, vdc_die_v=2.0, vac_die_pk_v=0.05)


def _around(rig_f0: float, points: int, span: float = 1e-3, **extra: Any) -> dict[str, Any]:
    return {
        "/gridnode": "oscs/0/freq",
        "/start": rig_f0 * (1 - span),
        "/stop": rig_f0 * (1 + span),
        "/samplecount": points,
        "/settling/inaccuracy": 1e-3,
        "/averaging/sample": 15,
        **extra,
    }


def _f0(make_rig: RigFactory) -> float:
    return float(make_rig().params().drive.f0_hz)


@pytest.mark.parametrize(
    "bench",
    [{}, {"thermomechanical": False}, {"frequency_noise": False}],
    ids=["noisy", "no-thermal-motion", "no-frequency-noise"],
)
def test_a_linear_sweep_batched_is_the_per_point_sweep(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch, bench: dict[str, Any]
) -> None:
    """A 1ω sweep near the resonance, on a die with its noises, without thermal kicks
    (no kicks drawn) and without frequency noise (no buffers)."""
    f0 = _f0(make_rig)
    counts = _both(make_rig, monkeypatch, _one_w, _around(f0, 40), bench=bench)
    assert counts["points"] >= 20  # most points ran in batches


@pytest.mark.parametrize("shift_deg", [0.0, 12.5])
def test_a_harmonic_3w_sweep_with_two_demodulators_is_the_per_point_sweep(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch, shift_deg: float
) -> None:
    """Pure AC at f0/2 (3ω detection on demodulator 0, the 1ω feedthrough on 1) and
    demodulator 2 enabled without a listener; with a phase shift on the 3ω demodulator
    (a complex product numpy makes with a fused multiply-add) the points stay per point."""
    f0 = _f0(make_rig)

    def setup(rig: Rig) -> None:
        rig.demod(0, tc_s=0.002, order=4, rate_hz=1800.0, harmonic=3)
        rig.demod(1, tc_s=0.002, order=4, rate_hz=1800.0, harmonic=1)
        rig.demod(2, tc_s=0.004, order=2, rate_hz=900.0, harmonic=2)
        rig.set("demods/0/phaseshift", shift_deg)
        rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=1.0)

    nodes = _around(f0 / 2, 30, span=2e-3)
    counts = _both(make_rig, monkeypatch, setup, nodes, subs=(0, 1))
    if shift_deg:
        assert counts["points"] == 0
    else:
        assert counts["points"] >= 15


@pytest.mark.parametrize("scan", [1, 2, 3])
def test_binary_bidirectional_and_reverse_scans_are_the_per_point_sweep(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch, scan: int
) -> None:
    """Binary order (large steps: mostly per point), there and back (the grid values come
    back: the input-peak cache's keys cut the batch), reverse."""
    f0 = _f0(make_rig)
    counts = _both(make_rig, monkeypatch, _one_w, _around(f0, 16, **{"/scan": scan}))
    if scan == 3:
        assert counts["points"] >= 8


@pytest.mark.parametrize("profile", ["rest-then-ramp", "constant-300dps"])
def test_a_sweep_under_a_rate_source_is_the_per_point_sweep(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch, profile: str
) -> None:
    """A rate table as the HF2's rate source (as the simulated bench wires it): at rest,
    then ramping (the batch holds the points at rest, the ramp's run per point); at a
    constant 300 °/s (the die's rate is the source's once the first advance set it)."""
    f0 = _f0(make_rig)

    def setup(rig: Rig) -> None:
        _one_w(rig)
        t_ramp = rig.bench.clock.now() + 1.5

        def source(t: np.ndarray) -> np.ndarray:
            t = np.asarray(t, dtype=float)
            if profile == "rest-then-ramp":
                return np.where(t < t_ramp, 0.0, 200.0 * (t - t_ramp))
            return np.full(t.shape, 300.0)

        rig.bench.hf2.rate_source = source

    counts = _both(make_rig, monkeypatch, setup, _around(f0, 60))
    assert 10 <= counts["points"] < 60  # some in batches, the ramp's (or the first) per point


def test_a_sweep_cut_by_node_writes_and_a_poll_is_the_per_point_sweep(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Mid-sweep the client writes the drive's amplitude (a new settings entry), reads a
    node and polls a demodulator for a while (a listener that is not the sweeper's)."""
    f0 = _f0(make_rig)

    def during(rig: Rig, i: int) -> None:
        if i == 2:
            rig.set("sigouts/0/amplitudes/6", rig.get("sigouts/0/amplitudes/6") * 1.2)
        if i == 3:
            rig.get("oscs/0/freq")
        if i == 4:
            rig.stream(0, 0.3)

    counts = _both(make_rig, monkeypatch, _one_w, _around(f0, 60), during=during)
    assert counts["points"] >= 20


def test_a_bent_resonances_pieces_in_the_batch_are_the_per_point_pieces(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A strongly driven softening sweep across the resonance: ``GyroDie.evolve`` splits
    the points into pieces (the per-point path judges their spring drift), the batch runs
    the same pieces in the kernel."""
    f0 = _f0(make_rig)
    judged = [0]
    drift = GyroDie._spring_drift

    def counted(self: GyroDie, *args: Any) -> float:
        judged[0] += 1
        return drift(self, *args)

    monkeypatch.setattr(GyroDie, "_spring_drift", counted)

    def setup(rig: Rig) -> None:
        rig.demod(0, tc_s=0.002, order=4, rate_hz=1800.0)
        rig.drive(0, vdc_die_v=20.0, vac_die_pk_v=0.4)

    counts = _both(make_rig, monkeypatch, setup, _around(f0 * 0.995, 40, span=6e-3))
    assert judged[0] >= 10  # (the per-point run's pieces)
    assert counts["points"] >= 30


@pytest.mark.parametrize("range_per_peak", [2.0, 0.9])
def test_an_input_near_or_past_its_range_is_the_per_point_sweep(
    make_rig: RigFactory, monkeypatch: pytest.MonkeyPatch, range_per_peak: float
) -> None:
    """The input's range at twice its peak (every point's clip check computes the peak:
    the input-peak cache's pairs as the per-point path makes them) and just under it
    (the points that would clip stop the batch: ``clip``)."""
    f0 = _f0(make_rig)

    def setup(rig: Rig) -> None:
        _one_w(rig)
        rig.stream(0, 0.05)
        peak = rig.bench.hf2._last_peak_v[0]
        rig.bench.hf2.nodes.values["sigins/0/range"] = range_per_peak * peak

    counts = _both(make_rig, monkeypatch, setup, _around(f0, 30))
    if range_per_peak > 1.0:
        assert counts["points"] >= 15
    else:
        assert counts.get("clip", 0) + counts.get("points", 0) >= 1


def test_the_noise_density_terms_are_the_noise_density(rig: Rig) -> None:
    """The batch's noise scale: :meth:`SimHF2LI.noise_psd_terms` composed as the density
    is, bit for bit, across frequencies, both inputs and an HF2TA gain change."""
    hf2 = rig.bench.hf2
    for gain in (10000, 1000000):
        rig.set("zctrls/0/tamp/0/currentgain", gain)
        for inp in (0, 1):
            g, i2, ta_2pi, c_port, floor_v2 = hf2.noise_psd_terms(inp)
            for f in np.geomspace(1.0, 3e6, 97).tolist():
                mine = g * g * (i2 + (ta_2pi * f * c_port) ** 2) + floor_v2 if g > 0 else None
                ref = hf2._noise_psd_v2_per_hz(inp, f)
                assert mine is None or mine == ref
                if mine is None:
                    assert g * g * i2 + floor_v2 == ref


def test_the_compiled_pairwise_sum_is_numpys() -> None:
    """The die's truth integral sums a block's frequency noise as numpy does (pairwise)."""
    rng = np.random.default_rng(3)
    for n in [*range(0, 300), 1000, 1023, 1024, 1025, 4096, 9001]:
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3, n)
        assert pairwise_sum(a) == float(np.add.reduce(a))


def test_one_draw_of_normals_is_the_per_point_draws() -> None:
    """The batch's premise: a Generator's normals in one call are those of the calls in
    sequence (kicks, then each demodulator's noise, point after point), state included."""
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    shapes = [(2, 2, 150, 2), (150, 2), (150, 2), (1, 2, 151, 2), (151, 2)]
    parts = [a.standard_normal(s).reshape(-1) for s in shapes]
    one = b.standard_normal(sum(p.size for p in parts))
    assert np.array_equal(np.concatenate(parts), one)
    assert a.bit_generator.state == b.bit_generator.state
