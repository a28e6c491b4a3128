"""Drive-cycle world reproduces the paper's modified US06 and UDDS cycles; the scenario ends after
one pass of the cycle (the paper's tables), or after its laps when the cycle loops."""

from __future__ import annotations

import numpy as np
import pytest

from sim_helpers import shared_dir
from vilrt.sim.drive_cycle import (PAPER_FIGURE_TIME_OFFSET_S, PAPER_PV_START_BEFORE_UTURN_M, DriveCycleWorld,
                                   cycle_scale, load_cycle, modified_cycle)
from vilrt.sim.params import DriveCycleParams
from vilrt.sim.world import FINISH_MARGIN_M
from vilrt.track import Track, TrackParams

TRACK = Track.from_params(TrackParams())
PAPER_START_S = TRACK.uturns[0][0] - PAPER_PV_START_BEFORE_UTURN_M


def _paper_curve(name: str) -> np.ndarray:
    path = shared_dir() / "data" / "paper" / f"EPA_{name}_modified__Modified_EPA_{name}.csv"
    return np.loadtxt(path, delimiter=",", skiprows=1)


@pytest.mark.parametrize("cycle,name", [("us06", "US06"), ("udds", "UDDS")])
def test_modified_cycle_matches_the_paper_figure(cycle, name):
    p = DriveCycleParams(cycle=cycle)
    t, s, v, a = modified_cycle(p, TRACK, PAPER_START_S)
    paper = _paper_curve(name)
    t_fig = t + PAPER_FIGURE_TIME_OFFSET_S
    sel = (t_fig >= paper[0, 0]) & (t_fig <= paper[-1, 0])
    err = v[sel] - np.interp(t_fig[sel], paper[:, 0], paper[:, 1])
    rmse = float(np.sqrt(np.mean(err**2)))
    # baseline: the merely scaled cycle (no U-turn modification) against the same figure
    cyc_t, cyc_v = load_cycle(cycle)
    scaled = cycle_scale(p) * np.interp(t[sel], cyc_t, cyc_v)
    baseline = float(np.sqrt(np.mean((scaled - np.interp(t_fig[sel], paper[:, 0], paper[:, 1])) ** 2)))
    assert rmse < 0.4, rmse
    assert rmse < 0.25 * baseline, (rmse, baseline)
    assert np.percentile(np.abs(err), 95) < 0.8


def _follow_until_finished(world: DriveCycleWorld) -> None:
    """An ego 6.5 m behind the PV (its start: d_min + a car length) until the world is finished."""
    world.add_ego(1, PAPER_START_S - 6.5, 0.0)
    steps = 0
    while not world.finished and steps < 30000:
        world.step()
        world.set_ego_state(1, world.pv_state()[0] - 6.5, 0.0)
        steps += 1
    assert world.finished


@pytest.mark.parametrize("cycle", ["us06", "udds"])
def test_uturn_limits_are_respected_and_three_laps_complete_when_the_cycle_loops(cycle):
    p = DriveCycleParams(cycle=cycle, passes=0)
    t, s, v, a = modified_cycle(p, TRACK, PAPER_START_S)
    in_uturn = np.array([TRACK.speed_limit(x) < 10 for x in s])
    assert np.all(v[in_uturn] <= 7.0 + 1e-9)
    assert a.min() >= -2.0 - 0.05  # the cycle's own decelerations are milder than a_c after scaling
    assert s[-1] - s[0] >= 3 * TRACK.lap_length_m
    world = DriveCycleWorld(p, TRACK)
    _follow_until_finished(world)
    assert world.laps_completed == 3
    driven = world.ego_laps.driven_m - 3 * TRACK.lap_length_m
    assert FINISH_MARGIN_M <= driven < FINISH_MARGIN_M + 3.0  # finished within one step's travel of the ego's 3rd lap


@pytest.mark.parametrize("cycle,laps_in_pass", [("us06", 2), ("udds", 2)])
def test_the_scenario_ends_after_one_pass_of_the_modified_cycle(cycle, laps_in_pass):
    """The paper's tables score one pass of the modified cycle (US06: 6.75 km, 2.1 laps), so by
    default the scenario ends once the ego has driven as far as the PV did in that pass."""
    p = DriveCycleParams(cycle=cycle)
    assert p.passes == 1 and p.laps == 3
    period = load_cycle(cycle)[0][-1]
    t, s, _, _ = modified_cycle(p, TRACK, PAPER_START_S)
    pass_m = float(np.interp(period, t, s)) - s[0]  # how far the PV drives in one pass
    world = DriveCycleWorld(p, TRACK)
    _follow_until_finished(world)
    assert world.laps_completed == laps_in_pass  # before the 3 laps the cycle would loop for
    assert FINISH_MARGIN_M <= world.ego_laps.driven_m - pass_m < FINISH_MARGIN_M + 3.0  # within one step's travel
    assert period <= world.time_s < period + 60.0  # the PV's next pass has only begun


