"""Runs vilrt's own car-following controllers (``vilrt.control``: MPC-C, MPC-U, IDM, W99) as the
simulated CAVs of a world, through the :class:`~vilrt.sim.vehicle_controller.VehicleController`
hook -- the paper's MPC-C string of 5 simulated CAVs runs the same library as the ego's planner.

Frames: a world's :class:`~vilrt.sim.world.Plan` holds displacements from the sender's position at
sample 0 on the world clock; ``vilrt.control``'s ``PvPlan`` accepts positions in any road-fixed
frame on the receiver's clock and anchors them to the measured gap, so the arrays pass through
unchanged.  The controller's own plan (ego frame, front bumper at 0 now) becomes the CAV's V2V
plan the same way.
"""

from __future__ import annotations

from vilrt.control.controllers import build_controller
from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import Command, Controller, EgoState, PvInfo, PvPlan, SpeedLimitAhead
from vilrt.sim.client import Surroundings
from vilrt.sim.vehicle_controller import CavCommand, CavObservation, ControllerFactory
from vilrt.sim.world import Plan


class ControlLibraryCav:
    """One simulated CAV driven by a ``vilrt.control`` controller."""

    def __init__(self, vehicle_id: int, controller: Controller) -> None:
        self.vehicle_id = vehicle_id
        self.controller = controller
        self.last_command: Command | None = None  # for inspection (flags, solver status)

    def __call__(self, obs: CavObservation) -> CavCommand:
        pv = None
        if obs.has_leader:
            lp = obs.leader_plan
            plan = None if lp is None else PvPlan(lp.t0_s, lp.step_s, lp.displacement_m, lp.velocity_mps)
            pv = PvInfo(obs.gap_m, obs.leader_v_mps, obs.leader_a_mps2, plan)
        limits = SpeedLimitAhead(obs.speed_limit_mps, obs.next_speed_limit_mps, obs.distance_to_next_limit_m)
        cmd = self.controller.step(EgoState(obs.time_s, obs.v_mps, obs.a_mps2), pv, limits)
        self.last_command = cmd
        own = Plan(self.vehicle_id, obs.time_s, cmd.plan_dt_s, cmd.plan_s_m - cmd.plan_s_m[0], cmd.plan_v_mps.copy())
        return CavCommand(cmd.a_d_mps2, own)


def control_library_factory(kind: str = "mpc_c", cfg: ControllersConfig | None = None, *,
                            dt_s: float) -> ControllerFactory:
    """A factory giving each CAV its own controller of ``kind`` (default MPC-C, paper Table mpc) for
    the control period ``dt_s`` (the world's step: the CAVs are called once per step)."""
    config = cfg or ControllersConfig()
    build_controller(config, kind, dt_s=dt_s)  # fail at start-up on a bad kind or period, not at the first CAV

    def factory(vehicle_id: int) -> ControlLibraryCav:
        return ControlLibraryCav(vehicle_id, build_controller(config, kind, dt_s=dt_s))

    return factory


def pv_info_from_surroundings(st: Surroundings) -> PvInfo | None:
    """The planner's view of the PV from the simulation link's :class:`Surroundings`
    (``None`` without a leader).  The plan is attached only while ``plan_valid``; its time is
    seconds on the client's clock (``plan_t0_ns / 1e9``), the clock the planner must then use."""
    if not st.has_leader:
        return None
    plan = None
    if st.plan_valid:
        plan = PvPlan(st.plan_t0_ns / 1e9, st.plan_step_s, st.plan_displacement_m, st.plan_velocity_mps)
    return PvInfo(st.gap_m, st.pv_speed_mps, st.pv_accel_mps2, plan)
