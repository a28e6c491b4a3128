"""Chance constraint buffer (paper eqs. Lambda, s_alpha, alpha) and MPC-U PV prediction."""

from statistics import NormalDist

import numpy as np
import pytest

from vilrt.control.chance import alpha_schedule, buffer_profile_m, pv_position_variance
from vilrt.control.following_params import ChanceParams
from vilrt.control.interface import PvPlan
from vilrt.control.pv_prediction import predict_unconnected, resample_plan


def test_buffer_matches_closed_form_and_paper_peak():
    p = ChanceParams(sigma_a_mps2=1.0)
    buf = buffer_profile_m(p, 1.0, 16)
    t = np.arange(17.0)
    alpha = np.clip(0.99999 - (0.99999 - 0.5) * t / 10.0, 0.5, 0.99999)
    closed = 1.0 * t**2 / 2.0 * np.array([max(NormalDist().inv_cdf(a), 0.0) for a in alpha])
    np.testing.assert_allclose(buf, closed, atol=1e-9)
    k = int(np.argmax(buf))
    assert 9.4 <= buf[k] <= 9.5 and 6.0 <= t[k] <= 7.0      # paper: ~9.5 m near t = 6 s
    assert buf[0] == 0.0 and np.all(buf[10:] == 0.0)          # alpha = 0.5 from t_f on
    assert buffer_profile_m(ChanceParams(sigma_a_mps2=2.0), 1.0, 16) == pytest.approx(2.0 * buf)


def test_variance_and_alpha_schedule():
    np.testing.assert_allclose(pv_position_variance(1.5, 1.0, 5), 1.5**2 * (np.arange(6.0) ** 2 / 2) ** 2)
    a = alpha_schedule(ChanceParams(), np.array([0.0, 5.0, 10.0, 15.0]))
    np.testing.assert_allclose(a, [0.99999, 0.749995, 0.5, 0.5])


def test_unconnected_prediction_saturates_speed():
    out = np.empty(6)
    predict_unconnected(20.0, 4.0, -2.0, 22.3, 1.0, out)      # stops after 2 s, never reverses
    np.testing.assert_allclose(out, [20.0, 23.0, 24.0, 24.0, 24.0, 24.0])
    predict_unconnected(0.0, 21.0, 1.0, 22.3, 1.0, out)       # capped at the limit
    s2 = 21.5 + 0.5 * (22.0 + 22.3) * 0.3 + 22.3 * 0.7        # saturates 0.3 s into step 2
    np.testing.assert_allclose(out, [0.0, 21.5, s2, s2 + 22.3, s2 + 44.6, s2 + 66.9])
    predict_unconnected(10.0, 0.0, 1.0, 22.3, 1.0, out)       # a stopped PV that accelerates drives off
    assert out[1] == pytest.approx(10.5)


def test_plan_resampling_anchors_to_gap_and_extrapolates():
    plan = PvPlan(t_s=0.0, dt_s=1.0, s_m=100.0 + 10.0 * np.arange(5), v_mps=np.full(5, 10.0))
    out = np.empty(8)
    resample_plan(plan, 0.5, 20.0, 1.0, out)
    np.testing.assert_allclose(out, 20.0 + 10.0 * np.arange(8))
