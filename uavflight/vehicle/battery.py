"""The flight battery that BATTERY_STATUS reports: energy drawn by the propulsion model, voltage and current.

The pack is sized for the paper's rotorcraft (Zeng 2019, weight 20 N, hover power P1 + P2 = 138 W): a 4S
5000 mAh LiPo, a common pack for a 2 kg quadrotor, which hovers it for about half an hour. The voltage
falls linearly with the state of charge from 4.2 V to 3.5 V per cell; that is coarse, but BATTERY_STATUS
is telemetry here, not a battery study, and the energy it reports is the propulsion model's exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from uavflight.checks import require_int_at_least, require_positive


@dataclass(frozen=True)
class BatteryParams:
    """A LiPo pack: cells in series, capacity, cell voltage at full and at empty."""

    cells: int = 4  # 4S, typical for a 2 kg quadrotor
    capacity_mah: float = 5000.0
    cell_full_v: float = 4.2  # LiPo charge voltage
    cell_empty_v: float = 3.5  # a common LiPo cut-off under load

    def __post_init__(self) -> None:
        require_int_at_least(self, "cells", 1)
        require_positive(self, ("capacity_mah", "cell_full_v", "cell_empty_v"))
        if self.cell_empty_v >= self.cell_full_v:
            raise ValueError(
                f"BatteryParams.cell_empty_v = {self.cell_empty_v!r}: must be below cell_full_v = {self.cell_full_v!r}"
            )

    @property
    def nominal_voltage_v(self) -> float:
        return self.cells * 0.5 * (self.cell_full_v + self.cell_empty_v)

    @property
    def capacity_j(self) -> float:
        """Usable energy at the mean of the linear voltage curve."""
        return self.capacity_mah * 3.6 * self.nominal_voltage_v


@dataclass
class BatteryState:
    """Energy drawn so far per vehicle, and the readings derived from it."""

    energy_used_j: NDArray[np.float64]
    charge_used_mah: NDArray[np.float64]

    @classmethod
    def fresh(cls, num_vehicles: int) -> BatteryState:
        return cls(np.zeros(num_vehicles), np.zeros(num_vehicles))

    def remaining_frac(self, params: BatteryParams) -> NDArray[np.float64]:
        return np.clip(1.0 - self.energy_used_j / params.capacity_j, 0.0, 1.0)

    def voltage_v(self, params: BatteryParams) -> NDArray[np.float64]:
        soc = self.remaining_frac(params)
        return params.cells * (params.cell_empty_v + soc * (params.cell_full_v - params.cell_empty_v))

    def draw(self, energy_j: NDArray[np.float64], params: BatteryParams) -> None:
        """Take energy_j (N,) from each pack; the charge follows at the voltage before the draw."""
        self.charge_used_mah += energy_j / self.voltage_v(params) / 3.6
        self.energy_used_j += energy_j
