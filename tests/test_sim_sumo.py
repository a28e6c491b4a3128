"""SUMO ring world (libsumo): 74 W99 vehicles circulate without collisions or teleports, the
embedded ego sees a plausible leader every step, the MPC-C string of 5 CAVs exchanges plans."""

from __future__ import annotations


import numpy as np
import pytest

from sim_helpers import NS, ego_at
from vilrt.control.controllers import build_controller
from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import EgoState, Flag, PvInfo, SpeedLimitAhead
from vilrt.sim.control_adapter import control_library_factory
from vilrt.sim.params import SimLinkParams, SimServerParams, SumoWorldParams
from vilrt.sim.sumo_world import SumoWorld
from vilrt.track import Track, TrackParams

TRACK = Track.from_params(TrackParams())
LAP = TRACK.lap_length_m


class KinematicEgo:
    """The ego for these tests: vilrt.control's IDM on a point mass (no plant needed here)."""

    def __init__(self, s_m: float) -> None:
        self.s_m, self.v_mps, self.a_mps2 = s_m, 0.0, 0.0
        self.ctl = build_controller(ControllersConfig(), "idm", dt_s=SumoWorldParams().dt_s)

    def step(self, t_s: float, gap_m: float | None, leader_v: float, dt: float = 0.1) -> None:
        pv = None if gap_m is None else PvInfo(gap_m, leader_v, 0.0)
        cmd = self.ctl.step(EgoState(t_s, self.v_mps, self.a_mps2), pv, SpeedLimitAhead(*TRACK.limits_ahead(self.s_m)))
        self.a_mps2 = cmd.a_d_mps2
        self.v_mps = max(self.v_mps + self.a_mps2 * dt, 0.0)
        self.s_m += self.v_mps * dt


def test_ring_of_74_w99_vehicles_with_an_embedded_ego():
    world = SumoWorld(SumoWorldParams(), TRACK)
    try:
        ego = KinematicEgo(100.0)
        world.add_ego(1, ego.s_m, 0.0)
        start = None
        gaps = []
        for k in range(3000):  # 300 s
            world.set_ego_state(1, ego.s_m, ego.v_mps)
            world.step()
            ids, s, v, a = world.snapshot()
            assert len(ids) == 74 and len(set(ids.tolist())) == 74  # nobody lost, nobody duplicated
            if start is None:
                start = dict(zip(ids.tolist(), s))
            has_leader, nbrs = world.neighbours(1, 3)
            assert has_leader  # every step
            lead = nbrs[0]
            # the gap agrees with the recorded positions (bumper to bumper, 4.5 m vehicles); during
            # the step SUMO moved the ego on from its reported position at its reported speed
            s_lead = s[ids.tolist().index(lead.vehicle_id)]
            geometric = (s_lead - 4.5 - (ego.s_m + ego.v_mps * 0.1)) % LAP
            assert lead.gap_m == pytest.approx(geometric, abs=0.05)
            assert 0.0 < lead.gap_m < 400.0
            gaps.append(lead.gap_m)
            ego.step(world.time_s, lead.gap_m, lead.speed_mps)
        assert world.collisions == 0 and world.teleports == 0 and world.ego_move_errors == 0
        travelled = np.array([s_i - start[i] for i, s_i in zip(ids.tolist(), s)])
        assert travelled.min() > 0.5 * LAP  # all keep circulating
        assert ego.s_m - 100.0 > 0.5 * LAP  # and the ego with them
        assert min(gaps) > 1.0
    finally:
        world.close()


def test_mpc_c_string_of_five_cavs_exchanges_plans():
    cavs = {}
    base = control_library_factory("mpc_c", dt_s=SumoWorldParams().dt_s)

    def factory(vehicle_id):
        cavs[vehicle_id] = base(vehicle_id)
        return cavs[vehicle_id]

    world = SumoWorld(SumoWorldParams(num_cavs=5), TRACK, factory)
    try:
        ego = KinematicEgo(100.0)
        world.add_ego(1, ego.s_m, 0.0)
        assert len(cavs) == 5
        connected_steps = {vid: 0 for vid in cavs}
        for k in range(400):  # 40 s
            world.set_ego_state(1, ego.s_m, ego.v_mps)
            world.step()
            for vid, cav in cavs.items():
                if cav.last_command is not None and not cav.last_command.flags & Flag.PLAN_STALE:
                    connected_steps[vid] += 1
            has_leader, nbrs = world.neighbours(1, 1)
            ego.step(world.time_s, nbrs[0].gap_m if has_leader else None, nbrs[0].speed_mps if has_leader else 0.0)
        # the 5 CAVs are the vehicles directly ahead of the ego
        _, ahead = world.neighbours(1, 5)
        assert sorted(n.vehicle_id for n in ahead) == sorted(cavs) and all(n.vehicle_type == 1 for n in ahead)
        head = ahead[-1].vehicle_id  # follows a W99 human: no plan -> MPC-U fallback every step
        assert connected_steps[head] == 0
        # the four following CAVs ran connected (the leader's plan arrived) nearly every step
        assert all(connected_steps[n.vehicle_id] >= 390 for n in ahead[:-1])
        # the ego's leader (last CAV) offers its plan for V2V
        plan = world.leader_plan(1)
        assert plan is not None and plan.vehicle_id == ahead[0].vehicle_id
        assert plan.displacement_m[0] == 0.0 and plan.displacement_m.shape == plan.velocity_mps.shape
        assert world.collisions == 0 and world.teleports == 0
    finally:
        world.close()


