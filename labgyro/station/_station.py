"""The station: the instruments of one bench, their limits, and their safe state.

A :class:`Station` is built from a validated station file: every registered instrument kind
(:mod:`labgyro.station._instruments`) whose section the file gives is opened, and the
station's snapshot, safe state and close loop over them. Procedures get a station and use its
drivers, its clock and :meth:`Station.set_drive`, which states voltages *at the die* and
enforces the interlock before anything is written. The simulated bench builds its station in
:mod:`sim_backend`; nothing here knows about it.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Mapping
from types import TracebackType
from typing import TYPE_CHECKING, Any

from drivers.aerotech import Soloist
from drivers.ika import HotPlate
from drivers.keysight import N9010A
from drivers.zurich import HF2LI, HF2TA, OutputSettings
from labgyro.catalog import CatalogError, DeviceSpec, device
from labgyro.core import Clock, InterlockError, StationConfigError, WallClock
from labgyro.run import RunSubscriber
from labgyro.station._bench_instruments import HF2Instrument, SoloistInstrument  # registers
from labgyro.station._instruments import (
    Instrument,
    OpenContext,
    SafeStateError,
    instrument_kinds,
)

if TYPE_CHECKING:  # the station-file schema (pydantic) is imported where a file is read
    from zhinst.toolkit import Session

    from labgyro.station._config import StationConfig, WiringConfig

__all__ = ["Station"]

_log = logging.getLogger(__name__)


class Station:
    """The bench a procedure runs on.

    Parameters
    ----------
    config : StationConfig
        The validated station description.
    clock : Clock
        The clock every wait goes through.
    instruments : Mapping[str, Instrument]
        The open instruments by kind name (registration order), the HF2LI (``hf2li``)
        among them.
    source : str
        Where the description came from (in error messages).

    Attributes
    ----------
    instruments : Mapping[str, Instrument]
        The open instruments; :meth:`snapshot`, :meth:`safe_state` and :meth:`close` loop
        over them.
    run_subscribers : list
        Run subscribers (``labgyro.run.RunSubscriber``) that procedures attach to every run
        they open on this station (e.g. the simulated bench's truth recorder).

    A station is a context manager: leaving the ``with`` block closes it (not the safe
    state: that is the run's).
    """

    def __init__(
        self,
        config: StationConfig,
        *,
        clock: Clock,
        instruments: Mapping[str, Instrument],
        source: str = "<station>",
    ) -> None:
        if "hf2li" not in instruments:
            raise ValueError("a station needs its HF2LI (instrument 'hf2li')")
        self.config = config
        self.clock = clock
        self.source = source
        self._instruments = dict(instruments)
        self.run_subscribers: list[RunSubscriber] = []

    # ------------------------------------------------------------------ instruments
    @property
    def instruments(self) -> Mapping[str, Instrument]:
        """The open instruments by kind name, in registration order."""
        return self._instruments

    def _driver(self, kind: str) -> Any:
        inst = self._instruments.get(kind)
        return None if inst is None else inst.driver

    @property
    def hf2(self) -> HF2LI:
        """The connected lock-in."""
        hf2: HF2LI = self._instruments["hf2li"].driver
        return hf2

    @property
    def hf2ta(self) -> HF2TA | None:
        """Its current amplifier, when the station has one."""
        ta: HF2TA | None = self._driver("hf2ta")
        return ta

    @property
    def table(self) -> Soloist | None:
        """The rate table's Soloist (station file ``instruments.soloist``), or None."""
        table: Soloist | None = self._driver("soloist")
        return table

    @property
    def plate(self) -> HotPlate | None:
        """The hot plate's driver, link open (``instruments.hotplate``), or None.

        Its safe state is *heater off*."""
        plate: HotPlate | None = self._driver("hotplate")
        return plate

    @property
    def spectrum(self) -> N9010A | None:
        """The spectrum analyzer, VISA session open (``instruments.spectrum_analyzer``), or
        None. Its safe state is *continuous sweep*."""
        spectrum: N9010A | None = self._driver("spectrum")
        return spectrum

    @property
    def table_safe_state_notes(self) -> list[str]:
        """Notes of the last table safe state that ended safe (failed steps, active fault)."""
        table = self._instruments.get("soloist")
        return list(table.notes) if isinstance(table, SoloistInstrument) else []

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
        from labgyro.station._config import load_station_config

        cfg = load_station_config(path)
        return cls.connect(cfg, source=os.fspath(path))

    @staticmethod
    def open_instruments(
        config: StationConfig, clock: Clock, given: Mapping[str, Instrument] | None = None
    ) -> dict[str, Instrument]:
        """Open every registered kind whose section ``config`` gives (nothing is sent that
        changes an instrument's state); ``given`` instruments are taken as they are.

        When one fails to open, those opened before it are closed and the error raised.
        """
        opened: dict[str, Instrument] = {}
        try:
            for kind in instrument_kinds():
                if given is not None and kind.name in given:
                    opened[kind.name] = given[kind.name]
                    continue
                section = getattr(config.instruments, kind.section, None)
                if section is None:
                    continue
                inst = kind.open(section, OpenContext(clock, config, dict(opened)))
                if inst is not None:
                    opened[kind.name] = inst
        except BaseException:
            _close_all(opened)
            raise
        return opened

    @classmethod
    def connect(
        cls,
        config: StationConfig,
        *,
        clock: Clock | None = None,
        source: str = "<station>",
        given: Mapping[str, Instrument] | None = None,
    ) -> Station:
        """Connect to the bench described by ``config`` (every registered instrument whose
        section it gives; ``given`` ones, already open, are used as they are)."""
        cls._check_catalog(config, source)
        clk = clock or WallClock()
        instruments = cls.open_instruments(config, clk, given)
        return cls(config, clock=clk, instruments=instruments, source=source)

    @classmethod
    def from_session(
        cls,
        config: StationConfig,
        session: Session,
        *,
        clock: Clock,
        source: str = "<station>",
    ) -> Station:
        """Build the station over an existing toolkit session (e.g. a simulated data
        server's); the other instruments are opened from their sections."""
        cls._check_catalog(config, source)
        h = config.instruments.hf2li
        hf2 = HF2LI(
            session, h.serial, clock=clock, interface=h.interface, required_options=h.options
        )
        return cls.connect(config, clock=clock, source=source, given={"hf2li": HF2Instrument(hf2)})

    @classmethod
    def preflight(
        cls,
        config: StationConfig,
        devices: list[str],
        *,
        source: str = "<station>",
        drive_pk_v: float | None = None,
        sense_pk_v: float | None = None,
    ) -> None:
        """Every check that the station file and the catalog allow before anything connects.

        Each of ``devices`` is in the catalog and wired on this station; a drive of
        ``drive_pk_v`` (|Vdc| + Vac peak at the die's bottom electrode) and ``sense_pk_v``
        (at its sidewall electrode) passes the interlock. No instrument is opened.

        Raises
        ------
        StationConfigError, CatalogError, InterlockError
            As the connected station would, but before any connection.
        """
        cls._check_catalog(config, source)
        offline = cls(
            config, clock=WallClock(), instruments={"hf2li": _NotConnected()}, source=source
        )
        for dev in devices:
            device(dev)
            offline.wiring(dev)
            if drive_pk_v is not None:
                offline.check_drive(dev, vdc_v=drive_pk_v, vac_pk_v=0.0)
            if sense_pk_v is not None:
                offline.check_drive(dev, vdc_v=sense_pk_v, vac_pk_v=0.0, electrode="side")

    # ------------------------------------------------------------------ wiring and limits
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
            # a comb has no pull-in: the catalog value is its voltage limit (crab-leg-2)
            basis = "voltage limit" if spec.electrode(electrode).is_comb else "pull-in"
            raise InterlockError(
                f"{device_id} ({electrode} electrode): |Vdc| + Vac = {peak:.4g} V at the die "
                f"exceeds its limit "
                f"{limit:.4g} V ({basis} {spec.pull_in_v:g} V x margin "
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
        """Every instrument to its safe state, each attempted whatever the others did;
        never raises.

        Returns
        -------
        dict
            Record name -> None when made safe, else what went wrong (instruments without a
            safe state of their own, such as the HF2TA, are left out).
        """
        out: dict[str, str | None] = {}
        for inst in self._instruments.values():
            try:
                if inst.safe_state():
                    out[inst.name] = None
            except SafeStateError as exc:
                out[inst.name] = str(exc)
            except Exception as exc:  # record, never raise: the other instruments come next
                out[inst.name] = f"{type(exc).__name__}: {exc}"
        return out

    def snapshot(self) -> dict[str, Any]:
        """Station description plus every instrument setting, in plain types."""
        from labgyro.station._config import dump_station_config

        snap: dict[str, Any] = {
            "station": dump_station_config(self.config),
            "simulated": False,
        }
        for inst in self._instruments.values():
            entry = inst.snapshot()
            if entry is not None:
                snap[inst.name] = dict(entry)
        return snap

    def close(self) -> None:
        """Close every instrument's link (last opened first); never raises.

        Nothing is sent to make an instrument safe: that is :meth:`safe_state`."""
        _close_all(self._instruments)

    def __enter__(self) -> Station:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class _NotConnected:
    """The HF2LI of a :meth:`Station.preflight` check: nothing may use it."""

    def __getattr__(self, name: str) -> Any:
        raise RuntimeError(f"pre-flight station check: the HF2LI is not connected ({name})")


def _close_all(instruments: Mapping[str, Instrument]) -> None:
    for name, inst in reversed(list(instruments.items())):
        try:
            inst.close()
        except Exception:  # closing a broken link: log it, close the others
            _log.warning("closing instrument %s failed", name, exc_info=True)
