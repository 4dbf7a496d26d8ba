"""The simulated N9010A EXA: its SCPI dialect, its display model, and its physics.

The physics test reads the same lines of the same bench two independent ways: the simulated
analyzer (through pyvisa-py and the N9010A driver, from the die's steady state and
``GyroModel.current_lines``) and the simulated HF2's demodulators (through zhinst-toolkit and
the HF2LI driver, from the die's evolved envelopes). They must agree within 0.5 dB.
"""

from __future__ import annotations

import math
import socket
from collections.abc import Iterator

import numpy as np
import pytest

from drivers.keysight import N9010A
from labgyro.core import SimClock
from labgyro.station import Station, parse_station_config
from procedures.blocks import line_reading
from sim_backend import SimBench, simulated_station
from sim_backend.keysight import (
    ENBW_PER_RBW,
    RBW_STEPS_HZ,
    HF2InputSpectrum,
    SimEXA,
    SpectralLine,
    gaussian_response,
    snap_rbw_hz,
)

DEVICE = "cantilever-1"


class _Source:
    def __init__(self, lines: list[SpectralLine], psd_w: float = 1e-18) -> None:
        self._lines = lines
        self.psd_w = psd_w

    def lines(self) -> list[SpectralLine]:
        return self._lines

    def noise_psd_w_per_hz(self, f: np.ndarray) -> np.ndarray:
        return np.full(np.shape(f), self.psd_w)


class _Raw:
    """A bare socket client (no pyvisa): what the SCPI server answers, byte for byte."""

    def __init__(self, exa: SimEXA) -> None:
        self.sock = socket.create_connection(exa.address, timeout=1.0)
        self.buf = b""

    def send(self, line: str) -> None:
        self.sock.sendall(line.encode() + b"\n")

    def ask(self, line: str) -> bytes:
        self.send(line)
        while b"\n" not in self.buf:
            self.buf += self.sock.recv(65536)
        out, _, self.buf = self.buf.partition(b"\n")
        return out

    def ask_block(self, line: str) -> bytes:
        self.send(line)
        while len(self.buf) < 2:
            self.buf += self.sock.recv(65536)
        nd = int(self.buf[1:2])
        while len(self.buf) < 2 + nd:
            self.buf += self.sock.recv(65536)
        n = int(self.buf[2 : 2 + nd])
        while len(self.buf) < 2 + nd + n + 1:
            self.buf += self.sock.recv(65536)
        data = self.buf[2 + nd : 2 + nd + n]
        assert self.buf[2 + nd + n : 2 + nd + n + 1] == b"\n"
        self.buf = self.buf[2 + nd + n + 1 :]
        return data

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def raw() -> Iterator[tuple[SimEXA, _Raw]]:
    exa = SimEXA(SimClock(), _Source([SpectralLine(1e4, 0.01 + 0j)])).start()
    client = _Raw(exa)
    try:
        yield exa, client
    finally:
        client.close()
        exa.close()


# ---------------------------------------------------------------------- SCPI dialect
def test_long_short_and_lower_case_forms(raw: tuple[SimEXA, _Raw]) -> None:
    exa, c = raw
    c.send(":SENSe:FREQuency:CENTer 12.5 kHz")
    assert float(c.ask("FREQ:CENT?")) == 12500.0
    c.send("sense:frequency:span 1khz")
    assert float(c.ask(":FREQ:SPAN?")) == 1000.0
    c.send(":BWIDth 33")
    assert float(c.ask(":SENS:BAND:RES?")) == 33.0
    c.send(":SENS:BAND:RES 0.11 kHz")
    assert float(c.ask(":BAND?")) == 110.0
    c.send(":SENS:FREQ:CENT 1e4;SPAN 200")  # relative path after ';'
    assert c.ask(":FREQ:CENT?;:FREQ:SPAN?") == b"+1.00000000000E+04;+2.00000000000E+02"
    assert c.ask(":SWE:POIN?") == b"1001"
    assert c.ask(":INIT:CONT?") == b"1"
    assert c.ask(":SYST:ERR?") == b'+0,"No error"'
    assert c.ask("*IDN?").startswith(b"Agilent Technologies,N9010A,")
    assert exa.errors() == []


def test_errors_go_to_the_queue(raw: tuple[SimEXA, _Raw]) -> None:
    exa, c = raw
    c.send(":FREQ:CENT 99 GHz")
    c.send(":NOPE 1")
    c.send(":FREQ:SPAN abc")
    c.send(":SWE:POIN 1.5")
    c.send(":UNIT:POW V")
    c.send(":CALC:MARK1:X?")  # marker off: no reply, an error
    assert c.ask("*OPC?") == b"1"  # in order: the failing query sent nothing
    assert [code for code, _ in exa.errors()] == [-222, -113, -104, -104, -221, -221]
    for code in (-222, -113, -104, -104, -221, -221):
        assert c.ask(":SYST:ERR:NEXT?").startswith(f"{code:+d},".encode())
    assert c.ask(":SYST:ERR?") == b'+0,"No error"'


