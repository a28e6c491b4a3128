"""OBD-II over ISO-TP on a real python-can virtual bus: logger <-> ECU emulator, both addressings."""

import can
import pytest

from vilrt.drivers.obd_logger import ObdLogger, ObdLoggerParams, ObdSample
from vilrt.drivers.obd_pids import PIDS, decode_supported_bitmap, encode_pid
from vilrt.plant.ecu import EcuParams, ObdEcuEmulator, obd_sources
from vilrt.plant.vehicle import EvConfig, IcevConfig, PlantCommand, VehiclePlant

pytest_plugins = ("can_fixtures",)  # bus_pair / bus_trio fixtures

TICK_NS = 10_000_000
ALL_PIDS = (0x0C, 0x0D, 0x10, 0x44, 0x06, 0x07)
MODES = ["11bit", "29bit"]


def _rig(bus_pair, mode, pids=ALL_PIDS, rate_hz=8.0):
    tester_bus, ecu_bus = bus_pair
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=18.0)
    ecu = ObdEcuEmulator(ecu_bus, obd_sources(plant), EcuParams(addressing=mode))
    logger = ObdLogger(tester_bus, ObdLoggerParams(addressing=mode, pids=pids, rate_hz=rate_hz))
    tester_bus.set_filters(logger.receive_filters())  # as the obdlogger process does
    return plant, ecu, logger


@pytest.mark.parametrize("mode", MODES)
def test_each_pid_matches_plant_truth_within_resolution(bus_pair, mode):
    plant, ecu, logger = _rig(bus_pair, mode)
    cmd = PlantCommand(0.25)
    checked = {pid: 0 for pid in ALL_PIDS}
    for k in range(100):
        plant.step(0.01, cmd)
        truth = {pid: src() for pid, src in obd_sources(plant).items()}  # values the ECU will encode
        samples = logger.step(k * TICK_NS)
        ecu.step()  # answers with the same truth
        samples += logger.step(k * TICK_NS + 1_000_000)
        for s in samples:
            assert isinstance(s, ObdSample)
            half_step = PIDS[s.pid].scale / 2 + 1e-9
            assert s.value == pytest.approx(truth[s.pid], abs=half_step), PIDS[s.pid].name
            checked[s.pid] += 1
    # 1 s at 8 Hz: every PID polled 8 times and every poll answered
    assert all(n == 8 for n in checked.values()), checked
    assert logger.timeouts == 0 and logger.malformed == 0 and logger.replies == 48


@pytest.mark.parametrize("mode", MODES)
def test_supported_pid_bitmaps(bus_pair, mode):
    plant, ecu, logger = _rig(bus_pair, mode, pids=(0x0C,))
    tester_bus = bus_pair[0]
    logger.link.send(bytes((0x01, 0x00)))  # raw requests through the logger's ISO-TP link
    logger.link.send(bytes((0x01, 0x40)))
    logger.link.process()
    ecu.step()
    for msg in iter(lambda: tester_bus.recv(0.0), None):
        logger.link.feed(msg)
    replies = logger.link.process()
    assert replies[0][:2] == b"\x41\x00" and replies[1][:2] == b"\x41\x40"
    assert decode_supported_bitmap(0x00, replies[0][2:]) == {0x06, 0x07, 0x0C, 0x0D, 0x10, 0x20}
    assert decode_supported_bitmap(0x40, replies[1][2:]) == {0x44}


@pytest.mark.parametrize("mode", MODES)
def test_unsupported_pid_gets_no_answer_and_counts_timeout(bus_pair, mode):
    tester_bus, ecu_bus = bus_pair
    plant = VehiclePlant.from_config(EvConfig(), v0_mps=10.0)  # the EV ECU has no engine PIDs
    ecu = ObdEcuEmulator(ecu_bus, obd_sources(plant), EcuParams(addressing=mode))
    logger = ObdLogger(tester_bus, ObdLoggerParams(addressing=mode, pids=(0x0D, 0x0C), rate_hz=4.0))
    samples = []
    for k in range(102):  # polls at 0, 250, ..., 1000 ms; last reply read at 1010 ms
        samples += logger.step(k * TICK_NS)
        ecu.step()
    assert {s.pid for s in samples} == {0x0D} and len(samples) == 5
    assert samples[0].value == pytest.approx(36.0, abs=0.5)
    assert logger.timeouts == 4 and ecu.unanswered == 5


def test_unknown_pid_in_config_is_a_startup_error(bus_pair):
    with pytest.raises(ValueError):
        ObdLogger(bus_pair[0], ObdLoggerParams(pids=(0x05,)))


@pytest.mark.parametrize("mode", MODES)
def test_silent_ecu_counts_timeouts(bus_pair, mode):
    logger = ObdLogger(
        bus_pair[0], ObdLoggerParams(addressing=mode, pids=(0x0C, 0x10), rate_hz=8.0, reply_timeout_s=0.1)
    )
    samples = []
    for k in range(101):  # 1 s, nobody answers
        samples += logger.step(k * TICK_NS)
    assert samples == []
    assert logger.requests == 2 * 9  # polls at 0, 125, ..., 1000 ms
    assert logger.timeouts == 2 * 8  # the last poll's requests are still open


