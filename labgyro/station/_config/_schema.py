"""The station file's schema: the document, its instruments, wiring and limits.

Each optional instrument has its own section model in its own module (``_hf2li``,
``_tabor``, ``_soloist``, ``_hotplate``, ``_spectrum_analyzer``); :class:`InstrumentsConfig`
lists them under their YAML keys, and :func:`instrument_sections` gives that list to code
that works on every instrument in turn. The checks that involve several sections (an HF2
output drives one electrode, two dies never share an input, a Tabor-fed output needs a valid
Tabor section) run on raw data, so that they are reported alongside the field errors.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Annotated

from pydantic import BaseModel, Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from labgyro.station._config._fields import (
    DEVICE_ID,
    Frozen,
    HF2Channel,
    PositiveFloat,
    StrictStr,
    is_int,
)
from labgyro.station._config._hf2li import HF2Config
from labgyro.station._config._hotplate import HotPlateConfig
from labgyro.station._config._problems import CROSS_CHECK_ERROR, Problem
from labgyro.station._config._soloist import SoloistConfig
from labgyro.station._config._spectrum_analyzer import SpectrumAnalyzerConfig
from labgyro.station._config._tabor import TaborConfig

__all__ = [
    "InstrumentsConfig",
    "LimitsConfig",
    "StationConfig",
    "WiringConfig",
    "cross_check",
    "instrument_sections",
]


class InstrumentsConfig(Frozen):
    """Instruments of the bench.

    Attributes
    ----------
    hf2li : HF2Config
        The HF2LI lock-in amplifier (required).
    tabor : TaborConfig or None
        The Tabor 9400 HV amplifier, or None when no output goes through one.
    soloist : SoloistConfig or None
        The rate table's Soloist controller, or None when there is no rate table.
    hotplate : HotPlateConfig or None
        The hot plate (thermal protocol), or None when there is none.
    spectrum_analyzer : SpectrumAnalyzerConfig or None
        The N9010A spectrum analyzer (spectrum procedure), or None when there is none.
    """

    hf2li: HF2Config
    tabor: TaborConfig | None = None
    soloist: SoloistConfig | None = None
    hotplate: HotPlateConfig | None = None
    spectrum_analyzer: SpectrumAnalyzerConfig | None = None


def instrument_sections() -> dict[str, type[BaseModel]]:
    """The instrument sections of a station file and their models.

    Returns
    -------
    dict
        YAML key under ``instruments`` (``"hf2li"``, ``"soloist"``...) -> the section's
        pydantic model, in file order.
    """
    sections: dict[str, type[BaseModel]] = {}
    for name, field in InstrumentsConfig.model_fields.items():
        model = model_in(field.annotation)
        if model is not None:
            sections[name] = model
    return sections


def model_in(annotation: object) -> type[BaseModel] | None:
    """The pydantic model a field holds (``X``, ``X | None``, ``tuple[X, ...]``), if any.

    Parameters
    ----------
    annotation : object
        A resolved field annotation.

    Returns
    -------
    type or None
        The first :class:`pydantic.BaseModel` subclass found in it.
    """
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()):
        model = model_in(arg)
        if model is not None:
            return model
    return None


class WiringConfig(Frozen):
    """One die on the bench: the HF2 output that drives it and the input that senses it.

    Attributes
    ----------
    device : str
        Catalog device id (lower-case letters, digits and ``-``).
    drive_output : {0, 1}
        HF2 signal output wired (directly or through the Tabor) to the drive electrode
        (the bottom electrode: out-of-plane drive mode).
    sense_input : {0, 1}
        HF2 signal input that reads the die's current (the proof mass, through the HF2TA
        channel of the same index when there is an HF2TA): single-port detection.
    sense_output : {0, 1} or None
        HF2 signal output wired to the sidewall electrode (in-plane sense mode), if any.
    """

    device: StrictStr
    drive_output: HF2Channel
    sense_input: HF2Channel
    sense_output: HF2Channel | None = None

    @field_validator("device")
    @classmethod
    def _device(cls, value: str) -> str:
        if not DEVICE_ID.match(value):
            raise ValueError(
                f"must be a catalog device id (lower-case letters, digits and '-'), got {value!r}"
            )
        return value


class LimitsConfig(Frozen):
    """Limits that protect the dies.

    Attributes
    ----------
    die_voltage_margin : float
        Fraction of a device's pull-in voltage allowed at the die, 0 < m <= 1 (default 0.8).
    max_die_voltage_v : float or None
        Absolute cap on the die voltage, in volts (> 0), on top of the margin; None for no
        absolute cap.
    """

    die_voltage_margin: Annotated[float, Field(strict=True, gt=0, le=1, allow_inf_nan=False)] = 0.8
    max_die_voltage_v: PositiveFloat | None = None


class StationConfig(Frozen):
    """A validated station file.

    Attributes
    ----------
    name : str
        Name of the station (non-empty), recorded in every run file.
    instruments : InstrumentsConfig
        The instruments and their links.
    wiring : tuple of WiringConfig
        Which die is on which HF2 output and input (at least one entry; no two entries
        share an output or an input).
    limits : LimitsConfig
        Safety limits (defaults apply when the section is absent).
    """

    name: StrictStr
    instruments: InstrumentsConfig
    wiring: Annotated[tuple[WiringConfig, ...], Field(min_length=1)]
    limits: LimitsConfig = LimitsConfig()

    @field_validator("name")
    @classmethod
    def _name(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("must not be empty")
        return value

    @model_validator(mode="after")
    def _cross_checks(self) -> StationConfig:
        problems = list(cross_check(self.model_dump(mode="python"), tabor_valid=True))
        if problems:
            text = "; ".join(f"{p.key}: {p.reason}" for p in problems)
            raise PydanticCustomError(CROSS_CHECK_ERROR, "{text}", {"text": text})
        return self

    def drive_gain_v_per_v(self, hf2_output: int) -> float:
        """Gain from an HF2 output to the die: the Tabor's gain if it feeds it, else 1.

        Parameters
        ----------
        hf2_output : int
            HF2 signal output index (0 or 1).

        Returns
        -------
        float
            Voltage gain in V/V.
        """
        tabor = self.instruments.tabor
        if tabor is not None and hf2_output in tabor.hf2_outputs:
            return tabor.gain_v_per_v
        return 1.0


# --------------------------------------------------------------------------------------
# Cross-field checks (on raw data, so they run alongside the field errors)
# --------------------------------------------------------------------------------------


def _get(data: object, *keys: str) -> object:
    """``data[k1][k2]...``, or None where a level is missing or not a mapping."""
    for key in keys:
        if not isinstance(data, Mapping):
            return None
        data = data.get(key)
    return data


def _channel(value: object) -> int | None:
    """A valid HF2 channel index (0 or 1), or None for anything else."""
    if isinstance(value, int) and not isinstance(value, bool) and value in (0, 1):
        return value
    return None


class _WiringChecker:
    """Which HF2 outputs and inputs the wiring entries seen so far already use."""

    def __init__(self, tabor_fed: set[int], *, tabor_valid: bool) -> None:
        self.tabor_fed = tabor_fed
        self.tabor_valid = tabor_valid
        self.drivers: dict[int, tuple[int, str]] = {}
        self.sensors: dict[int, int] = {}

    def outputs(self, index: int, entry: Mapping[object, object]) -> Iterator[Problem]:
        """Problems of the entry's ``drive_output`` and ``sense_output``."""
        where = f"wiring[{index}]"
        for key in ("drive_output", "sense_output"):
            out = _channel(entry.get(key))
            if out is None:
                continue
            if out in self.tabor_fed and not self.tabor_valid:
                yield Problem(
                    f"{where}.{key}",
                    f"HF2 output {out} feeds the Tabor (instruments.tabor.hf2_outputs), "
                    "which needs a valid instruments.tabor section (see its errors)",
                )
            if out in self.drivers:
                yield Problem(
                    f"{where}.{key}",
                    f"HF2 output {out} already drives an electrode "
                    f"({self.drivers[out][1]} of wiring[{self.drivers[out][0]}]); an output "
                    "drives one electrode",
                )
            else:
                self.drivers[out] = (index, key)

    def sense_input(self, index: int, entry: Mapping[object, object]) -> Iterator[Problem]:
        """Problem of the entry's ``sense_input``, when another die already uses it."""
        sense = _channel(entry.get("sense_input"))
        if sense is None:
            return
        if sense in self.sensors:
            yield Problem(
                f"wiring[{index}].sense_input",
                f"HF2 input {sense} is already the sense input of "
                f"wiring[{self.sensors[sense]}]; two dies cannot share an input",
            )
        else:
            self.sensors[sense] = index