def test_trace_formats(raw: tuple[SimEXA, _Raw]) -> None:
    exa, c = raw
    c.send(":FREQ:CENT 1e4;SPAN 100;:BAND 10;:SWE:POIN 11;:INIT:CONT OFF")
    assert c.ask(":INIT:IMM;*OPC?") == b"1"
    ascii_values = np.array([float(v) for v in c.ask(":TRAC? TRACE1").split(b",")])
    c.send(":FORM REAL,32")
    big = np.frombuffer(c.ask_block(":TRAC:DATA? TRACE1"), dtype=">f4")
    c.send(":FORM:BORD SWAP")
    little = np.frombuffer(c.ask_block(":TRAC:DATA? TRACE1"), dtype="<f4")
    assert ascii_values.size == big.size == little.size == 11
    np.testing.assert_array_equal(big, little)
    np.testing.assert_allclose(ascii_values, little, rtol=1e-6)
    assert exa.sweeps == 1  # single sweep: every read shows the same held trace
    c.send(":INIT:CONT ON")
    c.ask_block(":TRAC:DATA? TRACE1")
    assert exa.sweeps == 2  # continuous: a fresh sweep per read


def test_rbw_steps() -> None:
    assert RBW_STEPS_HZ[0] == 1.0 and RBW_STEPS_HZ[-1] == 8e6
    assert snap_rbw_hz(11.5) == pytest.approx(12.0)
    assert snap_rbw_hz(3.2e6) == pytest.approx(3e6)
    assert snap_rbw_hz(100.0) == pytest.approx(100.0)
    assert snap_rbw_hz(0.3) == 1.0


# ---------------------------------------------------------------------- display model
def test_line_shape_and_noise_floor() -> None:
    p_line_w = 1e-6  # -30 dBm
    c = math.sqrt(p_line_w * 50.0 / 2.0)
    exa = SimEXA(SimClock(), _Source([SpectralLine(1e4, complex(c))], psd_w=1e-16), averages=64)
    with exa:
        exa._state.center_hz, exa._state.span_hz, exa._state.rbw_hz = 1e4, 200.0, 10.0
        exa._state.points = 2001
        f = exa.frequency_axis()
        expect = exa.expected_power_w()
        # the Gaussian RBW filter: -3.01 dB at +-RBW/2, noise through its noise bandwidth
        floor = 1e-16 * 10.0 * ENBW_PER_RBW
        i0 = int(np.argmin(np.abs(f - 1e4)))
        i3 = int(np.argmin(np.abs(f - 1e4 - 5.0)))
        assert expect[i0] == pytest.approx(p_line_w + floor)
        assert 10 * math.log10(expect[i3] / expect[i0]) == pytest.approx(-3.0103, abs=1e-3)
        assert pytest.approx(1.0645, abs=1e-4) == ENBW_PER_RBW
        assert gaussian_response(np.array([5.0]), 10.0)[0] == pytest.approx(0.5)
        trace = exa._sweep()
        far = np.abs(f - 1e4) > 40.0
        mean_floor = float(np.mean(10.0 ** (trace[far] / 10.0) * 1e-3))
        assert mean_floor == pytest.approx(floor, rel=0.03)  # RMS detector: unbiased power
        # 64 averages: the floor scatters by about 4.34/8 dB
        assert float(np.std(trace[far])) == pytest.approx(4.34 / 8, rel=0.25)
        assert trace[i0] == pytest.approx(-30.0, abs=0.01)


@pytest.mark.parametrize("snr", [0.0, 0.3, 1.0, 10.0])
def test_detector_is_the_mean_of_averages_samples(snr: float) -> None:
    """The one-draw detector has the moments of the mean of M samples of |a + n|²:
    E = |a|² + σ², Var = (σ⁴ + 2 |a|² σ²) / M (and no noise gives the line itself)."""
    m, n_pts, sigma2 = 16, 40000, 1e-15
    exa = SimEXA(SimClock(), _Source([], psd_w=1e-16), averages=m, rng=np.random.default_rng(5))
    with exa:
        line = np.full(n_pts, snr * sigma2)
        got = exa._detected_w(line, np.full(n_pts, sigma2))
        assert float(np.mean(got)) == pytest.approx(line[0] + sigma2, rel=0.01)
        var = (sigma2**2 + 2 * line[0] * sigma2) / m
        assert float(np.var(got)) == pytest.approx(var, rel=0.05)
        # the samples' own model, drawn the long way, agrees in its moments
        rng = np.random.default_rng(6)
        z = rng.standard_normal((n_pts, m, 2)).view(np.complex128)[..., 0]
        long_way = np.mean(np.abs(np.sqrt(line)[:, None] + z * math.sqrt(sigma2 / 2)) ** 2, axis=1)
        assert float(np.var(long_way)) == pytest.approx(var, rel=0.05)
        np.testing.assert_array_equal(exa._detected_w(line, np.zeros(n_pts)), line)


