"""The simulated cars behave like the paper's cars in public figures (calibration targets).

Targets: Mazda CX-7 2.3T 0-100 km/h ~8 s, EPA highway 24 mpg (9.8 L/100 km); Nissan Leaf 0-100 km/h
~11 s, ~120-160 Wh/km (battery side) at a steady 80 km/h.
"""

import pytest

from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant


def _zero_to_100_s(config):
    plant = VehiclePlant.from_config(config)
    cmd = PlantCommand(1.0)
    for k in range(3000):
        plant.step(0.01, cmd)
        if plant.state.v_mps >= 100 / 3.6:
            return (k + 1) * 0.01
    return float("inf")


def _steady_cruise(config, v_target):
    plant = VehiclePlant.from_config(config, v0_mps=v_target)
    cmd = PlantCommand(0.1)
    integral = 0.0
    for _ in range(4000):  # PI on the pedal, 40 s
        err = v_target - plant.state.v_mps
        integral += err * 0.01
        cmd.pedal_setpoint = min(1.0, max(-1.0, 0.5 * err + 0.05 * integral + 0.1))
        plant.step(0.01, cmd)
    assert plant.state.v_mps == pytest.approx(v_target, abs=0.05)
    return plant.powertrain


@pytest.mark.parametrize("config, lo, hi", [(IcevConfig(), 6.0, 10.0), (EvConfig(), 9.0, 13.0)], ids=["icev", "ev"])
def test_zero_to_100_kmh(config, lo, hi):
    assert lo < _zero_to_100_s(config) < hi


def test_icev_highway_consumption():
    pt = _steady_cruise(IcevConfig(), 22.2)
    l_per_100km = pt.fuel_rate_gps / 1000 / pt.p.fuel_density_kgpl / 22.2 * 1e5
    assert 7.0 < l_per_100km < 11.0 and pt.lambda_cmd == 1.0


def test_ev_highway_consumption():
    pt = _steady_cruise(EvConfig(), 22.2)
    wh_per_km = pt.battery_power_w / 22.2 / 3.6
    assert 100.0 < wh_per_km < 170.0 and pt.current_a > 0
