"""MPC-U / MPC-C behaviour: convergence, bounds, hard braking, fallbacks (paper eq. mini)."""

import dataclasses

import numpy as np
import pytest

from vilrt.control.following_params import ControllersConfig, MpcParams
from vilrt.control.interface import EgoState, Flag, PvInfo, PvPlan, SpeedLimitAhead
from vilrt.control.lag_model import discretize
from vilrt.control.mpc import MpcController
from vilrt.control.speed_limits import moving_speed_limit

from control_closed_loop import DT_S, braking_pv, constant_speed_pv, plan_of, run

CFG = ControllersConfig()


def test_exact_discretization_matches_fine_integration():
    a_d, b_d = discretize(0.275, 1.0)
    x, u, h = np.array([0.0, 10.0, -1.0]), 1.5, 1e-4
    y = x.copy()
    for _ in range(10000):                      # RK2 on eq. (linmodel)
        f = lambda z: np.array([z[1], z[2], (u - z[2]) / 0.275])
        y = y + h * f(y + 0.5 * h * f(y))
    np.testing.assert_allclose(a_d @ x + b_d * u, y, atol=1e-6)


def test_mpc_u_converges_to_target_gap():
    p = CFG.mpc_u
    tr = run(MpcController(CFG, "u", dt_s=DT_S), 120.0, v0_mps=15.0, pv=constant_speed_pv(40.0, 15.0))
    s_t = p.ref_gap_m + p.headway_s * 15.0          # s_r - s_t = T v + d_r
    assert tr.gap[-1] == pytest.approx(s_t, abs=0.05)
    assert tr.v[-1] == pytest.approx(15.0, abs=0.01)
    assert all(c.flags == Flag.NONE for c in tr.cmds[-100:])


def test_mpc_c_converges_to_reference_gap_with_zero_headway():
    tr = run(MpcController(CFG, "c", dt_s=DT_S), 150.0, v0_mps=15.0, pv=constant_speed_pv(40.0, 15.0),
             connected=True)
    assert CFG.mpc_c.headway_s == 0.0
    assert tr.gap[-1] == pytest.approx(CFG.mpc_c.ref_gap_m, abs=0.05)
    assert all(c.mode == "mpc_c" and not c.flags & Flag.PLAN_STALE for c in tr.cmds)


@pytest.mark.parametrize("variant", ["u", "c"])
def test_plans_never_exceed_speed_bounds_when_feasible(variant):
    ctl = MpcController(CFG, variant, dt_s=DT_S)
    p = CFG.mpc_c if variant == "c" else CFG.mpc_u
    rng = np.random.default_rng(7)
    v_bar = np.empty(p.horizon_steps + 1)
    for k in range(150):
        v = rng.uniform(0.0, 22.3)
        a = rng.uniform(-1.0, 1.0)
        v_pv = rng.uniform(0.0, 25.0)
        gap = rng.uniform(p.headway_s * v + 15.0, 120.0)
        zone_d = rng.uniform(250.0, 600.0)              # far enough to brake at a_c
        limits = SpeedLimitAhead(22.3, 7.0, zone_d)
        t = 100.0 * k
        pv = PvInfo(gap, v_pv, 0.0, plan_of(constant_speed_pv(gap, v_pv), t))
        ctl.reset()
        cmd = ctl.step(EgoState(t, v, a), pv if k % 5 else None, limits)
        moving_speed_limit(v, limits, CFG.speed_limit, p.dt_h_s, v_bar)
        planned = cmd.plan_v_mps[1:p.horizon_steps + 1]
        assert not cmd.flags & (Flag.SPEED_SLACK | Flag.SOLVER_FAILED), (k, cmd.flags)
        assert np.all(planned <= v_bar[1:] + 1e-3), k
        assert np.all(planned >= -1e-3), k


def test_mpc_u_survives_hard_pv_braking_at_target_gap():
    p = CFG.mpc_u
    pv = braking_pv(p.ref_gap_m + p.headway_s * 20.0, 20.0, -5.5, 3.0)
    tr = run(MpcController(CFG, "u", dt_s=DT_S), 15.0, v0_mps=20.0, pv=pv)
    # d_min is soft (eq. slim, "even under unexpectedly harsh PV braking"): stopping behind the
    # PV that braked at the hardware limit the ego may use a little of it, flagged
    assert min(tr.gap) > p.min_gap_m - 0.5
    assert all(c.flags & Flag.COLLISION_SLACK for c, g in zip(tr.cmds, tr.gap) if g < p.min_gap_m - 0.01)
    assert not any(c.flags & Flag.SOLVER_FAILED for c in tr.cmds)


