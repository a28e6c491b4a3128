"""E-stop rules on topic contents: stale inputs and unsafe values latch the e-stop.

The supervisor evaluates every rule whose topic is written by a process of the running table, at
10 Hz, once `experiment.stale_grace_s` has passed since every process first ran (at start-up every
topic is stale and no estimate valid yet); a rule `from_start` (a collision, judged only on fresh
data) from the first check on. A rule trips on age (the newest record is older than its
`max_age`, or there is none) or on a field value. Process
death and silence are the supervisor's own triggers; the operator's key, `vilrt estop` and
SIGTERM come through the command queue and signal handlers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vilrt.config import ExperimentConfig


@dataclass(frozen=True)
class EstopRule:
    topic: str
    reason: str
    max_age: Callable[[ExperimentConfig], float] | None = None  # trip when the newest record is older (or missing)
    field: str | None = None  # the field a value rule watches (named in the reason)
    trips: Callable[[Any, ExperimentConfig], bool] | None = None  # trips(record, experiment)
    from_start: bool = False  # armed from the first check, not after the start-up grace


# Ages and thresholds are ExperimentConfig fields (etc/vilrt.toml [experiment]), with their reasons.
RULES: tuple[EstopRule, ...] = (
    EstopRule("planner.plan", "stale plan (planner silent)", max_age=lambda e: e.plan_stale_estop_s),
    EstopRule("sensors.ins", "stale INS", max_age=lambda e: e.ins_stale_estop_s),
    EstopRule("sensors.rtk", "stale RTK", max_age=lambda e: e.rtk_stale_estop_s),
    # set by the gnss driver: no RTK-fixed position for rtk.fix_loss_max_age_s (etc/sensors.toml) while moving
    EstopRule("sensors.rtk", "RTK fix lost while moving", field="fix_lost", trips=lambda r, e: bool(r["fix_lost"])),
    EstopRule("ego.state", "no valid state estimate (sensors stale)", field="valid", trips=lambda r, e: not r["valid"]),
    EstopRule("lowlevel.status", "lost actuator feedback", field="actuator_feedback_age_s",
              trips=lambda r, e: not r["actuator_ok"] and r["actuator_feedback_age_s"] > e.actuator_feedback_max_age_s),
    EstopRule("sim.surroundings", "stale surroundings (simulation link lost)", max_age=lambda e: e.surroundings_stale_estop_s),
    EstopRule("sim.surroundings", "stale surroundings (simulation link lost)", field="fresh",
              trips=lambda r, e: not r["fresh"]),
    # the ego ran into the virtual PV (a negative gap on fresh surroundings): the run is void and
    # the controller past its model (no paper run comes within 1.7 m); stop the real car, from the
    # start (the car stands 2 m behind the PV then: stop 33's start-up collision came in second 1)
    EstopRule("sim.surroundings", "collision with the virtual PV", field="gap_m",
              trips=lambda r, e: bool(r["fresh"]) and bool(r["has_leader"]) and r["gap_m"] < 0.0, from_start=True),
    # while moving (experiment.moving_v_d_mps): in motion it means the safe gap is being lost
    EstopRule("planner.plan", "collision-constraint slack beyond threshold", field="collision_slack_m",
              trips=lambda r, e: r["collision_slack_m"] > e.collision_slack_estop_m and r["v_d_mps"] > e.moving_v_d_mps),
)


def violation(rule: EstopRule, record, now_ns: int, experiment: ExperimentConfig) -> str | None:
    """The e-stop reason if `record` (newest of the rule's topic, or None) breaks `rule`."""
    if rule.max_age is not None:
        if record is None:
            return f"{rule.reason}: no {rule.topic} record"
        age_s = (now_ns - int(record["t_ns"])) * 1e-9
        if age_s > rule.max_age(experiment):
            return f"{rule.reason}: {rule.topic} {age_s:.2f} s old"
    if rule.trips is not None and record is not None and rule.trips(record, experiment):
        return f"{rule.reason}: {rule.topic}.{rule.field} = {record[rule.field]}"
    return None
