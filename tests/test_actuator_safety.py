"""Actuator-side safety over a real python-can virtual bus: timeout, bad counter/checksum, e-stop."""

import math

import can
import pytest

from vilrt.drivers.actuator_protocol import PEDAL_CMD_ID, MotorDriverState, SecuredMessage
from vilrt.drivers.actuators import ActuatorDriver
from vilrt.plant.motor_driver import MotorDriverParams, SimulatedMotorDriver

pytest_plugins = ("can_fixtures",)  # bus_pair / bus_trio fixtures

TICK_NS = 10_000_000  # 100 Hz


class Rig:
    """Vehicle-computer driver and simulated motor driver on one bus, simulated time."""

    def __init__(self, bus_pair, params=None):
        vc_bus, md_bus = bus_pair
        self.vc = ActuatorDriver(vc_bus)
        self.md = SimulatedMotorDriver(md_bus, params or MotorDriverParams())
        self.now_ns = 0
        self.setpoint = (0.0, 0.0)

    def tick(self, pedal=None, steer=0.0, **kw):
        """One 10 ms cycle: VC sends (unless pedal is None), MD reacts, VC reads feedback."""
        if pedal is not None:
            self.vc.send(pedal, steer, **kw)
        self.setpoint = self.md.step(self.now_ns, self.setpoint[0], self.setpoint[1])
        fb = self.vc.poll(self.now_ns)
        self.now_ns += TICK_NS
        return fb


def test_startup_brakes_until_valid_commands_then_follows(bus_pair):
    rig = Rig(bus_pair)
    fb = rig.tick()
    assert rig.setpoint[0] < 0 and rig.md.safety.state == MotorDriverState.NO_COMMAND
    for _ in range(5):
        fb = rig.tick(0.4, 1.2)
    assert rig.md.safety.state == MotorDriverState.ACTIVE
    assert rig.setpoint == (pytest.approx(0.4, abs=1e-4), pytest.approx(1.2, abs=1e-3))
    assert fb.state == MotorDriverState.ACTIVE and not fb.failsafe and fb.relay_closed
    assert fb.pedal_pos == pytest.approx(0.4, abs=1e-4)  # encoder feedback of the set-point echo


def test_command_loss_brakes_within_timeout(bus_pair):
    params = MotorDriverParams(command_timeout_s=0.1, failsafe_brake=0.35)
    rig = Rig(bus_pair, params)
    for _ in range(10):
        rig.tick(0.5, 0.3)
    assert rig.setpoint[0] == pytest.approx(0.5, abs=1e-4)
    lost_at_ns = rig.now_ns
    braked_at_ns = None
    for _ in range(30):
        rig.tick(None)
        if rig.setpoint[0] < 0 and braked_at_ns is None:
            braked_at_ns = rig.now_ns - TICK_NS
    assert braked_at_ns is not None
    # last valid command was one tick before lost_at_ns; detection at the first tick past 100 ms
    assert braked_at_ns - (lost_at_ns - TICK_NS) <= params.command_timeout_s * 1e9 + TICK_NS
    assert rig.setpoint == (pytest.approx(-0.35), pytest.approx(0.3, abs=1e-3))  # steering held
    fb = rig.vc.feedback
    assert fb.state == MotorDriverState.TIMEOUT and fb.failsafe and fb.timeouts_by_driver == 1
    # recovery after recover_frames valid commands
    for _ in range(3):
        rig.tick(0.2, 0.0)
    assert rig.md.safety.state == MotorDriverState.ACTIVE
    assert rig.setpoint[0] == pytest.approx(0.2, abs=1e-4)


def test_bad_checksum_brakes_immediately_and_is_reported(bus_pair):
    rig = Rig(bus_pair)
    for _ in range(5):
        rig.tick(0.5)
    good = SecuredMessage("PEDAL_CMD").encode({"PedalPosCmd": 0.9, "Enable": 1, "EstopRequest": 0})
    data = bytearray(good.data)
    data[7] ^= 0xFF
    bus_pair[0].send(can.Message(arbitration_id=PEDAL_CMD_ID, data=data, is_extended_id=False))
    fb = rig.tick(None)
    assert rig.setpoint[0] < 0
    assert fb.state == MotorDriverState.BAD_CHECKSUM and fb.rejected_by_driver == 1


def test_bad_counter_brakes(bus_pair):
    rig = Rig(bus_pair)
    for _ in range(5):
        rig.tick(0.5)
    rig.vc._pedal_codec._counter = (rig.vc._pedal_codec._counter + 5) % 16  # skipped frames
    fb = rig.tick(0.5)
    assert rig.setpoint[0] < 0 and fb.state == MotorDriverState.BAD_COUNTER


def test_short_and_foreign_frames_do_not_crash(bus_pair):
    rig = Rig(bus_pair)
    for _ in range(5):
        rig.tick(0.5)
    vc_bus = bus_pair[0]
    vc_bus.send(can.Message(arbitration_id=PEDAL_CMD_ID, data=b"\x01\x02", is_extended_id=False))
    vc_bus.send(can.Message(arbitration_id=0x7DF, data=b"\x02\x01\x0c", is_extended_id=False))
    rig.tick(None)
    assert rig.md.safety.rejected == 1 and rig.setpoint[0] < 0


def test_estop_latches_until_explicit_release(bus_pair):
    rig = Rig(bus_pair)
    for _ in range(5):
        rig.tick(0.5)
    fb = rig.tick(0.5, estop=True)
    assert fb.state == MotorDriverState.ESTOP and not fb.relay_closed and rig.setpoint[0] < 0
    for _ in range(5):
        rig.tick(0.5)  # enabled commands do not release the e-stop
    assert rig.md.safety.state == MotorDriverState.ESTOP
    rig.tick(0.0, enable=False)
    for _ in range(4):
        rig.tick(0.5)
    assert rig.md.safety.state == MotorDriverState.ACTIVE and rig.setpoint[0] == pytest.approx(0.5, abs=1e-4)


def test_nan_setpoint_is_sent_as_disable(bus_pair):
    rig = Rig(bus_pair)
    for _ in range(5):
        rig.tick(0.5)
    rig.tick(math.nan)
    assert rig.vc.nan_commands == 1 and rig.setpoint[0] < 0


def test_vehicle_computer_counts_corrupt_feedback(bus_pair):
    rig = Rig(bus_pair)
    md_bus = bus_pair[1]
    md_bus.send(can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False))
    fb = rig.vc.poll(0)
    assert rig.vc.bad_frames == 1 and fb.stale


def test_garbage_during_timeout_keeps_the_first_cause(bus_pair):
    rig = Rig(bus_pair)
    for _ in range(5):
        rig.tick(0.5)
    for _ in range(15):
        rig.tick(None)
    assert rig.md.safety.state == MotorDriverState.TIMEOUT
    bus_pair[0].send(can.Message(arbitration_id=PEDAL_CMD_ID, data=bytes(8), is_extended_id=False))
    for _ in range(15):
        fb = rig.tick(None)
    assert fb.state == MotorDriverState.TIMEOUT and fb.timeouts_by_driver == 1 and fb.rejected_by_driver == 1
