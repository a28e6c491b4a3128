"""The one test-track module (vilrt.track): geometry of the default (drive-cycle fitted) track,
(x, y) <-> s mapping, speed zones, and the shipped waypoint map is the generator's output."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vilrt.track import Track, TrackParams, main

ETC_MAP = Path(__file__).resolve().parents[1] / "etc" / "track_waypoints.csv"
ETC_PARAMS = Path(__file__).resolve().parents[1] / "etc" / "track.toml"


def test_shipped_waypoint_map_is_generated_from_the_shipped_params(tmp_path):
    assert main([str(tmp_path / "wp.csv"), str(ETC_PARAMS)]) == 0
    assert (tmp_path / "wp.csv").read_text() == ETC_MAP.read_text()


def test_default_geometry_is_the_drive_cycle_fit():
    track = Track.from_params(TrackParams())
    # 1510 m straights + 105 m U-turns (fitted to the paper's modified drive cycles): 3230 m loop
    assert track.lap_length_m == pytest.approx(3230.0)
    assert track.uturns == ((1510.0, 1615.0), (3125.0, 3230.0))
    x_end, y_end, _ = track.position(track.lap_length_m - 1e-6)
    assert math.hypot(x_end, y_end) < 1e-3  # the loop closes
    # the U-turn is a semicircle: straight 2 runs back at y = 2 r
    assert track.position(2000.0)[1] == pytest.approx(2 * 105.0 / math.pi)
    assert track.speed_limit(10.0) == 22.3 and track.speed_limit(1600.0) == 7.0
    assert track.in_uturn(3229.0) and not track.in_uturn(3230.5)


@pytest.mark.parametrize("params", [TrackParams(), TrackParams(origin_x_m=-300.0, origin_y_m=42.0, heading_rad=2.2)])
def test_position_and_projection_are_inverse_around_the_loop(params):
    track = Track.from_params(params)
    for s in np.linspace(0.0, track.lap_length_m, 97, endpoint=False):
        x, y, heading = track.position(s)
        # 0.8 m to the right of the lane centre
        s_back, lateral, _ = track.project(x + 0.8 * math.sin(heading), y - 0.8 * math.cos(heading))
        assert min(abs(s_back - s), track.lap_length_m - abs(s_back - s)) < 0.05
        assert lateral == pytest.approx(-0.8, abs=0.02)


def test_interpolated_heading_is_the_tangent_in_the_uturn():
    track = Track.from_params(TrackParams())
    r = 105.0 / math.pi
    s = 1510.0 + 40.5  # between two waypoints of U-turn 1
    assert track.position(s)[2] == pytest.approx(40.5 / r, abs=1e-6)
    # across the +-pi wrap of the heading (U-turn 2 after its midpoint)
    s = 3125.0 + 52.5
    h = track.position(s)[2]
    assert math.cos(h - (math.pi + 52.5 / r)) == pytest.approx(1.0, abs=1e-9)


def test_windowed_projection_matches_the_full_search():
    track = Track.from_params(TrackParams())
    x, y, _ = track.position(1560.3)
    full = track.project(x + 0.3, y)
    near = track.project(x + 0.3, y, hint_index=full[2] + 5, window=20)
    assert near == pytest.approx(full)
    # the window wraps over the end of the loop
    x, y, _ = track.position(3229.6)
    assert track.project(x, y, hint_index=3, window=10)[0] == pytest.approx(3229.6, abs=1e-6)


def test_speed_zones_and_map_loaded_from_csv():
    track = Track.from_csv(ETC_MAP)
    p = TrackParams()
    assert track.lap_length_m == pytest.approx(2 * (p.straight_length_m + p.uturn_length_m), abs=0.01)
    assert [round(e) for zone in track.uturns for e in zone] == [1510, 1615, 3125, 3230]
    assert track.speed_limit(100.0) == 22.3 and track.speed_limit(1550.0) == 7.0
    assert track.distance_ahead(3200.0, 10.0) == pytest.approx(40.0)
    # what a controller sees: the limit here, the limit from the next boundary, the distance to it
    assert track.limits_ahead(1000.0) == pytest.approx((22.3, 7.0, 510.0), abs=0.01)
    assert track.limits_ahead(1550.0) == pytest.approx((7.0, 22.3, 65.0), abs=0.01)
    assert track.limits_ahead(3200.0) == pytest.approx((7.0, 22.3, 30.0), abs=0.01)  # the exit is the lap seam
    assert track.limits_ahead(track.lap_length_m + 1550.0) == pytest.approx((7.0, 22.3, 65.0), abs=0.01)  # unwrapped


def test_bad_waypoint_map_is_a_startup_error(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("s_m,x_m,y_m,heading_rad,speed_limit_mps\n0,0,0,0,22.3\n")
    with pytest.raises(ValueError):
        Track.from_csv(bad)


def test_experiment_track_is_the_shipped_map_a_track_directory_or_a_clear_error(tmp_path):
    from vilrt.survey.track_dir import WAYPOINTS
    from vilrt.track import experiment_track

    assert np.array_equal(experiment_track().waypoints, Track.from_csv(ETC_MAP).waypoints)
    small = Track.from_params(TrackParams(straight_length_m=200.0, uturn_length_m=60.0))
    (tmp_path / "small").mkdir()
    small.write_csv(tmp_path / "small" / WAYPOINTS)
    loaded = experiment_track(str(tmp_path / "small"))  # a name with a '/' is the directory itself
    assert loaded.lap_length_m == pytest.approx(520.0) and np.allclose(loaded.waypoints, small.waypoints, atol=1e-3)
    with pytest.raises(ValueError, match="waypoints_csv must name"):
        experiment_track(waypoints_csv="")


def test_processes_take_the_track_without_importing_the_sim_server_program():
    code = ("import sys, vilrt.processes.lowlevel, vilrt.processes.plant, vilrt.processes.planner, "
            "vilrt.processes.foxglove_bridge, vilrt.processes.recorder, vilrt.core.preflight\n"
            "print(sorted(m for m in sys.modules if m == 'vilrt.sim.server_main'))")
    out = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.strip() == "[]"


def _zoned_track() -> Track:
    """A 1000 m loop with four zones of their own limits: one from the lap's start, two adjacent,
    one up to the lap seam."""
    zones = (((0.0, 50.0), 5.0), ((200.0, 260.0), 7.0), ((260.0, 300.0), 9.0), ((900.0, 1000.0), 6.0))
    s = np.arange(0.0, 1000.0, 10.0)
    limit = np.full(s.size, 22.3)
    for (a, b), v in zones:
        limit[(s >= a) & (s < b)] = v
    angle = s / 1000.0 * 2 * math.pi
    radius = 1000.0 / (2 * math.pi)
    wp = np.column_stack([s, radius * np.cos(angle), radius * np.sin(angle), angle + math.pi / 2, limit])
    return Track(wp, 1000.0, tuple(zone for zone, _ in zones))


def _limit_by_definition(track: Track, s_m: float) -> float:
    s = s_m % track.lap_length_m
    for (entry, exit_), v in zip(track.uturns, track._zone_limits):
        if entry <= s < exit_:
            return v
    return track._v_high


@pytest.mark.parametrize("track", [Track.from_params(TrackParams()), _zoned_track()], ids=["stadium", "zoned"])
@given(s_m=st.floats(-1e5, 1e5, allow_nan=False) | st.sampled_from([-1e-300, 0.0, 50.0, 260.0, 1510.0, 1615.0, 3125.0, 3229.999999]))
@settings(max_examples=400, deadline=None)
def test_zone_lookups_by_bisection_equal_the_zone_definition(track, s_m):
    """speed_limit and limits_ahead find the zone by bisection; they must equal the definition (the
    first zone holding the wrapped s, else the highest limit; the first boundary ahead) exactly."""
    assert track.speed_limit(s_m) == _limit_by_definition(track, s_m)
    s = s_m % track.lap_length_m
    bounds = sorted({b for zone in track.uturns for b in zone})
    nxt = next((b for b in bounds if b > s), bounds[0] + track.lap_length_m)
    assert track.limits_ahead(s_m) == (_limit_by_definition(track, s), _limit_by_definition(track, nxt), nxt - s)


@pytest.mark.parametrize("edit, says", [
    (lambda rows: rows.__setitem__(7, rows[7].replace(",22.3000", ",nan")), "line 8 (speed_limit_mps = nan): a value that is not finite"),
    (lambda rows: rows.__setitem__(3, rows[3].replace("0.0000,", "inf,", 1)), "line 4 (y_m = inf): a value that is not finite"),
    (lambda rows: rows.__setitem__(20, rows[20].replace(",22.3000", ",0")), "line 21 (speed_limit_mps = 0): a speed limit <= 0"),
    (lambda rows: rows.__setitem__(20, rows[20].replace(",22.3000", ",-5")), "line 21 (speed_limit_mps = -5): a speed limit <= 0"),
    (lambda rows: rows.__delitem__(slice(51, None)), "the loop closes with a 49.0 m segment from the last row (line 51)"),
], ids=["nan-limit", "inf-y", "zero-limit", "negative-limit", "cut-short"])
def test_a_waypoint_map_with_bad_rows_names_the_file_and_the_row(edit, says, tmp_path):
    rows = ETC_MAP.read_text().splitlines()
    edit(rows)
    bad = tmp_path / "waypoints.csv"
    bad.write_text("\n".join(rows) + "\n")
    with pytest.raises(ValueError) as exc:
        Track.from_csv(bad)
    assert str(exc.value).startswith(f"{bad}: ") and says in str(exc.value)


def test_start_on_a_bad_waypoint_map_is_a_config_error_before_anything_starts(tmp_path, ns):
    from instance_helpers import vilrt  # noqa: PLC0415 (a subprocess: the pre-flight of `vilrt start`)

    track = tmp_path / "cut"
    track.mkdir()
    (track / "waypoints.csv").write_text("\n".join(ETC_MAP.read_text().splitlines()[:51]) + "\n")
    result = vilrt("start", "--fast", "--no-dashboard", "--namespace", ns.name, "--duration", "1",
                   "--run-dir", str(tmp_path / "runs"), "--track", str(track))
    assert result.returncode == 2 and "experiment.track" in result.stderr and "is the map cut short?" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "runs").exists()
