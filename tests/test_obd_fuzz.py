"""Arbitrary frames never crash the OBD logger or the ECU emulator; they are counted or ignored."""

import math

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vilrt.drivers.obd_logger import ObdLogger, ObdLoggerParams
from vilrt.plant.ecu import ObdEcuEmulator, obd_sources
from vilrt.plant.vehicle import IcevConfig, VehiclePlant

pytest_plugins = ("can_fixtures",)  # bus_pair / bus_trio fixtures

IDS = st.sampled_from([0x7E8, 0x7DF, 0x7E0, 0x1DB, 0x55B, 0x18DAF110, 0x18DB33F1, 0x123])
FRAMES = st.lists(st.tuples(IDS, st.binary(min_size=0, max_size=8), st.booleans()), max_size=20)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(frames=FRAMES)
def test_random_frames_are_survived(bus_pair, frames):
    tester_bus, ecu_bus = bus_pair
    logger = ObdLogger(tester_bus, ObdLoggerParams(pids=(0x0C, 0x10), leaf_evcan=True))
    ecu = ObdEcuEmulator(ecu_bus, obd_sources(VehiclePlant.from_config(IcevConfig())))
    logger.step(0)
    for arb_id, data, extended in frames:
        if not extended and arb_id > 0x7FF:
            extended = True
        msg = can.Message(arbitration_id=arb_id, data=data, is_extended_id=extended)
        tester_bus.send(msg)
        ecu_bus.send(msg)
    samples = logger.step(1_000_000)
    ecu.step()
    samples += logger.step(2_000_000)
    obd = [s for s in samples if hasattr(s, "pid")]
    assert all(s.pid in (0x0C, 0x10) and math.isfinite(s.value) for s in obd)
    assert len(obd) == logger.replies <= logger.requests == 2  # one poll: at most one reply per PID
    assert ecu.answered + ecu.unanswered == ecu.requests
