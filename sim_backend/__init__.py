"""The simulated bench: device physics and instrument emulators behind the real transports."""

from sim_backend._bench import SimBench
from sim_backend._gyro import ElectrodeDrive, GyroModel, dominant_amplitudes
from sim_backend._gyro_params import GyroParams
from sim_backend._gyrodie import GyroDie
from sim_backend._kernels import kernel_signatures, warm_kernels
from sim_backend._station import SimulatedStation, simulated_station
from sim_backend._truth import (
    TRUTH_GROUP,
    DieTruth,
    TruthRecorder,
    mean_frequency_hz,
    read_truth,
    read_truth_table,
    truth_at,
    truth_path,
)
from sim_backend._wafer import (
    DEFAULT_TOLERANCES,
    TOLERANCE_KEYS,
    DrawnDie,
    ToleranceSpec,
    die_seed_sequence,
    draw_die,
    model_sensitivities,
    nominal_die,
    wafer_die_id,
    wafer_model,
)
from sim_backend.zi import HF2Noise, SimHF2Connection, SimHF2LI, TaborStage

__all__ = [
    "DEFAULT_TOLERANCES",
    "TOLERANCE_KEYS",
    "TRUTH_GROUP",
    "DieTruth",
    "DrawnDie",
    "ElectrodeDrive",
    "GyroDie",
    "GyroModel",
    "GyroParams",
    "HF2Noise",
    "SimBench",
    "SimHF2Connection",
    "SimHF2LI",
    "SimulatedStation",
    "TaborStage",
    "ToleranceSpec",
    "TruthRecorder",
    "die_seed_sequence",
    "dominant_amplitudes",
    "draw_die",
    "kernel_signatures",
    "mean_frequency_hz",
    "model_sensitivities",
    "nominal_die",
    "read_truth",
    "read_truth_table",
    "simulated_station",
    "truth_at",
    "truth_path",
    "wafer_die_id",
    "wafer_model",
    "warm_kernels",
]
