"""Aerotech Soloist HLe controller of the ARMS-200 rate table, over its ASCII interface."""

from drivers.aerotech._protocol import (
    SoloistCommandError,
    SoloistCommands,
    SoloistError,
    SoloistFaultError,
    SoloistLinkError,
    SoloistProtocolError,
    SoloistSafeStateError,
    SoloistTimeoutError,
)
from drivers.aerotech._soloist import Soloist
from drivers.aerotech._status import AxisFault, AxisStatus, flag_names

__all__ = [
    "AxisFault",
    "AxisStatus",
    "Soloist",
    "SoloistCommandError",
    "SoloistCommands",
    "SoloistError",
    "SoloistFaultError",
    "SoloistLinkError",
    "SoloistProtocolError",
    "SoloistSafeStateError",
    "SoloistTimeoutError",
    "flag_names",
]
