"""Wiedemann 99: following states in their defining situations, steady-state gap CC0 + CC1 v."""


import numpy as np
import pytest

from vilrt.control.collision import collision_imminent
from vilrt.control.following_params import ControllersConfig, W99Params
from vilrt.control.interface import EgoState, PvInfo, SpeedLimitAhead
from vilrt.control.w99 import W99Controller, w99_accel
from vilrt.sim.drive_cycle import modified_cycle
from vilrt.sim.params import DriveCycleParams
from vilrt.track import experiment_track

from control_closed_loop import DT_S, constant_speed_pv, run

P = W99Params()


def test_free_road_is_w_with_speed_dependent_max_accel():
    a0, state = w99_accel(P, 0.0, 0.0, 30.0)
    assert state == "w" and a0 == pytest.approx(P.cc8_mps2 + P.driver_x)
    a80, _ = w99_accel(P, 80 / 3.6, 0.0, 40.0)
    assert a80 == pytest.approx(P.cc9_mps2 + P.driver_x)            # CC9 is the value at 80 km/h
    a_top, _ = w99_accel(P, 29.9, 0.0, 30.0)
    assert a_top == pytest.approx(0.1)                              # capped by v_desired - v
    assert w99_accel(P, 15.0, 0.0, 30.0, 300.0, 15.0)[1] == "w"    # PV far beyond sdxo


def test_too_close_is_A_and_decelerates():
    v = 15.0
    sdxc = P.cc0_m + P.cc1_s * v
    a, state = w99_accel(P, v, 0.0, 30.0, sdxc - 8.0, v)
    assert state == "A" and a == pytest.approx(-P.cc7_mps2)
    a, state = w99_accel(P, v, 0.0, 30.0, sdxc - 8.0, v - 3.0)      # and closing: brake harder
    assert state == "A" and a < -P.cc7_mps2


def test_approaching_slower_pv_is_B():
    # dv = -10: v_slower = v_r + dv (X - 0.5) = 11.5 -> sdxc 18.5, sdxv ~ 103.7, sdvc ~ -2.17
    a, state = w99_accel(P, 20.0, 0.0, 30.0, 40.0, 10.0)
    sdxc = P.cc0_m + P.cc1_s * (10.0 + (-10.0) * (P.driver_x - 0.5))
    assert state == "B"
    assert a == pytest.approx(0.5 * 100.0 / (sdxc - 40.0 - 0.1))
    assert w99_accel(P, 20.0, 0.0, 30.0, 120.0, 10.0)[1] == "w"     # not yet perceived (> sdxv)


def test_inside_following_band_is_f_and_keeps_its_oscillation_sign():
    v = 15.0
    gap = P.cc0_m + P.cc1_s * v + P.cc2_m / 2.0                     # between sdxc and sdxo
    a, state = w99_accel(P, v, -0.1, 30.0, gap, v)
    assert state == "f" and a == pytest.approx(-P.cc7_mps2)
    a, state = w99_accel(P, v, 0.3, 30.0, gap, v)
    assert state == "f" and a == pytest.approx(0.3)


def test_controller_exposes_following_state():
    ctl = W99Controller(ControllersConfig(), dt_s=DT_S)
    assert ctl.following_state == ""
    cmd = ctl.step(EgoState(0.0, 15.0, 0.0), PvInfo(10.0, 15.0, 0.0), SpeedLimitAhead(30.0))
    assert ctl.following_state == "A" == cmd.mode
    cmd = ctl.step(EgoState(0.1, 15.0, 0.0), None, SpeedLimitAhead(30.0))
    assert ctl.following_state == "w" == cmd.mode


def test_steady_state_gap_follows_cc0_plus_cc1_v():
    speeds = np.array([6.0, 12.0, 18.0, 22.0])
    mins, means = [], []
    for v in speeds:
        tr = run(W99Controller(ControllersConfig(), dt_s=DT_S), 200.0, v0_mps=v, pv=constant_speed_pv(40.0, v),
                 limits=lambda s: SpeedLimitAhead(30.0))
        gap = tr.arr("gap")[-600:]
        modes = {c.mode for c in tr.cmds[-600:]}
        assert "f" in modes                                         # it is car-following
        sdxc = P.cc0_m + P.cc1_s * v
        assert sdxc - 0.5 <= gap.min() and gap.max() <= sdxc + P.cc2_m
        assert abs(tr.arr("v")[-600:].mean() - v) < 0.2
        mins.append(gap.min())
        means.append(gap.mean())
    slope_min, icpt_min = np.polyfit(speeds, mins, 1)
    assert slope_min == pytest.approx(P.cc1_s, abs=0.05)
    assert icpt_min == pytest.approx(P.cc0_m, abs=1.0)
    assert np.polyfit(speeds, means, 1)[0] == pytest.approx(P.cc1_s, abs=0.1)


def _paper_cycle_run(cycle: str):
    """W99 behind the PV of the paper's modified drive cycle (3 laps, ego starting as on the bench)."""
    p = DriveCycleParams(cycle=cycle)
    track = experiment_track()
    s_ego0 = 20.0
    t, s, v, a = modified_cycle(p, track, s_ego0 + p.start_gap_m + p.vehicle_length_m)
    length = p.vehicle_length_m

    def pv(tt: float) -> tuple[float, float, float]:
        return (float(np.interp(tt, t, s)) - length - s_ego0, float(np.interp(tt, t, v)),
                float(np.interp(tt, t, a)))

    tr = run(W99Controller(ControllersConfig(), dt_s=DT_S), t[-1], pv=pv,
             limits=lambda s_m: SpeedLimitAhead(*track.limits_ahead(s_m + s_ego0)))
    return tr, pv


@pytest.mark.parametrize("cycle", ["us06", "udds"])
def test_no_brake_jabs_on_the_paper_cycles_unless_a_collision_is_imminent(cycle):
    tr, pv = _paper_cycle_run(cycle)
    a_d = np.array([c.a_d_mps2 for c in tr.cmds])
    hard = np.flatnonzero(a_d < -P.comfort_decel_mps2 - 1e-9)
    for k in hard:                                  # only an imminent collision brakes harder
        _, v_r, a_r = pv(tr.t[k])
        assert collision_imminent(tr.gap[k], tr.v[k], v_r, a_r, P.comfort_decel_mps2), (
            f"t={tr.t[k]:.1f} s: a_d {a_d[k]:.2f} m/s^2 with gap {tr.gap[k]:.1f} m")
    assert tr.arr("gap").min() > 0.0                # and the bound never causes a collision


def test_brakes_beyond_the_comfort_bound_only_when_a_collision_is_imminent():
    a, state = w99_accel(P, 20.0, 0.0, 30.0, 40.0, 0.0)           # standing PV 40 m ahead
    assert state == "B" and a == pytest.approx(0.5 * 400.0 / (P.cc0_m - 40.0 - 0.1))
    assert a < -P.comfort_decel_mps2                                # needs 57 m at 3.5 m/s^2
    a, state = w99_accel(P, 8.06, -1.7, 30.0, 13.91, 6.70, -1.15)  # the drive-cycle jab
    assert state == "B" and a == pytest.approx(-P.comfort_decel_mps2)
