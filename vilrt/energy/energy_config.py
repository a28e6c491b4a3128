"""``etc/energy.toml``: parameters of the OBD energy models."""

from __future__ import annotations

from dataclasses import dataclass

from vilrt.energy.battery import BatteryEnergyParams
from vilrt.energy.fuel import FuelModelParams


@dataclass(frozen=True, slots=True)
class EnergyConfig:
    fuel: FuelModelParams = FuelModelParams()
    battery: BatteryEnergyParams = BatteryEnergyParams()
