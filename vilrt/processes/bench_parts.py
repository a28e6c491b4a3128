"""What the bench processes share: vehicle files, CAN buses and speed zones (the experiment's track:
`vilrt.track.experiment_track`).

Each helper loads one etc/ file through `vilrt.config` (errors name the file and key), so every
process of a run sees the same track and vehicle.
"""

from __future__ import annotations

import can

from vilrt.config import ExperimentConfig, load_etc
from vilrt.drivers.canbus import CanBusParams, open_bus
from vilrt.plant.vehicle import EvConfig, IcevConfig
from vilrt.track import Track


def vehicle_config(exp: ExperimentConfig) -> IcevConfig | EvConfig:
    cls = EvConfig if exp.vehicle == "ev" else IcevConfig
    return load_etc(cls, f"vehicles/{exp.vehicle}.toml")


def bench_bus(exp: ExperimentConfig) -> can.BusABC:
    """One node on the experiment's CAN bus (each driver opens its own: it drains its bus)."""
    return open_bus(CanBusParams(interface=exp.can_interface, channel=exp.can_channel))


class SpeedZones:
    """The track's speed limits as seen from a position: the limit now and the next change ahead
    (paper section "Speed limit control logic"), with the zone boundaries found once."""

    def __init__(self, trk: Track):
        self.track = trk
        self.lap_m = trk.lap_length_m
        self.boundaries = sorted({b for zone in trk.uturns for b in zone})

    def ahead(self, s_m: float) -> tuple[float, float, float]:
        """(v_now, v_next, distance to the change) at `s_m`; distance inf when the limit never changes."""
        s = self.track.wrap(s_m)
        v_now = self.track.speed_limit(s)
        if not self.boundaries:
            return v_now, v_now, float("inf")
        nxt = next((b for b in self.boundaries if b > s), self.boundaries[0] + self.lap_m)
        return v_now, self.track.speed_limit(nxt % self.lap_m), nxt - s
