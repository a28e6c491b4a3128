"""From epochs to records: geodesy round trip, lever arm, the multipath jump gate and the
RTK-fix-loss flag of the e-stop rule (driven through a real pty)."""

import math

import numpy as np
import pytest

from gnss_helpers import Rig
from vilrt.config import ExperimentConfig
from vilrt.core.estop_rules import RULES, violation
from vilrt.drivers.gnss.epoch import FixType
from vilrt.drivers.gnss.geodesy import LocalFrame, antenna_to_reference, reference_to_antenna
from vilrt.drivers.gnss.sensors_config import GeodesyConfig, RtkGateConfig
from vilrt.plant.receivers import nmea_epoch

GEO = GeodesyConfig()
FRAME = LocalFrame(GEO.origin_lat_deg, GEO.origin_lon_deg, GEO.origin_alt_m)


def test_enu_round_trip_and_a_known_offset():
    lat, lon, alt = FRAME.to_geodetic(1000.0, -500.0, 0.0)
    e, n, u = FRAME.to_enu(lat, lon, alt)
    assert (e, n, u) == (pytest.approx(1000.0, abs=1e-6), pytest.approx(-500.0, abs=1e-6), pytest.approx(0.0, abs=1e-6))
    # 1 arc-minute of latitude is ~1852 m (a nautical mile) at any longitude
    e, n, _ = FRAME.to_enu(GEO.origin_lat_deg + 1 / 60, GEO.origin_lon_deg, GEO.origin_alt_m)
    assert abs(e) < 0.01 and n == pytest.approx(1852.0, rel=2e-3)


def test_lever_arm_both_ways():
    x, y = antenna_to_reference(10.0, 20.0, math.pi / 2, 2.0, 0.5)  # heading North, antenna 2 m ahead, 0.5 m left
    assert (x, y) == (pytest.approx(10.5), pytest.approx(18.0))
    assert reference_to_antenna(x, y, math.pi / 2, 2.0, 0.5) == (pytest.approx(10.0), pytest.approx(20.0))


def epoch_bytes(t_s, x, y, fix=FixType.RTK_FIXED, speed=10.0):
    lat, lon, alt = FRAME.to_geodetic(x, y, 0.0)
    return nmea_epoch(round(t_s * 1e9), lat, lon, alt, fix, 0.02, speed, 0.0)


def test_a_position_jump_is_dropped_until_enough_fixes_agree(tmp_path):
    rig = Rig(tmp_path, gate=RtkGateConfig(max_jump_mps=50.0, jump_reanchor=3))
    try:
        xs = []
        for k, x in enumerate([0.0, 1.0, 40.0, 2.0, 80.0, 80.5, 81.0, 81.5]):  # 40: multipath; 80..: a real move
            rig.send(epoch_bytes(0.1 * k, x, 0.0))
            xs += [round(float(r["x_m"]), 2) for r in rig.poll()]
        assert xs == [0.0, 1.0, 2.0, 81.0, 81.5]
        assert rig.drops["jump"] == 3  # 40, 80 and 80.5 rejected; the third fix over there adopted
    finally:
        rig.close()


def test_fix_lost_is_set_after_the_configured_age_while_moving_and_latches_the_estop(tmp_path):
    gate = RtkGateConfig(fix_loss_max_age_s=1.0, moving_mps=1.0)
    rig = Rig(tmp_path, gate=gate)
    try:
        flags = []
        for k in range(30):  # 10 Hz; RTK fixed for 1 s, then float
            fix = FixType.RTK_FIXED if k < 10 else FixType.RTK_FLOAT
            rig.send(epoch_bytes(0.1 * k, 0.5 * k, 0.0, fix))
            flags += [int(r["fix_lost"]) for r in rig.poll()]
        first = flags.index(1)
        assert flags[:first] == [0] * first and set(flags[first:]) == {1}
        assert first == 20  # last fixed at k = 9; lost once more than 1.0 s older (k = 20)
        rule = next(r for r in RULES if r.field == "fix_lost")
        reason = violation(rule, rig.records[-1], rig.now_ns, ExperimentConfig())
        assert reason is not None and "RTK fix lost while moving" in reason
        assert violation(rule, rig.records[0], rig.now_ns, ExperimentConfig()) is None
    finally:
        rig.close()


def test_no_fix_loss_at_standstill(tmp_path):
    rig = Rig(tmp_path, gate=RtkGateConfig(fix_loss_max_age_s=1.0))
    try:
        for k in range(30):
            rig.send(epoch_bytes(0.1 * k, 5.0, 0.0, FixType.SINGLE, speed=0.0))
            rig.poll()
        assert [int(r["fix_lost"]) for r in rig.records] == [0] * 30
        assert set(np.unique([r["fix_type"] for r in rig.records])) == {FixType.SINGLE}
    finally:
        rig.close()

