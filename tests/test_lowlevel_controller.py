"""The wired low-level layer (KF + pedal + pure pursuit) drives the in-test car through a U-turn
at the track's speed limits, and degrades safely when RTK or the plan drop out."""

import math
import random

from lowlevel_loop import calibrated_map
from lowlevel_plant import ICEV, MiniPlant
from test_lowlevel_pure_pursuit import lap_speed_mps

from vilrt.control.lowlevel_controller import LowLevelController, LowLevelParams
from vilrt.control.pedal_controller import BAD_COMMAND
from vilrt.track import Track, TrackParams

DT = 0.01


def drive(track, seconds, start_s_m, rtk_dropout=None, plan_dropout=None, seed=0):
    rng = random.Random(seed)
    ll = LowLevelController(LowLevelParams(), calibrated_map("icev"), track)
    plant = MiniPlant(ICEV, grade_amplitude=0.01)
    x, y, heading = track.position(start_s_m)
    v0 = lap_speed_mps(track, start_s_m)
    plant.reset(v_mps=v0)
    steer, pedal = 0.0, 0.0
    log = []
    for k in range(int(seconds / DT)):
        t = k * DT
        v, a = plant.step(pedal, DT)
        x += v * math.cos(heading) * DT
        y += v * math.sin(heading) * DT
        heading += v / ll.params.steering.wheelbase_m * math.tan(steer) * DT
        ll.on_ins(t, v + rng.gauss(0, 0.03), a + rng.gauss(0, 0.1), heading)
        if k % 10 == 0 and not (rtk_dropout and rtk_dropout[0] <= t < rtk_dropout[1]):
            ll.on_rtk(t, x + rng.gauss(0, 0.02), y + rng.gauss(0, 0.02))
        s_here, lat, _ = track.project(x, y)
        # Stand-in planner: track the speed-limit envelope (braking at 1.5 m/s^2) with a P law.
        v_target = lap_speed_mps(track, s_here + 0.5 * v, decel_mps2=1.5)
        a_d = min(max(1.5 * (v_target - v), -2.5), 1.5)
        if plan_dropout and plan_dropout[0] <= t < plan_dropout[1]:
            a_d = math.nan
        out = ll.step(t, a_d)
        pedal = out.pedal.pedal
        if out.steering.valid:
            steer += (out.steering.steer_rad - steer) * DT / 0.1
        log.append((t, s_here, lat, v, v_target, out))
    return log


def test_wired_layer_drives_through_uturn_at_speed_limits():
    track = Track.from_params(TrackParams())
    start = track.uturns[0][0] - 250.0  # 250 m before U-turn 1
    log = drive(track, 50.0, start)
    settled = [r for r in log if r[0] > 3.0]
    assert max(abs(r[2]) for r in settled) < 0.5  # lateral error, U-turn included
    in_turn = [r for r in settled if track.in_uturn(r[1])]
    assert in_turn and max(r[3] for r in in_turn) < 7.0 + 0.6  # entering the 7.0 m/s zone
    deep = [r[3] for r in in_turn if track.uturns[0][0] + 20.0 < r[1] < track.uturns[0][1]]
    assert abs(sum(deep) / len(deep) - 7.0) < 0.15  # and holding it through the U-turn
    assert max(abs(r[1] - r[5].estimate.s_m) for r in settled) < 1.0  # KF path position
    assert all(r[5].steering.valid and r[5].estimate.valid for r in settled)


def test_rtk_dropout_flags_steering_and_plan_dropout_brakes():
    track = Track.from_params(TrackParams())
    log = drive(track, 12.0, 100.0, rtk_dropout=(4.0, 6.0), plan_dropout=(8.0, 12.0))
    during = [r[5] for r in log if 4.6 < r[0] < 6.0]
    assert during and all(o.estimate.stale[2] and not o.steering.valid for o in during)
    assert all(o.estimate.valid for o in during)  # INS speed still carries the estimate
    after = [r[5] for r in log if 6.6 < r[0] < 8.0]
    assert all(o.steering.valid for o in after)
    braking = [r for r in log if 8.0 <= r[0] < 12.0]
    assert all(r[5].pedal.flags & BAD_COMMAND for r in braking)
    assert braking[-1][3] < braking[0][3] - 4.0  # fallback deceleration slows the car
