"""Arbitrary command frames never crash the motor driver and never yield an out-of-range set-point."""

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from vilrt.drivers.actuator_protocol import PEDAL_CMD_ID, STEER_CMD_ID, MotorDriverState
from vilrt.plant.motor_driver import MotorDriverSafety

FRAMES = st.lists(st.tuples(st.sampled_from([PEDAL_CMD_ID, STEER_CMD_ID, 0x110]), st.binary(max_size=8)), max_size=40)


@settings(max_examples=200, deadline=None)
@given(frames=FRAMES)
def test_garbage_commands_keep_failsafe(frames):
    safety = MotorDriverSafety()
    for k, (arb_id, data) in enumerate(frames):
        safety.on_frame(can.Message(arbitration_id=arb_id, data=data, is_extended_id=False), k * 10_000_000)
        pedal, steer = safety.update(k * 10_000_000)
        assert -1.0 <= pedal <= 1.0 and abs(steer) <= 33.0
        # anything but an engaged, healthy link means the failsafe brake
        assert pedal == -safety.params.failsafe_brake or safety.state == MotorDriverState.ACTIVE
