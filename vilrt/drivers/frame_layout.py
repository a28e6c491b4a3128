"""Precompiled bit layouts of DBC messages: the per-cycle encode / decode of the CAN loops.

cantools is general (multiplexing, choices, range checks, bitstruct formats, a dict of raw values
per call); the loops send and receive the same few fixed-layout frames every cycle.
`FrameLayout` is built once at start-up from a cantools message of the DBC (the DBC stays the
single source of the layout: start bit, length, byte order, sign, scale, offset) and packs each
signal with one shift and mask into the frame read as one integer — a little-endian integer for
Intel signals, a big-endian one for Motorola signals, both for a frame that mixes them.

Semantics are those of cantools `encode(..., scaling=True, strict=False)` and
`decode(..., decode_choices=False, scaling=True)`, to the byte (tests/test_frame_layout.py keeps
cantools as the oracle): physical -> raw with the signal's own cantools conversion (same
rounding), raw -> physical as `raw * scale + offset`. A raw value wider than its signal is cut to
the signal's bits (two's complement for signed ones); callers clamp to the signal range first.
Multiplexed messages and float signals are refused at start-up.
"""

from __future__ import annotations

from collections.abc import Mapping

import cantools


class _Signal:
    """One signal's place in the frame integer and its conversion."""

    __slots__ = ("name", "big_endian", "shift", "mask", "sign_bit", "scale", "offset", "to_raw")

    def __init__(self, sig: cantools.database.can.Signal, n_bytes: int) -> None:
        if sig.is_float or sig.is_multiplexer or sig.multiplexer_ids:
            raise ValueError(f"signal {sig.name}: float and multiplexed signals have no precompiled layout")
        self.name = sig.name
        self.big_endian = sig.byte_order == "big_endian"
        if self.big_endian:  # DBC start bit = MSB, counted in the sawtooth numbering
            msb_from_top = 8 * (sig.start // 8) + 7 - sig.start % 8
            self.shift = 8 * n_bytes - msb_from_top - sig.length
        else:  # DBC start bit = LSB of the little-endian frame integer
            self.shift = sig.start
        self.mask = (1 << sig.length) - 1
        self.sign_bit = 1 << (sig.length - 1) if sig.is_signed else 0
        self.scale, self.offset = sig.scale, sig.offset
        self.to_raw = sig.conversion.numeric_scaled_to_raw


class FrameLayout:
    """Encoder / decoder of one DBC message; `encode` and `decode` allocate only their result."""

    __slots__ = ("name", "frame_id", "length", "names", "_signals", "_has_big", "_has_little")

    def __init__(self, message: cantools.database.can.Message) -> None:
        if message.is_multiplexed():
            raise ValueError(f"message {message.name}: multiplexed messages have no precompiled layout")
        self.name, self.frame_id, self.length = message.name, message.frame_id, message.length
        self._signals = tuple(_Signal(s, message.length) for s in message.signals)
        self.names = tuple(s.name for s in self._signals)
        self._has_big = any(s.big_endian for s in self._signals)
        self._has_little = any(not s.big_endian for s in self._signals)

    def encode(self, values: Mapping[str, float]) -> bytearray:
        """The frame's data bytes for physical `values` (every signal of the message)."""
        little = big = 0
        for s in self._signals:
            raw = (s.to_raw(values[s.name]) & s.mask) << s.shift
            if s.big_endian:
                big |= raw
            else:
                little |= raw
        data = bytearray(little.to_bytes(self.length, "little"))
        if big:
            for i, b in enumerate(big.to_bytes(self.length, "big")):
                data[i] |= b
        return data

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        """Physical values of every signal (`data` must have the message's length: check first)."""
        if len(data) != self.length:
            raise ValueError(f"{self.name}: {len(data)} data bytes, the DBC says {self.length}")
        little = int.from_bytes(data, "little") if self._has_little else 0
        big = int.from_bytes(data, "big") if self._has_big else 0
        out = {}
        for s in self._signals:
            raw = ((big if s.big_endian else little) >> s.shift) & s.mask
            if raw & s.sign_bit:
                raw -= s.mask + 1
            out[s.name] = raw * s.scale + s.offset
        return out


def frame_layout(db: cantools.database.can.Database, name: str) -> FrameLayout:
    """The precompiled layout of message `name` of a loaded DBC."""
    return FrameLayout(db.get_message_by_name(name))
