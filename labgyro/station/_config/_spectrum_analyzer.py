"""Section ``instruments.spectrum_analyzer``: the Agilent/Keysight N9010A (optional)."""

from __future__ import annotations

from pydantic import field_validator

from labgyro.station._config._fields import Frozen, HF2Channel, PositiveFloat, StrictStr

__all__ = ["SpectrumAnalyzerConfig"]


class SpectrumAnalyzerConfig(Frozen):
    """Agilent/Keysight N9010A EXA signal analyzer (:class:`drivers.keysight.N9010A`), optional.

    Attributes
    ----------
    resource : str
        VISA resource name, opened with pyvisa-py: ``TCPIP0::HOST::5025::SOCKET`` (raw
        SCPI socket) or ``TCPIP0::HOST::inst0::INSTR`` (VXI-11).
    timeout_s : float
        Reply timeout of a command, wall seconds (> 0, default 5).
    sweep_timeout_s : float
        Longest wait for the end of one sweep, wall seconds (> 0, default 60).
    hf2_input : {0, 1} or None
        The HF2 signal input whose signal the analyzer sees (a tee after the HF2TA); the
        spectrum procedure refuses a die sensed on another input. None: not checked.
    """

    resource: StrictStr
    timeout_s: PositiveFloat = 5.0
    sweep_timeout_s: PositiveFloat = 60.0
    hf2_input: HF2Channel | None = None

    @field_validator("resource")
    @classmethod
    def _resource(cls, value: str) -> str:
        from pyvisa import rname  # the VISA grammar itself; pyvisa loads only when needed

        try:
            rname.parse_resource_name(value)
        except rname.InvalidResourceName:
            raise ValueError(
                f"is not a VISA resource name (e.g. 'TCPIP0::192.168.1.30::5025::SOCKET'), "
                f"got {value!r}"
            ) from None
        return value
