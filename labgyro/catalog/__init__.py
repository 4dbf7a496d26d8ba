"""Device catalog of the thesis dies (see :mod:`labgyro.catalog._catalog`), and the design
model that predicts their frequencies, stiffness and pull-in from the catalog geometry (see
:mod:`labgyro.catalog._design`)."""

from labgyro.catalog._catalog import (
    EPSILON_0_F_PER_M,
    CatalogError,
    DesignSpec,
    DeviceSpec,
    ModeSpec,
    ThermalSpec,
    device,
    device_ids,
    load_catalog,
)
from labgyro.catalog._design import (
    LEG_MASS_FRACTION,
    DesignPrediction,
    TiltPullIn,
    cantilever_frequency_hz,
    crab_leg_stiffness_n_per_m,
    design_prediction,
    frequency_determinant,
    frequency_parameter,
    parallel_plate_deflection_m,
    parallel_plate_pull_in_v,
    static_deflection_m,
    thesis_comparison,
    tilting_plate_pull_in,
    tip_stiffness_n_per_m,
)
from labgyro.catalog._noise import (
    OPERATING_CURRENT_GAIN_V_PER_A,
    DieNoiseCalibration,
    die_noise_calibration,
    operating_point_budget,
)

__all__ = [
    "EPSILON_0_F_PER_M",
    "LEG_MASS_FRACTION",
    "OPERATING_CURRENT_GAIN_V_PER_A",
    "CatalogError",
    "DesignPrediction",
    "DesignSpec",
    "DeviceSpec",
    "DieNoiseCalibration",
    "ModeSpec",
    "ThermalSpec",
    "TiltPullIn",
    "cantilever_frequency_hz",
    "crab_leg_stiffness_n_per_m",
    "design_prediction",
    "device",
    "device_ids",
    "die_noise_calibration",
    "frequency_determinant",
    "frequency_parameter",
    "load_catalog",
    "operating_point_budget",
    "parallel_plate_deflection_m",
    "parallel_plate_pull_in_v",
    "static_deflection_m",
    "thesis_comparison",
    "tilting_plate_pull_in",
    "tip_stiffness_n_per_m",
]
