"""Device catalog of the thesis dies (see :mod:`labgyro.catalog._catalog`), and the design
model that predicts their frequencies, stiffness and pull-in from the catalog geometry (see
:mod:`labgyro.catalog._design`)."""

from labgyro.catalog._catalog import (
    EPSILON_0_F_PER_M,
    SILICON_DENSITY_KG_PER_M3,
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

__all__ = [
    "EPSILON_0_F_PER_M",
    "LEG_MASS_FRACTION",
    "SILICON_DENSITY_KG_PER_M3",
    "CatalogError",
    "DesignPrediction",
    "DesignSpec",
    "DeviceSpec",
    "ModeSpec",
    "ThermalSpec",
    "TiltPullIn",
    "cantilever_frequency_hz",
    "crab_leg_stiffness_n_per_m",
    "design_prediction",
    "device",
    "device_ids",
    "frequency_determinant",
    "frequency_parameter",
    "load_catalog",
    "parallel_plate_deflection_m",
    "parallel_plate_pull_in_v",
    "static_deflection_m",
    "thesis_comparison",
    "tilting_plate_pull_in",
    "tip_stiffness_n_per_m",
]
