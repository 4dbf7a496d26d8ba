"""SimBench: what it accepts, how it wires the dies, the station file it describes.

Wiring (``sim_backend/_bench.py``): one device has its bottom (drive-mode) electrode on HF2
output 0, its sidewall (sense-mode) electrode on output 1 and its current on input 0; with
two devices, device ``i`` has its bottom electrode on output ``i`` and its current on input
``i``. Every output goes through the Tabor stage.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest
from scipy import constants
from scipy.optimize import brentq

from labgyro.analysis import fit_resonance
from labgyro.catalog import CatalogError, device
from labgyro.core import SimClock, WallClock
from labgyro.station import StationConfig, parse_station_config
from sim_backend import HF2Noise, SimBench, TaborStage
from sim_backend._gyro_params import GyroParams

if TYPE_CHECKING:
    from conftest import Rig, RigFactory

EPS0 = constants.epsilon_0
QUIET_NOISE = HF2Noise(
    hf2_input_noise_v_per_rthz=1e-12, ta_voltage_noise_v_per_rthz=0.0, temp_k=0.0
)


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    ("devices", "match"),
    [
        ([], "at least one device"),
        (["cantilever-1", "crab-leg-2", "cantilever-1"], "two output/input pairs; got 3"),
        (["crab-leg-2", "crab-leg-2"], "wired once"),
    ],
)
def test_device_list_is_validated(devices: list[str], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SimBench(devices)


def test_unknown_device_names_the_known_ones() -> None:
    with pytest.raises(CatalogError, match="unknown device 'gyro-9'") as info:
        SimBench(["gyro-9"])
    assert "cantilever-1" in str(info.value)
    assert "crab-leg-2" in str(info.value)


def test_q_state_is_validated_and_selects_the_catalog_q() -> None:
    with pytest.raises(ValueError, match="'initial' or 'aged'"):
        SimBench(q_state="old")
    assert SimBench(q_state="initial").truth("cantilever-1")["q_mechanical"] == 1850.0
    assert SimBench(q_state="aged").truth("cantilever-1")["q_mechanical"] == pytest.approx(14.7)


def test_clock_is_simulated_unless_realtime() -> None:
    assert isinstance(SimBench().clock, SimClock)
    assert isinstance(SimBench(realtime=True).clock, WallClock)
    bench = SimBench()
    assert bench.hf2.clock is bench.clock
    assert bench.hf2_connection() is bench.hf2_connection()  # one connection per bench


# ------------------------------------------------------------------ wiring
def test_one_device_has_bottom_on_output_0_and_sidewall_on_output_1() -> None:
    bench = SimBench(["cantilever-1"])
    assert bench.wiring == {"cantilever-1": {"electrodes": {"bottom": 0, "side": 1}, "input": 0}}
    (att,) = bench.hf2.attachments
    assert att.die is bench.dies["cantilever-1"]
    assert (att.electrodes, att.input, att.tabor) == ({"bottom": 0, "side": 1}, 0, bench.tabor)
    # each electrode sees its own output through the Tabor, on its own oscillator
    conn = bench.hf2_connection()
    conn.connectDevice(bench.hf2_serial, "USB")
    p = f"/{bench.hf2_serial}/"
    conn.set(
        [
            (p + "oscs/0/freq", 40e3),
            (p + "oscs/1/freq", 41e3),
            (p + "sigouts/0/offset", 0.1),  # 1 V range → 0.1 V → 5 V at the die
            (p + "sigouts/0/amplitudes/6", 0.01),
            (p + "sigouts/0/enables/6", 1),
            (p + "sigouts/0/on", 1),
            (p + "sigouts/1/offset", 0.4),
            (p + "sigouts/1/amplitudes/7", 0.002),
            (p + "sigouts/1/enables/7", 1),
            (p + "sigouts/1/on", 1),
        ]
    )
    drives = bench.hf2.die_drives(att)
    assert set(drives) == {"bottom", "side"}
    b, s = drives["bottom"], drives["side"]
    assert (b.vdc_v, b.vac_pk_v, b.freq_hz, b.osc) == pytest.approx((5.0, 0.5, 40e3, 0))
    assert (s.vdc_v, s.vac_pk_v, s.freq_hz, s.osc) == pytest.approx((20.0, 0.1, 41e3, 1))
    truth = bench.truth("cantilever-1")
    assert (truth["vdc_at_die_v"], truth["vac_at_die_pk_v"]) == pytest.approx((5.0, 0.5))


def test_wiring_puts_device_i_on_output_and_input_i() -> None:
    bench = SimBench(["crab-leg-2", "cantilever-1"])
    assert bench.wiring == {
        "crab-leg-2": {"electrodes": {"bottom": 0}, "input": 0},
        "cantilever-1": {"electrodes": {"bottom": 1}, "input": 1},
    }
    atts = {a.die.params.device_id: a for a in bench.hf2.attachments}
    assert (atts["crab-leg-2"].electrodes, atts["crab-leg-2"].input) == ({"bottom": 0}, 0)
    assert (atts["cantilever-1"].electrodes, atts["cantilever-1"].input) == ({"bottom": 1}, 1)
    assert all(a.tabor is bench.tabor for a in atts.values())
    die = atts["crab-leg-2"].die
    with pytest.raises(ValueError, match="HF2 output 0 already drives an electrode"):
        bench.hf2.attach(die, electrodes={"side": 0}, input=1, tabor=None)
    with pytest.raises(ValueError, match="HF2 input 1 already reads a die"):
        bench.hf2.attach(die, electrodes={}, input=1, tabor=None)
    with pytest.raises(ValueError, match="unknown electrode 'top'"):
        bench.hf2.attach(die, electrodes={"top": 0}, input=0, tabor=None)


def test_each_die_answers_only_on_its_own_input(make_rig: RigFactory) -> None:
    """Output 1 (mixer channel 7) drives the crab leg, seen on input 1 and not on input 0."""
    rig: Rig = make_rig(["cantilever-1", "crab-leg-2"], seed=4)
    rig.set("oscs/1/freq", 10e3)
    rig.drive(1, vdc_die_v=0.0, vac_die_pk_v=2.0)  # feedthrough only
    rig.demod(0, tc_s=0.01, order=4, rate_hz=200.0, input=0, osc=1)
    rig.demod(3, tc_s=0.01, order=4, rate_hz=200.0, input=1, osc=1)
    rig.bench.clock.sleep(0.5)
    z_own = rig.mean_z(3, 0.2)
    z_other = rig.mean_z(0, 0.2)
    c_port = device("crab-leg-2").parasitic_capacitance_f  # measured: Cp + C0 of the bottom
    expected = 1e4 * 2 * math.pi * 10e3 * c_port * 2.0 / math.sqrt(2)  # G·ω·C·Vac, in Vrms
    assert abs(z_own) == pytest.approx(expected, rel=1e-3)
    assert abs(z_other) < 1e-4 * abs(z_own)  # noise only
    # output 0 is untouched
    assert rig.bench.truth("cantilever-1")["vac_at_die_pk_v"] == 0.0
    assert rig.bench.truth("crab-leg-2")["vac_at_die_pk_v"] == pytest.approx(2.0)


def sense_mode_softened_hz(p: GyroParams, vdc: float, vac: float) -> float:
    """The sense mode under a sidewall bias, from the parameters.

    Static equilibrium k_x u (g − u)² = ε0 A_s ⟨V²⟩/2 of the sidewall electrode,
    k_eff = k_x − ε0 A_s ⟨V²⟩/(g − u)³, f = f0x sqrt(k_eff/k_x).
    """
    e = p.side
    kx = p.mass_kg * (2 * math.pi * p.sense.f0_hz) ** 2
    v2 = vdc**2 + vac**2 / 2
    rhs = EPS0 * e.area_m2 * v2 / 2
    u = brentq(lambda x: kx * x * (e.gap_m - x) ** 2 - rhs, 0.0, e.gap_m / 3, xtol=1e-24)
    return p.sense.f0_hz * math.sqrt(1 - EPS0 * e.area_m2 * v2 / ((e.gap_m - u) ** 3 * kx))


SIDE_VDC, SIDE_VAC = 40.0, 0.0005  # at the die (small AC: linear regime); sidewall pull-in 91 V


def test_sidewall_electrode_on_output_1_drives_the_sense_mode(make_rig: RigFactory) -> None:
    """A DC-biased 1ω sweep on output 1 finds the sense mode, softened by the sidewall bias."""
    rig = make_rig(noise=QUIET_NOISE, seed=12)
    p = rig.params()
    f_sense = sense_mode_softened_hz(p, SIDE_VDC, SIDE_VAC)
    lw = p.sense.f0_hz / p.sense.q
    assert p.sense.f0_hz - f_sense > 40 * lw  # softened by 1.3 kHz: far from both f0s
    rig.drive(1, vdc_die_v=SIDE_VDC, vac_die_pk_v=SIDE_VAC)
    rig.demod(0, tc_s=5e-3, order=4, rate_hz=1000.0, input=0, osc=1)
    rec = rig.sweep(
        f_sense - 4 * lw,
        f_sense + 4 * lw,
        61,
        osc=1,
        settling__time=0.12,
        settling__inaccuracy=1e-3,
        averaging__sample=20,
    )
    fit = fit_resonance(rec["grid"], rec["x"] + 1j * rec["y"])
    assert abs(fit.f0_hz - f_sense) < 0.05, (fit.f0_hz, f_sense)
    assert fit.q == pytest.approx(p.sense.q * f_sense / p.sense.f0_hz, rel=0.01)
    # the bench's eigenfrequencies hold the softened sense mode and the unbiased drive mode
    truth = rig.bench.truth("cantilever-1")
    found = sorted((truth["f_drive_hz"], truth["f_sense_hz"]))
    assert found == pytest.approx([f_sense, p.drive.f0_hz], rel=1e-7)  # damped: 1/(8Q²) low


def test_truth_names_the_modes_when_the_sense_mode_is_softened_below_the_drive() -> None:
    bench = SimBench(["cantilever-1"])
    conn = bench.hf2_connection()
    conn.connectDevice(bench.hf2_serial, "USB")
    g = bench.tabor.gain_v_per_v
    conn.set(f"/{bench.hf2_serial}/sigouts/1/offset", SIDE_VDC / g)  # 1 V range
    conn.set(f"/{bench.hf2_serial}/sigouts/1/on", 1)
    p = bench.dies["cantilever-1"].params
    truth = bench.truth("cantilever-1")
    assert truth["f_sense_hz"] == pytest.approx(sense_mode_softened_hz(p, SIDE_VDC, 0.0), rel=1e-7)
    assert truth["f_drive_hz"] == pytest.approx(p.drive.f0_hz, rel=1e-7)


def test_truth_past_pull_in_has_no_drive_mode_and_keeps_the_sense_mode() -> None:
    bench = SimBench(["cantilever-1"])
    conn = bench.hf2_connection()
    conn.connectDevice(bench.hf2_serial, "USB")
    p = bench.dies["cantilever-1"].params
    vdc = 1.1 * bench.truth("cantilever-1")["static_pull_in_v"]
    conn.set(f"/{bench.hf2_serial}/sigouts/0/offset", vdc / bench.tabor.gain_v_per_v)
    conn.set(f"/{bench.hf2_serial}/sigouts/0/on", 1)
    bench.clock.sleep(0.01)
    truth = bench.truth("cantilever-1")
    assert truth["contact"]
    assert math.isnan(truth["f_drive_hz"])  # no oscillatory drive mode (docstring: NaN)
    assert truth["f_sense_hz"] == pytest.approx(p.sense.f0_hz, rel=1e-7)  # sidewall unbiased


def test_rate_and_reset_reach_the_die() -> None:
    """set_rate splits the modes as the Coriolis coupling says; reset_device frees a die."""
    bench = SimBench(["cantilever-1"])
    bench.set_rate(None, 1500.0)
    truth = bench.truth("cantilever-1")
    assert truth["rate_dps"] == 1500.0
    split = abs(truth["f_sense_hz"] - truth["f_drive_hz"])
    # sqrt(Δf0² + (κΩ/π)²) with κ = 1; the damping takes 1.5e-4 of it (test_physics)
    assert split == pytest.approx(math.hypot(9.0, math.radians(1500.0) / math.pi), rel=3e-4)
    die = bench.dies["cantilever-1"]
    die.stick("test")
    assert bench.truth("cantilever-1")["contact"]
    bench.reset_device("cantilever-1")
    assert not bench.truth("cantilever-1")["contact"]
    with pytest.raises(KeyError):
        bench.reset_device("crab-leg-2")


# ------------------------------------------------------------------ station file
@pytest.mark.parametrize("devices", [["cantilever-1"], ["cantilever-1", "crab-leg-2"]])
def test_station_config_validates(devices: list[str]) -> None:
    bench = SimBench(devices, tabor=TaborStage(gain_v_per_v=20.0, max_output_v=150.0))
    cfg = parse_station_config(bench.station_config(), source="<simbench>")
    assert isinstance(cfg, StationConfig)
    hf2 = cfg.instruments.hf2li
    assert (hf2.serial, hf2.interface, hf2.hf2ta_zctrl) == ("dev1234", "USB", 0)
    assert tuple(hf2.options) == ("PLL", "PID")
    assert cfg.instruments.tabor is not None
    assert cfg.instruments.tabor.gain_v_per_v == 20.0
    assert cfg.instruments.tabor.max_output_v == 150.0
    # both outputs go through the Tabor: one die's two electrodes, or two dies' bottoms
    assert tuple(cfg.instruments.tabor.hf2_outputs) == (0, 1)
    wiring = [(w.device, w.drive_output, w.sense_input, w.sense_output) for w in cfg.wiring]
    if len(devices) == 1:
        assert wiring == [("cantilever-1", 0, 0, 1)]
    else:
        assert wiring == [(d, i, i, None) for i, d in enumerate(devices)]


# ------------------------------------------------------------------ robustness of the nodes
def test_aux_input_selection_gives_no_signal(rig: Rig) -> None:
    """adcselect 2..5 (auxiliary inputs) is a documented option: nothing is wired there."""
    rig.drive(0, vdc_die_v=10.0, vac_die_pk_v=1.0)
    rig.demod(0, tc_s=0.01, order=4, rate_hz=200.0, input=2)
    rig.bench.clock.sleep(0.3)
    z = rig.mean_z(0, 0.2)
    assert abs(z) < 1e-7  # HF2 input noise only
    assert rig.get("oscs/0/freq") == 100e3  # the bench still answers


def test_oscselect_is_clamped_to_the_fitted_oscillators(rig: Rig) -> None:
    rig.set("demods/0/oscselect", 5)
    assert rig.conn.getInt(rig.path("demods/0/oscselect")) == 1
    rig.set("demods/0/enable", 1)
    rig.bench.clock.sleep(0.1)
    assert rig.get("demods/0/freq") == pytest.approx(rig.get("oscs/1/freq"))


def test_demod_rate_zero_does_not_break_the_bench(rig: Rig) -> None:
    rig.demod(0, tc_s=1e-3, order=4, rate_hz=0.0)
    rig.bench.clock.sleep(0.2)
    assert rig.get("demods/0/rate") == 0.0
    s = rig.conn.getSample(rig.path("demods/0/sample"))
    assert np.isfinite(s["x"][0])
