"""ICEV (Mazda CX-7 like) and BEV (Nissan Leaf like) powertrain behaviour and truth accounting."""

import statistics

import pytest
from plant_helpers import run

from vilrt.plant.icev import LAMBDA_REPORTED_IN_DFCO
from vilrt.plant.table import Table1D
from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant


def test_icev_lambda_goes_rich_at_high_load_only():
    plant = VehiclePlant.from_config(IcevConfig())
    pt = plant.powertrain
    lambdas = []
    cmd = PlantCommand(1.0)
    for _ in range(1200):
        plant.step(0.01, cmd)
        lambdas.append(pt.lambda_cmd)
    assert 0.70 <= min(lambdas) < 0.75                                 # full load: lambda_min
    assert not pt.closed_loop and pt.stft_pct == 0.0  # open loop while rich
    cruise = VehiclePlant.from_config(IcevConfig(), v0_mps=20.0)
    run(cruise, 3.0, 0.15)
    assert cruise.powertrain.lambda_cmd == 1.0 and cruise.powertrain.closed_loop


@pytest.mark.parametrize("pedal, lambda_range", [(0.55, (1.0, 1.0)), (0.8, (0.80, 0.90))])
def test_icev_enrichment_follows_the_load_not_the_power(pedal, lambda_range):
    """A firm pull-away in a low gear (load ~0.7 of full-load torque) is rich at a third of rated
    power, as the paper's MPCs were (richest lambda 0.88); a moderate one (load ~0.38) is not."""
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=8.0)
    pt = plant.powertrain
    run(plant, 1.5, pedal)
    load = pt.torque_nm / Table1D(pt.p.torque_curve_rpm, pt.p.torque_curve_nm)(pt.engine_rpm)
    brake_power_w = pt.torque_nm * pt.engine_rpm / 60.0 * 6.283185307179586
    assert brake_power_w < 0.45 * 182e3                                 # 182 kW rated (Mazda spec sheet)
    assert lambda_range[0] <= pt.lambda_cmd <= lambda_range[1], (load, pt.lambda_cmd)
    assert pt.closed_loop == (pt.lambda_cmd == 1.0)


def test_icev_signal_ranges_and_fuel_truth():
    plant = VehiclePlant.from_config(IcevConfig())
    pt = plant.powertrain
    run(plant, 5.0, 0.0)
    idle_l_per_h = pt.fuel_rate_gps * 3600 / 1000 / 0.745
    assert 0.5 < idle_l_per_h < 1.5 and 600 < pt.engine_rpm < 900 and 1.5 < pt.maf_gps < 5.0
    mass0 = pt.fuel_mass_g
    integral = 0.0
    cmd = PlantCommand(0.8)
    for _ in range(1000):
        plant.step(0.01, cmd)
        integral += pt.fuel_rate_gps * 0.01
        assert pt.engine_rpm <= 6500.0 and pt.maf_gps < 220.0
    assert pt.fuel_mass_g - mass0 == pytest.approx(integral, rel=1e-9)
    assert pt.fuel_volume_l == pytest.approx(pt.fuel_mass_g / 1000 / 0.745)
    assert pt.gear >= 3


def test_icev_deceleration_fuel_cut():
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=25.0)
    run(plant, 2.0, 0.0)
    pt = plant.powertrain
    assert pt.fuel_cut and pt.fuel_rate_gps == 0.0 and pt.lambda_cmd == LAMBDA_REPORTED_IN_DFCO
    assert plant.state.a_mps2 < -0.3  # engine braking + road load


def test_icev_fuel_trims_scatter_around_the_needed_trim():
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=15.0)
    pt = plant.powertrain
    run(plant, 2.0, 0.12)
    stft, total = [], []
    cmd = PlantCommand(0.12)
    for _ in range(3000):
        plant.step(0.01, cmd)
        stft.append(pt.stft_pct)
        total.append(pt.stft_pct + pt.ltft_pct)
    assert 1.0 < statistics.pstdev(stft) < 5.0  # realistic scatter
    e_a_true = Table1D(pt.p.maf_error_gps, pt.p.maf_error_factor)(pt.maf_gps)
    needed = 100 * (e_a_true * (1 + pt.p.injector_error) - 1)
    assert statistics.fmean(total) == pytest.approx(needed, abs=1.0)


def test_ev_battery_model():
    config = EvConfig()
    plant = VehiclePlant.from_config(config)
    pt = plant.powertrain
    soc0 = pt.soc
    charge_ah = 0.0
    cmd = PlantCommand(0.7)
    for _ in range(1000):
        plant.step(0.01, cmd)
        charge_ah += pt.current_a * 0.01 / 3600
        assert pt.terminal_v == pytest.approx(pt.ocv_v - 0.1 * pt.current_a, rel=1e-12)
    assert pt.current_a > 100.0 and pt.terminal_v < pt.ocv_v
    assert soc0 - pt.soc == pytest.approx(charge_ah / config.powertrain.battery_capacity_ah, rel=1e-9)
    e_before = pt.energy_regen_j
    cmd = PlantCommand(-0.25)
    regen_powers = []
    for _ in range(300):
        plant.step(0.01, cmd)
        regen_powers.append(pt.battery_power_w)
    assert pt.current_a < 0 and pt.terminal_v > pt.ocv_v  # regen charges
    assert pt.energy_regen_j < e_before
    assert min(regen_powers) >= -config.powertrain.max_charge_power_w - 1e-6
    assert pt.energy_net_j == pytest.approx(pt.energy_discharge_j + pt.energy_regen_j)


def test_ev_regen_fades_at_low_speed_and_friction_takes_over():
    plant = VehiclePlant.from_config(EvConfig(), v0_mps=1.0)
    run(plant, 0.5, -0.3)
    assert plant.powertrain.regen_force_n == pytest.approx(0.0, abs=1.0)
    assert plant.state.friction_brake_n > 1000.0
