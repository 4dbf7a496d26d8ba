"""The simulated bench: one clock, the simulated instruments, the dies wired to them."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from labgyro._clock import Clock, SimClock, WallClock
from labgyro.catalog import device
from sim_backend._fnoise import FrequencyNoise, gyro_noise_spec
from sim_backend._gyro import dominant_amplitudes
from sim_backend._gyro_params import GyroParams
from sim_backend._gyrodie import GyroDie
from sim_backend.zi import HF2Noise, SimHF2Connection, SimHF2LI, TaborStage
from sim_backend.zi._hf2 import Attachment

__all__ = ["SimBench"]


class SimBench:
    """A simulated lab bench with thesis dies wired to the HF2LI.

    Wiring: with one device, its bottom (drive-mode) electrode is on HF2 output 0, its
    sidewall (sense-mode) electrode on output 1, both through the Tabor stage, and its
    current on input 0 through HF2TA channel 0. With two devices (the thesis's thermal setup)
    device ``i`` has its bottom electrode on output ``i`` and its current on input ``i``.

    Parameters
    ----------
    devices : sequence of str
        Catalog ids (one or two).
    seed : int or None
        Seed of every random process of the bench; the same seed gives the same run.
    realtime : bool
        Follow the wall clock instead of simulated time (``labgyro sim serve``, demos).
    q_state : {"initial", "aged"}
        Which of the catalog's Q values the dies have.
    tabor : TaborStage
        Gain and maximum output of the simulated Tabor 9400.
    noise : HF2Noise
        Electronic noise of the detection chain.
    thermomechanical : bool
        Include the dies' thermomechanical noise.
    frequency_noise : bool
        Give each mode the frequency noise (white, flicker and random-walk FM) whose Allan
        deviation has the catalog's bias-instability feature (thesis 5.5), where the catalog
        has one; the scale factor is κ/360 Hz per °/s per mode.
    """

    def __init__(
        self,
        devices: Sequence[str] = ("cantilever-1",),
        seed: int | None = 0,
        *,
        realtime: bool = False,
        q_state: str = "initial",
        tabor: TaborStage | None = None,
        noise: HF2Noise | None = None,
        serial: str = "dev1234",
        thermomechanical: bool = True,
        frequency_noise: bool = True,
    ) -> None:
        devices = list(devices)
        if not devices:
            raise ValueError("SimBench needs at least one device")
        if len(devices) > 2:
            raise ValueError(f"the HF2LI has two output/input pairs; got {len(devices)} devices")
        if len(set(devices)) != len(devices):
            raise ValueError(f"each device can be wired once: {devices}")
        self.clock: Clock = WallClock() if realtime else SimClock()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.tabor = tabor or TaborStage()
        self.q_state = q_state
        self.dies: dict[str, GyroDie] = {}
        for d in devices:
            spec = device(d)
            params = GyroParams.from_catalog(spec, q_state=q_state)
            fnoise: dict[str, FrequencyNoise] = {}
            if frequency_noise and spec.noise is not None:
                sf = params.angular_gain / 360.0
                for axis, mode in (("z", params.drive), ("x", params.sense)):
                    fspec = gyro_noise_spec(
                        bias_instability_deg_per_h=spec.noise["bias_instability_deg_per_h"],
                        tau_bi_s=spec.noise["bias_instability_tau_s"],
                        f0_hz=mode.f0_hz,
                        scale_factor_hz_per_dps=sf,
                    )
                    fnoise[axis] = FrequencyNoise(fspec, self.rng)
            self.dies[d] = GyroDie(
                params,
                thermal=spec.thermal,
                noise=fnoise,
                thermomechanical=thermomechanical,
            )
        self.hf2 = SimHF2LI(
            clock=self.clock, rng=self.rng, serial=serial, noise=noise or HF2Noise()
        )
        self.wiring: dict[str, dict[str, Any]] = {}
        for i, (dev_id, die) in enumerate(self.dies.items()):
            electrodes = {"bottom": i} if len(self.dies) > 1 else {"bottom": 0, "side": 1}
            self.hf2.attach(die, electrodes=electrodes, input=i, tabor=self.tabor)
            self.wiring[dev_id] = {"electrodes": electrodes, "input": i}
        self._connection: SimHF2Connection | None = None

    @property
    def hf2_serial(self) -> str:
        """Serial of the simulated HF2LI (``dev1234``)."""
        return self.hf2.serial

    def hf2_connection(self) -> SimHF2Connection:
        """The ``ziDAQServer``-shaped connection to give ``zhinst.toolkit.Session``."""
        if self._connection is None:
            self._connection = SimHF2Connection(self.hf2)
        return self._connection

    def station_config(self) -> dict[str, Any]:
        """A station-file mapping describing this bench (validated like a real one)."""
        outputs = sorted(o for w in self.wiring.values() for o in w["electrodes"].values())
        wiring = []
        for d, w in self.wiring.items():
            entry: dict[str, Any] = {
                "device": d,
                "drive_output": w["electrodes"]["bottom"],
                "sense_input": w["input"],
            }
            if "side" in w["electrodes"]:
                entry["sense_output"] = w["electrodes"]["side"]
            wiring.append(entry)
        return {
            "name": "simulated-bench",
            "instruments": {
                "hf2li": {
                    "host": "localhost",
                    "port": 8005,
                    "serial": self.hf2_serial,
                    "interface": "USB",
                    "options": list(self.hf2.options),
                    "hf2ta_zctrl": self.hf2.hf2ta_zctrl,
                },
                "tabor": {
                    "gain_v_per_v": self.tabor.gain_v_per_v,
                    "max_output_v": self.tabor.max_output_v,
                    "hf2_outputs": outputs,
                },
            },
            "wiring": wiring,
            "limits": {"die_voltage_margin": 0.8},
        }

    # ------------------------------------------------------------------ bench controls
    def _attachment(self, device_id: str) -> Attachment:
        die = self.dies[device_id]
        return next(a for a in self.hf2.attachments if a.die is die)

    def set_rate(self, device_id: str | None, rate_dps: float) -> None:
        """Rotation rate seen by a die (all dies when ``device_id`` is None), °/s."""
        self.hf2.advance()
        for d, die in self.dies.items():
            if device_id is None or d == device_id:
                die.rate_dps = float(rate_dps)

    def set_die_temperature(self, device_id: str | None, temp_c: float) -> None:
        """Die temperature (all dies when ``device_id`` is None), °C."""
        self.hf2.advance()
        for d, die in self.dies.items():
            if device_id is None or d == device_id:
                die.set_temperature(temp_c)

    def reset_device(self, device_id: str) -> None:
        """Free a die that stuck after pull-in or contact (what a probe-station reset does)."""
        self.hf2.advance()
        self.dies[device_id].reset()

    def truth(self, device_id: str) -> dict[str, Any]:
        """What the simulator knows about a die under its present drive (for validation).

        Returns the natural frequencies of the coupled modes under the present drive (with
        electrostatic softening) and rate — where a resonance fit finds them — and their
        free-decay (damped) frequencies, their Q, the mechanical values, the port capacitance
        of each electrode and the contact state.
        """
        die = self.dies[device_id]
        att = self._attachment(device_id)
        self.hf2.advance()
        drives = self.hf2.die_drives(att)
        m = die.model
        p = m.params
        f_drive, f_sense = m.mode_frequencies_hz(drives, die.rate_dps)
        fd_damped, fs_damped = m.mode_frequencies_hz(drives, die.rate_dps, damped=True)
        u_static, _ = m.static_state(drives, contact=die.contact)
        dk = m.amplitude_springs(drives, u_static, dominant_amplitudes(die.x))
        fd_bent, fs_bent = m.mode_frequencies_hz(drives, die.rate_dps, amplitude_springs=dk)
        fz, fx = p.drive.f0_hz, p.sense.f0_hz
        bottom = drives.get("bottom")
        return {
            "f0_hz": f_drive,
            "f_drive_hz": f_drive,
            "f_sense_hz": f_sense,
            "f_drive_damped_hz": fd_damped,
            # with the amplitude-dependent spring of the present motion (a bent resonance)
            "f_drive_bent_hz": fd_bent,
            "f_sense_bent_hz": fs_bent,
            "f_sense_damped_hz": fs_damped,
            "f0_mechanical_hz": fz,
            "f_sense_mechanical_hz": fx,
            # damping c = m ω0/Q is fixed, so a softened mode has Q_eff = Q ω_eff/ω0
            "q": p.drive.q * f_drive / fz,
            "q_sense": p.sense.q * f_sense / fx,
            "q_mechanical": p.drive.q,
            "port_capacitance_f": p.bottom.port_capacitance_f,
            "port_capacitance_side_f": p.side.port_capacitance_f,
            "vdc_at_die_v": bottom.vdc_v if bottom else 0.0,
            "vac_at_die_pk_v": bottom.vac_pk_v if bottom else 0.0,
            "static_pull_in_v": p.static_pull_in_v("bottom"),
            "rate_dps": die.rate_dps,
            "temp_c": die.temp_c,
            "contact": die.contact,
        }
