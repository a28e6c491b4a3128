"""Leaf EV-CAN: frames encoded by the plant, decoded by the logger; CRC and sign convention."""

import math

import can
import pytest

from vilrt.drivers.actuators import ActuatorDriver
from vilrt.drivers.crc import crc8_leaf
from vilrt.drivers.evcan import LEAF_BATTERY_ID, LeafCodec
from vilrt.drivers.obd_logger import LeafSample, ObdLogger, ObdLoggerParams
from vilrt.plant.bench import BenchPlant
from vilrt.plant.evcan_broadcaster import LeafBroadcaster
from vilrt.plant.vehicle import EvConfig

pytest_plugins = ("can_fixtures",)  # bus_pair / bus_trio fixtures

TICK_NS = 10_000_000


def test_layout_matches_reference_bit_formulas():
    codec = LeafCodec()
    msg = codec.encode_battery(-100.5, 380.0, counter=2)
    d = msg.data
    raw_i = (d[0] << 3) | (d[1] >> 5)
    raw_i = raw_i - 2048 if raw_i & 0x400 else raw_i
    assert raw_i * 0.5 == -100.5
    assert ((d[2] << 2) | (d[3] >> 6)) * 0.5 == 380.0
    assert d[6] & 0x03 == 2 and d[7] == crc8_leaf(bytes(d[:7]))
    soc = codec.encode_soc(81.3, counter=1).data
    assert ((soc[0] << 2) | (soc[1] >> 6)) * 0.1 == pytest.approx(81.3)


def test_crc_rejects_corruption_and_invalid_voltage_flagged():
    codec = LeafCodec()
    data = bytearray(codec.encode_battery(50.0, 360.0, 0).data)
    assert codec.decode_battery(data) == (50.0, 360.0, 0)
    data[0] ^= 0x10
    assert codec.decode_battery(data) is None
    invalid = codec.decode_battery(codec.encode_battery(10.0, math.nan, 1).data)
    assert invalid is not None and math.isnan(invalid.voltage_v)


def test_sign_convention_end_to_end(bus_trio):
    """Plant discharging (accelerating) -> positive current in the logger; regen -> negative."""
    vc_bus, logger_bus, plant_bus = bus_trio
    bench = BenchPlant(EvConfig(), plant_bus, plant_bus, v0_mps=15.0)
    logger = ObdLogger(logger_bus, ObdLoggerParams(pids=(0x0D,), rate_hz=4.0, leaf_evcan=True))
    pt = bench.plant.powertrain
    vc = ActuatorDriver(vc_bus)
    samples = []
    now = 0
    for pedal in (0.5, -0.3):
        for _ in range(150):
            vc.send(pedal, 0.0)
            bench.tick(now, 0.01)
            samples += [s for s in logger.step(now + 1_000_000) if isinstance(s, LeafSample)]
            now += TICK_NS
        last = samples[-1]
        assert last.current_a == pytest.approx(pt.current_a, abs=0.6)  # <= 1 frame old, 0.5 A/bit
        assert last.voltage_v == pytest.approx(pt.terminal_v, abs=0.6)
        assert last.soc_pct == pytest.approx(100 * pt.soc, abs=0.2)
        assert (last.current_a > 0) == (pedal > 0)
    assert len(samples) == pytest.approx(12, abs=1) and logger.malformed == 0
    assert logger.leaf_frames > 250


def test_broadcast_rates(bus_pair):
    rx_bus, plant_bus = bus_pair
    caster = LeafBroadcaster(plant_bus)
    for k in range(100):
        caster.step(k * TICK_NS, 20.0, 370.0, 0.5)
    ids = [m.arbitration_id for m in iter(lambda: rx_bus.recv(0.0), None)]
    assert ids.count(LEAF_BATTERY_ID) == 100 and ids.count(0x55B) == 10


def test_logger_counts_bad_leaf_frames(bus_pair):
    logger_bus, plant_bus = bus_pair
    logger = ObdLogger(logger_bus, ObdLoggerParams(pids=(), rate_hz=4.0, leaf_evcan=True))
    good = LeafCodec().encode_battery(20.0, 370.0, 0)
    bad = bytearray(good.data)
    bad[7] ^= 1
    plant_bus.send(can.Message(arbitration_id=LEAF_BATTERY_ID, data=bad, is_extended_id=False))
    plant_bus.send(can.Message(arbitration_id=LEAF_BATTERY_ID, data=b"\x00\x01", is_extended_id=False))
    plant_bus.send(can.Message(arbitration_id=0x55B, data=b"\x00" * 7 + b"\x01", is_extended_id=False))
    assert logger.step(0) == []  # nothing valid yet -> stale, no sample
    assert logger.malformed == 3 and logger.leaf_stale == 1
    plant_bus.send(good)
    samples = logger.step(300_000_000)
    assert samples == [LeafSample(300_000_000, 20.0, 370.0, samples[0].soc_pct)] and math.isnan(samples[0].soc_pct)
