"""Precompiled payload layouts of flat UBX messages: the 100 Hz decode path of the INS driver.

`pyubx2.UBXReader.parse` interprets its payload definition attribute by attribute on every
frame. `UbxLayout` compiles the same definition (`pyubx2.ubxtypes_get.UBX_PAYLOADS_GET`, so
pyubx2 stays the single source of the layout) once at start-up into one `struct` format and a
message class whose attributes are pyubx2's names and values, each computed when read (a
handler reads a third of them): integers as integers, scaled attributes as
`round(raw * scale, SCALROUND)`, bits as integers (tests/test_ubx_layout.py keeps pyubx2 as the
oracle); `parse` only unpacks. Only flat definitions compile (no repeating groups, strings or
high-precision parts); the codec sends everything else, and every frame of the wrong length or
with a bad checksum, to pyubx2 as before.
"""

from __future__ import annotations

import itertools
import operator
import re
import struct

from pyubx2.ubxtypes_core import SCALROUND, UBX_MSGIDS
from pyubx2.ubxtypes_get import UBX_PAYLOADS_GET

_TYPE = re.compile(r"[A-Z]\d{3}")  # e.g. U004; not CH (a string) nor a repeating group's count name
_INT_FORMATS = {("U", 1): "B", ("U", 2): "H", ("U", 4): "I", ("U", 8): "Q",
                ("I", 1): "b", ("I", 2): "h", ("I", 4): "i", ("I", 8): "q", ("R", 4): "f", ("R", 8): "d"}


def fletcher(body: bytes | bytearray) -> tuple[int, int]:
    """(CK_A, CK_B), UBX's 8-bit Fletcher checksum of class, id, length and payload: CK_A the
    byte sum, CK_B the sum of the running CK_A, both mod 256 (u-blox interface description)."""
    return sum(body) & 0xFF, sum(itertools.accumulate(body)) & 0xFF


def fletcher_ok(frame: bytes | bytearray) -> bool:
    """The checksum of a whole frame (sync, body, CK_A, CK_B) matches its body."""
    return fletcher(frame[2:-2]) == (frame[-2], frame[-1])


def _scaled(item: int, scale: float) -> property:
    return property(lambda msg: round(msg[item] * scale, SCALROUND), doc=f"raw item {item} * {scale}")


def _bits(item: int, shift: int, mask: int) -> property:
    return property(lambda msg: (msg[item] >> shift) & mask, doc=f"bits {shift}.. of raw item {item}")


class UbxLayout:
    """One flat pyubx2 payload definition as a struct format plus a message class over its items."""

    __slots__ = ("identity", "msg_class", "msg_id", "length", "_struct", "_message")

    def __init__(self, identity: str) -> None:
        self.identity = identity
        self.msg_class, self.msg_id = next(k for k, v in UBX_MSGIDS.items() if v == identity)
        fmt = "<"
        attributes: dict[str, property] = {}  # pyubx2's attribute -> its value from the unpacked items
        for item, (name, spec) in enumerate(UBX_PAYLOADS_GET[identity].items()):
            kind, scale = (spec, 1) if isinstance(spec, str) else spec
            if not isinstance(kind, str) or not _TYPE.fullmatch(kind) or name.startswith("_HP"):
                raise ValueError(f"UBX {identity}: attribute {name} has no precompiled layout")
            size = int(kind[1:4])
            if kind[0] == "X" and isinstance(scale, dict):
                fmt += _INT_FORMATS["U", size]
                shift = 0
                for bit, bit_kind in scale.items():
                    width = int(bit_kind[1:4])
                    if not bit.startswith("reserved"):  # pyubx2 does not set reserved bits either
                        attributes[bit] = _bits(item, shift, (1 << width) - 1)
                    shift += width
            elif kind[0] == "X":
                fmt += f"{size}s"
                attributes[name] = property(operator.itemgetter(item))
            elif (code := _INT_FORMATS.get(("U" if kind[0] in "EL" else kind[0], size))) is not None:
                fmt += code  # E (enumeration) and L (logical) are unsigned integers too
                attributes[name] = property(operator.itemgetter(item)) if scale == 1 else _scaled(item, scale)
            else:
                raise ValueError(f"UBX {identity}: attribute {name} of type {kind} has no precompiled layout")
        if clash := set(attributes) & set(dir(tuple)):
            raise ValueError(f"UBX {identity}: attributes {sorted(clash)} would shadow the message's tuple methods")
        self._struct = struct.Struct(fmt)
        self.length = self._struct.size
        self._message = type(identity.replace("-", "_"), (tuple,), {
            "__slots__": (), "__doc__": f"UBX {identity}: the unpacked items, pyubx2's attributes over them",
            "identity": identity, "attributes": tuple(attributes), **attributes})

    def parse(self, payload: bytes | bytearray) -> tuple:
        """pyubx2's attributes (`attributes`: their names) of one payload of exactly `length` bytes."""
        return self._message(self._struct.unpack(payload))
