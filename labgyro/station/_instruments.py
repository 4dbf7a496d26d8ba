"""The instruments of a station: one protocol, one registry.

Every instrument kind a station can have is registered once, with :func:`register_instrument`:
its name (the key in :attr:`Station.instruments <labgyro.station.Station.instruments>`), the
section of the station file it is described by (``instruments.<section>``) and a factory that
opens its driver from that section and wraps it in an :class:`Instrument` adapter. The
station opens the registered kinds in registration order (a kind may use the instruments
opened before it, as the HF2TA uses the HF2LI) and loops over them for its snapshot, its
safe state and its close. The bench's own kinds are registered in
:mod:`labgyro.station._bench_instruments`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from labgyro.core import Clock

__all__ = [
    "Instrument",
    "InstrumentKind",
    "OpenContext",
    "SafeStateError",
    "instrument_kinds",
    "register_instrument",
    "unregister_instrument",
]


class SafeStateError(Exception):
    """An instrument could not be confirmed safe; the message is the safe-state report's."""


@runtime_checkable
class Instrument(Protocol):
    """One instrument of a station, as the station drives it.

    Attributes
    ----------
    name : str
        Its record name: the key of its snapshot and of its line in the safe-state report
        (the driver's name: ``hf2li``, ``soloist``, ``hotplate`` ...).
    driver : object
        What procedures use (an :class:`~drivers.zurich.HF2LI`, a
        :class:`~drivers.aerotech.Soloist` ...); None for a passive stage.
    """

    name: str
    driver: Any

    def snapshot(self) -> Mapping[str, Any] | None:
        """Its settings in plain types for the run file; None when it has none of its own."""
        ...

    def safe_state(self) -> bool:
        """Put it in its safe state.

        Returns True when it was made safe, False when it has no safe state of its own (it
        is then left out of the report, as the HF2TA that is safe with its HF2LI). Raises
        when it could not be confirmed safe (:class:`SafeStateError` for a prepared
        message, any other exception otherwise).
        """
        ...

    def close(self) -> None:
        """Close its link (nothing is sent to the instrument; the safe state is separate)."""
        ...


@dataclass(frozen=True)
class OpenContext:
    """What a factory gets besides its section.

    Attributes
    ----------
    clock : Clock
        The station's clock (every wait of a driver goes through it).
    config : object
        The whole :class:`~labgyro.station.StationConfig`.
    opened : Mapping[str, Instrument]
        The instruments opened so far (kinds registered earlier), by kind name.
    """

    clock: Clock
    config: Any
    opened: Mapping[str, Instrument]


#: A factory: the kind's station-file section (never None) -> the open instrument, or None
#: when this station has none of it after all (e.g. an HF2 without an HF2TA).
InstrumentFactory = Callable[[Any, OpenContext], Instrument | None]


@dataclass(frozen=True)
class InstrumentKind:
    """One kind of instrument a station may have.

    Attributes
    ----------
    name : str
        Key in :attr:`Station.instruments`.
    section : str
        Field of :class:`~labgyro.station.InstrumentsConfig` describing it (station file
        ``instruments.<section>``); the kind is opened only when that section is given.
    open : InstrumentFactory
        Opens the driver from the section and returns its adapter (nothing is sent that
        changes the instrument's state).
    """

    name: str
    section: str
    open: InstrumentFactory


_KINDS: dict[str, InstrumentKind] = {}


def register_instrument(name: str, section: str, open: InstrumentFactory) -> InstrumentKind:
    """Register an instrument kind (once per name; registration order is opening order)."""
    if name in _KINDS:
        raise ValueError(f"instrument kind {name!r} is already registered")
    kind = InstrumentKind(name, section, open)
    _KINDS[name] = kind
    return kind


def instrument_kinds() -> tuple[InstrumentKind, ...]:
    """The registered kinds, in registration (opening) order."""
    return tuple(_KINDS.values())


def unregister_instrument(name: str) -> None:
    """Forget a registered kind (tests that register a toy one)."""
    del _KINDS[name]
