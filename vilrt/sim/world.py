"""The interface between the simulation server and a traffic world (drive cycle or SUMO ring).

A world advances in fixed steps of ``dt_s`` and knows vehicles by along-track position ``s`` of
their front bumper (metres, unwrapped: it keeps growing lap after lap).  The server maps the
egos' reported (x, y) onto ``s`` with the track's waypoint map (``vilrt.track``) before
handing them over, so worlds never see the RTK frame.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class VehicleType(enum.IntEnum):
    """``SimVehicle.vehicle_type`` on the wire."""

    HUMAN = 0  # W99 driver
    CAV = 1  # simulated connected automated vehicle (MPC)
    DRIVE_CYCLE = 2  # the drive-cycle PV
    EGO = 3  # another physical vehicle (multi-client)


@dataclass(slots=True)
class Neighbour:
    """A vehicle as seen from one ego; ``gap_m`` is bumper to bumper along the track."""

    vehicle_id: int
    vehicle_type: int
    gap_m: float
    speed_mps: float
    accel_mps2: float
    heading_rad: float = 0.0
    lateral_m: float = 0.0
    brake_on: bool = False


@dataclass(slots=True)
class Plan:
    """A V2V plan: along-track displacements ``s_i - s_0`` and speeds ``v_i`` at ``t0_s + i step_s``,
    i = 0..N (so ``displacement_m[0] == 0``)."""

    vehicle_id: int
    t0_s: float  # world time of the plan origin (sample 0)
    step_s: float
    displacement_m: np.ndarray
    velocity_mps: np.ndarray

    @property
    def terminal_velocity_mps(self) -> float:
        return float(self.velocity_mps[-1])


FINISH_MARGIN_M = 10.0  # driven past the last lap line: a recording's odometry (integrated speed) counts it complete


class EgoLaps:
    """Laps the first ego has driven since it joined a world (its unwrapped along-track positions);
    the scenario is finished after ``laps`` of them (plus ``FINISH_MARGIN_M``)."""

    def __init__(self, lap_length_m: float, laps: int) -> None:
        self.lap_length_m = lap_length_m
        self.target_m = laps * lap_length_m + FINISH_MARGIN_M
        self.ego_id: int | None = None
        self._start_m = self._now_m = 0.0

    def update(self, ego_id: int, s_m: float) -> None:
        """The position of ``ego_id`` (the first one seen is the one counted)."""
        if self.ego_id is None:
            self.ego_id, self._start_m = ego_id, s_m
        if ego_id == self.ego_id:
            self._now_m = s_m

    @property
    def driven_m(self) -> float:
        return self._now_m - self._start_m

    @property
    def finished(self) -> bool:
        return self.ego_id is not None and self.driven_m >= self.target_m


class World(Protocol):
    dt_s: float
    time_s: float

    @property
    def finished(self) -> bool:
        """True when the scenario is complete: the first ego drove its ``laps`` laps (`EgoLaps`), or, on a
        drive cycle, as far as its PV in the cycle's ``passes``."""

    def add_ego(self, ego_id: int, s_m: float, v_mps: float) -> None: ...

    def remove_ego(self, ego_id: int) -> None: ...

    def set_ego_state(self, ego_id: int, s_m: float, v_mps: float) -> None: ...

    def set_ego_plan(self, ego_id: int, plan: Plan) -> None: ...

    def step(self) -> None: ...

    def neighbours(self, ego_id: int, max_count: int) -> tuple[bool, list[Neighbour]]:
        """(has_leader, vehicles): the preceding vehicle first when has_leader."""

    def leader_plan(self, ego_id: int) -> Plan | None: ...

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(vehicle ids, s [m], v [m/s], a [m/s^2]) of every virtual vehicle, for the recorder."""
