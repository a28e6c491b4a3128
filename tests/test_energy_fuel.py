"""Fuel model on synthetic signals: eqs. (fuelest), (mafcorrdef), binning, e_F calibration, integration."""

import math
from dataclasses import replace

import pytest

from vilrt.energy.fuel import (
    FuelIntegrator,
    FuelModel,
    FuelModelParams,
    FuelRow,
    FuelRowAssembler,
    airflow_correction_sample,
    calibrate_e_f,
    estimate_fuel_volume_l,
    fit_trim_bins,
    fuel_rate_gps,
)

FLAT = replace(FuelModelParams(), trim_factor_maf_gps=(0.0, 200.0), trim_factor=(1.0, 1.0))


def test_equations_exact():
    assert airflow_correction_sample(ltft_pct=3.0, stft_pct=-1.0, e_f=0.01) == pytest.approx(1.01)
    assert fuel_rate_gps(28.2, 1.0, 1.0, 14.1, 1.5) == pytest.approx(2.0)
    assert fuel_rate_gps(28.2, 0.8, 1.05, 14.1, 1.5) == pytest.approx(28.2 / (14.1 * 0.8) * 1.05)
    assert fuel_rate_gps(1.5, 1.99997, 1.0, 14.1, 1.5) == 0.0  # fuel cut-off


def test_paper_curve_is_the_default_correction():
    model = FuelModel()
    assert model.ea_bar(50.0) == pytest.approx(1.04436)
    assert model.ea_bar(55.0) == pytest.approx((1.04436 + 1.03361) / 2)
    assert model.ea_bar(500.0) == pytest.approx(1.01628)  # clamped


def test_constant_flow_integrates_exactly():
    # 14.1 g/s air at lambda 1 with E_A_bar 1 -> 1 g/s fuel; 100 s at 8 Hz -> 100 g
    rows = [FuelRow(k / 8.0, 14.1, 1.0, 0.0, 0.0) for k in range(801)]
    assert estimate_fuel_volume_l(rows, FLAT) == pytest.approx(0.1 / FLAT.fuel_density_kgpl, rel=1e-12)


def test_linear_ramp_trapezoid_exact():
    rows = [FuelRow(t, 14.1 * t, 1.0, 0.0, 0.0) for t in (0.0, 0.5, 1.0, 2.0)]  # rate = t g/s
    assert estimate_fuel_volume_l(rows, FLAT) * FLAT.fuel_density_kgpl * 1000 == pytest.approx(2.0)


def test_gaps_and_bad_samples_are_skipped_and_counted():
    integ = FuelIntegrator(FuelModel(FLAT))
    for t, maf in ((0.0, 14.1), (1.0, 14.1), (1.5, math.nan), (2.0, 14.1), (5.0, 14.1), (5.5, 14.1)):
        integ.add(t, maf, 1.0)
    integ.add(6.0, 14.1, 0.0)  # lambda 0: invalid
    assert integ.mass_g == pytest.approx(1.0 + 0.5)
    assert integ.bad_samples == 2 and integ.skipped_intervals == 1


def test_bins_average_closed_loop_trims_only():
    rows = []
    for k in range(100):
        rows.append(FuelRow(k, 5.0, 1.0, 2.0 + (k % 2) * 2.0, 1.0))  # bin 0: trims 3 or 5 -> 1.04
        rows.append(FuelRow(k, 25.0, 1.0, -1.0, 0.0))  # bin 2: 0.99
        rows.append(FuelRow(k, 25.0, 0.8, 0.0, 20.0))  # open loop: ignored
    centres, trims = fit_trim_bins(rows, bin_width_gps=10.0)
    assert centres == (5.0, 25.0) and trims == pytest.approx((1.04, 0.99))


def test_e_f_calibration_recovers_a_known_offset():
    rows = [FuelRow(k / 8.0, 20.0 + 10 * math.sin(k / 50), 1.0, 0.0, 0.0) for k in range(2000)]
    params = replace(FLAT, trim_factor=(1.03, 1.03))
    true_params = replace(params, e_f=0.02)
    known = estimate_fuel_volume_l(rows, true_params)
    assert calibrate_e_f(rows, known, params) == pytest.approx(0.02, abs=1e-12)


def test_row_assembler_holds_latest_values():
    asm = FuelRowAssembler()
    assert asm.add(0.0, "lambda_cmd", 0.9) is None
    row = asm.add(0.1, "maf_gps", 30.0)
    assert row.maf_gps == 30.0 and row.lambda_cmd == 0.9 and math.isnan(row.stft_pct)
