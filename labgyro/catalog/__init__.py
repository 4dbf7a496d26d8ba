"""Device catalog of the thesis dies (see :mod:`labgyro.catalog._catalog`), and the design
model that predicts their frequencies, stiffness and pull-in from the catalog geometry (see
:mod:`labgyro.catalog._design`); ``devices.yaml`` is read through its JSON image while that
was made from the same text (:func:`write_catalog_image`, :mod:`labgyro.catalog._image`)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from labgyro.catalog._catalog import (
    EPSILON_0_F_PER_M,
    SILICON_DENSITY_KG_PER_M3,
    CatalogError,
    DesignSpec,
    DeviceSpec,
    ElectrodeSpec,
    ModeSpec,
    ThermalSpec,
    device,
    device_ids,
    load_catalog,
)
from labgyro.catalog._image import write_catalog_image

if TYPE_CHECKING:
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

#: Names of the design model (numpy), imported at their first use: ``labgyro devices`` and
#: the CLI's start-up read the catalog without them.
_LAZY = {
    name: "labgyro.catalog._design"
    for name in (
        "LEG_MASS_FRACTION",
        "DesignPrediction",
        "TiltPullIn",
        "cantilever_frequency_hz",
        "crab_leg_stiffness_n_per_m",
        "design_prediction",
        "frequency_determinant",
        "frequency_parameter",
        "parallel_plate_deflection_m",
        "parallel_plate_pull_in_v",
        "static_deflection_m",
        "thesis_comparison",
        "tilting_plate_pull_in",
        "tip_stiffness_n_per_m",
    )
}
_LAZY.update(
    {
        name: "labgyro.catalog._noise"
        for name in (
            "OPERATING_CURRENT_GAIN_V_PER_A",
            "DieNoiseCalibration",
            "die_noise_calibration",
            "operating_point_budget",
        )
    }
)


def __getattr__(name: str) -> Any:
    """The design model's names, imported on first access (PEP 562)."""
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "EPSILON_0_F_PER_M",
    "LEG_MASS_FRACTION",
    "OPERATING_CURRENT_GAIN_V_PER_A",
    "SILICON_DENSITY_KG_PER_M3",
    "CatalogError",
    "DesignPrediction",
    "DesignSpec",
    "DeviceSpec",
    "DieNoiseCalibration",
    "ElectrodeSpec",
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
    "write_catalog_image",
]
