"""Kinematic bicycle model (rear-axle reference point) driven by the steering actuator.

    x' = v cos(psi),  y' = v sin(psi),  psi' = v tan(delta) / L,  delta = steering-wheel angle / ratio

The reference point is the rear-axle centre, where the RTK antenna is assumed mounted and where
pure pursuit (paper eq. for psi with wheelbase L) measures from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class LateralParams:
    wheelbase_m: float = 2.75  # Mazda CX-7
    steering_ratio: float = 15.9  # steering-wheel angle / road-wheel angle
    max_road_wheel_angle_rad: float = 0.61


class BicycleKinematics:
    __slots__ = ("params", "x_m", "y_m", "heading_rad", "yaw_rate_radps", "road_wheel_angle_rad")

    def __init__(self, params: LateralParams, x_m: float = 0.0, y_m: float = 0.0, heading_rad: float = 0.0) -> None:
        self.params = params
        self.x_m = x_m
        self.y_m = y_m
        self.heading_rad = heading_rad
        self.yaw_rate_radps = 0.0
        self.road_wheel_angle_rad = 0.0

    def step(self, dt_s: float, v_mps: float, steering_wheel_rad: float, ds_m: float) -> None:
        """Advance by dt at speed v having travelled ds (midpoint heading for the position update)."""
        p = self.params
        delta = max(-p.max_road_wheel_angle_rad, min(p.max_road_wheel_angle_rad, steering_wheel_rad / p.steering_ratio))
        self.road_wheel_angle_rad = delta
        curvature = math.tan(delta) / p.wheelbase_m
        dpsi = curvature * ds_m
        mid = self.heading_rad + 0.5 * dpsi
        self.x_m += ds_m * math.cos(mid)
        self.y_m += ds_m * math.sin(mid)
        self.heading_rad = math.remainder(self.heading_rad + dpsi, math.tau)
        self.yaw_rate_radps = curvature * v_mps
