"""The planner plans only on known traffic: until the simulation link delivers fresh surroundings
(a real-time start, before the first Sim2V; a stale link) "no leader" is not a free road, since
the PV may stand 2 m ahead. Found in review: a real-time default run drove off at +2 m/s^2 on
NO_PV for the 1.4 s before its first Sim2V and hit the PV standing 1.8 m ahead."""

from __future__ import annotations

import pytest

from process_helpers import process_context
from vilrt.msgs.enums import PlanFlag
from vilrt.processes.planner import planner

NS_PER_S = 1_000_000_000
NOW_NS = 10 * NS_PER_S


@pytest.fixture(params=["mpc_u", "mpc_c", "idm", "w99"])
def planned(request, ns, tmp_path):
    """plan(surroundings or None) -> the plan record of one planner cycle with the car at rest and
    a valid estimate, after publishing `surroundings` (field values) on sim.surroundings."""
    ctx = process_context(ns, tmp_path, "planner", f"experiment.controller={request.param}")
    step = planner(ctx)
    ego = ns.writer(ctx.topics["ego.state"])
    ego.record["t_ns"], ego.record["valid"], ego.record["v_mps"], ego.record["s_m"] = NOW_NS, True, 0.0, 50.0
    ego.publish()
    road = ns.writer(ctx.topics["sim.surroundings"])
    plans = ns.reader(ctx.topics["planner.plan"])

    def plan(surroundings: dict | None):
        if surroundings is not None:
            road.record["t_ns"] = NOW_NS
            for name, value in surroundings.items():
                road.record[name] = value
            road.publish()
        step(NOW_NS)
        return plans.latest()

    return plan


FREE_ROAD = {"fresh": True, "subscribed": True, "has_leader": False}
NOT_YET = {"fresh": False, "subscribed": False, "has_leader": False}  # what simlink publishes before its first Sim2V


def test_a_fresh_free_road_is_driven_on(planned):
    plan = planned(FREE_ROAD)
    assert plan["inputs_ok"] and plan["flags"] & PlanFlag.NO_PV and not plan["flags"] & PlanFlag.NO_TRAFFIC
    assert plan["a_d_mps2"] > 0.5  # pulls away from rest


@pytest.mark.parametrize("surroundings", [None, NOT_YET, {**FREE_ROAD, "fresh": False}],
                         ids=["no record", "before the first Sim2V", "stale link"])
def test_unknown_traffic_holds_the_car(planned, surroundings):
    plan = planned(surroundings)
    assert not plan["inputs_ok"]
    assert plan["flags"] & PlanFlag.NO_TRAFFIC and plan["flags"] & PlanFlag.FALLBACK_BRAKE
    assert plan["a_d_mps2"] < 0.0 and plan["v_d_mps"] == 0.0  # at rest: braked, not driving off


def test_stale_surroundings_with_an_old_leader_are_not_planned_on(planned):
    plan = planned({"fresh": False, "subscribed": False, "has_leader": True, "gap_m": 80.0, "pv_v_mps": 20.0,
                    "pv_a_mps2": 0.0})
    assert plan["flags"] & PlanFlag.NO_TRAFFIC and plan["a_d_mps2"] < 0.0
