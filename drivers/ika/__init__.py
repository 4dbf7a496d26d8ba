"""IKA hot plate on the NAMUR serial protocol, through pyserial."""

from drivers.ika._hotplate import (
    HotPlate,
    HotPlateError,
    HotPlateLinkError,
    HotPlateProtocolError,
    HotPlateSetpointError,
    HotPlateTimeoutError,
)

__all__ = [
    "HotPlate",
    "HotPlateError",
    "HotPlateLinkError",
    "HotPlateProtocolError",
    "HotPlateSetpointError",
    "HotPlateTimeoutError",
]
