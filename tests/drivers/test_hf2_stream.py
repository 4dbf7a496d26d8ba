"""A subscription held over many polls and the tracking poll's flags in one ``get``: the
server calls they make (fewer round trips than a record or a read per window), and the same
samples and values as the per-window calls they replace."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

from labgyro import InstrumentError
from tests.drivers.conftest import make_rig

if TYPE_CHECKING:
    from tests.drivers.conftest import DriverRig


def _two_demods(drv: DriverRig) -> None:
    drv.hf2.configure_output(0, amplitude_vpk=0.002, offset_v=0.2, range_v=1.0)
    drv.hf2.configure_demod(0, input=0, osc=0, tc_s=1e-3, rate_hz=1000.0)
    drv.hf2.configure_demod(3, input=1, osc=1, tc_s=1e-3, rate_hz=500.0)


def test_a_subscription_subscribes_once_and_polls_every_window(drv: DriverRig) -> None:
    _two_demods(drv)
    drv.clear()
    windows = []
    with drv.hf2.stream([0, 3]) as sub:
        for _ in range(5):
            windows.append(sub.poll(0.1))
        assert sub.is_open
    names = [c[0] for c in drv.conn.calls]
    assert names.count("subscribe") == 2 and names.count("unsubscribe") == 2
    assert names.count("sync") == 1 and names.count("poll") == 5
    assert names.index("sync") < names.index("poll")  # older samples dropped first
    assert all(not d.listeners for d in drv.bench.hf2.demods)  # unsubscribed at the end
    t0 = np.concatenate([w[0].time_s for w in windows])
    t3 = np.concatenate([w[3].time_s for w in windows])
    assert [w[0].time_s.size for w in windows] == [100] * 5
    assert [w[3].time_s.size for w in windows] == [50] * 5
    np.testing.assert_allclose(np.diff(t0), 1e-3, atol=1e-8)  # no gap between windows
    np.testing.assert_allclose(np.diff(t3), 2e-3, atol=1e-8)


def test_a_subscription_gives_the_samples_of_records_per_window(drv: DriverRig) -> None:
    """Same seed, same windows: a record per window and one subscription give equal data."""
    other = make_rig()  # a second bench, same seed
    for rig in (drv, other):
        _two_demods(rig)
    with drv.hf2.stream([0, 3]) as sub:
        held = [sub.poll(0.1) for _ in range(3)]
    each = [other.hf2.record([0, 3], 0.1, poll_s=0.1) for _ in range(3)]
    for a, b in zip(held, each, strict=True):
        for d in (0, 3):
            np.testing.assert_array_equal(a[d].time_s, b[d].time_s)
            np.testing.assert_array_equal(a[d].x_v, b[d].x_v)
            np.testing.assert_array_equal(a[d].freq_hz, b[d].freq_hz)


def test_a_subscription_checks_the_overload_of_every_window(drv: DriverRig) -> None:
    _two_demods(drv)
    with drv.hf2.stream([0]) as sub:
        sub.poll(0.05)
        drv.conn.inject_fault("input_overload", input=0)
        with pytest.raises(InstrumentError, match="input overload") as exc:
            sub.poll(0.05)
        assert exc.value.command == "sigins/0"
        assert not sub.is_open  # a failed poll unsubscribes
        with pytest.raises(RuntimeError, match="not subscribed"):
            sub.poll(0.05)
    assert not any(d.listeners for d in drv.bench.hf2.demods)


def test_a_subscription_refuses_an_empty_window(drv: DriverRig) -> None:
    _two_demods(drv)
    with drv.hf2.stream([0]) as sub, pytest.raises(ValueError, match="duration"):
        sub.poll(0.0)


def test_poll_status_is_one_get_with_the_single_reads_values(drv: DriverRig) -> None:
    _two_demods(drv)
    drv.hf2.loops.configure_pll(
        0, input=0, center_hz=40174.1, range_hz=50.0, p_hz_per_deg=1.5,
        i_hz2_per_deg=20.0, tc_s=1e-3, setpoint_deg=-90.0, harmonic=1,
    )  # fmt: skip
    drv.conn.inject_fault("input_overload", input=1)
    drv.clear()
    status, over = drv.hf2.loops.poll_status([0], [0, 1])
    serial = drv.bench.hf2_serial
    assert drv.conn.calls == [
        (
            "get",
            (
                f"/{serial}/plls/0/locked,/{serial}/plls/0/freqdelta,/{serial}/plls/0/error,"
                f"/{serial}/status/flags/adcclip/0,/{serial}/status/flags/adcclip/1",
            ),
        )
    ]
    assert over == [1]
    single = drv.hf2.loops.pll_status(0)
    assert status == [single]  # nothing moved in between: the same values
    drv.conn.clear_faults()
    drv.hf2.input_overloaded(1)  # the latch was read: cleared once the input is back
    assert drv.hf2.loops.poll_status([0], [1])[1] == []
    # the next poll sends the same query (kept by the driver's one HF2Loops), other
    # PLLs and inputs their own
    drv.clear()
    assert drv.hf2.loops is drv.hf2.loops
    drv.hf2.loops.poll_status([0], [0, 1])
    drv.hf2.loops.poll_status([0], [])
    assert [c[1][0] for c in drv.conn.calls] == [
        f"/{serial}/plls/0/locked,/{serial}/plls/0/freqdelta,/{serial}/plls/0/error,"
        f"/{serial}/status/flags/adcclip/0,/{serial}/status/flags/adcclip/1",
        f"/{serial}/plls/0/locked,/{serial}/plls/0/freqdelta,/{serial}/plls/0/error",
    ]


def test_poll_status_refuses_an_input_the_hf2_has_not(drv: DriverRig) -> None:
    drv.clear()
    with pytest.raises(ValueError, match="signal input index"):
        drv.hf2.loops.poll_status([0], [2])
    assert drv.conn.calls == []
