"""Simulated Agilent/Keysight N9010A EXA signal analyzer: SCPI on loopback, bench physics."""

from sim_backend.keysight._exa import (
    ENBW_PER_RBW,
    LINK_FAULTS,
    RBW_STEPS_HZ,
    HF2InputSpectrum,
    SimEXA,
    SpectralLine,
    SpectrumSource,
    gaussian_response,
    snap_rbw_hz,
)

__all__ = [
    "ENBW_PER_RBW",
    "LINK_FAULTS",
    "RBW_STEPS_HZ",
    "HF2InputSpectrum",
    "SimEXA",
    "SpectralLine",
    "SpectrumSource",
    "gaussian_response",
    "snap_rbw_hz",
]
