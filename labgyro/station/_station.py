"""The station: the instruments of one bench, their limits, and their safe state.

A :class:`Station` is built from a validated station file (the real bench) or from a
:class:`sim_backend.SimBench` (the simulated bench) — this module is the only place in the
core that knows the difference. Procedures get a station and use its drivers, its clock and
:meth:`Station.set_drive`, which states voltages *at the die* and enforces the interlock
before anything is written.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from drivers.aerotech import Soloist, SoloistCommands, SoloistSafeStateError
from drivers.ika import HotPlate
from drivers.keysight import N9010A
from drivers.zurich import HF2LI, HF2TA, OutputSettings
from labgyro.catalog import CatalogError, DeviceSpec, device
from labgyro.core import Clock, InterlockError, StationConfigError, WallClock
from labgyro.station._config import (
    StationConfig,
    WiringConfig,
    dump_station_config,
    load_station_config,
    parse_station_config,
)

if TYPE_CHECKING:
    from zhinst.toolkit import Session

__all__ = ["Station"]


class Station:
    """The bench a procedure runs on.

    Parameters
    ----------
    config : StationConfig
        The validated station description.
    clock : Clock
        The clock every wait goes through.
    hf2 : HF2LI
        The connected lock-in.
    hf2ta : HF2TA or None
        Its current amplifier, when the station has one.
    simulation : object, optional
        The simulated bench behind the instruments (None on a real bench).
    table : Soloist or None
        The rate table's connected Soloist controller (station file section
        ``instruments.soloist``), or None when the bench has no rate table.
    plate : HotPlate or None
        The hot plate's driver, link open (station file section ``instruments.hotplate``),
        or None when the bench has none. Its safe state is *heater off*.
    spectrum : N9010A or None
        The spectrum analyzer, VISA session open (station file section
        ``instruments.spectrum_analyzer``), or None. Its safe state is *continuous sweep*.
    """

    def __init__(
        self,
        config: StationConfig,
        *,
        clock: Clock,
        hf2: HF2LI,
        hf2ta: HF2TA | None,
        simulation: Any = None,
        source: str = "<station>",
        table: Soloist | None = None,
        plate: HotPlate | None = None,
        spectrum: N9010A | None = None,
    ) -> None:
        self.config = config
        self.spectrum = spectrum
        self.clock = clock
        self.hf2 = hf2
        self.hf2ta = hf2ta
        self.simulation = simulation
        self.source = source
        self.table = table
        self.plate = plate
        #: Notes of the last table safe state that ended safe (failed steps, active fault).
        self.table_safe_state_notes: list[str] = []

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _check_catalog(config: StationConfig, source: str) -> None:
        for i, w in enumerate(config.wiring):
            try:
                device(w.device)
            except CatalogError as exc:
                raise StationConfigError(source, f"wiring[{i}].device", str(exc)) from None

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> Station:
        """Load and validate a station file, then connect to the real instruments."""
        cfg = load_station_config(path)
        return cls.connect(cfg, source=os.fspath(path))

    @classmethod
    def connect(
        cls, config: StationConfig, *, clock: Clock | None = None, source: str = "<station>"
    ) -> Station:
        """Connect to the real bench described by ``config`` (HF2 data server from the file)."""
        cls._check_catalog(config, source)
        clk = clock or WallClock()
        h = config.instruments.hf2li
        hf2 = HF2LI.open(
            h.host,
            h.port,
            h.serial,
            clock=clk,
            interface=h.interface,
            required_options=h.options,
        )
        ta = HF2TA(hf2, h.hf2ta_zctrl) if h.hf2ta_zctrl is not None else None
        table = cls._open_table(config, clk)
        plate = cls._open_plate(config, clk)
        spectrum = cls._open_spectrum(config, clk)
        return cls(
            config,
            clock=clk,
            hf2=hf2,
            hf2ta=ta,
            source=source,
            table=table,
            plate=plate,
            spectrum=spectrum,
        )

    @staticmethod
    def _open_spectrum(config: StationConfig, clock: Clock) -> N9010A | None:
        """Open the spectrum analyzer's VISA session when the station has one (nothing sent)."""
        a = config.instruments.spectrum_analyzer
        if a is None:
            return None
        return N9010A.open(
            a.resource, clock=clock, timeout_s=a.timeout_s, sweep_timeout_s=a.sweep_timeout_s
        )

    @staticmethod
    def _open_plate(config: StationConfig, clock: Clock) -> HotPlate | None:
        """Open the hot plate's serial link when the station has one (nothing is sent)."""
        h = config.instruments.hotplate
        if h is None:
            return None
        return HotPlate(
            h.url,
            max_temp_c=h.max_temp_c,
            baudrate=h.baudrate,
            bytesize=h.bytesize,
            parity=h.parity,
            stopbits=h.stopbits,
            timeout_s=h.timeout_s,
            retries=h.retries,
            clock=clock,
        ).open()

    @staticmethod
    def _open_table(config: StationConfig, clock: Clock) -> Soloist | None:
        """Connect the rate table's Soloist when the station has one (nothing is sent)."""
        s = config.instruments.soloist
        if s is None:
            return None
        given = s.commands.given()
        commands = SoloistCommands(**given) if given else None
        return Soloist.open(
            s.address,
            clock=clock,
            max_rate_dps=s.max_rate_dps,
            max_accel_dps2=s.max_accel_dps2,
            accel_dps2=s.accel_dps2,
            commands=commands,
            timeout_s=s.timeout_s,
            query_retries=s.query_retries,
            baudrate=s.baudrate,
        )

    @classmethod
    def from_session(
        cls,
        config: StationConfig,
        session: Session,
        *,
        clock: Clock,
        simulation: Any = None,
        source: str = "<station>",
    ) -> Station:
        """Build the station over an existing toolkit session (used for the simulated bench)."""
        cls._check_catalog(config, source)
        h = config.instruments.hf2li
        hf2 = HF2LI(
            session, h.serial, clock=clock, interface=h.interface, required_options=h.options
        )
        ta = HF2TA(hf2, h.hf2ta_zctrl) if h.hf2ta_zctrl is not None else None
        table = cls._open_table(config, clock)
        plate = cls._open_plate(config, clock)
        spectrum = cls._open_spectrum(config, clock)
        return cls(
            config,
            clock=clock,
            hf2=hf2,
            hf2ta=ta,
            simulation=simulation,
            source=source,
            table=table,
            plate=plate,
            spectrum=spectrum,
        )

    @classmethod
    def simulated(
        cls,
        devices: Sequence[str],
        *,
        seed: int | None = 0,
        realtime: bool = False,
        q_state: str = "initial",
        table: bool = False,
        hotplate: bool = False,
        hotplate_options: dict[str, Any] | None = None,
        spectrum: bool = False,
        readout_noise: bool = True,
        hf2_options: Sequence[str] = ("PLL", "PID"),
    ) -> Station:
        """A station on a fresh simulated bench with ``devices`` wired to outputs/inputs 0, 1.

        ``hf2_options`` are the simulated HF2LI's installed options (add ``"MF"`` for the
        multi-frequency routing a circular drive needs).

        ``readout_noise=False`` removes the detection chain's and the thermomechanical noise
        (the dies keep their own frequency noise): what the dies' noise model alone gives.

        The real zhinst-toolkit runs on top of the simulated data server connection. With
        ``table`` the dies sit on the simulated rate table, reached by :attr:`table` (the
        Soloist driver over loopback TCP). With ``hotplate`` the dies sit on the simulated
        hot plate, reached by :attr:`plate` (the NAMUR driver over ``socket://``), whose die
        temperature drives their f(T) and Q(T); ``hotplate_options`` are passed to
        :class:`sim_backend.ika.HotPlateThermal` (heating rate, lags, safety dial ...).
        With ``spectrum`` the first die's HF2 input is also seen by the simulated N9010A,
        reached by :attr:`spectrum` (the pyvisa driver over loopback TCP).
        """
        for d in devices:
            device(d)  # clear error naming the known devices, before building anything
        from zhinst.toolkit import Session

        from sim_backend import SimBench  # the one place the core meets the simulator

        quiet: dict[str, Any] = {}
        if not readout_noise:
            from sim_backend import HF2Noise

            quiet = {
                "noise": HF2Noise(
                    hf2_input_noise_v_per_rthz=0.0, ta_voltage_noise_v_per_rthz=0.0, temp_k=1e-12
                ),
                "thermomechanical": False,
            }
        bench = SimBench(
            devices,
            seed=seed,
            realtime=realtime,
            q_state=q_state,
            table=table,
            hotplate=hotplate,
            hotplate_options=hotplate_options,
            spectrum=spectrum,
            hf2_options=hf2_options,
            **quiet,
        )
        cfg = parse_station_config(bench.station_config(), source="<simulated bench>")
        # the simulated connection is duck-typed to zhinst.core.ziDAQServer
        conn: Any = bench.hf2_connection()
        session = Session("localhost", connection=conn)
        return cls.from_session(
            cfg, session, clock=bench.clock, simulation=bench, source="<simulated bench>"
        )

    # ------------------------------------------------------------------ wiring and limits
    @property
    def is_simulated(self) -> bool:
        """True on the simulated bench."""
        return self.simulation is not None

    def wiring(self, device_id: str) -> WiringConfig:
        """Where ``device_id`` is wired; an error listing the wired devices otherwise."""
        for w in self.config.wiring:
            if w.device == device_id:
                return w
        wired = ", ".join(w.device for w in self.config.wiring)
        raise StationConfigError(
            self.source, "wiring", f"device {device_id!r} is not on this station (wired: {wired})"
        )

    def device_spec(self, device_id: str) -> DeviceSpec:
        """Catalog entry of a wired device."""
        self.wiring(device_id)
        return device(device_id)

    def electrode_output(self, device_id: str, electrode: str = "bottom") -> int:
        """HF2 output wired to a die's ``bottom`` (drive) or ``side`` (sense) electrode."""
        w = self.wiring(device_id)
        if electrode == "bottom":
            return w.drive_output
        if electrode == "side" and w.sense_output is not None:
            return w.sense_output
        raise StationConfigError(
            self.source,
            "wiring",
            f"{device_id}: no HF2 output on its {electrode!r} electrode "
            "(drive_output = bottom, sense_output = side)",
        )

    def drive_gain_v_per_v(self, device_id: str, electrode: str = "bottom") -> float:
        """Gain between the HF2 output and the electrode (the Tabor's, or 1)."""
        return self.config.drive_gain_v_per_v(self.electrode_output(device_id, electrode))

    def die_voltage_limit_v(self, device_id: str, electrode: str = "bottom") -> float:
        """Largest peak voltage allowed at an electrode of the die.

        The smallest of: pull-in × margin (station ``limits.die_voltage_margin``; the
        catalog's pull-in is the drive mode's and is applied to both electrodes, which is
        conservative for the stiffer sidewall gap), the station's absolute cap, the Tabor's
        maximum output when the electrode is behind it, and the HF2's own 10 V range times
        the stage gain.
        """
        spec = self.device_spec(device_id)
        lim = self.config.limits
        limits = [spec.pull_in_v * lim.die_voltage_margin]
        if lim.max_die_voltage_v is not None:
            limits.append(lim.max_die_voltage_v)
        out = self.electrode_output(device_id, electrode)
        gain = self.config.drive_gain_v_per_v(out)
        tabor = self.config.instruments.tabor
        if tabor is not None and out in tabor.hf2_outputs:
            limits.append(tabor.max_output_v)
        limits.append(10.0 * gain)
        return min(limits)

    def check_drive(
        self, device_id: str, *, vdc_v: float, vac_pk_v: float, electrode: str = "bottom"
    ) -> None:
        """Raise :class:`InterlockError` if the drive would exceed the die's limit."""
        if not (math.isfinite(vdc_v) and math.isfinite(vac_pk_v)) or vac_pk_v < 0:
            raise InterlockError(
                f"{device_id}: drive must be finite with a non-negative amplitude "
                f"(got Vdc={vdc_v}, Vac={vac_pk_v})"
            )
        peak = abs(vdc_v) + vac_pk_v
        limit = self.die_voltage_limit_v(device_id, electrode)
        if peak > limit * (1 + 1e-12):
            spec = self.device_spec(device_id)
            raise InterlockError(
                f"{device_id} ({electrode} electrode): |Vdc| + Vac = {peak:.4g} V at the die "
                f"exceeds its limit "
                f"{limit:.4g} V (pull-in {spec.pull_in_v:g} V x margin "
                f"{self.config.limits.die_voltage_margin:g}, station caps included); "
                "nothing was sent"
            )

    def set_drive(
        self,
        device_id: str,
        *,
        vdc_v: float,
        vac_pk_v: float,
        on: bool = True,
        electrode: str = "bottom",
    ) -> OutputSettings:
        """Drive an electrode with ``vdc_v`` + ``vac_pk_v`` (volts at the die), after the
        interlock; nothing is written when it refuses."""
        self.check_drive(device_id, vdc_v=vdc_v, vac_pk_v=vac_pk_v, electrode=electrode)
        out = self.electrode_output(device_id, electrode)
        gain = self.config.drive_gain_v_per_v(out)
        return self.hf2.configure_output(
            out, amplitude_vpk=vac_pk_v / gain, offset_v=vdc_v / gain, on=on
        )

    # ------------------------------------------------------------------ safety and records
    def safe_state(self) -> dict[str, str | None]:
        """Every instrument to its safe state; never raises.

        Returns
        -------
        dict
            Instrument name -> None when made safe, else what went wrong.
        """
        out: dict[str, str | None] = {}
        try:
            self.hf2.safe_state()
            out[self.hf2.name] = None
        except Exception as exc:  # record, never raise: the other instruments come next
            out[self.hf2.name] = f"{type(exc).__name__}: {exc}"
        if self.config.instruments.tabor is not None:
            out["tabor"] = None  # passive stage: safe once its HF2 input is at zero
            if out[self.hf2.name] is not None:
                out["tabor"] = "its HF2 output could not be confirmed at zero"
        if self.table is not None:
            # decelerate to rest at the station's ramp rate, disable, read back; steps that
            # failed on a table that ended safe (and an active fault) are kept as notes
            try:
                self.table_safe_state_notes = self.table.safe_state()
                out[self.table.name] = None
            except SoloistSafeStateError as exc:
                out[self.table.name] = "; ".join(exc.problems)
            except Exception as exc:
                out[self.table.name] = f"{type(exc).__name__}: {exc}"
        if self.plate is not None:
            # heater off (STOP_1, retried and reconnected by the driver); NAMUR writes are
            # not acknowledged, so "safe" means STOP_1 was written
            try:
                self.plate.safe_state()
                out[self.plate.name] = None
            except Exception as exc:
                out[self.plate.name] = f"{type(exc).__name__}: {exc}"
        if self.spectrum is not None:
            # continuous sweep back on: the analyzer drives nothing, nothing else to undo
            try:
                self.spectrum.safe_state()
                out[self.spectrum.name] = None
            except Exception as exc:
                out[self.spectrum.name] = f"{type(exc).__name__}: {exc}"
        return out

    def snapshot(self) -> dict[str, Any]:
        """Station description plus every instrument setting, in plain types."""
        snap: dict[str, Any] = {
            "station": dump_station_config(self.config),
            "simulated": self.is_simulated,
            self.hf2.name: self.hf2.snapshot(),
        }
        if self.hf2ta is not None:
            snap[self.hf2ta.name] = self.hf2ta.snapshot()
        if self.table is not None:
            snap[self.table.name] = self.table.snapshot()
        if self.plate is not None:
            try:
                snap[self.plate.name] = self.plate.snapshot()
            except Exception as exc:  # a plate that does not answer must not stop the record
                snap[self.plate.name] = {
                    "url": self.plate.url,
                    "max_temp_c": self.plate.max_temp_c,
                    "error": f"{type(exc).__name__}: {exc}",
                }
        if self.spectrum is not None:
            snap[self.spectrum.name] = self.spectrum.snapshot()  # failed reads under "errors"
        if self.simulation is not None:
            snap["simulation"] = {"seed": getattr(self.simulation, "seed", None)}
        return snap

    def simulation_truth(self, device_id: str) -> dict[str, float] | None:
        """The simulated bench's knowledge of a die (None on a real bench)."""
        if self.simulation is None:
            return None
        truth: dict[str, float] = self.simulation.truth(device_id)
        return truth
