"""What the bench processes share: vehicle files and CAN buses.

Each helper loads one etc/ file through `vilrt.config` (errors name the file and key), so every
process of a run sees the same vehicle.
"""

from __future__ import annotations

import can

from vilrt.config import ExperimentConfig, load_etc
from vilrt.drivers.canbus import CanBusParams, open_bus
from vilrt.plant.vehicle import EvConfig, IcevConfig


def vehicle_config(exp: ExperimentConfig) -> IcevConfig | EvConfig:
    cls = EvConfig if exp.vehicle == "ev" else IcevConfig
    return load_etc(cls, f"vehicles/{exp.vehicle}.toml")


def bench_bus(exp: ExperimentConfig) -> can.BusABC:
    """One node on the experiment's CAN bus (each driver opens its own: it drains its bus)."""
    return open_bus(CanBusParams(interface=exp.can_interface, channel=exp.can_channel))
