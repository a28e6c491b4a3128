"""Battery energy eq. (ebattery) on synthetic signals; R_s fit."""

import math

import numpy as np
import pytest

from vilrt.energy.battery import BatteryEnergyIntegrator, BatteryEnergyParams, battery_energy, fit_series_resistance


def test_constant_discharge_exact():
    t = np.arange(0.0, 3600.0 + 0.125, 0.25)
    e = battery_energy(t, np.full_like(t, 360.0), np.full_like(t, 10.0), BatteryEnergyParams(0.1))
    assert e.net_kwh == pytest.approx((360.0 * 10.0 + 0.1 * 100.0) / 1000.0, rel=1e-12)
    assert e.regen_kwh == 0.0


def test_trapezoid_terms_and_regen_separated():
    # two intervals of 1 s: discharge at 100 A then regen at -50 A
    t, v, i = [0.0, 1.0, 2.0, 3.0], [350.0, 350.0, 370.0, 370.0], [100.0, 100.0, -50.0, -50.0]
    e = battery_energy(t, v, i, BatteryEnergyParams(0.1))
    p = [vv * ii + 0.1 * ii * ii for vv, ii in zip(v, i)]
    terms = [(p[k] + p[k + 1]) / 2 for k in range(3)]
    assert e.discharge_kwh * 3.6e6 == pytest.approx(sum(x for x in terms if x > 0))
    assert e.regen_kwh * 3.6e6 == pytest.approx(sum(x for x in terms if x < 0))
    assert e.net_kwh == pytest.approx(e.discharge_kwh + e.regen_kwh)


def test_invalid_voltage_and_gaps_counted():
    integ = BatteryEnergyIntegrator(BatteryEnergyParams(0.1, max_gap_s=1.0))
    for t, v in ((0.0, 360.0), (0.25, math.nan), (0.5, 360.0), (0.75, 360.0), (5.0, 360.0)):
        integ.add(t, v, 10.0)
    assert integ.bad_samples == 1 and integ.skipped_intervals == 1
    assert integ.discharge_j == pytest.approx((360.0 * 10 + 10.0) * 0.25)


def test_fit_series_resistance_exact_on_linear_model():
    rng = np.random.default_rng(0)
    soc = rng.uniform(30, 80, 200)
    i = rng.uniform(-80, 200, 200)
    v = 330.0 + 0.6 * soc - 0.1 * i
    r_s, a, b = fit_series_resistance(soc, v, i)
    assert (r_s, a, b) == (pytest.approx(0.1), pytest.approx(330.0), pytest.approx(0.6))
