"""Simulated Aerotech Soloist HLe + ARMS-200 rate table behind a loopback TCP server."""

from sim_backend.aerotech._soloist import AXIS_FAULTS, LINK_FAULTS, SimSoloist
from sim_backend.aerotech._table import TableProfile

__all__ = ["AXIS_FAULTS", "LINK_FAULTS", "SimSoloist", "TableProfile"]