def test_malformed_and_foreign_frames_are_counted_and_ignored(bus_pair):
    plant, ecu, logger = _rig(bus_pair, "11bit", pids=(0x0D,))
    ecu_bus = bus_pair[1]
    logger.step(0)
    bad = [
        bytes((0x03, 0x41, 0x0D)) + bytes(5),  # well-formed 0x0D reply (0 km/h)
        bytes((0x03, 0x7F, 0x01, 0x12)) + bytes(4),  # negative response
        bytes((0x04, 0x41, 0x0C, 0x10, 0x00)) + bytes(3),  # PID not requested
        bytes((0x02, 0x41, 0x0D)) + bytes(5),  # missing data byte
        bytes((0x30, 0x00)),  # stray flow control
    ]
    for data in bad:
        ecu_bus.send(can.Message(arbitration_id=0x7E8, data=data, is_extended_id=False))
    ecu_bus.send(can.Message(arbitration_id=0x123, data=b"\xff" * 8, is_extended_id=False))
    ecu_bus.send(can.Message(arbitration_id=0x7E8, data=b"\x02\x41\x0d", is_extended_id=True))
    samples = logger.step(1_000_000)
    assert len(samples) == 1 and samples[0].value == 0.0  # the first frame is a valid 0x0D reply (0 km/h)
    assert logger.malformed >= 4
    ecu.step()
    samples = logger.step(2_000_000)
    assert samples == []  # the real reply came after the forged one


def test_encode_clamps_and_rounds():
    assert encode_pid(0x0D, 300.0) == b"\xff"
    assert encode_pid(0x06, -150.0) == b"\x00"
    assert encode_pid(0x0C, 812.4) == (round(812.4 * 4)).to_bytes(2, "big")
    assert encode_pid(0x10, float("nan")) == b"\x00\x00"


@pytest.mark.parametrize("mode", MODES)
def test_multi_pid_physical_request_gets_multi_frame_reply(bus_pair, mode):
    """Up to six PIDs per request (J1979); the longer reply uses ISO-TP flow control."""
    import isotp

    from vilrt.drivers.isotp_link import IsoTpLink

    tester_bus, ecu_bus = bus_pair
    plant = VehiclePlant.from_config(IcevConfig(), v0_mps=18.0)
    ecu = ObdEcuEmulator(ecu_bus, obd_sources(plant), EcuParams(addressing=mode))
    if mode == "11bit":
        address = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7E0, rxid=0x7E8)
    else:
        address = isotp.Address(isotp.AddressingMode.NormalFixed_29bits, source_address=0xF1, target_address=0x10)
    tester = IsoTpLink(tester_bus, address)
    tester.send(bytes((0x01, 0x0C, 0x0D, 0x10, 0x05)))  # 0x05 unsupported: left out of the reply
    replies = []
    for _ in range(10):
        tester.process()
        ecu.step()
        for msg in iter(lambda: tester_bus.recv(0.0), None):
            tester.feed(msg)
        replies += tester.process()
    expected = b"\x41" + b"\x0c" + encode_pid(0x0C, plant.powertrain.engine_rpm) + b"\x0d" + encode_pid(0x0D, 18 * 3.6)
    expected += b"\x10" + encode_pid(0x10, plant.powertrain.maf_gps)
    assert replies == [expected] and len(expected) > 7 and ecu.answered == 1


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("leaf", [False, True])
def test_the_receive_filters_pass_the_replies_and_leaf_broadcasts_and_nothing_else(mode, leaf):
    import types

    from vilrt.drivers.evcan import LEAF_BATTERY_ID, LEAF_SOC_ID

    logger = ObdLogger(can.Bus(interface="virtual", channel=f"f-{mode}-{leaf}"),
                       ObdLoggerParams(addressing=mode, pids=(0x0D,), leaf_evcan=leaf))
    rule = types.SimpleNamespace(_filters=logger.receive_filters())

    def passes(ident, extended):
        return can.BusABC._matches_filters(rule, can.Message(arbitration_id=ident, is_extended_id=extended))

    reply = (0x7E8, False) if mode == "11bit" else (0x18DAF110, True)
    assert passes(*reply) and not passes(reply[0], not reply[1])
    assert not passes(0x7E0, False) and not passes(0x18DA10F1, True)  # requests (own or another tester's)
    assert not passes(0x123, False) and not passes(0x7E9, False) and not passes(0x18DAF111, True)
    assert passes(LEAF_BATTERY_ID, False) == leaf and passes(LEAF_SOC_ID, False) == leaf
    assert not passes(LEAF_BATTERY_ID, True)
    logger.bus.shutdown()


def test_an_idle_link_still_times_out_a_reception_left_half_done(bus_pair):
    """The link skips its state machines when idle; a multi-frame reception whose consecutive
    frames never come is not idle: its timeout (ISO-TP N_Cr, 1 s) fires and is counted."""
    import isotp

    from instance_helpers import wait_for
    from vilrt.drivers.isotp_link import IsoTpLink

    tester_bus, _ = bus_pair
    link = IsoTpLink(tester_bus, isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7E0, rxid=0x7E8))
    assert link.process() == [] and link.errors == 0                     # idle: nothing happens
    link.feed(can.Message(arbitration_id=0x7E8, data=bytes((0x10, 20, 1, 2, 3, 4, 5, 6)), is_extended_id=False))
    assert link.process() == []                                          # a first frame of 20 bytes
    wait_for(lambda: link.process() == [] and link.errors == 1, 5.0, "the consecutive-frame timeout")
    assert link.process() == [] and link.errors == 1                     # idle again
