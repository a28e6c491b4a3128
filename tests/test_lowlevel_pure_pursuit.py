"""Pure pursuit keeps a kinematic-bicycle car on the test track, U-turns included."""

import math

import pytest

from vilrt.control.pure_pursuit import PurePursuit, PurePursuitParams
from vilrt.track import Track, TrackParams

DT_S = 0.01


def lap_speed_mps(track: Track, s_m: float, decel_mps2: float = 2.0) -> float:
    """Speed-limit envelope with braking at |a_c| = 2 m/s^2 before each U-turn (paper a_c)."""
    s = track.wrap(s_m)
    v_turn = track.speed_limit(track.uturns[0][0])
    if track.in_uturn(s):
        return v_turn
    entries = [entry for entry, _ in track.uturns]
    d = min((entry - s) % track.lap_length_m for entry in entries)
    v_brake = math.sqrt(v_turn**2 + 2.0 * decel_mps2 * d)
    return min(track.speed_limit(s), v_brake)


def drive_lap(track: Track, params: PurePursuitParams, start_offset_m: float = 0.0,
              steer_tau_s: float = 0.1):
    """Kinematic bicycle (rear axle reference) with a first-order steering actuator."""
    pp = PurePursuit(params, track.x_m, track.y_m)
    x, y, heading = 0.0, start_offset_m, 0.0
    steer = 0.0
    s_travelled = 0.0
    max_abs_lat = 0.0
    max_abs_lat_after_settle = 0.0
    hint = None
    while s_travelled < track.lap_length_m + 20.0:
        s_here, lat, hint = track.project(x, y, hint_index=hint, window=20)
        max_abs_lat = max(max_abs_lat, abs(lat))
        if s_travelled > 60.0:
            max_abs_lat_after_settle = max(max_abs_lat_after_settle, abs(lat))
        v = lap_speed_mps(track, s_here)
        cmd = pp.step(x, y, heading, v)
        assert cmd.valid
        steer += (cmd.steer_rad - steer) * DT_S / steer_tau_s
        x += v * math.cos(heading) * DT_S
        y += v * math.sin(heading) * DT_S
        heading += v / params.wheelbase_m * math.tan(steer) * DT_S
        s_travelled += v * DT_S
    return max_abs_lat, max_abs_lat_after_settle


@pytest.mark.parametrize("wheelbase_m", [2.75, 2.70])
def test_pure_pursuit_whole_lap_within_lateral_bound(wheelbase_m):
    track = Track.from_params(TrackParams())
    params = PurePursuitParams(wheelbase_m=wheelbase_m)
    max_lat, max_lat_settled = drive_lap(track, params, start_offset_m=1.0)
    # Lane half width 1.8 m minus half car width 0.9 m: the car must stay within 0.5 m of the
    # centre line everywhere once it has converged from its 1 m start offset.
    assert max_lat_settled < 0.5
    assert max_lat <= 1.0 + 1e-9


def test_lookahead_search_wraps_around_the_loop():
    track = Track.from_params(TrackParams())
    pp = PurePursuit(PurePursuitParams(), track.x_m, track.y_m)
    # Just before the end of the loop, heading along the second U-turn's exit: the look-ahead
    # point must be found after the wrap, at the beginning of straight 1.
    x, y, h = track.position(track.lap_length_m - 2.0)
    cmd = pp.step(x, y, h, 20.0)
    assert cmd.valid and cmd.target_x_m > 0.0 and abs(cmd.target_y_m) < 0.2
    assert math.hypot(cmd.target_x_m - x, cmd.target_y_m - y) == pytest.approx(cmd.lookahead_m, rel=1e-3)


def test_pure_pursuit_nan_pose_keeps_last_command():
    track = Track.from_params(TrackParams())
    pp = PurePursuit(PurePursuitParams(), track.x_m, track.y_m)
    good = pp.step(1600.0, 5.0, 1.0, 7.0)
    bad = pp.step(math.nan, 5.0, 1.0, 7.0)
    assert not bad.valid and bad.steer_rad == good.steer_rad
    assert pp.step(1600.5, 5.2, 1.0, 7.0).valid


def test_tracks_index_locally_and_relocalises_after_a_jump():
    track = Track.from_params(TrackParams())
    pp = PurePursuit(PurePursuitParams(), track.x_m, track.y_m)
    first = pp.step(100.0, 0.2, 0.0, 10.0)
    assert first.relocalized and first.nearest_index == 100
    nxt = pp.step(100.2, 0.2, 0.0, 10.0)
    assert not nxt.relocalized and nxt.nearest_index == 100
    x, y, h = track.position(2000.0)  # RTK jump onto straight 2
    jumped = pp.step(x, y, h, 10.0)
    assert jumped.relocalized and abs(jumped.nearest_index - 2000) <= 1
    assert abs(jumped.steer_rad) < 0.05  # on the line, heading along it
