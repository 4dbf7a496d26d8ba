"""The AGC block: a PID holding the detected amplitude of a locked mode."""

from __future__ import annotations

import numpy as np

from labgyro.station import Station
from procedures.blocks._lock import Lock
from procedures.blocks._overload import overload_context

__all__ = [
    "start_agc",
]


def start_agc(
    station: Station,
    device_id: str,
    lock: Lock,
    electrode: str,
    *,
    vdc_v: float,
    pid: int,
    max_fraction: float = 1.0,
) -> dict[str, float]:
    """Hold the detected R at its present value with PID ``pid`` on the probe's output.

    The PID's output range is capped so that ``|Vdc| + Vac`` at the die stays within the
    interlock's limit whatever the loop does, and to ``± max_fraction`` of the present
    amplitude (a 3ω probe's motion goes as A²: a pure-AC drive near a quarter of the gap
    must not be doubled by a loop chasing a lost lock). Returns the PID settings (HF2 volts).
    """
    out = station.hf2.output_settings(lock.probe.output)
    gain = station.config.drive_gain_v_per_v(lock.probe.output)
    vac_max_hf2 = (station.die_voltage_limit_v(device_id, electrode) - abs(vdc_v)) / gain
    amp = out.amplitude_vpk
    with overload_context(station, lock.probe.output, lock.probe.input):
        rec = station.hf2.record([lock.demod], max(0.1, 20 * lock.design.tc_s))[lock.demod]
    r_now = float(np.mean(np.hypot(rec.x_v, rec.y_v)))
    half = min(amp * min(1.0, max_fraction), vac_max_hf2 - amp)
    if half <= 0 or r_now <= 0:
        raise RuntimeError(f"{device_id}: no headroom for the amplitude loop")
    # integral-only loop, about 4 decay times slow: the resonator's R follows the drive
    # amplitude with gain r/amp and one decay time's lag
    k_i = 1.0 / (lock.design.tau_s * (r_now / amp)) / 4.0
    station.hf2.loops.configure_pid(
        pid,
        input="r",
        input_channel=lock.demod,
        output=f"sigout{lock.probe.output}_amplitude",
        output_channel=station.hf2.mixer_channel(lock.probe.output),
        setpoint=r_now,
        p=0.0,
        i=k_i,
        center=amp,
        range=half,
    )
    return {"setpoint_v": r_now, "center_v": amp, "range_v": half, "i": k_i}
