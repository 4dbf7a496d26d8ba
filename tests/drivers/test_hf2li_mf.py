"""HF2LI with the MF option: output routing (an output on any oscillator, at a phase).

The exact node writes of :meth:`HF2LI.route_output`, the mixer channel labgyro uses with MF
(never a PLL's detector nor a probe's demodulator), and the refusal without MF before any
write. The simulated HF2's signal chain follows the routing (oscillator and phase at the die).
"""

from __future__ import annotations

import math

import pytest
from zhinst.toolkit import Session

from drivers.zurich import HF2LI
from labgyro.core import InstrumentError
from sim_backend import SimBench
from tests.drivers.conftest import DriverRig


@pytest.fixture
def mf() -> DriverRig:
    bench = SimBench(("cantilever-1",), seed=0, hf2_options=("PLL", "PID", "MF"))
    conn = bench.hf2_connection()
    session = Session("localhost", connection=conn)
    hf2 = HF2LI(session, bench.hf2_serial, clock=bench.clock, required_options=("MF",))
    return DriverRig(bench, conn, session, hf2)


def test_mf_mixer_channels_avoid_pll_detectors_and_probes(mf: DriverRig) -> None:
    assert mf.hf2.has_mf
    assert [mf.hf2.mixer_channel(o) for o in (0, 1)] == [2, 5]  # demods 0, 3 are PLL detectors
    mf.clear()
    mf.hf2.configure_output(1, amplitude_vpk=0.05)
    assert ("sigouts/1/amplitudes/5", pytest.approx(0.5)) in mf.writes()


def test_route_output_writes_oscselect_harmonic_phase_in_one_transaction(mf: DriverRig) -> None:
    mf.clear()
    mf.hf2.route_output(1, osc=0, phase_deg=45.0)
    tx = mf.transactions()
    assert len(tx) == 1
    p = f"/{mf.bench.hf2_serial}/demods/5/"
    assert [(path, float(v)) for path, v in tx[0]] == [
        (p + "oscselect", 0.0),
        (p + "harmonic", 1.0),
        (p + "phaseshift", 45.0),
    ]


def test_route_output_without_mf_is_refused_before_any_write(drv: DriverRig) -> None:
    drv.clear()
    drv.hf2.route_output(1, osc=1, phase_deg=0.0)  # the fixed routing: accepted, nothing written
    with pytest.raises(InstrumentError, match="needs the MF option"):
        drv.hf2.route_output(1, osc=0, phase_deg=45.0)
    with pytest.raises(ValueError, match="finite"):
        drv.hf2.route_output(1, osc=1, phase_deg=math.nan)
    assert drv.set_calls() == []


def test_simulated_chain_follows_the_routing(mf: DriverRig) -> None:
    """Output 2 routed to oscillator 1 at 45°: the sidewall electrode sees oscillator 1's
    frequency and the phase; two channels on different oscillators are refused clearly."""
    hf2 = mf.hf2
    hf2.set_oscillator(0, 20_000.0)
    hf2.set_oscillator(1, 21_000.0)
    hf2.configure_output(0, amplitude_vpk=0.01)
    hf2.configure_output(1, amplitude_vpk=0.02)
    sim = mf.bench.hf2
    att = sim.attachments[0]
    d = sim.die_drives(att)["side"]
    assert (d.osc, d.freq_hz, d.phase_rad) == (1, pytest.approx(21_000.0), 0.0)
    hf2.route_output(1, osc=0, phase_deg=45.0)
    d = sim.die_drives(att)["side"]
    assert d.osc == 0 and d.freq_hz == pytest.approx(20_000.0)
    assert d.phase_rad == pytest.approx(math.pi / 4)
    assert d.vac_pk_v == pytest.approx(0.02 * mf.bench.tabor.gain_v_per_v)
    # a second channel on oscillator 2 on the same output: not simulated, said so
    mf.session.daq_server.set(f"/{mf.bench.hf2_serial}/sigouts/1/enables/4", 1)
    mf.session.daq_server.set(f"/{mf.bench.hf2_serial}/sigouts/1/amplitudes/4", 0.1)
    with pytest.raises(RuntimeError, match="one oscillator per output"):
        sim.die_drives(att)


def test_safe_state_routes_the_outputs_back(mf: DriverRig) -> None:
    """A circular drive's routing must not outlive its run: the safe state puts each
    output's mixer channel back on its own oscillator at zero phase, after the outputs."""
    mf.hf2.route_output(1, osc=0, phase_deg=-45.0)
    mf.clear()
    mf.hf2.safe_state()
    w = mf.writes()
    assert w[-6:] == [
        ("demods/2/oscselect", 0),
        ("demods/2/harmonic", 1),
        ("demods/2/phaseshift", 0.0),
        ("demods/5/oscselect", 1),
        ("demods/5/harmonic", 1),
        ("demods/5/phaseshift", 0.0),
    ]
    assert w.index(("sigouts/1/on", 0)) < w.index(("demods/5/oscselect", 1))
    d = mf.bench.hf2.die_drives(mf.bench.hf2.attachments[0])["side"]
    assert d.osc == 1 and d.phase_rad == 0.0
