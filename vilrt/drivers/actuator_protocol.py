"""Actuator CAN protocol (``actuators.dbc``): frames with a rolling counter and a checksum.

Every frame between the vehicle computer (VC) and the pedal/steering motor driver (MD) carries a
4-bit rolling counter in byte 6 (low nibble) and a CRC-8 SAE J1850 in byte 7 computed over the two
little-endian bytes of the arbitration id followed by data bytes 0..6 (so a frame copied onto the
wrong id fails its check). Both directions use the same :class:`SecuredMessage` codec.

Pedal convention (paper "Design of pedal and steering actuators", Fig. MechStruct): one motor turns
two levers in opposite directions, so one signed position describes the actuator: ``> 0`` presses the
accelerator, ``< 0`` the brake; the other pedal is released by construction (one pedal at a time).
"""

from __future__ import annotations

import enum

import can

from vilrt.drivers.crc import crc8_j1850
from vilrt.drivers.dbc import load_dbc
from vilrt.drivers.frame_layout import frame_layout

PEDAL_CMD_ID = 0x100
STEER_CMD_ID = 0x101
ACTUATOR_STATUS_ID = 0x110
ENCODER_FEEDBACK_ID = 0x111
COUNTER_MODULO = 16


class MotorDriverState(enum.IntEnum):
    """``ACTUATOR_STATUS.State``: why the motor driver is (not) following commands."""

    NO_COMMAND = 0  # since start-up (or an e-stop release) not enough valid commands yet
    ACTIVE = 1
    TIMEOUT = 2
    BAD_COUNTER = 3
    BAD_CHECKSUM = 4
    ESTOP = 5


def frame_checksum(frame_id: int, data: bytes | bytearray) -> int:
    """CRC-8 J1850 over id (2 bytes, little endian) + data[0:7]."""
    return crc8_j1850(bytes((frame_id & 0xFF, (frame_id >> 8) & 0xFF)) + bytes(data[:7]))


def checksum_ok(frame_id: int, data: bytes | bytearray) -> bool:
    """True if the frame is 8 bytes long and byte 7 matches :func:`frame_checksum`."""
    return len(data) == 8 and data[7] == frame_checksum(frame_id, data)


def frame_counter(data: bytes | bytearray) -> int:
    """The rolling counter (byte 6, low nibble)."""
    return data[6] & 0x0F


class SecuredMessage:
    """Encoder/decoder for one DBC message with a rolling counter and checksum.

    ``encode`` stamps the next counter value and the checksum; ``decode`` returns the physical
    signal values (checksum/counter are checked separately with :func:`checksum_ok` and
    :class:`CounterCheck`, so the receiver can count each failure kind). Both run on the
    message's precompiled layout (:mod:`vilrt.drivers.frame_layout`), built from the DBC once.
    """

    __slots__ = ("_layout", "frame_id", "_counter")

    def __init__(self, name: str, dbc: str = "actuators") -> None:
        self._layout = frame_layout(load_dbc(dbc), name)
        self.frame_id = self._layout.frame_id
        self._counter = 0

    def encode(self, signals: dict[str, float]) -> can.Message:
        """A ready-to-send frame; increments the rolling counter."""
        data = self._layout.encode({**signals, "Counter": self._counter, "Checksum": 0})
        data[7] = frame_checksum(self.frame_id, data)
        self._counter = (self._counter + 1) % COUNTER_MODULO
        return can.Message(arbitration_id=self.frame_id, data=data, is_extended_id=False)

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        """Physical values of all signals (raises on a wrong length: check first)."""
        return self._layout.decode(data)


class CounterCheck:
    """Rolling-counter continuity: each counter must be the previous one + 1 (mod 16).

    The first frame after :meth:`reset` is accepted with any counter. After a jump the check
    re-synchronises on the received value, so one lost frame costs one rejection, not all.
    """

    __slots__ = ("_last",)

    def __init__(self) -> None:
        self._last: int | None = None

    def reset(self) -> None:
        self._last = None

    def accept(self, counter: int) -> bool:
        ok = self._last is None or counter == (self._last + 1) % COUNTER_MODULO
        self._last = counter
        return ok
