"""Speed-limit logic: moving velocity constraint (MPC) and switching law (IDM/W99)."""

import math

import numpy as np
import pytest

from vilrt.control.controllers import BUILDERS, build_controller
from vilrt.control.following_params import ControllersConfig, SpeedLimitParams
from vilrt.control.interface import Flag, SpeedLimitAhead
from vilrt.control.speed_limits import braking_distance_m, limit_switch, moving_speed_limit

from control_closed_loop import DT_S, run, speed_at, zone_approach

ZONE_M = 500.0
A_C = -2.0


def test_braking_distance_is_paper_delta_s():
    # paper eq. (deltas): (7.0^2 - 22.3^2) / (2 * -2.0) = 112.07 m
    assert braking_distance_m(22.3, 7.0, A_C) == pytest.approx((22.3**2 - 7.0**2) / 4.0)
    assert braking_distance_m(7.0, 22.3, A_C) == 0.0


def test_moving_limit_follows_kinematic_envelope():
    p = SpeedLimitParams()  # the paper's bound at s~(i): no anticipation, no margin
    out = np.empty(17)
    d = 150.0
    moving_speed_limit(22.3, SpeedLimitAhead(22.3, 7.0, d), p, 1.0, out)
    s_pred = 22.3 * np.arange(17)
    expect = np.where(s_pred >= d, 7.0, np.minimum(22.3, np.sqrt(np.maximum(49.0 - 2 * A_C * (d - s_pred), 0))))
    np.testing.assert_allclose(out, expect)
    assert out[0] == 22.3 and out[-1] == 7.0
    assert np.all(np.diff(out) <= 1e-12)            # never rises approaching a lower zone


def test_mpc_anticipation_and_margin_lower_the_bound_earlier_and_below_the_zone_limit():
    paper, early = np.empty(17), np.empty(17)
    limits = SpeedLimitAhead(22.3, 7.0, 150.0)
    moving_speed_limit(22.3, limits, SpeedLimitParams(), 1.0, paper)
    moving_speed_limit(22.3, limits, SpeedLimitParams(mpc_anticipation_s=1.375, mpc_margin_mps=0.1), 1.0, early)
    assert np.all(early <= paper) and early[1] < paper[1]   # braking asked for sooner
    assert early[-1] == pytest.approx(6.9) and paper[-1] == 7.0


def test_moving_limit_raises_at_higher_zone_and_ignores_unknown():
    p = SpeedLimitParams()
    out = np.empty(10)
    moving_speed_limit(7.0, SpeedLimitAhead(7.0, 22.3, 20.0), p, 1.0, out)
    assert out[0] == 7.0 and out[2] == 7.0 and np.all(out[3:] == 22.3)
    moving_speed_limit(7.0, SpeedLimitAhead(7.0, math.nan, 20.0), p, 1.0, out)
    assert np.all(out == 7.0)


def test_switch_is_paper_min_u_ac_on_the_nominal_path():
    p = SpeedLimitParams(lead_time_s=0.0)
    d = braking_distance_m(22.3, 7.0, A_C)
    u, active = limit_switch(0.5, 22.3, SpeedLimitAhead(22.3, 7.0, d - 0.01), p)
    assert active and u == pytest.approx(A_C, abs=1e-3)
    u, active = limit_switch(0.5, 22.3, SpeedLimitAhead(22.3, 7.0, d + 1.0), p)
    assert not active and u == 0.5
    # from a lower speed it brakes only as hard as needed, and car-following braking wins
    u, active = limit_switch(0.5, 15.0, SpeedLimitAhead(22.3, 7.0, d - 1.0), p)
    assert active and A_C < u < 0.0
    assert limit_switch(-4.0, 22.3, SpeedLimitAhead(22.3, 7.0, d - 1.0), p) == (-4.0, False)


@pytest.mark.parametrize("kind", sorted(BUILDERS))
def test_each_controller_reaches_zone_at_or_below_limit(kind):
    tr = run(build_controller(ControllersConfig(), kind, dt_s=DT_S), 60.0, v0_mps=22.3,
             limits=zone_approach(ZONE_M), stop_at_s_m=ZONE_M + 25.0)
    if kind in ("idm", "w99"):
        assert speed_at(tr, ZONE_M) <= 7.0
    else:  # the paper's bound holds at the QP's 1 s samples (soft, eq. vlim): in slightly fast, then onto it
        assert speed_at(tr, ZONE_M) <= 7.0 + 0.5 and max(speed_at(tr, ZONE_M + d) for d in (10.0, 15.0, 20.0)) <= 7.0 + 0.1
    assert speed_at(tr, ZONE_M) >= 6.0                    # not needlessly slow
    a = tr.arr("a")
    assert a.min() >= A_C - 0.25                          # no harder than a_c (+ lag overshoot)
    delta_s = braking_distance_m(22.3, 7.0, A_C)
    if kind in ("idm", "w99"):       # the switching law starts braking near delta_s
        assert speed_at(tr, ZONE_M - delta_s - 20.0) >= 22.0
        assert any(c.flags & Flag.SPEED_LIMIT_BRAKE for c in tr.cmds)
    else:                            # the MPC spreads it (acceleration penalty), not much earlier
        assert speed_at(tr, ZONE_M - 2.0 * delta_s) >= 21.5
    # after the zone start the limit in force is 7.0 and it is kept
    tr = run(build_controller(ControllersConfig(), kind, dt_s=DT_S), 20.0, v0_mps=7.0,
             limits=lambda s: SpeedLimitAhead(7.0))
    assert max(tr.v) <= 7.0 + 1e-3
