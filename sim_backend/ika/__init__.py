"""Simulated IKA hot plate: closed-form plate/die thermal model and a NAMUR serial device."""

from sim_backend.ika._hotplate import FAULTS, SimHotPlate
from sim_backend.ika._thermal import HotPlateThermal

__all__ = ["FAULTS", "HotPlateThermal", "SimHotPlate"]
