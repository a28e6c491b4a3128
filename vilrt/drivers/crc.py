"""Table-driven CRC-8 (MSB first, no reflection) for CAN frame checksums.

Two instances are used on the vehicle buses:
- ``crc8_j1850``: SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF), our actuator-command checksum.
- ``crc8_leaf``: Nissan Leaf LBC (poly 0x85, init 0, no xor-out) over bytes 0..6 of 0x1DB / 0x55B
  (as in dalathegreat/Battery-Emulator ``calculate_CRC_Nissan``).
"""

from __future__ import annotations

from collections.abc import Callable


def make_crc8(poly: int, init: int = 0, xor_out: int = 0) -> Callable[[bytes | bytearray], int]:
    """Return ``crc(data) -> int`` for an 8-bit CRC with the given polynomial (table built once)."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    table_t = tuple(table)

    def crc8(data: bytes | bytearray) -> int:
        crc = init
        for b in data:
            crc = table_t[crc ^ b]
        return crc ^ xor_out

    return crc8


crc8_j1850 = make_crc8(0x1D, init=0xFF, xor_out=0xFF)
crc8_leaf = make_crc8(0x85)
