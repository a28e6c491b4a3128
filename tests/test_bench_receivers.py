"""The bench car's emulated receivers: their byte streams decode back to the plant's samples
through the real drivers on pty pairs; fix changes and dropouts are seeded and switchable."""

import dataclasses
import math

import pytest

from gnss_helpers import Rig
from vilrt.drivers.gnss.epoch import FixType
from vilrt.drivers.gnss.sensors_config import BenchEmitterConfig, GeodesyConfig
from vilrt.plant.receivers import BenchReceivers, FixSchedule
from vilrt.plant.sensors import InsSample, RtkSample

GEO = dataclasses.replace(GeodesyConfig(), antenna_forward_m=1.2, antenna_left_m=-0.3)


def drive(tmp_path, cfg=BenchEmitterConfig(), seconds=3.0, rtk_valid=lambda t: True):
    """Run the emulator at 100 Hz (RTK 10 Hz) on a car going East at 10 m/s; the driver records."""
    bench = BenchReceivers(cfg, GEO, tmp_path, gnss=True, ins=True)
    gnss = Rig(tmp_path, "gnss", geodesy=GEO, link=bench.gnss)  # the drivers open the emulator's pty links
    ins = Rig(tmp_path, "ins", protocols=("ubx",), link=bench.ins)
    truth = []
    try:
        for k in range(round(seconds * 100)):
            t_ns = k * 10_000_000
            x = 10.0 * k * 0.01
            rtk = RtkSample(t_ns, x, 5.0) if k % 10 == 0 else None
            if rtk:
                truth.append((x, 5.0))
            before = (bench.gnss.written, bench.ins.written)
            bench.step(t_ns, InsSample(t_ns, 10.0, 0.25, 0.0), rtk, True, rtk_valid(t_ns * 1e-9))
            gnss.expect(bench.gnss.written - before[0])
            ins.expect(bench.ins.written - before[1])
            gnss.poll(0.01)
            ins.poll(0.01)
        return gnss.records, ins.records, truth, bench
    finally:
        gnss.close()
        ins.close()
        bench.close()


def test_the_emitted_streams_decode_back_to_the_samples_with_the_lever_arm(tmp_path):
    rtk, ins, truth, _ = drive(tmp_path)
    assert len(rtk) == len(truth) == 30 and len(ins) == 300
    for r, (x, y) in zip(rtk, truth):
        assert r["x_m"] == pytest.approx(x, abs=2e-3) and r["y_m"] == pytest.approx(y, abs=2e-3)
        assert r["fix_type"] == FixType.RTK_FIXED and r["std_e_m"] == pytest.approx(0.02)
    assert {round(float(r["speed_mps"]), 3) for r in ins} == {10.0}
    assert {round(float(r["accel_mps2"]), 2) for r in ins} == {0.25}
    assert all(abs(r["heading_rad"]) < 1e-6 for r in ins)


def test_an_invalid_solution_reaches_the_driver_as_no_fix(tmp_path):
    rtk, _, _, _ = drive(tmp_path, rtk_valid=lambda t: t < 1.0)
    fixes = [int(r["fix_type"]) for r in rtk]
    assert fixes == [FixType.RTK_FIXED] * 10 + [FixType.NO_FIX] * 20
    assert all(math.isnan(r["x_m"]) for r in rtk[10:])


def test_fix_changes_and_dropouts_are_seeded_and_switchable():
    cfg = BenchEmitterConfig(fix_changes=True, float_per_min=6.0, float_s=2.0, dropout_every_s=20.0, dropout_s=1.0)
    runs = []
    for _ in range(2):
        schedule = FixSchedule(cfg, seed=3)
        runs.append([schedule.at(0.1 * k) for k in range(1200)])  # 2 minutes at 10 Hz
    assert runs[0] == runs[1]
    floats = sum(fix == FixType.RTK_FLOAT for fix, _ in runs[0])
    silent = sum(s for _, s in runs[0])
    assert 0 < floats < 1200 and 0 < silent < 1200
    off = FixSchedule(BenchEmitterConfig(), seed=3)
    assert {off.at(0.1 * k) for k in range(1200)} == {(FixType.RTK_FIXED, False)}


def test_a_float_episode_is_reported_and_offsets_the_position(tmp_path):
    cfg = BenchEmitterConfig(fix_changes=True, float_per_min=60.0, float_s=1.0, float_std_m=0.5)
    rtk, _, truth, _ = drive(tmp_path, cfg, seconds=6.0)
    floats = [(r, t) for r, t in zip(rtk, truth) if r["fix_type"] == FixType.RTK_FLOAT]
    assert floats and all(r["std_e_m"] == pytest.approx(0.5) for r, _ in floats)
    assert max(math.hypot(r["x_m"] - x, r["y_m"] - y) for r, (x, y) in floats) > 0.05


def test_dropouts_silence_the_receivers(tmp_path):
    cfg = BenchEmitterConfig(dropout_every_s=1.0, dropout_s=0.5)
    rtk, ins, _, _ = drive(tmp_path, cfg, seconds=6.0)
    assert 0 < len(rtk) < 60 and 0 < len(ins) < 600
