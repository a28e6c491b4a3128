"""Nissan Leaf EV-CAN battery frames (``leaf_evcan.dbc``): 0x1DB (current, voltage, counter, CRC)
and 0x55B (SOC), encoded by the simulated plant and decoded by the OBD logger.

Layouts (REFERENCE.md; dalathegreat/leaf_can_bus_messages): current = signed 11 bits
``(d0<<3)|(d1>>5)`` x 0.5 A, voltage = 10 bits ``(d2<<2)|(d3>>6)`` x 0.5 V (0x3FF invalid), counter in
byte 6 (2 bits), CRC-8 poly 0x85 over bytes 0..6 in byte 7; SOC = ``(d0<<2)|(d1>>6)`` x 0.1 %.
Sign convention (sources disagree, so we define it): **positive current = discharge**, matching
paper eq. (ebattery) where positive energy leaves the battery.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import can

from vilrt.drivers.crc import crc8_leaf
from vilrt.drivers.dbc import load_dbc
from vilrt.drivers.frame_layout import FrameLayout

LEAF_BATTERY_ID = 0x1DB
LEAF_SOC_ID = 0x55B
VOLTAGE_INVALID_RAW = 0x3FF


class LeafBattery(NamedTuple):
    current_a: float  # positive = discharge
    voltage_v: float  # NaN when the BMS flags it invalid
    counter: int


class LeafCodec:
    """Encode/decode 0x1DB and 0x55B on their precompiled DBC layouts; CRC checked on decode."""

    __slots__ = ("_battery", "_soc")

    def __init__(self) -> None:
        db = load_dbc("leaf_evcan")
        self._battery = FrameLayout(db.get_message_by_frame_id(LEAF_BATTERY_ID))
        self._soc = FrameLayout(db.get_message_by_frame_id(LEAF_SOC_ID))

    @staticmethod
    def _seal(frame_id: int, buf: bytearray) -> can.Message:
        buf[7] = crc8_leaf(buf[:7])
        return can.Message(arbitration_id=frame_id, data=buf, is_extended_id=False)

    def encode_battery(self, current_a: float, voltage_v: float, counter: int) -> can.Message:
        """``voltage_v`` NaN -> the invalid marker 0x3FF. Values are clamped to the signal ranges."""
        current = max(-512.0, min(511.5, current_a if math.isfinite(current_a) else 0.0))
        raw_v = VOLTAGE_INVALID_RAW if not math.isfinite(voltage_v) else min(0x3FE, max(0, round(voltage_v / 0.5)))
        data = self._battery.encode({"LB_Current": current, "LB_Voltage": raw_v * 0.5, "LB_Counter": counter % 4, "LB_CRC": 0})
        return self._seal(LEAF_BATTERY_ID, data)

    def encode_soc(self, soc_pct: float, counter: int) -> can.Message:
        soc = max(0.0, min(100.0, soc_pct if math.isfinite(soc_pct) else 0.0))
        return self._seal(LEAF_SOC_ID, self._soc.encode({"LB_SOC": soc, "LB_Counter": counter % 4, "LB_CRC": 0}))

    @staticmethod
    def crc_ok(data: bytes | bytearray) -> bool:
        return len(data) == 8 and crc8_leaf(bytes(data[:7])) == data[7]

    def decode_battery(self, data: bytes | bytearray) -> LeafBattery | None:
        """None if the frame is malformed (length or CRC)."""
        if not self.crc_ok(data):
            return None
        sig = self._battery.decode(data)
        raw_v = (data[2] << 2) | (data[3] >> 6)
        voltage = math.nan if raw_v == VOLTAGE_INVALID_RAW else sig["LB_Voltage"]
        return LeafBattery(sig["LB_Current"], voltage, int(sig["LB_Counter"]))

    def decode_soc(self, data: bytes | bytearray) -> float | None:
        """SOC [%], None if malformed."""
        if not self.crc_ok(data):
            return None
        return self._soc.decode(data)["LB_SOC"]