def test_sumo_world_behind_the_udp_server():
    """The client sees the SUMO leader through the whole link (lock-step)."""
    import select

    from vilrt.sim.client import SimLinkClient
    from vilrt.sim.server import SimServer

    world = SumoWorld(SumoWorldParams(), TRACK)
    server = SimServer(SimServerParams(port=0, kernel_timestamps=False, world="sumo"), world, TRACK)
    client = SimLinkClient(SimLinkParams(server_port=server.address[1], kernel_timestamps=False))
    try:
        t0 = 1_700_000_000 * NS
        for k in range(20):
            now = t0 + k * NS // 10
            client.step(now, ego_at(TRACK, 100.0, 0.0))
            select.select([server.udp.sock], [], [], 0.5)
            server.poll(now)
            server.step(now)
            select.select([client.udp.sock], [], [], 0.5)
            client.poll(now)
        st = client.surroundings(t0 + 19 * NS // 10)
        assert st.fresh and st.has_leader and st.pv_id >= 10_000
        assert st.gap_m == pytest.approx(world.leader_gap(1), abs=1e-6)
        assert len(server.recorder) == 20 * 74
    finally:
        client.close(); server.close(); world.close()


def test_ego_inserted_onto_a_virtual_vehicle_displaces_it_and_keeps_74():
    world = SumoWorld(SumoWorldParams(), TRACK)
    try:
        s_v2 = 2 * LAP / 74  # v2's front bumper
        world.add_ego(1, s_v2 + 1.0, 0.0)
        for _ in range(50):
            world.set_ego_state(1, s_v2 + 1.0, 0.0)
            world.step()
        ids, s, _, _ = world.snapshot()
        assert len(ids) == 74 and 10002 in ids.tolist()
        gaps = [(x - (s_v2 + 1.0)) % LAP for x in s]
        assert min(g for g in gaps) > 4.5 and max(gaps) < LAP - 4.5  # nobody overlaps the ego
        assert world.collisions == 0 and world.leader_gap(1) is not None
    finally:
        world.close()


def test_the_ring_scenario_ends_after_the_egos_laps():
    world = SumoWorld(SumoWorldParams(laps=1), TRACK)
    try:
        world.add_ego(1, 100.0, 0.0)
        for s_m in (100.0, 100.0 + LAP / 2, 100.0 + LAP - 1.0):  # reported positions are unwrapped
            world.set_ego_state(1, s_m, 0.0)
            world.step()
            assert not world.finished
        world.set_ego_state(1, 100.0 + LAP + 20.0, 0.0)
        assert world.finished
    finally:
        world.close()


def _ring_speeds(traffic: str, steps: int, seed: int = 42, spread: float = 0.05):
    """(every vehicle's position and speed per step, the drivers' X, their desired-speed factors)
    of a ring without an ego; vehicles in wire-id order, X sorted."""
    world = SumoWorld(SumoWorldParams(traffic=traffic, seed=seed, desired_speed_spread=spread), TRACK)
    try:
        xs = sorted(world.driver_x.values())
        factors = world.desired_speed_factor
        s_all, v_all = [], []
        for _ in range(steps):
            world.step()
            ids, s, v, _ = world.snapshot()
            order = np.argsort(ids)
            s_all.append(s[order]), v_all.append(v[order])
        assert world.collisions == 0 and world.teleports == 0
        return np.array(s_all), np.array(v_all), xs, np.array([factors.get(i, 1.0) for i in np.sort(ids)])
    finally:
        world.close()


def test_the_rings_vilrt_w99_drivers_slow_for_the_uturns_and_lap_like_the_papers_vissim_ring():
    """The paper's VISSIM ring: every vehicle a W99 driver that slows for the U-turns; the WIE
    ego's 5 laps took 1441 s (Table VILcomparisonmazda), 288 s per lap. vilrt's W99 drivers (the
    same law and speed-limit logic as the W99 ego) give that pace; SUMO's own W99 brakes late for
    the U-turns' lane speed and laps ~18 % faster."""
    steps = 4000  # 400 s: the first 150 s (start from rest) are left out
    pace = {}
    for traffic in ("vilrt_w99", "sumo_w99"):
        s, v, _, factor = _ring_speeds(traffic, steps)
        travelled = s[-1] - s[1500]
        pace[traffic] = LAP / (travelled.mean() / ((steps - 1 - 1500) * 0.1))  # s per lap
        if traffic == "vilrt_w99":
            # inside a U-turn nobody is above its own desired U-turn speed, 7 m/s times its factor
            # (speed-limit logic, paper sec. Speed limit control logic)
            in_uturn = np.vectorize(TRACK.in_uturn)(s[1500:])
            over = v[1500:] - 7.0 * factor[None, :]
            assert over[in_uturn].max() <= 0.05
    assert pace["vilrt_w99"] == pytest.approx(1441.0 / 5, rel=0.06)
    assert pace["sumo_w99"] < 0.9 * pace["vilrt_w99"]


def test_the_rings_drivers_have_their_own_desired_speeds_so_its_straights_are_not_flat():
    """VISSIM's drivers have a desired-speed distribution: the paper's lap-3 PV runs 20.3-23.3 m/s
    on the 22.3 m/s straights. Drivers all at the limit (spread 0) hold exactly 22.3 m/s there,
    so a gap opened at a U-turn exit never closes (docs/fidelity.md, item 5)."""
    steps = 3000  # 300 s; the first 150 s (start from rest) are left out
    top = {}  # each vehicle's top speed on the straights
    for spread in (0.0, 0.05):
        s, v, _, factor = _ring_speeds("vilrt_w99", steps, spread=spread)
        assert np.all(np.abs(factor - 1.0) <= spread) and (spread == 0.0) == np.all(factor == 1.0)
        on_straight = ~np.vectorize(TRACK.in_uturn)(s[1500:])
        top[spread] = np.where(on_straight, v[1500:], 0.0).max(axis=0)
    assert np.all(np.abs(top[0.0] - 22.3) < 0.05)  # all alike: everyone cruises at exactly the limit
    assert top[0.05].max() <= 22.3 * 1.05 + 0.05 and np.ptp(top[0.05]) > 0.5
    with pytest.raises(ValueError, match="desired_speed_spread"):
        SumoWorld(SumoWorldParams(desired_speed_spread=0.6), TRACK)


def test_each_vilrt_w99_driver_draws_its_own_x_once_and_a_seed_repeats_the_ring():
    s1, v1, x1, f1 = _ring_speeds("vilrt_w99", 300)
    s2, v2, x2, f2 = _ring_speeds("vilrt_w99", 300)
    _, _, x3, f3 = _ring_speeds("vilrt_w99", 1, seed=7)
    assert len(set(x1)) == 74 and 0.0 <= min(x1) and max(x1) <= 1.0
    assert abs(np.mean(x1) - 0.5) < 0.1  # paper App.: X in [0, 1], expected value 0.5
    assert len(set(f1)) == 74 and abs(np.mean(f1) - 1.0) < 0.01  # desired speeds, uniform on 1 +- 0.05
    assert x1 == x2 and np.array_equal(f1, f2) and np.array_equal(s1, s2) and np.array_equal(v1, v2)
    assert x3 != x1 and not np.array_equal(f3, f1)


def test_a_virtual_vehicle_moved_out_of_the_egos_slot_keeps_its_driver():
    world = SumoWorld(SumoWorldParams(), TRACK)
    try:
        x_before, f_before = world.driver_x, world.desired_speed_factor
        world.add_ego(1, 2 * LAP / 74 + 1.0, 0.0)  # onto v2 (wire id 10002), which is moved
        assert len(x_before) == 74 and world.driver_x == x_before  # same drivers, same X, same wire ids
        assert world.desired_speed_factor == f_before
    finally:
        world.close()


def test_an_unknown_traffic_model_is_refused():
    with pytest.raises(ValueError, match="traffic must be one of vilrt_w99, sumo_w99"):
        SumoWorld(SumoWorldParams(traffic="vissim"), TRACK)
