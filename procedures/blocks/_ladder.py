"""The drive ladder: DC-bias steps at constant electrostatic force, all checked by the
interlock before anything is touched."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labgyro.station import Station

__all__ = [
    "DriveLadder",
]


@dataclass(frozen=True)
class DriveLadder:
    """DC biases and AC amplitudes (peak) at the die, one pair per step.

    Build it with :meth:`constant_force`; :meth:`check` runs the interlock on every step.
    """

    vdc_v: np.ndarray
    vac_pk_v: np.ndarray

    @classmethod
    def constant_force(
        cls, vdc_min_v: float, vdc_max_v: float, steps: int, vac_first_pk_v: float
    ) -> DriveLadder:
        """``steps`` biases equally spaced in V² (a softening is ~ quadratic in V) from
        ``vdc_min_v`` to ``vdc_max_v``; the AC amplitude scales as 1/Vdc from
        ``vac_first_pk_v`` so that the force 2·Vdc·Vac, hence the motion, stays the same."""
        biases = np.sqrt(np.linspace(vdc_min_v**2, vdc_max_v**2, steps))
        return cls(biases, vac_first_pk_v * biases[0] / biases)

    def __len__(self) -> int:
        return int(self.vdc_v.size)

    def step(self, i: int) -> tuple[float, float]:
        """(vdc_v, vac_pk_v) of step ``i``."""
        return float(self.vdc_v[i]), float(self.vac_pk_v[i])

    def v_rms_v(self, n: int | None = None) -> np.ndarray:
        """sqrt(⟨V²⟩) = sqrt(Vdc² + Vac²/2) of the first ``n`` steps (all by default)."""
        k = len(self) if n is None else n
        return np.asarray(np.sqrt(self.vdc_v[:k] ** 2 + 0.5 * self.vac_pk_v[:k] ** 2))

    def check(self, station: Station, device_id: str, electrode: str = "bottom") -> None:
        """The interlock on every step (InterlockError before anything is touched)."""
        for vdc, vac in zip(self.vdc_v, self.vac_pk_v, strict=True):
            station.check_drive(
                device_id, vdc_v=float(vdc), vac_pk_v=float(vac), electrode=electrode
            )
