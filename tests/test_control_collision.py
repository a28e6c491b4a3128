"""Imminent collision: the smallest future gap of two braking vehicles, against hand-solved cases."""

import pytest

from vilrt.control.collision import collision_imminent, min_future_gap_m


def test_both_stopping_leaves_the_difference_of_stopping_distances():
    # ego 20 m/s at -4: 50 m; PV 10 m/s at -2: 25 m -> 30 + 25 - 50 = 5 m
    assert min_future_gap_m(30.0, 20.0, -4.0, 10.0, -2.0) == pytest.approx(5.0)


def test_closest_approach_is_where_the_speeds_are_equal():
    # PV steady 10 m/s, ego 20 m/s at -2: equal after 5 s, ego gains 25 m
    assert min_future_gap_m(40.0, 20.0, -2.0, 10.0, 0.0) == pytest.approx(15.0)
    assert min_future_gap_m(40.0, 10.0, -2.0, 20.0, 0.0) == pytest.approx(40.0)   # opening


def test_imminent_only_when_comfortable_braking_cannot_avoid_contact():
    # ego 20 m/s behind a standing PV: 3.5 m/s^2 needs 57.1 m
    assert not collision_imminent(60.0, 20.0, 0.0, 0.0, 3.5)
    assert collision_imminent(50.0, 20.0, 0.0, 0.0, 3.5)
    assert not collision_imminent(14.0, 8.0, 6.7, -1.15, 3.5)   # the old brake-jab situation
