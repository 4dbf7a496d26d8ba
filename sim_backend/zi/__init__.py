"""Simulated Zurich Instruments HF2LI + HF2TA behind a ``ziDAQServer``-shaped connection."""

from sim_backend.zi._demod import enbw_hz, tc_for_enbw_s
from sim_backend.zi._fastkernel import run_kernel
from sim_backend.zi._hf2 import Attachment, HF2Noise, SimHF2LI, TaborStage
from sim_backend.zi._server import SimHF2Connection
from sim_backend.zi._sweeper import SimSweeperModule, settling_tcs

__all__ = [
    "Attachment",
    "HF2Noise",
    "SimHF2Connection",
    "SimHF2LI",
    "SimSweeperModule",
    "TaborStage",
    "enbw_hz",
    "run_kernel",
    "settling_tcs",
    "tc_for_enbw_s",
]
