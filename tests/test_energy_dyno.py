"""Simulated chassis-dyno runs (like the paper's Table fuelval): calibrated OBD estimates vs plant truth."""

from dataclasses import replace

import pytest
from dyno import ev_run, icev_run

from vilrt.energy.battery import BatteryEnergyParams, battery_energy, fit_series_resistance
from vilrt.energy.fuel import FuelModelParams, calibrate_e_f, estimate_fuel_volume_l, fit_trim_bins


@pytest.fixture(scope="module")
def icev_runs():
    return icev_run(seed=3, duration_s=600.0), icev_run(seed=11, duration_s=400.0)


def calibrated_params(cal_rows, cal_truth_l) -> FuelModelParams:
    """E_A_bar bins fitted from the logged trims, then e_F from the known-volume test (paper test 3)."""
    centres, trims = fit_trim_bins(cal_rows, bin_width_gps=10.0)
    params = replace(FuelModelParams(), trim_factor_maf_gps=centres, trim_factor=trims)
    return replace(params, e_f=calibrate_e_f(cal_rows, cal_truth_l, params))


def test_calibrated_fuel_estimate_within_2_percent(icev_runs):
    (cal_rows, cal_truth_l), (val_rows, val_truth_l) = icev_runs
    calibrated = calibrated_params(cal_rows, cal_truth_l)
    e_f = calibrated.e_f
    assert estimate_fuel_volume_l(cal_rows, calibrated) == pytest.approx(cal_truth_l, rel=1e-9)
    estimate = estimate_fuel_volume_l(val_rows, calibrated)
    print(f"\nfuel: truth {val_truth_l:.3f} L, estimate {estimate:.3f} L, e_F {e_f:.4f}")
    assert estimate == pytest.approx(val_truth_l, rel=0.01)   # measured -0.3 %
    assert 0.0 < e_f < 0.05  # plant injector error is 0.02
    uncorrected = replace(FuelModelParams(), trim_factor_maf_gps=(0.0, 1.0), trim_factor=(1.0, 1.0))
    assert abs(estimate_fuel_volume_l(val_rows, uncorrected) / val_truth_l - 1.0) > 0.02  # correction matters


def test_paper_curve_alone_is_off_by_the_units_scatter_and_calibration_improves(icev_runs):
    """The plant's MAF error is its own unit's curve (the paper's with per-unit scatter on another
    grid), so the shipped fleet curve misses it by about 1 % and the unit's calibration does better."""
    (cal_rows, cal_truth_l), (val_rows, val_truth_l) = icev_runs
    paper_error = estimate_fuel_volume_l(val_rows, FuelModelParams()) / val_truth_l - 1.0
    calibrated = calibrated_params(cal_rows, cal_truth_l)
    calibrated_error = estimate_fuel_volume_l(val_rows, calibrated) / val_truth_l - 1.0
    print(f"\nfuel: paper curve {100 * paper_error:+.2f} %, calibrated {100 * calibrated_error:+.2f} %")
    assert 0.005 < abs(paper_error) < 0.02                   # measured -1.1 % (seeds 3 / 11)
    assert abs(calibrated_error) < 0.5 * abs(paper_error)    # measured -0.3 %


def test_ev_battery_estimate_within_2_percent():
    (t, v, i, soc), (net, discharge, regen) = ev_run(seed=5, duration_s=600.0)
    est = battery_energy(t, v, i, BatteryEnergyParams(series_resistance_ohm=0.1))
    print(f"\nbattery: truth {net:.4f} kWh ({discharge:.4f} / {regen:.4f}), estimate {est}")
    assert est.net_kwh == pytest.approx(net, rel=0.02)
    assert est.discharge_kwh == pytest.approx(discharge, rel=0.02)
    assert est.regen_kwh == pytest.approx(regen, rel=0.05) and est.regen_kwh < 0
    r_s, _, _ = fit_series_resistance(soc, v, i)
    assert r_s == pytest.approx(0.1, rel=0.2)
