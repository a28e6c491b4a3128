"""Safety thresholds come from the config, not from literals: the e-stop rules' ages and moving
threshold (`[experiment]`) and the default heartbeat timeout (`[supervisor]`); and the collision
rule, which has no threshold: a negative gap is a collision."""

import dataclasses

import numpy as np

from vilrt.config import load_runtime
from vilrt.core.estop_rules import RULES, violation
from vilrt.msgs.topics import PLAN, SURROUNDINGS


def plan_record(t_ns: int, v_d_mps: float = 5.0, slack_m: float = 0.0):
    rec = np.zeros(1, PLAN.dtype)[0]
    rec["t_ns"], rec["v_d_mps"], rec["collision_slack_m"] = t_ns, v_d_mps, slack_m
    return rec


def test_the_stale_plan_age_is_the_configured_one():
    rule = next(r for r in RULES if r.topic == "planner.plan" and r.max_age is not None)
    default = load_runtime().experiment
    strict = load_runtime(overrides=("experiment.plan_stale_estop_s=0.3",)).experiment
    record = plan_record(t_ns=0)
    assert violation(rule, record, 400_000_000, default) is None  # 0.4 s old: within the default 0.6 s
    assert "stale plan" in violation(rule, record, 400_000_000, strict)


def test_the_collision_slack_rule_applies_above_the_configured_moving_speed():
    rule = next(r for r in RULES if r.field == "collision_slack_m")
    exp = load_runtime().experiment
    slow = plan_record(0, v_d_mps=0.5, slack_m=5.0)
    assert violation(rule, slow, 0, exp) is None
    assert violation(rule, slow, 0, dataclasses.replace(exp, moving_v_d_mps=0.2)) is not None


def surroundings_record(gap_m: float, fresh: bool = True, has_leader: bool = True):
    rec = np.zeros(1, SURROUNDINGS.dtype)[0]
    rec["fresh"], rec["has_leader"], rec["gap_m"] = fresh, has_leader, gap_m
    return rec


def test_a_negative_gap_to_the_virtual_pv_latches_a_collision():
    rule = next(r for r in RULES if r.field == "gap_m")
    exp = load_runtime().experiment
    assert "collision with the virtual PV: sim.surroundings.gap_m = -0.2" in violation(rule, surroundings_record(-0.2), 0, exp)
    assert violation(rule, surroundings_record(0.3), 0, exp) is None  # close behind, not touching
    assert violation(rule, surroundings_record(float("nan")), 0, exp) is None  # no gap measured: the staleness rules' case
    assert violation(rule, surroundings_record(-0.2, fresh=False), 0, exp) is None  # an old gap: the staleness rules' case
    assert violation(rule, surroundings_record(-0.2, has_leader=False), 0, exp) is None


def test_the_default_heartbeat_timeout_is_periods_plus_margin_from_the_supervisor_config():
    runtime = load_runtime(overrides=("supervisor.heartbeat_periods=10", "supervisor.heartbeat_margin_s=0.1"))
    planner = next(p for p in runtime.processes if p.name == "planner")
    assert planner.heartbeat_timeout_ns(runtime.supervisor) == 10 * 100_000_000 + 100_000_000
