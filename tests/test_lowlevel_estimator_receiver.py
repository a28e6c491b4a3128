"""The estimator fuses the receivers' reported standard deviations and gates RTK by fix type."""

import math

import pytest

from vilrt.control.estimator import EstimatorParams, SpeedEstimator
from vilrt.drivers.gnss.epoch import FixType


def pulled_by_second_fix(std=math.nan, fix=FixType.RTK_FIXED):
    """Position estimate after a fix at 0 m and a second one 0.1 m ahead 0.1 s later (at rest)."""
    est = SpeedEstimator(EstimatorParams())
    est.update_speed(0.0, 0.0)
    est.update_position(0.0, 0.0)
    est.update_speed(0.05, 0.0)
    est.update_position(0.1, 0.1, std, fix)
    return est, est.estimate(0.1).s_m


def test_a_larger_reported_std_pulls_the_estimate_less():
    _, s_default = pulled_by_second_fix()
    _, s_loose = pulled_by_second_fix(std=0.5)
    _, s_floor = pulled_by_second_fix(std=0.001)  # below the configured std: the configured one holds
    assert 0.0 < s_loose < 0.5 * s_default
    assert s_floor == pytest.approx(s_default)


def test_an_rtk_float_fix_is_down_weighted_and_counted():
    est, s_float = pulled_by_second_fix(fix=FixType.RTK_FLOAT)
    _, s_fixed = pulled_by_second_fix(fix=FixType.RTK_FIXED)
    assert est.downweighted == 1 and est.accepted["rtk_position"] == 2
    assert 0.0 < s_float < s_fixed


@pytest.mark.parametrize("fix", [FixType.NO_FIX, FixType.DEAD_RECKONING, FixType.SINGLE, FixType.DGPS])
def test_a_fix_worse_than_float_is_rejected_and_counted(fix):
    est, s = pulled_by_second_fix(fix=fix)
    assert est.rejected["rtk_position"]["fix"] == 1 and est.accepted["rtk_position"] == 1
    assert abs(s) < 1e-9


def test_a_reported_speed_std_weights_the_speed_update():
    def pull(std):
        est = SpeedEstimator(EstimatorParams())
        for k in range(20):
            est.update_speed(0.01 * k, 10.0)
        before = est.estimate(0.2).v_mps
        est.update_speed(0.2, 10.1, std)
        return est.estimate(0.2).v_mps - before

    assert 0.0 < pull(1.0) < 0.2 * pull(math.nan)
