"""The bench's instrument kinds: HF2LI, HF2TA, Tabor 9400, Soloist, hot plate, N9010A.

Each is one adapter (:class:`~labgyro.station._instruments.Instrument`) and one
registration. Registration order is opening order, and the order of the snapshot and of
the safe-state report.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from drivers.aerotech import Soloist, SoloistCommands, SoloistSafeStateError
from drivers.ika import HotPlate
from drivers.keysight import N9010A
from drivers.zurich import HF2LI, HF2TA
from labgyro.station._instruments import (
    Instrument,
    OpenContext,
    SafeStateError,
    register_instrument,
)

__all__ = [
    "DriverInstrument",
    "HF2Instrument",
    "HF2TAInstrument",
    "HotPlateInstrument",
    "SoloistInstrument",
    "SpectrumInstrument",
    "TaborInstrument",
]


class DriverInstrument:
    """The adapter of a driver that has ``name``, ``snapshot()``, ``safe_state()`` (raising
    when it could not be made safe) and ``close()``: most instruments need nothing else."""

    def __init__(self, driver: Any) -> None:
        self.driver = driver
        self.name: str = driver.name

    def snapshot(self) -> Mapping[str, Any] | None:
        snap: Mapping[str, Any] = self.driver.snapshot()
        return snap

    def safe_state(self) -> bool:
        self.driver.safe_state()
        return True

    def close(self) -> None:
        self.driver.close()


class HF2Instrument(DriverInstrument):
    """The HF2LI: safe state = outputs, PLLs and PIDs off.

    ``outputs_at_zero`` tells the stages behind its outputs (the Tabor) whether the last
    safe state succeeded.
    """

    driver: HF2LI

    def __init__(self, driver: HF2LI) -> None:
        super().__init__(driver)
        self.outputs_at_zero = False

    def safe_state(self) -> bool:
        self.outputs_at_zero = False
        self.driver.safe_state()
        self.outputs_at_zero = True
        return True

    def close(self) -> None:
        """Nothing to close: the data server session ends with the process."""


class HF2TAInstrument(DriverInstrument):
    """The HF2TA on the HF2LI's ZCtrl port: recorded, made safe with its HF2LI."""

    driver: HF2TA

    def safe_state(self) -> bool:
        return False  # no output of its own: safe once the HF2LI is

    def close(self) -> None:
        """Nothing to close: it talks through the HF2LI's session."""


class TaborInstrument:
    """The Tabor 9400: a passive stage, safe once its HF2 inputs are at zero."""

    driver: Any = None

    def __init__(self, hf2: HF2Instrument | None, name: str = "tabor") -> None:
        self.name = name
        self._hf2 = hf2

    def snapshot(self) -> Mapping[str, Any] | None:
        return None  # its gain and limits are in the station description

    def safe_state(self) -> bool:
        if self._hf2 is None or not self._hf2.outputs_at_zero:
            raise SafeStateError("its HF2 output could not be confirmed at zero")
        return True

    def close(self) -> None:
        """No link."""


class SoloistInstrument(DriverInstrument):
    """The rate table's Soloist: decelerate to rest, disable, read back.

    ``notes`` keeps the steps that failed on a table that ended safe (and an active fault)
    from the last safe state.
    """

    driver: Soloist

    def __init__(self, driver: Soloist) -> None:
        super().__init__(driver)
        self.notes: list[str] = []

    def safe_state(self) -> bool:
        try:
            self.notes = self.driver.safe_state()
        except SoloistSafeStateError as exc:
            raise SafeStateError("; ".join(exc.problems)) from exc
        return True


class HotPlateInstrument(DriverInstrument):
    """The hot plate: heater off (STOP_1, retried and reconnected by the driver).

    NAMUR writes are not acknowledged, so "safe" means STOP_1 was written. A plate that does
    not answer is still recorded (its link settings and the error).
    """

    driver: HotPlate

    def snapshot(self) -> Mapping[str, Any] | None:
        try:
            return self.driver.snapshot()
        except Exception as exc:  # a plate that does not answer must not stop the record
            return {
                "url": self.driver.url,
                "max_temp_c": self.driver.max_temp_c,
                "error": f"{type(exc).__name__}: {exc}",
            }


class SpectrumInstrument(DriverInstrument):
    """The N9010A: safe state = continuous sweep back on (it drives nothing)."""

    driver: N9010A


# ---------------------------------------------------------------------- registrations
def _open_hf2(section: Any, ctx: OpenContext) -> Instrument:
    hf2 = HF2LI.open(
        section.host,
        section.port,
        section.serial,
        clock=ctx.clock,
        interface=section.interface,
        required_options=section.options,
    )
    return HF2Instrument(hf2)


def _open_hf2ta(section: Any, ctx: OpenContext) -> Instrument | None:
    hf2 = ctx.opened.get("hf2li")
    if section.hf2ta_zctrl is None or hf2 is None:
        return None
    return HF2TAInstrument(HF2TA(hf2.driver, section.hf2ta_zctrl))


def _open_tabor(section: Any, ctx: OpenContext) -> Instrument:
    hf2 = ctx.opened.get("hf2li")
    return TaborInstrument(hf2 if isinstance(hf2, HF2Instrument) else None)


def _open_soloist(section: Any, ctx: OpenContext) -> Instrument:
    given = section.commands.given()
    commands = SoloistCommands(**given) if given else None
    table = Soloist.open(
        section.address,
        clock=ctx.clock,
        max_rate_dps=section.max_rate_dps,
        max_accel_dps2=section.max_accel_dps2,
        accel_dps2=section.accel_dps2,
        commands=commands,
        timeout_s=section.timeout_s,
        query_retries=section.query_retries,
        baudrate=section.baudrate,
    )
    return SoloistInstrument(table)


def _open_hotplate(section: Any, ctx: OpenContext) -> Instrument:
    plate = HotPlate(
        section.url,
        max_temp_c=section.max_temp_c,
        baudrate=section.baudrate,
        bytesize=section.bytesize,
        parity=section.parity,
        stopbits=section.stopbits,
        timeout_s=section.timeout_s,
        retries=section.retries,
        clock=ctx.clock,
    ).open()
    return HotPlateInstrument(plate)


def _open_spectrum(section: Any, ctx: OpenContext) -> Instrument:
    analyzer = N9010A.open(
        section.resource,
        clock=ctx.clock,
        timeout_s=section.timeout_s,
        sweep_timeout_s=section.sweep_timeout_s,
    )
    return SpectrumInstrument(analyzer)


register_instrument("hf2li", "hf2li", _open_hf2)
register_instrument("hf2ta", "hf2li", _open_hf2ta)
register_instrument("tabor", "tabor", _open_tabor)
register_instrument("soloist", "soloist", _open_soloist)
register_instrument("hotplate", "hotplate", _open_hotplate)
register_instrument("spectrum", "spectrum_analyzer", _open_spectrum)
