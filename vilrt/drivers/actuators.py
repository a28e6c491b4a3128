"""Vehicle-computer side of the pedal/steering actuators (paper Fig. LLArchitecture).

:class:`ActuatorDriver` sends ``PEDAL_CMD`` and ``STEER_CMD`` (rolling counter + checksum) and
decodes the motor driver's ``ACTUATOR_STATUS`` / ``ENCODER_FEEDBACK``. It never raises on bad
input: a NaN set-point is sent as ``Enable = 0`` (the motor driver then brakes by itself) and
counted; frames with a bad checksum/counter/length are counted and ignored; feedback older than
``feedback_timeout_s`` is flagged ``stale``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import can

from vilrt.drivers.actuator_protocol import (
    ACTUATOR_STATUS_ID,
    ENCODER_FEEDBACK_ID,
    CounterCheck,
    MotorDriverState,
    SecuredMessage,
    checksum_ok,
    frame_counter,
)
from vilrt.drivers.canbus import drain


@dataclass(frozen=True, slots=True)
class ActuatorDriverParams:
    feedback_timeout_s: float = 0.1
    steer_limit_rad: float = 10.0  # steering-wheel angle limit sent to the motor


class ActuatorFeedback:
    """Latest decoded feedback (mutable, updated in place by :meth:`ActuatorDriver.poll`)."""

    __slots__ = (
        "pedal_pos",
        "steer_pos_rad",
        "state",
        "relay_closed",
        "failsafe",
        "rejected_by_driver",
        "timeouts_by_driver",
        "last_rx_ns",
        "stale",
    )

    def __init__(self) -> None:
        self.pedal_pos = 0.0
        self.steer_pos_rad = 0.0
        self.state = MotorDriverState.NO_COMMAND
        self.relay_closed = False
        self.failsafe = True
        self.rejected_by_driver = 0
        self.timeouts_by_driver = 0
        self.last_rx_ns: int | None = None
        self.stale = True


class ActuatorDriver:
    """Send pedal/steering set-points, read actuator feedback."""

    __slots__ = (
        "bus",
        "params",
        "feedback",
        "bad_frames",
        "nan_commands",
        "tx_errors",
        "_pedal_codec",
        "_steer_codec",
        "_status_codec",
        "_encoder_codec",
        "_status_check",
        "_encoder_check",
        "_timeout_ns",
    )

    def __init__(self, bus: can.BusABC, params: ActuatorDriverParams = ActuatorDriverParams()) -> None:
        self.bus = bus
        self.params = params
        self.feedback = ActuatorFeedback()
        self.bad_frames = 0
        self.nan_commands = 0
        self.tx_errors = 0
        self._pedal_codec = SecuredMessage("PEDAL_CMD")
        self._steer_codec = SecuredMessage("STEER_CMD")
        self._status_codec = SecuredMessage("ACTUATOR_STATUS")
        self._encoder_codec = SecuredMessage("ENCODER_FEEDBACK")
        self._status_check = CounterCheck()
        self._encoder_check = CounterCheck()
        self._timeout_ns = int(params.feedback_timeout_s * 1e9)

    def send(self, pedal_pos: float, steer_pos_rad: float, enable: bool = True, estop: bool = False) -> None:
        """Send one pedal and one steering command (pedal > 0 accelerator, < 0 brake, in [-1, 1])."""
        if not (math.isfinite(pedal_pos) and math.isfinite(steer_pos_rad)):
            self.nan_commands += 1
            enable = False
            pedal_pos = 0.0 if not math.isfinite(pedal_pos) else pedal_pos
            steer_pos_rad = self.feedback.steer_pos_rad if not math.isfinite(steer_pos_rad) else steer_pos_rad
        lim = self.params.steer_limit_rad
        frames = (
            self._pedal_codec.encode(
                {"PedalPosCmd": max(-1.0, min(1.0, pedal_pos)), "Enable": int(enable), "EstopRequest": int(estop)}
            ),
            self._steer_codec.encode({"SteerPosCmd": max(-lim, min(lim, steer_pos_rad))}),
        )
        for frame in frames:
            try:
                self.bus.send(frame)
            except can.CanError:
                self.tx_errors += 1

    def _accept(self, msg: can.Message, check: CounterCheck) -> bool:
        if (
            msg.is_extended_id
            or not checksum_ok(msg.arbitration_id, msg.data)
            or not check.accept(frame_counter(msg.data))
        ):
            self.bad_frames += 1
            return False
        return True

    def on_frame(self, msg: can.Message, now_ns: int) -> None:
        fb = self.feedback
        if msg.arbitration_id == ACTUATOR_STATUS_ID:
            if not self._accept(msg, self._status_check):
                return
            sig = self._status_codec.decode(msg.data)
            try:
                fb.state = MotorDriverState(int(sig["State"]))
            except ValueError:
                self.bad_frames += 1
                return
            fb.relay_closed = bool(sig["EstopRelayClosed"])
            fb.failsafe = bool(sig["FailsafeActive"])
            fb.rejected_by_driver = int(sig["RejectedFrames"])
            fb.timeouts_by_driver = int(sig["Timeouts"])
            fb.last_rx_ns = now_ns
        elif msg.arbitration_id == ENCODER_FEEDBACK_ID:
            if not self._accept(msg, self._encoder_check):
                return
            sig = self._encoder_codec.decode(msg.data)
            fb.pedal_pos = sig["PedalPos"]
            fb.steer_pos_rad = sig["SteerPos"]

    @staticmethod
    def receive_filters() -> list[dict]:
        """python-can receive filters for exactly the frames this driver reads: the motor
        driver's ``ACTUATOR_STATUS`` and ``ENCODER_FEEDBACK`` (11-bit). Its own bus node should
        take them (``bus.set_filters``; socketcan: kernel filters, ``vilrt_shm``: the node's
        acceptance filter), so OBD-II, EV-CAN and the rest of a vehicle bus cost the loop nothing."""
        return [{"can_id": ident, "can_mask": 0x7FF, "extended": False} for ident in (ACTUATOR_STATUS_ID, ENCODER_FEEDBACK_ID)]

    def poll(self, now_ns: int) -> ActuatorFeedback:
        """Consume queued feedback frames; returns the (in-place updated) feedback."""
        for msg in drain(self.bus):
            self.on_frame(msg, now_ns)
        fb = self.feedback
        fb.stale = fb.last_rx_ns is None or now_ns - fb.last_rx_ns > self._timeout_ns
        return fb
