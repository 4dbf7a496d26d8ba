"""Section ``instruments.tabor``: the Tabor 9400 high-voltage amplifier (a passive stage)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, field_validator

from labgyro.station._config._fields import Frozen, HF2Channel, PositiveFloat

__all__ = ["TaborConfig"]


class TaborConfig(Frozen):
    """Tabor 9400 high-voltage amplifier: a passive stage after some HF2 outputs.

    It has no remote link; the station only needs its gain and output limit to compute
    and cap the voltage at the die.

    Attributes
    ----------
    gain_v_per_v : float
        Voltage gain, V/V (> 0), as set on the front panel.
    max_output_v : float
        Largest peak output magnitude allowed, in volts (> 0).
    hf2_outputs : tuple of {0, 1}
        HF2 signal outputs that feed the Tabor input (at least one, unique).
    """

    gain_v_per_v: PositiveFloat
    max_output_v: PositiveFloat
    hf2_outputs: Annotated[tuple[HF2Channel, ...], Field(min_length=1)]

    @field_validator("hf2_outputs")
    @classmethod
    def _unique_outputs(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        for index, output in enumerate(value):
            if value.index(output) != index:
                raise ValueError(f"HF2 output {output} is listed twice")
        return value
