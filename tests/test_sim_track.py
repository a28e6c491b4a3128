"""Track waypoint map: (x, y) <-> s mapping, speed zones, shipped map is current."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vilrt.sim.params import TrackParams
from vilrt.sim.track import Track

ETC_MAP = Path(__file__).resolve().parents[1] / "etc" / "track_waypoints.csv"


def test_shipped_waypoint_map_is_generated_from_the_default_params(tmp_path):
    Track.from_params(TrackParams()).write_csv(tmp_path / "wp.csv")
    assert (tmp_path / "wp.csv").read_text() == ETC_MAP.read_text()


@pytest.mark.parametrize("params", [TrackParams(), TrackParams(origin_x_m=-300.0, origin_y_m=42.0, heading_rad=2.2)])
def test_position_and_projection_are_inverse_around_the_loop(params):
    track = Track.from_params(params)
    for s in np.linspace(0.0, track.lap_length_m, 97, endpoint=False):
        x, y, heading = track.position(s)
        # 0.8 m to the right of the lane centre
        s_back, lateral = track.project(x + 0.8 * math.sin(heading), y - 0.8 * math.cos(heading))
        assert min(abs(s_back - s), track.lap_length_m - abs(s_back - s)) < 0.05
        assert lateral == pytest.approx(-0.8, abs=0.02)


def test_speed_zones_and_map_loaded_from_csv():
    track = Track.from_csv(ETC_MAP)
    p = TrackParams()
    assert track.lap_length_m == pytest.approx(2 * (p.straight_length_m + p.uturn_length_m), abs=0.01)
    assert [round(e) for zone in track.uturns for e in zone] == [1510, 1615, 3125, 3230]
    assert track.speed_limit(100.0) == 22.3 and track.speed_limit(1550.0) == 7.0
    assert track.distance_ahead(3200.0, 10.0) == pytest.approx(40.0)
