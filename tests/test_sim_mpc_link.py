"""MPC-C ego (vilrt.control) following the drive-cycle PV through the real UDP link: the PV's
V2V plan reaches the MPC in the form it expects, and the ego follows without collision."""

from __future__ import annotations

import select

from sim_helpers import NS, ego_at, lockstep_pair
from vilrt.control.controllers import build_controller
from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import EgoState, Flag, SpeedLimitAhead
from vilrt.sim.control_adapter import pv_info_from_surroundings
from vilrt.sim.drive_cycle import DriveCycleWorld
from vilrt.sim.params import DriveCycleParams


def test_mpc_c_ego_uses_the_pv_plan_from_v2v():
    track, server, (client,) = lockstep_pair(lambda tr: DriveCycleWorld(DriveCycleParams(cycle="us06"), tr))
    mpc = build_controller(ControllersConfig(), "mpc_c", dt_s=DriveCycleParams().dt_s)
    s, v, a = 300.0, 0.0, 0.0
    connected = stale = 0
    min_gap, max_gap = float("inf"), 0.0
    t0 = 1_700_000_000 * NS
    try:
        for k in range(700):  # 70 s of US06: launch, cruise, stop
            now = t0 + k * NS // 10
            client.step(now, ego_at(track, s, v))
            select.select([server.udp.sock], [], [], 0.5)
            server.poll(now)
            server.step(now)
            select.select([client.udp.sock], [], [], 0.5)
            client.poll(now)
            st = client.surroundings(now)
            pv = pv_info_from_surroundings(st)
            if pv is None:
                continue
            min_gap = min(min_gap, pv.gap_m)
            max_gap = max(max_gap, pv.gap_m)
            cmd = mpc.step(EgoState(now / 1e9, v, a), pv, SpeedLimitAhead(22.3))
            if cmd.flags & Flag.PLAN_STALE:
                stale += 1
            else:
                connected += 1
            a = cmd.a_d_mps2  # point-mass ego
            v = max(v + a * 0.1, 0.0)
            s += v * 0.1
        assert connected >= 690 and stale <= 5  # only the first steps before a plan arrived
        assert min_gap > 0.5  # the paper's d_min = 2 m start gap, never closed to contact
        # and the ego drove the cycle behind the PV, keeping up with it (the smooth MPC-C lets the
        # gap open while the PV accelerates, never by more than a few car lengths)
        pv_travel = server.world.pv_distance_m
        assert pv_travel > 300.0 and s - 300.0 > 0.85 * pv_travel and max_gap < 60.0
    finally:
        client.close(); server.close()