@pytest.mark.parametrize("variant,gap0", [("u", 10.0), ("c", 6.0)])
def test_hard_braking_from_close_gap_uses_collision_slack_not_failure(variant, gap0):
    tr = run(MpcController(CFG, variant, dt_s=DT_S), 30.0, v0_mps=20.0, pv=braking_pv(gap0, 20.0, -5.5, 1.0),
             connected=variant == "c")
    assert min(tr.gap) > 0.0                                  # no collision
    assert any(c.flags & Flag.COLLISION_SLACK for c in tr.cmds)
    assert not any(c.flags & (Flag.SOLVER_FAILED | Flag.FALLBACK_BRAKE) for c in tr.cmds)
    assert tr.v[-1] == pytest.approx(0.0, abs=0.05)


def test_mpc_c_falls_back_to_mpc_u_on_stale_or_missing_plan():
    ctl = MpcController(CFG, "c", dt_s=DT_S)
    limits = SpeedLimitAhead(22.3)
    fresh = plan_of(constant_speed_pv(30.0, 15.0), 10.0)
    cmd = ctl.step(EgoState(10.05, 15.0, 0.0), PvInfo(30.0, 15.0, 0.0, fresh), limits)
    assert cmd.mode == "mpc_c" and not cmd.flags & Flag.PLAN_STALE
    stale = dataclasses.replace(fresh, t_s=10.0 - 1.0)
    for plan in (None, stale, PvPlan(10.0, 1.0, np.array([np.nan, 1.0]), np.array([1.0, 1.0]))):
        cmd = ctl.step(EgoState(10.05, 15.0, 0.0), PvInfo(30.0, 15.0, 0.0, plan), limits)
        assert cmd.mode == "mpc_u" and cmd.flags & Flag.PLAN_STALE
        assert cmd.solver_status == "PIQP_SOLVED"


def test_failed_solve_is_flagged_fallback_never_raises():
    cfg = dataclasses.replace(CFG, mpc_u=dataclasses.replace(CFG.mpc_u, max_iter=1))
    ctl = MpcController(cfg, "u", dt_s=DT_S)
    cmd = ctl.step(EgoState(0.0, 15.0, 0.0), PvInfo(30.0, 15.0, 0.0), SpeedLimitAhead(22.3))
    assert cmd.flags & Flag.SOLVER_FAILED and cmd.flags & Flag.FALLBACK_BRAKE
    assert cmd.a_d_mps2 == cfg.fallback_decel_mps2 and cmd.solver_status != "PIQP_SOLVED"
    assert cmd.v_d_mps == pytest.approx(15.0 + cfg.fallback_decel_mps2 * DT_S)


def test_bad_input_after_good_plan_reuses_shifted_plan():
    ctl = MpcController(CFG, "u", dt_s=DT_S)
    good = ctl.step(EgoState(0.0, 15.0, 0.0), PvInfo(40.0, 12.0, -0.5), SpeedLimitAhead(22.3))
    bad = ctl.step(EgoState(0.1, 15.0, 0.0), PvInfo(float("nan"), 12.0, -0.5), SpeedLimitAhead(22.3))
    assert bad.flags & Flag.BAD_PV and bad.flags & Flag.FALLBACK_SHIFTED
    assert bad.a_d_mps2 == pytest.approx(good.a_d_mps2)        # u(0) of the plan, still in step 0
    assert bad.plan_s_m[0] == 0.0
    np.testing.assert_allclose(bad.plan_v_mps[0], np.interp(0.1, [0.0, 1.0], good.plan_v_mps[:2]))
    late = ctl.step(EgoState(10.0, 15.0, 0.0), PvInfo(float("nan"), 12.0, 0.0), SpeedLimitAhead(22.3))
    assert late.flags & Flag.FALLBACK_BRAKE                    # plan too old to reuse


@pytest.mark.parametrize("backend", ["dense", "sparse"])
def test_backends_give_the_same_plan(backend):
    cfg = dataclasses.replace(CFG, mpc_u=dataclasses.replace(CFG.mpc_u, backend=backend))
    ref = MpcController(CFG, "u", dt_s=DT_S).step(EgoState(0.0, 12.0, 0.3), PvInfo(25.0, 10.0, -1.0), SpeedLimitAhead(22.3))
    cmd = MpcController(cfg, "u", dt_s=DT_S).step(EgoState(0.0, 12.0, 0.3), PvInfo(25.0, 10.0, -1.0), SpeedLimitAhead(22.3))
    np.testing.assert_allclose(cmd.plan_v_mps, ref.plan_v_mps, atol=1e-4)


