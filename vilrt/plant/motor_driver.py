"""Simulated two-channel pedal/steering motor driver: the actuator-side safety of the paper's rig.

:class:`MotorDriverSafety` is the pure decision logic (frames in, motor set-points out);
:class:`SimulatedMotorDriver` wires it to a CAN bus and publishes ``ACTUATOR_STATUS`` and
``ENCODER_FEEDBACK`` like the real driver does.

Rules (chosen here; the paper only says the actuators have an emergency stop):
- A command frame is valid if its checksum is right and its counter continues the stream.
  A bad checksum or counter is counted (``rejected``), puts the driver in ``BAD_CHECKSUM`` /
  ``BAD_COUNTER`` and triggers the failsafe at once.
- If no valid pedal *or* steering command arrived for longer than ``command_timeout_s`` (default
  25 ms: 2.5 periods of the 100 Hz low level, so one late frame is tolerated and the third tick
  without a command brakes -- a dead low level is braked for within ~3 of its cycles) the driver
  enters ``TIMEOUT`` (counted in ``timeouts``) and triggers the failsafe.
- Failsafe = release the accelerator and press the brake to ``failsafe_brake`` (the single pedal
  motor cannot do one without the other); steering holds its last valid position.
- Leaving a fault needs ``recover_frames`` consecutive valid pedal commands (also at start-up,
  state ``NO_COMMAND``). ``Enable = 0`` keeps the failsafe brake while the link is healthy.
- ``EstopRequest = 1`` latches ``ESTOP`` (relay reported open, failsafe brake) until a valid frame
  with ``Enable = 0`` and ``EstopRequest = 0`` releases it; then the normal recovery applies.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import can

from vilrt.config import between, check_ranges
from vilrt.drivers.actuator_protocol import (
    PEDAL_CMD_ID,
    STEER_CMD_ID,
    CounterCheck,
    MotorDriverState,
    SecuredMessage,
    checksum_ok,
    frame_counter,
)
from vilrt.drivers.canbus import drain


@dataclass(frozen=True, slots=True)
class MotorDriverParams:
    """Actuator-side safety settings."""

    # the failsafe brakes after this much command silence: at most 0.5 s (11 m at 22 m/s), so a
    # long one cannot switch it off; at least 5 ms (half a 100 Hz low-level period)
    command_timeout_s: float = between(0.005, 0.5, 0.025)
    failsafe_brake: float = between(0.05, 1.0, 0.35)  # brake pedal fraction pressed by the failsafe (it must brake)
    recover_frames: int = between(1, 1000, 3)


class MotorDriverSafety:
    """Validates command frames and decides the pedal/steering motor set-points."""

    __slots__ = (
        "params",
        "state",
        "rejected",
        "timeouts",
        "_timeout_ns",
        "_pedal_check",
        "_steer_check",
        "_pedal_codec",
        "_steer_codec",
        "_last_pedal_ns",
        "_last_steer_ns",
        "_valid_run",
        "_pedal_cmd",
        "_steer_cmd",
        "_enabled",
    )

    def __init__(self, params: MotorDriverParams = MotorDriverParams()) -> None:
        check_ranges(params)  # params built in code, not read by vilrt.config
        self.params = params
        self.state = MotorDriverState.NO_COMMAND
        self.rejected = 0
        self.timeouts = 0
        self._timeout_ns = int(params.command_timeout_s * 1e9)
        self._pedal_check = CounterCheck()
        self._steer_check = CounterCheck()
        self._pedal_codec = SecuredMessage("PEDAL_CMD")
        self._steer_codec = SecuredMessage("STEER_CMD")
        self._last_pedal_ns: int | None = None
        self._last_steer_ns: int | None = None
        self._valid_run = 0
        self._pedal_cmd = 0.0
        self._steer_cmd = 0.0
        self._enabled = False

    @property
    def failsafe(self) -> bool:
        """True while the driver ignores the pedal command and brakes on its own."""
        return self.state != MotorDriverState.ACTIVE or not self._enabled

    @property
    def relay_closed(self) -> bool:
        return self.state != MotorDriverState.ESTOP

    def _reject(self, state: MotorDriverState) -> None:
        self.rejected += 1
        self._valid_run = 0
        if self.state not in (MotorDriverState.ESTOP, MotorDriverState.TIMEOUT):  # keep the first cause
            self.state = state

    def _frame_valid(self, frame_id: int, data: bytes | bytearray, check: CounterCheck) -> bool:
        if not checksum_ok(frame_id, data):
            self._reject(MotorDriverState.BAD_CHECKSUM)
            return False
        if not check.accept(frame_counter(data)):
            self._reject(MotorDriverState.BAD_COUNTER)
            return False
        return True

    def on_frame(self, msg: can.Message, now_ns: int) -> None:
        """Feed one received frame (others than the two command ids are ignored)."""
        if msg.is_extended_id:
            return
        if msg.arbitration_id == PEDAL_CMD_ID:
            self._on_pedal(msg.data, now_ns)
        elif msg.arbitration_id == STEER_CMD_ID:
            if self._frame_valid(STEER_CMD_ID, msg.data, self._steer_check):
                value = self._steer_codec.decode(msg.data)["SteerPosCmd"]
                self._steer_cmd = value
                self._last_steer_ns = now_ns

    def _on_pedal(self, data: bytes | bytearray, now_ns: int) -> None:
        if not self._frame_valid(PEDAL_CMD_ID, data, self._pedal_check):
            return
        sig = self._pedal_codec.decode(data)
        self._last_pedal_ns = now_ns
        estop = sig["EstopRequest"] >= 0.5
        enable = sig["Enable"] >= 0.5
        if estop:
            self.state = MotorDriverState.ESTOP
            self._valid_run = 0
            return
        if self.state == MotorDriverState.ESTOP:
            if enable:  # e-stop is released only by an explicit disabled, non-e-stop frame
                return
            self.state = MotorDriverState.NO_COMMAND
        self._pedal_cmd = max(-1.0, min(1.0, sig["PedalPosCmd"]))
        self._enabled = enable
        self._valid_run += 1
        if self.state != MotorDriverState.ACTIVE and self._valid_run >= self.params.recover_frames:
            self.state = MotorDriverState.ACTIVE

    def _stale(self, now_ns: int) -> bool:
        return (
            self._last_pedal_ns is None
            or self._last_steer_ns is None
            or now_ns - self._last_pedal_ns > self._timeout_ns
            or now_ns - self._last_steer_ns > self._timeout_ns
        )

    def update(self, now_ns: int) -> tuple[float, float]:
        """Check the command timeout and return ``(pedal_setpoint, steer_setpoint_rad)``."""
        watched = self.state in (MotorDriverState.ACTIVE, MotorDriverState.BAD_COUNTER, MotorDriverState.BAD_CHECKSUM)
        if watched and self._stale(now_ns):
            self.timeouts += 1
            self.state = MotorDriverState.TIMEOUT
            self._valid_run = 0
            self._pedal_check.reset()
            self._steer_check.reset()
        pedal = -self.params.failsafe_brake if self.failsafe else self._pedal_cmd
        return pedal, self._steer_cmd


class SimulatedMotorDriver:
    """CAN adapter of the simulated motor driver: reads commands, publishes status and encoders.

    Call :meth:`step` once per plant tick with the motors' encoder positions; it returns the
    motor set-points for the plant (``PlantCommand``). When one bus object is shared with other
    consumers, the owner drains it once and passes the frames to every consumer.
    """

    __slots__ = ("bus", "safety", "_status_codec", "_encoder_codec", "tx_errors")

    def __init__(self, bus: can.BusABC, params: MotorDriverParams = MotorDriverParams()) -> None:
        self.bus = bus
        self.safety = MotorDriverSafety(params)
        self._status_codec = SecuredMessage("ACTUATOR_STATUS")
        self._encoder_codec = SecuredMessage("ENCODER_FEEDBACK")
        self.tx_errors = 0

    def step(
        self, now_ns: int, pedal_encoder: float, steer_encoder_rad: float, frames: Iterable[can.Message] | None = None
    ) -> tuple[float, float]:
        """Consume command frames (``frames``, or everything queued on the own bus if None), apply the
        safety rules, publish status + encoders; returns ``(pedal_setpoint, steer_setpoint_rad)``."""
        for msg in drain(self.bus) if frames is None else frames:
            self.safety.on_frame(msg, now_ns)
        setpoints = self.safety.update(now_ns)
        s = self.safety
        status = self._status_codec.encode(
            {
                "State": int(s.state),
                "EstopRelayClosed": int(s.relay_closed),
                "FailsafeActive": int(s.failsafe),
                "RejectedFrames": s.rejected % 256,
                "Timeouts": s.timeouts % 256,
            }
        )
        pedal_encoder = pedal_encoder if math.isfinite(pedal_encoder) else 0.0
        steer_encoder_rad = steer_encoder_rad if math.isfinite(steer_encoder_rad) else 0.0
        encoders = self._encoder_codec.encode(
            {
                "PedalPos": max(-1.0, min(1.0, pedal_encoder)),
                "SteerPos": max(-12.0, min(12.0, steer_encoder_rad)),
            }
        )
        for frame in (status, encoders):
            try:
                self.bus.send(frame)
            except can.CanError:
                self.tx_errors += 1
        return setpoints
