"""ICEV fuel truth: the engine efficiency map and the plant along the paper's measured traces
(issue 10, items 1-2; calibration in tools/calibrate_fuel_truth.py, docs/fidelity.md)."""

import numpy as np
import pytest

from vilrt.plant.engine_map import EngineMap, EngineMapParams
from vilrt.plant.paper_traces import CONTROLLERS, fit_all, savings_pct
from vilrt.plant.speed_trace import follow_speed_trace, trace_in_time
from vilrt.plant.vehicle import IcevConfig, VehiclePlant

CX7 = IcevConfig().powertrain


def _brake_efficiency(rpm: float, torque_nm: float) -> float:
    m = EngineMap(CX7.engine)
    pumping = CX7.pumping_torque_nm * (1.0 - torque_nm / 350.0)
    return m.brake_efficiency(rpm, torque_nm, m.friction_torque_nm(rpm) + pumping)


def test_brake_efficiency_map_has_the_shape_of_a_turbo_di_engine():
    speeds, torques = (1000, 1500, 2000, 2500, 3000, 4000, 5000), np.arange(10.0, 351.0, 10.0)
    grid = np.array([[_brake_efficiency(r, t) for t in torques] for r in speeds])
    assert 0.31 < grid.max() < 0.38                              # published peak BTE ~35-37 %
    peak_rpm = speeds[int(np.argmax(grid.max(axis=1)))]
    assert 1500 <= peak_rpm <= 3000                              # best at mid speed, high load
    assert np.all(grid[:, torques == 30.0] < 0.20)               # light load: friction + pumping
    assert np.all(np.diff(grid[:, torques <= 150.0], axis=1) > 0)  # rising with load below mid load
    assert np.all(np.diff(grid[:, torques == 100.0].ravel()) < 0)  # and falling with speed


def test_friction_follows_the_fmep_correlation_scaled():
    p = EngineMapParams(fmep_scale=1.0)
    m = EngineMap(p)
    nm_per_bar = 1e5 * p.displacement_l * 1e-3 / (4 * np.pi)
    assert m.friction_torque_nm(2000.0) == pytest.approx((0.97 + 0.30 + 0.20) * nm_per_bar)   # 1.47 bar
    assert EngineMap(EngineMapParams(fmep_scale=0.5)).friction_torque_nm(2000.0) == pytest.approx(
        0.5 * m.friction_torque_nm(2000.0))


def test_speed_trace_is_followed_and_its_time_axis_is_the_integral_of_dx_over_v():
    x = np.array([0.0, 100.0, 300.0, 600.0])
    v = np.array([10.0, 10.0, 20.0, 20.0])
    t, xs, vs = trace_in_time(x, v, 0.05)
    assert t[-1] == pytest.approx(10.0 + 200.0 / 15.0 + 15.0, abs=0.05)
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=10.0)
    speed = follow_speed_trace(plant, t, vs, lambda p: p.state.v_mps)
    assert np.sqrt(np.mean((speed - vs) ** 2)) < 0.15


@pytest.fixture(scope="module")
def fits():
    return fit_all(IcevConfig())


def test_calibrated_plant_matches_the_paper_lap3_fuel_of_every_controller(fits):
    error = {f.controller: f.fuel_plant_g / f.fuel_measured_g - 1.0 for f in fits}
    assert all(abs(e) < 0.12 for e in error.values()), error     # the Willans plant: IDM +22 %
    # g/s, 50 m bins. WIE's 1.72 is mostly its U-turn exit (6 g/s over 1540-1650 m, 0.4-1.6
    # elsewhere): the digitised speed rises there faster than the car can, so the trace-following
    # robot runs at full load, where the engine is at its richest (docs/fidelity.md, stop 24).
    assert all(f.rmse_gps < 1.8 for f in fits)


def test_plant_ranks_the_controllers_as_the_paper_measured(fits):
    save = savings_pct(fits)
    plant = {c: save[c][1] for c in CONTROLLERS}
    assert plant["MPC_C"] < plant["MPC_U"] < plant["WIE"] == 0.0
    assert plant["IDM"] < plant["MPC_U"]
