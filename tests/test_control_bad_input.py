"""Bad input never crashes a controller: it is flagged and the command stays safe."""

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vilrt.control.controllers import BUILDERS, build_controller
from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import (FALLBACK_FLAGS as FALLBACK, PLAN_LEN, Command, EgoState, Flag,
                                     PvInfo, PvPlan, SpeedLimitAhead)

from control_closed_loop import DT_S

CFG = ControllersConfig()
KINDS = sorted(BUILDERS)
NAN = math.nan
LIMITS = SpeedLimitAhead(22.3)
FUZZ_EXAMPLES = int(os.environ.get("VILRT_FUZZ_EXAMPLES", "60"))   # raise for a longer local fuzz


def assert_safe(cmd: Command) -> None:
    assert math.isfinite(cmd.a_d_mps2) and math.isfinite(cmd.v_d_mps)
    assert CFG.mpc_u.u_min_mps2 - 1e-9 <= cmd.a_d_mps2 <= 4.0
    assert cmd.v_d_mps >= 0.0
    for arr in (cmd.plan_s_m, cmd.plan_v_mps, cmd.plan_a_mps2):
        assert arr.shape == (PLAN_LEN,) and np.isfinite(arr).all()


@pytest.mark.parametrize("kind", KINDS)
def test_nan_gap_is_flagged_and_brakes(kind):
    ctl = build_controller(CFG, kind, dt_s=DT_S)
    cmd = ctl.step(EgoState(0.0, 15.0, 0.0), PvInfo(NAN, 15.0, 0.0), LIMITS)
    assert cmd.flags & Flag.BAD_PV and cmd.flags & Flag.FALLBACK_BRAKE
    assert cmd.a_d_mps2 < 0.0
    assert_safe(cmd)


@pytest.mark.parametrize("kind", KINDS)
def test_negative_speed_is_clamped_and_flagged(kind):
    ctl = build_controller(CFG, kind, dt_s=DT_S)
    cmd = ctl.step(EgoState(0.0, -0.4, 0.0), PvInfo(30.0, 5.0, 0.0), LIMITS)
    assert cmd.flags & Flag.BAD_EGO
    assert not cmd.flags & (Flag.FALLBACK_BRAKE | Flag.SOLVER_FAILED)
    assert_safe(cmd)
    assert cmd.a_d_mps2 > 0.0            # a stopped car with room ahead may drive on
    cmd = ctl.step(EgoState(0.1, 10.0, 0.0), PvInfo(30.0, -3.0, 0.0), LIMITS)
    assert cmd.flags & Flag.BAD_PV
    assert_safe(cmd)


@pytest.mark.parametrize("kind", KINDS)
def test_missing_pv_is_free_road(kind):
    ctl = build_controller(CFG, kind, dt_s=DT_S)
    cmd = ctl.step(EgoState(0.0, 10.0, 0.0), None, LIMITS)
    assert cmd.flags & Flag.NO_PV and not cmd.flags & FALLBACK
    assert cmd.a_d_mps2 > 0.0            # below the limit on a free road: speed up
    assert_safe(cmd)


@pytest.mark.parametrize("kind", KINDS)
def test_nan_ego_speed_and_bad_limits_fall_back(kind):
    ctl = build_controller(CFG, kind, dt_s=DT_S)
    cmd = ctl.step(EgoState(0.0, NAN, 0.0), PvInfo(30.0, 10.0, 0.0), LIMITS)
    assert cmd.flags & Flag.BAD_EGO and cmd.flags & FALLBACK
    assert_safe(cmd)
    cmd = ctl.step(EgoState(0.1, 10.0, 0.0), PvInfo(30.0, 10.0, 0.0), SpeedLimitAhead(NAN))
    assert cmd.flags & Flag.BAD_LIMITS and cmd.flags & FALLBACK
    assert_safe(cmd)


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=FUZZ_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(v=floats, a=floats, gap=floats, v_pv=floats, a_pv=floats, d=floats, v_next=floats,
       plan_age=floats, has_pv=st.booleans())
def test_arbitrary_floats_never_raise(kind, v, a, gap, v_pv, a_pv, d, v_next, plan_age, has_pv):
    ctl = build_controller(CFG, kind, dt_s=DT_S)
    plan = PvPlan(10.0 - plan_age if math.isfinite(plan_age) else plan_age, 1.0,
                  np.linspace(0.0, 100.0, 18), np.full(18, v_pv))
    pv = PvInfo(gap, v_pv, a_pv, plan) if has_pv else None
    for t in (10.0, 10.1):
        cmd = ctl.step(EgoState(t, v, a), pv, SpeedLimitAhead(22.3, v_next, d))
        assert math.isfinite(cmd.a_d_mps2) and cmd.a_d_mps2 >= CFG.mpc_u.u_min_mps2 - 1e-9
        assert math.isfinite(cmd.v_d_mps) and cmd.v_d_mps >= 0.0


def test_unknown_kind_rejected():
    with pytest.raises(ValueError, match="unknown controller kind"):
        build_controller(CFG, "pid", dt_s=DT_S)