def cross_check(data: object, *, tabor_valid: bool) -> Iterator[Problem]:
    """Checks that involve several sections; tolerant of malformed input (skips it).

    Parameters
    ----------
    data : object
        The raw station document (or a model dump of it).
    tabor_valid : bool
        Whether ``instruments.tabor`` validated; when not, an output said to feed the
        Tabor is itself a problem.

    Yields
    ------
    Problem
        One per conflict, keyed by the wiring entry that causes it.
    """
    wiring = _get(data, "wiring")
    if not isinstance(wiring, list | tuple):
        return
    tabor_outputs = _get(data, "instruments", "tabor", "hf2_outputs")
    fed: set[int] = set()
    if isinstance(tabor_outputs, list | tuple):
        fed = {o for o in tabor_outputs if is_int(o)}
    checker = _WiringChecker(fed, tabor_valid=tabor_valid)
    seen: dict[str, int] = {}
    for index, entry in enumerate(wiring):
        if isinstance(entry, Mapping):
            die = entry.get("device")
            if isinstance(die, str) and die in seen:
                yield Problem(
                    f"wiring[{index}].device",
                    f"die {die!r} is already wired in wiring[{seen[die]}]; a die is listed once",
                )
            elif isinstance(die, str):
                seen[die] = index
            yield from checker.outputs(index, entry)
            yield from checker.sense_input(index, entry)
