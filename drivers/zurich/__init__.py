"""Zurich Instruments HF2LI lock-in and HF2TA current amplifier, through zhinst-toolkit."""

from drivers.zurich._hf2li import HF2LI, OUTPUT_RANGES_V
from drivers.zurich._hf2ta import CURRENT_GAINS_V_PER_A, HF2TA
from drivers.zurich._loops import (
    PID_INPUTS,
    PID_OUTPUTS,
    HF2Loops,
    PIDSettings,
    PIDStatus,
    PLLSettings,
    PLLStatus,
)
from drivers.zurich._stream import DemodSubscription
from drivers.zurich._types import (
    DemodSample,
    DemodSettings,
    DemodStream,
    InputSettings,
    OutputSettings,
    SweepResult,
    SweepSettings,
    TASettings,
)

__all__ = [
    "CURRENT_GAINS_V_PER_A",
    "HF2LI",
    "HF2TA",
    "OUTPUT_RANGES_V",
    "PID_INPUTS",
    "PID_OUTPUTS",
    "DemodSample",
    "DemodSettings",
    "DemodStream",
    "DemodSubscription",
    "HF2Loops",
    "InputSettings",
    "OutputSettings",
    "PIDSettings",
    "PIDStatus",
    "PLLSettings",
    "PLLStatus",
    "SweepResult",
    "SweepSettings",
    "TASettings",
]
