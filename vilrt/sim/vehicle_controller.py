"""The pluggable controller of a simulated CAV in a world (paper section "Microsimulator
experiment": in MPC-C "a string of 5 simulated CAVs plus the experimental CAV were controlled by
the MPC").  The paper did this with a VISSIM plugin; vilrt's SUMO world calls a
:class:`VehicleController` once per step for each CAV, so the simulated CAVs can run the very
same library as the ego's planner (``vilrt.control``).

A controller sees plain values (:class:`CavObservation`) and returns the acceleration command and
its own V2V plan (:class:`CavCommand`); the world passes that plan, after the emulated V2V delay,
to the vehicle behind.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

from vilrt.sim.world import Plan


@dataclass(slots=True)
class CavObservation:
    time_s: float
    s_m: float  # front bumper, unwrapped along-track position
    v_mps: float
    a_mps2: float
    has_leader: bool
    gap_m: float  # bumper to bumper (inf without leader)
    leader_v_mps: float
    leader_a_mps2: float
    leader_plan: Plan | None  # the leader's latest V2V plan older than the V2V delay, if it sends one
    speed_limit_mps: float  # at the vehicle's position
    next_speed_limit_mps: float  # of the next zone ahead
    distance_to_next_limit_m: float  # to the start of that zone


@dataclass(slots=True)
class CavCommand:
    accel_mps2: float
    plan: Plan | None = None  # the vehicle's own plan for its follower (displacements from s_m)


class VehicleController(Protocol):
    def __call__(self, obs: CavObservation) -> CavCommand: ...


ControllerFactory = Callable[[int], VehicleController]  # vehicle id -> a controller for it
