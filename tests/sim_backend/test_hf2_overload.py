"""The HF2 input as an HF2 input: ADC range clipping, the overload flags, scope waves."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest

from labgyro.core import InstrumentError
from sim_backend import HF2Noise

if TYPE_CHECKING:
    from conftest import Rig, RigFactory

QUIET = HF2Noise(hf2_input_noise_v_per_rthz=1e-12, ta_voltage_noise_v_per_rthz=0.0, temp_k=0.0)


def feedthrough_rig(make_rig: RigFactory, vac_die_pk_v: float) -> Rig:
    """Cantilever-1 driven far off resonance (300 kHz): the input sees the port capacitance's
    current, ``ω C V`` times the HF2TA gain, a clean sine."""
    rig = make_rig(noise=QUIET, thermomechanical=False, frequency_noise=False)
    rig.set("oscs/0/freq", 300e3)
    rig.demod(0, tc_s=1e-3, order=4, rate_hz=2000.0)
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=vac_die_pk_v)
    rig.bench.clock.sleep(0.05)
    return rig


def test_input_clips_at_its_range_and_raises_the_overload_flag(make_rig: RigFactory) -> None:
    rig = feedthrough_rig(make_rig, 0.2)
    hf2 = rig.bench.hf2
    rig.set("sigins/0/range", 1.0)
    rig.get("status/flags/adcclip/0")  # clear the latch
    peak = hf2.input_peak_v(0)
    assert 0.01 < peak < 1.0
    z_lin = abs(rig.mean_z(0, 0.05))
    assert z_lin == pytest.approx(peak / math.sqrt(2), rel=0.02)  # rms of the sine
    assert rig.get("status/flags/adcclip/0") == 0
    # 2.2 V peak on the 1 V range: the fundamental of the clipped sine, flag set
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=0.2 * 2.2 / peak)
    rig.bench.clock.sleep(0.05)
    r = 1.0 / hf2.input_peak_v(0)
    fundamental = (2 / math.pi) * (math.asin(r) + r * math.sqrt(1 - r * r))
    z_clip = abs(rig.mean_z(0, 0.05))
    assert z_clip == pytest.approx(2.2 / math.sqrt(2) * fundamental, rel=0.02)
    assert z_clip < 1.0 / math.sqrt(2) * 1.28  # never far above the full scale
    assert rig.get("status/adc0max") == 32767
    assert rig.get("status/flags/adcclip/0") == 1
    # raising the range ends it; the flag is latched until read once more
    rig.set("sigins/0/range", 3.0)
    rig.bench.clock.sleep(0.05)
    assert rig.get("status/flags/adcclip/0") == 1
    assert rig.get("status/flags/adcclip/0") == 0
    assert abs(rig.mean_z(0, 0.05)) == pytest.approx(2.2 / math.sqrt(2), rel=0.02)


def test_a_transient_overload_is_latched_until_read(make_rig: RigFactory) -> None:
    rig = feedthrough_rig(make_rig, 0.2)
    hf2 = rig.bench.hf2
    rig.get("status/flags/adcclip/0")
    big = 0.2 * 3.0 / hf2.input_peak_v(0)
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=big)
    rig.bench.clock.sleep(0.01)
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=0.2)  # back under the range
    rig.bench.clock.sleep(0.01)
    assert rig.get("status/flags/adcclip/0") == 1
    assert rig.get("status/flags/adcclip/0") == 0


def test_the_driver_refuses_samples_of_a_clipping_input(make_rig: RigFactory) -> None:
    from zhinst.toolkit import Session

    from drivers.zurich import HF2LI

    rig = feedthrough_rig(make_rig, 0.2)
    session = Session("localhost", connection=rig.conn)  # type: ignore[arg-type]
    drv = HF2LI(session, "dev1234", clock=rig.bench.clock)
    drv.record([0], 0.05)  # under the range: data
    rig.drive(0, vdc_die_v=0.0, vac_die_pk_v=0.2 * 3.0 / rig.bench.hf2.input_peak_v(0))
    rig.bench.clock.sleep(0.02)
    with pytest.raises(InstrumentError, match="HF2 input 1 overloaded"):
        drv.record([0], 0.05)


def test_scope_wave_of_the_input_is_the_port_current_and_clips(make_rig: RigFactory) -> None:
    rig = feedthrough_rig(make_rig, 0.2)
    peak = rig.bench.hf2.input_peak_v(0)
    rig.conn.set(
        [
            ("/dev1234/scopes/0/channel", 0),
            ("/dev1234/scopes/0/time", 4),  # 13.1 MHz: 2048 samples over 156 µs
            ("/dev1234/scopes/0/trigchannel", 0),
            ("/dev1234/scopes/0/triglevel", 0),
            ("/dev1234/scopes/0/enable", 1),
        ]
    )
    rig.conn.subscribe("/dev1234/scopes/0/wave")
    rig.bench.clock.sleep(0.01)
    shots = rig.conn.poll(0.0, 10, 0, True)["/dev1234/scopes/0/wave"]
    assert shots
    wave = shots[0]["wave"][0]
    assert wave.size == shots[0]["totalsamples"] == 2048
    assert np.max(np.abs(wave)) == pytest.approx(peak, rel=0.01)
    assert wave[0] == pytest.approx(0.0, abs=0.05 * peak)  # triggered on the rising zero
    spec = np.abs(np.fft.rfft(wave * np.hanning(wave.size)))
    f_peak = np.argmax(spec) / (wave.size * shots[0]["dt"])
    assert f_peak == pytest.approx(300e3, rel=0.02)
    rig.set("sigins/0/range", 0.5 * peak)
    rig.bench.clock.sleep(0.01)
    clipped = rig.conn.poll(0.0, 10, 0, True)["/dev1234/scopes/0/wave"][0]["wave"][0]
    assert np.max(np.abs(clipped)) == pytest.approx(0.5 * peak, rel=1e-9)
    rig.conn.unsubscribe("/dev1234/scopes/0/wave")


def test_scope_module_records_and_fft(make_rig: RigFactory) -> None:
    rig = feedthrough_rig(make_rig, 0.2)
    rig.conn.set([("/dev1234/scopes/0/channel", 2), ("/dev1234/scopes/0/time", 4)])
    sm = rig.conn.scopeModule()
    sm.set("mode", 3)
    sm.subscribe("/dev1234/scopes/0/wave")
    sm.execute()
    rig.set("scopes/0/enable", 1)
    rig.bench.clock.sleep(0.02)
    assert sm.getInt("records") >= 5
    rec = sm.read(True)["/dev1234/scopes/0/wave"][-1][0]
    spec = rec["wave"][0]
    f = np.argmax(spec) * rec["dt"]
    assert f == pytest.approx(300e3, rel=0.02)  # the output's own sine, 0.2/50 V peak
    assert spec.max() == pytest.approx(0.2 / 50.0, rel=0.05)
