"""Agilent/Keysight N9010A EXA signal analyzer, SCPI over LAN through pyvisa (pyvisa-py)."""

from drivers.keysight._n9010a import (
    N9010A,
    Identity,
    MarkerReading,
    SpectrumCommandError,
    SpectrumError,
    SpectrumLinkError,
    SpectrumReplyError,
    SpectrumSettings,
    SpectrumTimeoutError,
    SpectrumTrace,
    format_number,
)

__all__ = [
    "N9010A",
    "Identity",
    "MarkerReading",
    "SpectrumCommandError",
    "SpectrumError",
    "SpectrumLinkError",
    "SpectrumReplyError",
    "SpectrumSettings",
    "SpectrumTimeoutError",
    "SpectrumTrace",
    "format_number",
]