def test_a_pass_longer_than_the_laps_ends_at_the_laps():
    world = DriveCycleWorld(DriveCycleParams(cycle="us06", laps=1), TRACK)
    _follow_until_finished(world)
    assert world.laps_completed == 1 and world.time_s < load_cycle("us06")[0][-1]


def test_the_scenario_ends_after_the_first_egos_laps_not_the_pvs():
    world = DriveCycleWorld(DriveCycleParams(cycle="us06", laps=1), TRACK)
    world.add_ego(1, 100.0, 0.0)
    world.add_ego(2, 50.0, 0.0)
    world.set_ego_state(2, 50.0 + 2 * TRACK.lap_length_m, 0.0)  # a second ego counts for nothing
    world.set_ego_state(1, 100.0 + TRACK.lap_length_m - 1.0, 0.0)
    assert not world.finished
    world.set_ego_state(1, 100.0 + TRACK.lap_length_m + FINISH_MARGIN_M, 0.0)
    assert world.finished and world.laps_completed == 0  # the PV itself has not moved yet


def test_pv_starts_d_min_ahead_and_its_plan_is_its_future():
    p = DriveCycleParams(cycle="us06")
    world = DriveCycleWorld(p, TRACK)
    world.add_ego(1, 200.0, 0.0)
    has_leader, (pv,) = world.neighbours(1, 8)
    assert has_leader and pv.gap_m == pytest.approx(p.start_gap_m)
    for _ in range(400):  # 40 s into the cycle
        world.step()
    plan = world.leader_plan(1)
    s_now = world.pv_state()[0]
    assert plan.displacement_m.shape == (18,) and plan.displacement_m[0] == 0.0
    for i in (1, 5, 17):
        assert plan.displacement_m[i] == pytest.approx(world.pv_state(world.time_s + i)[0] - s_now, abs=1e-6)
        assert plan.velocity_mps[i] == pytest.approx(world.pv_state(world.time_s + i)[1], abs=1e-6)
    assert plan.terminal_velocity_mps == pytest.approx(world.pv_state(world.time_s + 17)[1], abs=1e-6)


@pytest.mark.parametrize("cycle", ["us06", "udds"])
def test_the_world_computes_the_pv_ahead_of_it_and_exactly_as_the_whole_trajectory(cycle):
    """The world computes the PV's trajectory one cycle period at a time as it reaches it (a soak's
    hundreds of laps are never computed at the start) with the values of the whole trajectory."""
    p = DriveCycleParams(cycle=cycle, laps=300)
    world = DriveCycleWorld(p, TRACK)
    world.add_ego(1, PAPER_START_S - 6.5, 0.0)
    period_steps = int(np.ceil(load_cycle(cycle)[0][-1] / p.dt_s))
    assert world._traj.n <= 2 * period_steps  # started: about one period, not 300 laps
    t, s, v, a = modified_cycle(DriveCycleParams(cycle=cycle), TRACK, PAPER_START_S)  # 3 laps
    for k in range(len(t) - 40):
        if k % 7 == 0:  # between samples too: the interpolation, and the leader plan over the horizon
            tau = t[k] + 0.37 * p.dt_s
            u = (tau - t[k]) / p.dt_s
            expected = (s[k] + u * (s[k + 1] - s[k]), v[k] + u * (v[k + 1] - v[k]), a[k] + u * (a[k + 1] - a[k]))
            assert world.pv_state(world._t_start_s + tau) == pytest.approx(expected, abs=1e-12, rel=1e-12)
        if k == len(t) // 2:  # the V2V plan reads the trajectory a horizon ahead of the world
            plan = world.leader_plan(1)
            horizon = world.time_s - world._t_start_s + p.plan_step_s * np.arange(p.plan_horizon_steps + 1)
            expected_disp = np.interp(horizon, t, s) - world.pv_state()[0]
            assert plan.displacement_m[1:] == pytest.approx(expected_disp[1:], abs=1e-9)
        world.step()
    assert world._traj.n < len(t) + 2 * period_steps  # computed as far as the world got, plus a period