# ---------------------------------------------------------------------- physics
@pytest.fixture(scope="module")
def station() -> Iterator[Station]:
    st = simulated_station([DEVICE], seed=3, spectrum=True)
    try:
        yield st
    finally:
        assert st.spectrum is not None
        st.spectrum.close()
        st.bench.close()


def _drive_half_frequency(station: Station, a_pk: float) -> float:
    """Pure AC at the die, at half the resonance under that drive; the drive frequency."""
    station.hf2ta.configure(0, current_gain_v_per_a=1e6)  # type: ignore[union-attr]
    station.hf2.configure_input(0, range_v=1.0)
    station.set_drive(DEVICE, vdc_v=0.0, vac_pk_v=a_pk)
    f0 = station.bench.truth(DEVICE)["f_drive_hz"]
    f_a = station.hf2.set_oscillator(0, f0 / 2)
    tau = 1850.0 / (math.pi * f0)
    station.clock.sleep(15 * tau)
    return float(f_a)


def _hf2_dbm(station: Station, f_a: float, harmonics: tuple[int, ...]) -> dict[int, float]:
    hf2 = station.hf2
    tc = 2e-3
    for d, h in enumerate(harmonics):
        hf2.configure_demod(d, input=0, osc=0, tc_s=tc, rate_hz=7200.0, harmonic=h)
    station.clock.sleep(20 * tc)
    rec = hf2.record(list(range(len(harmonics))), 0.4)
    out = {}
    for d, h in enumerate(harmonics):
        z = complex(np.mean(rec[d].x_v), np.mean(rec[d].y_v))  # rms volts at the input
        out[h] = 10 * math.log10(abs(z) ** 2 / 50.0 / 1e-3)
    return out


def test_spectrum_lines_agree_with_the_hf2_demodulators(station: Station) -> None:
    sa = station.spectrum
    assert sa is not None
    f_a = _drive_half_frequency(station, 0.6)
    hf2 = _hf2_dbm(station, f_a, (1, 3, 5))
    readings = {}
    traces = {}
    for k in (1, 2, 3, 5):
        trace, marker = sa.measure(center_hz=k * f_a, span_hz=200.0, rbw_hz=10.0, points=1001)
        assert trace.settings.rbw_hz == 10.0
        readings[k] = (marker, float(np.median(trace.power_dbm[:300])))
        traces[k] = trace
    for k in (1, 3):
        marker, floor = readings[k]
        assert marker.freq_hz == pytest.approx(k * f_a, abs=0.2)
        assert marker.power_dbm - floor > 40.0
        assert marker.power_dbm == pytest.approx(hf2[k], abs=0.5), k
    # 5ω stands only ~20 dB above the floor: the RBW shape fitted over the line's points
    # (the procedure's reading) rather than the single noisy highest point
    fit5 = line_reading(traces[5].frequency_hz, traces[5].power_dbm, 5 * f_a, 10.0, 5, 10.0)
    assert fit5.detected and fit5.power_dbm == pytest.approx(hf2[5], abs=0.5)
    # 2ω: the force and the motion, but no current line: only the noise floor
    marker2, floor2 = readings[2]
    assert marker2.power_dbm - floor2 < 8.0
    src = station.bench.exa.source
    assert not any(abs(ln.freq_hz - 2 * f_a) < 1.0 for ln in src.lines())
    # the floor is the HF2 noise model (TA Johnson noise of 1 MOhm dominates), RBW 10 Hz
    expect_floor = 10 * math.log10(
        float(src.noise_psd_w_per_hz(np.array([2 * f_a]))[0]) * 10.0 * ENBW_PER_RBW / 1e-3
    )
    assert floor2 == pytest.approx(expect_floor, abs=1.0)
    station.set_drive(DEVICE, vdc_v=0.0, vac_pk_v=0.0, on=False)


def test_noise_density_is_the_hf2_model(station: Station) -> None:
    hf2 = station.bench.hf2
    src = HF2InputSpectrum(hf2, 0)
    f = np.array([1e3, 2e4, 6e4, 1.5e5, 3e6])
    want = np.array([hf2._noise_psd_v2_per_hz(0, x) for x in f]) / 50.0
    np.testing.assert_allclose(src.noise_psd_w_per_hz(f), want, rtol=1e-9)


