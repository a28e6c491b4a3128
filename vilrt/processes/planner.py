"""planner (critical): the configured car-following controller (MPC-U, MPC-C, IDM, W99), built for
the control period of the process's rate in the stack table (`process.planner.rate_hz`).

Reads the newest `ego.state` (the estimate, whose `t_ns` stamps the controller's `EgoState`) and
`sim.surroundings`, computes the speed limits ahead from the
track, runs `vilrt.control` and publishes a_d, v_d and the plan X* on `planner.plan` (the simlink
sends that plan to followers over V2V). An ego state older than `experiment.ego_max_age_s` or
flagged invalid is not planned on: the controller gets no usable ego state, which makes it
return its bounded-braking fallback, and `inputs_ok = 0` says why.

Nor is a road whose traffic is unknown: until the simulation link delivers fresh surroundings
(at start-up, before the first Sim2V; when the link goes stale) "no leader" does not mean free
road, since the PV may stand 2 m ahead. The controller then gets an unusable PV (NaN), so it
returns its fallback (the MPC: its last plan while young, else bounded braking; at rest the car
stays braked), the plan's flags carry NO_TRAFFIC and `inputs_ok = 0`.

A QP that PIQP does not solve (flag SOLVER_FAILED: the MPC falls back) is logged as a warning the
first time and every `SOLVER_FAILURES_LOGGED_EVERY`th time, with the count, and the total at exit.
"""

from __future__ import annotations

import math

import numpy as np

from vilrt.config import load_etc
from vilrt.control.controllers import build_controller
from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import EgoState, PvInfo, PvPlan, SpeedLimitAhead
from vilrt.core.runner import ProcessContext
from vilrt.msgs.enums import PlanFlag
from vilrt.track import experiment_track

UNKNOWN_TRAFFIC = PvInfo(math.nan, math.nan, math.nan, None)  # no fresh surroundings: the controller falls back
SOLVER_FAILURES_LOGGED_EVERY = 100  # 10 s of failing solves at 10 Hz


def pv_from_record(sur) -> PvInfo | None:
    """The PV as the controllers take it, from a `sim.surroundings` record (None: no leader)."""
    if sur is None or not sur["has_leader"]:
        return None
    plan = None
    n = int(sur["plan_len"])
    if sur["plan_valid"] and n >= 2:
        plan = PvPlan(int(sur["plan_t0_ns"]) * 1e-9, float(sur["plan_step_s"]),
                      np.array(sur["plan_s_m"][:n]), np.array(sur["plan_v_mps"][:n]))
    return PvInfo(float(sur["gap_m"]), float(sur["pv_v_mps"]), float(sur["pv_a_mps2"]), plan)


class PlannerProcess:
    def __init__(self, ctx: ProcessContext):
        exp = ctx.runtime.experiment
        self.kind = exp.controller
        self.controller = build_controller(load_etc(ControllersConfig, "controllers.toml"), exp.controller,
                                           dt_s=1.0 / ctx.process.rate_hz)
        self.track = experiment_track(exp.track)
        self.ego, self.surroundings = ctx.reader("ego.state"), ctx.reader("sim.surroundings")
        self.out = ctx.writer("planner.plan")
        self.ego_max_age_ns = round(exp.ego_max_age_s * 1e9)
        self.log = ctx.log
        self.cycles = self.solver_failures = 0

    def __call__(self, now_ns: int) -> None:
        ego = self.ego.latest()
        ego_ok = ego is not None and bool(ego["valid"]) and now_ns - int(ego["t_ns"]) <= self.ego_max_age_ns
        if ego_ok:
            state = EgoState(int(ego["t_ns"]) * 1e-9, float(ego["v_mps"]), float(ego["a_mps2"]))  # the estimate's time
            v_now, v_next, distance = self.track.limits_ahead(float(ego["s_m"]))
        else:
            state = EgoState(now_ns * 1e-9, math.nan, math.nan)
            v_now, v_next, distance = self.track.limits_ahead(0.0)
        sur = self.surroundings.latest()
        traffic_known = sur is not None and bool(sur["fresh"])
        pv = pv_from_record(sur) if traffic_known else UNKNOWN_TRAFFIC
        cmd = self.controller.step(state, pv, SpeedLimitAhead(v_now, v_next, distance))
        flags = cmd.flags if traffic_known else cmd.flags | PlanFlag.NO_TRAFFIC
        self.cycles += 1
        if flags & PlanFlag.SOLVER_FAILED:
            self._solver_failed(cmd.solver_status, cmd.iterations)
        r = self.out.record
        r["t_ns"] = now_ns
        r["a_d_mps2"], r["v_d_mps"], r["plan_dt_s"] = cmd.a_d_mps2, cmd.v_d_mps, cmd.plan_dt_s
        r["plan_s_m"], r["plan_v_mps"], r["plan_a_mps2"] = cmd.plan_s_m, cmd.plan_v_mps, cmd.plan_a_mps2
        r["flags"], r["mode"], r["controller"] = int(flags), cmd.mode.encode()[:8], self.kind.encode()
        r["solver_status"], r["iterations"], r["solve_us"] = cmd.solver_status.encode()[:24], cmd.iterations, cmd.solve_time_s * 1e6
        r["gap_m"] = pv.gap_m if pv is not None else math.nan
        r["pv_v_mps"] = pv.v_mps if pv is not None else math.nan
        r["speed_limit_mps"], r["collision_slack_m"] = v_now, cmd.collision_slack_m
        r["inputs_ok"] = ego_ok and traffic_known
        self.out.publish()

    def _solver_failed(self, status: str, iterations: int) -> None:
        self.solver_failures += 1
        if self.solver_failures == 1 or self.solver_failures % SOLVER_FAILURES_LOGGED_EVERY == 0:
            self.log.warning("QP not solved (%s after %d iterations), the plan falls back: %d of %d cycles so far",
                             status, iterations, self.solver_failures, self.cycles)

    def close(self) -> None:
        if self.solver_failures:
            self.log.warning("QP not solved in %d of %d cycles", self.solver_failures, self.cycles)


def planner(ctx: ProcessContext) -> PlannerProcess:
    return PlannerProcess(ctx)
