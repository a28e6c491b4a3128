"""The simulated vehicle as a library: ``VehiclePlant.step(dt_s, PlantCommand) -> PlantState``.

Composition per sub-step (at most ``max_substep_s``, default 10 ms, i.e. >= 100 Hz):
pedal/steering motors (``actuator_motors``) -> pedal split (one pedal at a time) -> powertrain
(``icev`` or ``bev``) -> longitudinal dynamics with grade and brake (``longitudinal``) ->
kinematic bicycle (``lateral``). The command holds the *motor set-points* exactly as the motor driver
would pass them on (signed pedal position, steering-wheel angle). NaN set-points are counted in
``bad_commands`` and the motors hold their positions. Configs: :class:`IcevConfig` /
:class:`EvConfig` (``etc/vehicles/icev.toml`` / ``ev.toml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from vilrt.plant.actuator_motors import ActuatorParams, ServoAxis, split_pedal
from vilrt.plant.bev import EvParams, EvPowertrain
from vilrt.plant.ecu import EcuParams
from vilrt.plant.icev import IcevParams, IcevPowertrain
from vilrt.plant.lateral import BicycleKinematics, LateralParams
from vilrt.plant.longitudinal import BodyParams, Longitudinal, Road
from vilrt.plant.motor_driver import MotorDriverParams
from vilrt.plant.sensors import SensorParams


@dataclass(frozen=True, slots=True)
class VehicleParams:
    body: BodyParams = BodyParams()
    actuators: ActuatorParams = ActuatorParams()
    lateral: LateralParams = LateralParams()
    sensors: SensorParams = SensorParams()
    max_substep_s: float = 0.01


@dataclass(frozen=True, slots=True)
class IcevConfig:
    """``etc/vehicles/icev.toml``: Mazda CX-7 (OBD-II on 11-bit CAN, paper)."""

    vehicle: VehicleParams = VehicleParams()
    powertrain: IcevParams = IcevParams()
    motor_driver: MotorDriverParams = MotorDriverParams()
    ecu: EcuParams = EcuParams()


LEAF_VEHICLE = VehicleParams(
    body=BodyParams(
        mass_kg=1620.0, drag_coefficient=0.28, frontal_area_m2=2.29, rolling_resistance=0.0095, wheel_radius_m=0.316
    ),
    lateral=LateralParams(wheelbase_m=2.70, steering_ratio=15.6),
)


@dataclass(frozen=True, slots=True)
class EvConfig:
    """``etc/vehicles/ev.toml``: Nissan Leaf (curb 1,520 kg + driver/instruments, Cd 0.28, 205/55 R16)."""

    vehicle: VehicleParams = field(default_factory=lambda: LEAF_VEHICLE)
    powertrain: EvParams = EvParams()
    motor_driver: MotorDriverParams = MotorDriverParams()
    ecu: EcuParams = EcuParams()


@dataclass(slots=True)
class PlantCommand:
    pedal_setpoint: float = 0.0  # signed: > 0 accelerator, < 0 brake, in [-1, 1]
    steer_setpoint_rad: float = 0.0  # steering-wheel angle


class PlantState:
    """Truth of the vehicle after the last step (one object, updated in place)."""

    __slots__ = (
        "t_ns",
        "v_mps",
        "a_mps2",
        "s_m",
        "x_m",
        "y_m",
        "heading_rad",
        "yaw_rate_radps",
        "grade_rad",
        "pedal_pos",
        "accel_pedal",
        "brake_pedal",
        "steer_pos_rad",
        "road_wheel_angle_rad",
        "friction_brake_n",
    )

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, 0.0)
        self.t_ns = 0


class VehiclePlant:
    """Vehicle dynamics + powertrain; ``powertrain`` is an :class:`IcevPowertrain` or :class:`EvPowertrain`."""

    __slots__ = (
        "params",
        "powertrain",
        "state",
        "bad_commands",
        "_pedal",
        "_steer",
        "_long",
        "_lat",
        "_road",
        "_is_ev",
        "_t_s",
    )

    def __init__(
        self,
        params: VehicleParams,
        powertrain: IcevPowertrain | EvPowertrain,
        v0_mps: float = 0.0,
        x0_m: float = 0.0,
        y0_m: float = 0.0,
        heading0_rad: float = 0.0,
        pedal0: float = 0.0,
        steer0_rad: float = 0.0,
    ) -> None:
        self.params = params
        self.powertrain = powertrain
        self._is_ev = isinstance(powertrain, EvPowertrain)
        self._pedal = ServoAxis(params.actuators.pedal, pedal0)
        self._steer = ServoAxis(params.actuators.steer, steer0_rad)
        self._long = Longitudinal(params.body, v0_mps)
        self._lat = BicycleKinematics(params.lateral, x0_m, y0_m, heading0_rad)
        self._road = Road(params.body)
        self.state = PlantState()
        self.bad_commands = 0
        self._t_s = 0.0
        self._publish()

    @classmethod
    def from_config(cls, config: IcevConfig | EvConfig, seed: int = 0, **initial: float) -> VehiclePlant:
        """Build the plant for a vehicle config (ICEV or EV)."""
        r = config.vehicle.body.wheel_radius_m
        if isinstance(config, EvConfig):
            return cls(config.vehicle, EvPowertrain(config.powertrain, r), **initial)
        return cls(config.vehicle, IcevPowertrain(config.powertrain, r, seed=seed), **initial)

    def step(self, dt_s: float, command: PlantCommand) -> PlantState:
        """Advance the plant by ``dt_s`` (sub-stepped at ``max_substep_s``)."""
        pedal_sp, steer_sp = command.pedal_setpoint, command.steer_setpoint_rad
        if not (math.isfinite(pedal_sp) and math.isfinite(steer_sp)):
            self.bad_commands += 1
        n = max(1, math.ceil(dt_s / self.params.max_substep_s - 1e-9))
        h = dt_s / n
        for _ in range(n):
            self._substep(h, pedal_sp, steer_sp)
        self._publish()
        return self.state

    def _substep(self, h: float, pedal_sp: float, steer_sp: float) -> None:
        pedal = self._pedal.step(h, pedal_sp)
        steer = self._steer.step(h, steer_sp)
        accel, brake = split_pedal(pedal, self.params.actuators.lever_gap)
        lon = self._long
        v = lon.v_mps
        brake_demand = lon.brake_demand_n(brake)
        if self._is_ev:
            drive, friction = self.powertrain.step(h, v, accel, brake_demand)
        else:
            drive, friction = self.powertrain.step(h, v, accel), brake_demand
        s0 = lon.s_m
        v_new = lon.step(h, drive, friction, self._road.grade(s0))
        self._lat.step(h, v_new, steer, lon.s_m - s0)
        self._t_s += h

    def _publish(self) -> None:
        st, lon, lat = self.state, self._long, self._lat
        st.t_ns = round(self._t_s * 1e9)
        st.v_mps, st.a_mps2, st.s_m = lon.v_mps, lon.a_mps2, lon.s_m
        st.x_m, st.y_m, st.heading_rad, st.yaw_rate_radps = lat.x_m, lat.y_m, lat.heading_rad, lat.yaw_rate_radps
        st.road_wheel_angle_rad = lat.road_wheel_angle_rad
        st.grade_rad = self._road.grade(lon.s_m)
        st.pedal_pos, st.steer_pos_rad = self._pedal.pos, self._steer.pos
        st.accel_pedal, st.brake_pedal = split_pedal(self._pedal.pos, self.params.actuators.lever_gap)
        st.friction_brake_n = lon.brake_force_n