def test_gain_and_contact_follow_the_bench() -> None:
    bench = SimBench((DEVICE,), seed=0, spectrum=True)
    assert bench.exa is not None
    address = bench.exa.address
    try:
        cfg = parse_station_config(bench.station_config())
        sec = cfg.instruments.spectrum_analyzer
        assert bench.exa is not None and sec is not None
        assert sec.resource == bench.exa.resource and sec.hf2_input == 0
        hf2 = bench.hf2
        f0 = bench.truth(DEVICE)["f0_hz"]
        for node, value in (
            ("oscs/0/freq", f0 / 2),
            ("sigouts/0/range", 0.1),
            ("sigouts/0/on", 1),
            ("sigouts/0/enables/6", 1),
            ("sigouts/0/amplitudes/6", (0.5 / 50) / 0.1),  # 0.5 V at the die (Tabor x50)
            ("zctrls/0/tamp/0/currentgain", 1e5),
        ):
            hf2.set(node, value)
        src = bench.exa.source
        lines = {round(ln.freq_hz / (f0 / 2)): ln for ln in src.lines()}
        assert sorted(lines) == [1, 3, 5]  # odd harmonics only under a pure AC drive
        hf2.set("zctrls/0/tamp/0/currentgain", 1e6)
        louder = {round(ln.freq_hz / (f0 / 2)): ln for ln in src.lines()}
        for k in (1, 3, 5):
            assert louder[k].power_dbm - lines[k].power_dbm == pytest.approx(20.0, abs=1e-9)
        bench.dies[DEVICE].stick("test")  # on the electrode: feedthrough only
        stuck = {round(ln.freq_hz / (f0 / 2)): ln for ln in src.lines()}
        assert sorted(stuck) == [1]
        assert stuck[1].power_dbm > louder[1].power_dbm  # contact capacitance > C0
    finally:
        bench.close()
    with pytest.raises(OSError):  # bench.close() stopped the server
        socket.create_connection(address, timeout=0.5)


def test_driver_reads_the_bench_through_pyvisa() -> None:
    bench = SimBench((DEVICE,), seed=0, spectrum=True)
    assert bench.exa is not None
    sa = N9010A.open(bench.exa.resource, clock=bench.clock, timeout_s=1.0)
    try:
        assert sa.identity().model == "N9010A"
        tr, marker = sa.measure(center_hz=20e3, span_hz=1000.0, rbw_hz=30.0, points=501)
        assert tr.power_dbm.shape == (501,) and marker.power_dbm < -100  # nothing driven
    finally:
        sa.close()
        bench.close()


def test_lines_are_solved_again_only_when_their_inputs_change() -> None:
    """The source's lines are kept while nothing they depend on changed (a spectrum's six
    sweeps at one working point) and are the freshly solved lines after every change: the
    drive's amplitude and frequency, the TA gain, the rate, the temperature, the contact."""
    bench = SimBench((DEVICE,), seed=0, spectrum=True)
    try:
        assert bench.exa is not None
        hf2, src, die = bench.hf2, bench.exa.source, bench.dies[DEVICE]
        assert isinstance(src, HF2InputSpectrum)
        f0 = bench.truth(DEVICE)["f0_hz"]
        for node, value in (("oscs/0/freq", f0 / 2), ("sigouts/0/range", 0.1),
                            ("sigouts/0/on", 1), ("sigouts/0/enables/6", 1),
                            ("sigouts/0/amplitudes/6", 0.1)):  # fmt: skip
            hf2.set(node, value)
        solved = 0
        solve = src._lines

        def counting() -> list[SpectralLine]:
            nonlocal solved
            solved += 1
            return solve()

        src._lines = counting  # type: ignore[method-assign]  # counts the solves
        first = src.lines()
        assert src.lines() == first and src.lines() == first and solved == 1
        changes = (
            lambda: hf2.set("sigouts/0/amplitudes/6", 0.05),
            lambda: hf2.set("oscs/0/freq", f0 / 2 + 3.0),
            lambda: hf2.set("zctrls/0/tamp/0/currentgain", 1e5),
            lambda: setattr(die, "rate_dps", 300.0),
            lambda: die.set_temperature(60.0),
            lambda: die.stick("test"),
        )
        seen = [first]
        for n, change in enumerate(changes, start=2):
            change()
            got = src.lines()
            assert solved == n and got == solve() and got not in seen, n
            assert src.lines() == got and solved == n
            seen.append(got)
    finally:
        bench.close()
