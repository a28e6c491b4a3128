"""Closed 100 Hz loop on the project's simulated vehicle (``vilrt.plant``): its INS/RTK sensor
models -> Kalman estimator -> fused pedal controller -> motor set-point, with a graded road."""

from __future__ import annotations

import dataclasses
import math

from lowlevel_loop import Trace

from vilrt.control.estimator import EstimatorParams, SpeedEstimator
from vilrt.control.following_params import TargetGeneratorParams
from vilrt.control.idm import IdmTargetGenerator
from vilrt.control.pedal_controller import PedalController, PedalControllerParams
from vilrt.control.pedal_map import PedalMap, PedalMapParams
from vilrt.plant.longitudinal import BodyParams
from vilrt.plant.sensors import SensorSuite
from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant

DT_S = 0.01
CONFIGS = {"icev": IcevConfig, "ev": EvConfig}


def graded_config(vehicle: str, grade_amplitude: float, wavelength_m: float = 400.0):
    """The vehicle config with a sinusoidal grade table repeated every ``wavelength_m``."""
    cfg = CONFIGS[vehicle]()
    n = 33
    s = tuple(wavelength_m * k / (n - 1) for k in range(n))
    g = tuple(math.atan(grade_amplitude * math.sin(2 * math.pi * k / (n - 1))) for k in range(n))
    body: BodyParams = dataclasses.replace(cfg.vehicle.body, grade_s_m=s, grade_rad=g,
                                           grade_period_m=wavelength_m)
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, body=body))


def run_square_wave_real(vehicle: str, map_params: PedalMapParams, ctrl_params: PedalControllerParams,
                         grade_amplitude: float, levels_mps=(6.0, 14.0), period_s: float = 40.0,
                         duration_s: float = 120.0):
    cfg = graded_config(vehicle, grade_amplitude)
    plant = VehiclePlant.from_config(cfg, v0_mps=levels_mps[0])
    sensors = SensorSuite(cfg.vehicle.sensors, seed=3)
    est = SpeedEstimator(EstimatorParams())
    ctrl = PedalController(ctrl_params, PedalMap(map_params))
    command = PlantCommand()
    target = IdmTargetGenerator(TargetGeneratorParams(), levels_mps[0])
    trace = Trace()
    for k in range(int(round(duration_s / DT_S))):
        st = plant.step(DT_S, command)
        t = st.t_ns * 1e-9
        ins, rtk = sensors.poll(st.t_ns, st.v_mps, st.a_mps2, st.heading_rad, st.x_m, st.y_m)
        if ins is not None:
            est.update_speed(ins.t_ns * 1e-9, ins.speed_mps)
            est.update_acceleration(ins.t_ns * 1e-9, ins.accel_mps2)
        if rtk is not None:
            est.update_position(rtk.t_ns * 1e-9, math.hypot(rtk.x_m, rtk.y_m))  # straight road
        e = est.estimate(t)
        v0 = levels_mps[int(t // (period_s / 2.0)) % len(levels_mps)]
        a_d, _ = target.step(v0, DT_S, v_measured_mps=e.v_mps)
        cmd = ctrl.step(a_d, e.v_mps, e.a_mps2, DT_S, e.valid)
        command.pedal_setpoint = cmd.pedal
        trace.t_s.append(t)
        trace.v_mps.append(st.v_mps)
        trace.v0_mps.append(v0)
        trace.a_d.append(a_d)
        trace.a_mps2.append(st.a_mps2)
        trace.pedal.append(cmd.pedal)
        trace.region.append(cmd.region)
    return trace, ctrl