def test_invalid_parameters_rejected_at_construction():
    with pytest.raises(ValueError):
        MpcController(dataclasses.replace(CFG, mpc_u=MpcParams(backend="gpu")), "u", dt_s=DT_S)
    with pytest.raises(ValueError):
        MpcController(dataclasses.replace(CFG, mpc_u=MpcParams(horizon_steps=30)), "u", dt_s=DT_S)
    with pytest.raises(ValueError):
        MpcController(CFG, "x", dt_s=DT_S)


def test_mpc_c_anticipates_a_communicated_braking_plan():
    """The V2V plan is used: a PV that plans to brake in 2 s makes MPC-C slow down now."""
    now, gap, v = 0.0, 20.0, 15.0
    cruise = plan_of(constant_speed_pv(gap, v), now)
    brake = plan_of(braking_pv(gap, v, -2.0, 2.0), now)
    ego = EgoState(now, v, 0.0)
    a_cruise = MpcController(CFG, "c", dt_s=DT_S).step(ego, PvInfo(gap, v, 0.0, cruise), SpeedLimitAhead(22.3)).a_d_mps2
    a_brake = MpcController(CFG, "c", dt_s=DT_S).step(ego, PvInfo(gap, v, 0.0, brake), SpeedLimitAhead(22.3)).a_d_mps2
    # MPC-U sees only the current (constant-speed) PV state and cannot tell the two apart
    a_u = MpcController(CFG, "u", dt_s=DT_S).step(ego, PvInfo(gap, v, 0.0, brake), SpeedLimitAhead(22.3)).a_d_mps2
    assert a_brake < a_cruise - 0.2
    assert a_u == pytest.approx(
        MpcController(CFG, "u", dt_s=DT_S).step(ego, PvInfo(gap, v, 0.0, cruise), SpeedLimitAhead(22.3)).a_d_mps2)


def test_connected_string_over_v2v_plans():
    """MPC-U leader behind a hard-braking scripted PV, MPC-C follower fed the leader's own X*."""
    from vilrt.control.interface import plan_for_followers
    from vilrt.control.lag_model import LagPlant

    pv = braking_pv(CFG.mpc_u.ref_gap_m + CFG.mpc_u.headway_s * 15.0, 15.0, -4.0, 20.0)
    leader, follower = MpcController(CFG, "u", dt_s=DT_S), MpcController(CFG, "c", dt_s=DT_S)
    car_l, car_f = LagPlant(0.275, 0.0, 15.0), LagPlant(0.275, -11.5, 15.0)
    length_m = 5.5                                 # leader's rear bumper = front - length
    gaps, stale = [], 0
    for k in range(600):
        t = 0.1 * k
        s_pv, v_pv, a_pv = pv(t)
        cmd_l = leader.step(EgoState(t, car_l.v_mps, car_l.a_mps2), PvInfo(s_pv - car_l.s_m, v_pv, a_pv),
                            SpeedLimitAhead(22.3))
        gap_f = car_l.s_m - length_m - car_f.s_m
        cmd_f = follower.step(EgoState(t, car_f.v_mps, car_f.a_mps2),
                              PvInfo(gap_f, car_l.v_mps, car_l.a_mps2, plan_for_followers(cmd_l, t)),
                              SpeedLimitAhead(22.3))
        stale += bool(cmd_f.flags & Flag.PLAN_STALE)
        gaps.append(gap_f)
        car_l.step(cmd_l.a_d_mps2, 0.1)
        car_f.step(cmd_f.a_d_mps2, 0.1)
    assert stale == 0
    assert gaps[199] == pytest.approx(CFG.mpc_c.ref_gap_m, abs=0.3)   # holds d_r while cruising
    # the leader's plan under-predicts its braking at first (it re-plans as the PV brakes), so the
    # follower closes in, but not below the minimum gap d_min
    assert min(gaps) >= CFG.mpc_c.min_gap_m - 0.1
    assert car_l.v_mps == car_f.v_mps == 0.0


def test_mpc_u_closes_up_to_the_minimum_gap_behind_a_standing_pv():
    # the PV does not drive backwards: the chance buffer (up to 9.4 m) must not hold the ego
    # d_min + 9.4 m behind a standing PV (it did: 11.4 m; WIE stops at CC0 = 3 m)
    cfg = ControllersConfig()
    tr = run(MpcController(cfg, "u", dt_s=DT_S), 60.0, v0_mps=5.0, pv=constant_speed_pv(30.0, 0.0))
    assert tr.v[-1] < 0.05
    assert cfg.mpc_u.min_gap_m - 0.1 < tr.gap[-1] < cfg.mpc_u.min_gap_m + 1.0
    moving = tr.arr("v") > 0.1
    assert max(c.collision_slack_m for c, m in zip(tr.cmds, moving) if m) < 0.05
