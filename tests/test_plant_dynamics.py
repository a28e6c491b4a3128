"""Longitudinal and lateral dynamics, actuator motors, pedal regions of the simulated vehicle."""

import dataclasses
import math

import pytest
from plant_helpers import run

from vilrt.plant.actuator_motors import ServoAxis, ServoParams, split_pedal
from vilrt.plant.lateral import LateralParams
from vilrt.plant.longitudinal import G_MPS2, BodyParams, Longitudinal
from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant

CONFIGS = [IcevConfig(), EvConfig()]


def test_coast_deceleration_matches_road_load():
    body = BodyParams()
    lon = Longitudinal(body, v0_mps=25.0)
    lon.step(0.01, 0.0, 0.0, 0.0)
    expected = -(
        0.5 * body.air_density_kgpm3 * body.drag_coefficient * body.frontal_area_m2 * 25.0**2
        + body.mass_kg * G_MPS2 * body.rolling_resistance
    ) / (body.rotating_mass_factor * body.mass_kg)
    assert lon.a_mps2 == pytest.approx(expected, rel=1e-9)


def test_grade_downhill_accelerates_and_brake_holds_at_standstill():
    body = BodyParams()
    theta = math.atan(0.06)
    lon = Longitudinal(body)
    for _ in range(100):
        lon.step(0.01, 0.0, 0.0, -theta)
    expected = G_MPS2 * (math.sin(theta) - body.rolling_resistance * math.cos(theta)) / body.rotating_mass_factor
    assert lon.a_mps2 == pytest.approx(expected, rel=1e-3)  # aero at < 0.5 m/s is negligible
    held = Longitudinal(body)
    for _ in range(100):
        held.step(0.01, 0.0, held.brake_demand_n(0.3), -theta)
    assert held.v_mps == 0.0


@pytest.mark.parametrize("config", CONFIGS, ids=["icev", "ev"])
def test_creep_below_idle_and_brake_stops_it(config):
    plant = VehiclePlant.from_config(config)
    st = run(plant, 20.0, 0.0)
    creep = config.powertrain.creep_speed_mps
    assert 0.3 < st.v_mps < creep
    st = run(plant, 5.0, -0.3)
    assert st.v_mps == 0.0


@pytest.mark.parametrize("config", CONFIGS, ids=["icev", "ev"])
def test_accelerator_region_monotone_and_nonlinear(config):
    accel = []
    for pedal in (0.2, 0.4, 0.8):
        plant = VehiclePlant.from_config(config, v0_mps=10.0)
        run(plant, 1.5, pedal)  # motor travel and torque lag settle, speed still near 10 m/s
        accel.append(plant.state.a_mps2)
    assert accel[0] < accel[1] < accel[2]
    assert accel[1] / accel[0] > 2.2 or accel[1] / accel[0] < 1.8  # not a linear map


@pytest.mark.parametrize("config", CONFIGS, ids=["icev", "ev"])
def test_brake_region_monotone(config):
    decel = []
    for pedal in (-0.15, -0.3, -0.6):
        plant = VehiclePlant.from_config(config, v0_mps=20.0)
        run(plant, 0.6, pedal)
        decel.append(plant.state.a_mps2)
    assert decel[0] > decel[1] > decel[2] and decel[2] < -3.0


def test_servo_rate_limit_and_one_pedal_at_a_time():
    servo = ServoAxis(ServoParams(time_constant_s=0.03, max_rate_per_s=4.0), pos=0.5)
    seen_release = False
    for k in range(100):
        pos = servo.step(0.005, -0.5)
        accel, brake = split_pedal(pos, 0.02)
        assert accel == 0.0 or brake == 0.0
        seen_release |= accel == 0.0 and brake == 0.0
        assert abs(pos - 0.5) <= 4.0 * 0.005 * (k + 1) + 1e-12
    assert seen_release and servo.pos == pytest.approx(-0.5, abs=1e-3)
    servo.step(0.01, math.nan)
    assert servo.pos == pytest.approx(-0.5, abs=1e-3)


def test_bicycle_circle_radius():
    config = IcevConfig()
    lat: LateralParams = config.vehicle.lateral
    plant = VehiclePlant.from_config(config, v0_mps=5.0)
    steer = 2.0  # steering-wheel angle
    run(plant, 1.0, 0.05, steer)  # let the steering motor settle
    delta = plant.state.road_wheel_angle_rad
    assert delta == pytest.approx(steer / lat.steering_ratio, rel=1e-3)
    v = plant.state.v_mps
    assert plant.state.yaw_rate_radps == pytest.approx(v * math.tan(delta) / lat.wheelbase_m, rel=1e-6)
    # positions on a circle of radius L / tan(delta) around a fixed centre
    radius = lat.wheelbase_m / math.tan(delta)
    pts = []
    for _ in range(5):
        run(plant, 1.0, 0.05, steer)
        st = plant.state
        pts.append(
            (
                st.x_m + radius * math.cos(st.heading_rad + math.pi / 2),
                st.y_m + radius * math.sin(st.heading_rad + math.pi / 2),
            )
        )
    for cx, cy in pts[1:]:
        assert math.hypot(cx - pts[0][0], cy - pts[0][1]) < 0.02 * radius


def test_substepping_is_consistent():
    a = VehiclePlant.from_config(EvConfig())
    b = VehiclePlant.from_config(EvConfig())
    for _ in range(50):
        a.step(0.1, PlantCommand(0.5, 0.3))
    for _ in range(500):
        b.step(0.01, PlantCommand(0.5, 0.3))
    assert a.state.v_mps == pytest.approx(b.state.v_mps, rel=1e-9)
    assert a.state.x_m == pytest.approx(b.state.x_m, rel=1e-9)


def test_nan_command_counted_and_state_stays_finite():
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=10.0)
    run(plant, 0.5, 0.3)
    plant.step(0.01, PlantCommand(math.nan, math.inf))
    st = run(plant, 0.5, math.nan)
    assert plant.bad_commands == 51
    assert all(math.isfinite(getattr(st, n)) for n in ("v_mps", "x_m", "pedal_pos", "steer_pos_rad"))


def test_grade_profile_from_config():
    body = dataclasses.replace(
        BodyParams(), grade_s_m=(0.0, 100.0, 200.0), grade_rad=(0.0, 0.05, 0.0), grade_period_m=200.0
    )
    vehicle = dataclasses.replace(IcevConfig().vehicle, body=body)
    plant = VehiclePlant.from_config(IcevConfig(vehicle=vehicle), v0_mps=10.0)
    run(plant, 10.0, 0.3)
    s = plant.state.s_m % 200.0
    expected = 0.05 * (s / 100.0 if s < 100.0 else (200.0 - s) / 100.0)
    assert plant.state.grade_rad == pytest.approx(expected, rel=1e-6)
