"""ROS 1 serialization of topic records: the recorder's binary MCAP encoding.

A topic record is a packed little-endian numpy struct (`vilrt.shm.namespace.record_dtype`), and
ROS 1 serialization is the fields in order, packed and little-endian, a fixed-size array without
a length prefix and a string as a uint32 length and its bytes. So a record without text fields
*is* its ROS 1 message (`tobytes()`), and a record with text fields (`S<n>`) differs only there:
each is a `string` of the bytes numpy reads from the field (trailing NULs dropped). A float that
is not finite stays what it is (NaN: a missing value).

`message_definition(spec)` is the channel's schema (`ros1msg`; Foxglove, the `mcap` CLI and
mcap-ros1-support decode the messages from it, `tests/test_ros1.py` keeps the last as the
oracle). `Ros1Decoder` reads the messages back from that definition alone, so a recording
decodes without the topic table that wrote it, into the values the JSON encoding
(`vilrt.msgs.schemas`) gives: lists for arrays, `None` for a non-finite float, `str` for text.
"""

from __future__ import annotations

import re
import struct

import numpy as np

from vilrt.msgs.schemas import finite_or_none, floats_or_none
from vilrt.shm.namespace import TopicSpec

SCHEMA_ENCODING = "ros1msg"
MESSAGE_ENCODING = "ros1"

_PRIMITIVES = {"b1": "bool", "i1": "int8", "u1": "uint8", "i2": "int16", "u2": "uint16", "i4": "int32",
               "u4": "uint32", "i8": "int64", "u8": "uint64", "f4": "float32", "f8": "float64"}
_NUMPY = {ros: "<" + code.replace("b1", "?") for code, ros in _PRIMITIVES.items()}
_LENGTH = struct.Struct("<I")
_FIELD = re.compile(r"^([a-z0-9]+)(?:\[(\d+)\])?\s+([A-Za-z][A-Za-z0-9_]*)$")


def schema_name(spec: TopicSpec) -> str:
    """The ROS 1 type name of a topic's records (`vilrt/<topic>`, dots as underscores)."""
    return "vilrt/" + re.sub(r"[^A-Za-z0-9_]", "_", spec.name)


def _field_type(name: str, field: np.dtype) -> str:
    base = field.base
    if len(field.shape) > 1:
        raise ValueError(f"field {name!r}: ROS 1 arrays have one dimension, not {field.shape}")
    if base.kind == "S":
        if field.shape:
            raise ValueError(f"field {name!r}: an array of text has no fixed-size ROS 1 layout")
        return "string"
    if base.byteorder == ">" or f"{base.kind}{base.itemsize}" not in _PRIMITIVES:
        raise ValueError(f"field {name!r}: {base.str} has no ROS 1 type")
    return _PRIMITIVES[f"{base.kind}{base.itemsize}"] + (f"[{field.shape[0]}]" if field.shape else "")


def _check_packed(dtype: np.dtype) -> None:
    """ROS 1's layout is numpy's only for fields packed in order (no padding, no overlap)."""
    offset = 0
    for name in dtype.names:
        field, at = dtype.fields[name][:2]
        if at != offset:
            raise ValueError(f"field {name!r} at byte {at}, not {offset}: the record dtype is not packed in order")
        offset += field.itemsize
    if offset != dtype.itemsize:
        raise ValueError(f"record dtype of {dtype.itemsize} bytes has {dtype.itemsize - offset} bytes of padding")


def message_definition(spec: TopicSpec) -> str:
    """The ROS 1 message definition (`.msg` text) of a topic's records; the doc as a comment."""
    dtype = spec.dtype
    try:
        _check_packed(dtype)
        fields = [f"{_field_type(name, dtype.fields[name][0])} {name}" for name in dtype.names]
    except ValueError as exc:
        raise ValueError(f"topic {spec.name!r}: {exc}") from None
    lines = [f"# {line}" for line in spec.doc.splitlines()] + fields
    return "\n".join(lines) + "\n"


class Ros1Encoder:
    """Records of one dtype -> ROS 1 messages (bytes), one `tobytes()` and a slice per record;
    a text field is cut out of the slice and written as a length and its bytes."""

    def __init__(self, dtype: np.dtype):
        _check_packed(dtype)
        self.itemsize = dtype.itemsize
        texts = sorted((offset, field.itemsize) for field, offset in (dtype.fields[n][:2] for n in dtype.names)
                       if field.kind == "S")
        self._texts = tuple(texts)
        edges = [0, *(e for offset, size in texts for e in (offset, offset + size)), self.itemsize]
        self._fixed = tuple(zip(edges[::2], edges[1::2]))  # the byte ranges around the text fields

    def encode(self, records: np.ndarray) -> list[bytes]:
        raw, size = records.tobytes(), self.itemsize
        if not self._texts:
            return [raw[i:i + size] for i in range(0, len(raw), size)]
        out = []
        fixed, texts, length = self._fixed, self._texts, _LENGTH.pack
        for start in range(0, len(raw), size):
            parts = [raw[start + fixed[0][0]:start + fixed[0][1]]]
            for (offset, width), (a, b) in zip(texts, fixed[1:]):
                text = raw[start + offset:start + offset + width].rstrip(b"\0")
                parts += (length(len(text)), text, raw[start + a:start + b])
            out.append(b"".join(parts))
        return out


class Ros1Decoder:
    """ROS 1 messages of a definition written by `message_definition` -> dicts of plain values
    (the JSON encoding's: arrays as lists, a non-finite float as None, text as str).

    The definition is split into runs of fixed-size fields, each read by one numpy dtype, and the
    strings between them. A message that does not fit its definition raises ValueError.
    """

    def __init__(self, definition: str):
        self.names: list[str] = []
        self._runs: list[np.dtype | None] = []  # None: a string
        fixed: list[tuple] = []
        self._convert: list[tuple[int, object]] = []
        for line in definition.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            match = _FIELD.match(line)
            if match is None or (match[1] != "string" and match[1] not in _NUMPY) or (match[1] == "string" and match[2]):
                raise ValueError(f"ROS 1 definition: {line!r} is not a field vilrt writes")
            ros_type, count, name = match[1], match[2], match[3]
            index = len(self.names)
            self.names.append(name)
            if ros_type == "string":
                if fixed:
                    self._runs.append(np.dtype(fixed))
                    fixed = []
                self._runs.append(None)
                continue
            fixed.append((name, _NUMPY[ros_type], (int(count),)) if count else (name, _NUMPY[ros_type]))
            if count:
                self._convert.append((index, _float_list if ros_type.startswith("float") else np.ndarray.tolist))
            elif ros_type.startswith("float"):
                self._convert.append((index, finite_or_none))
        if fixed:
            self._runs.append(np.dtype(fixed))

    def decode(self, data: bytes) -> dict:
        values: list = []
        offset = 0
        try:
            for run in self._runs:
                if run is None:
                    (n,) = _LENGTH.unpack_from(data, offset)
                    if offset + 4 + n > len(data):
                        raise ValueError("a string runs past the end")
                    values.append(data[offset + 4:offset + 4 + n].decode(errors="replace"))
                    offset += 4 + n
                else:
                    values.extend(np.frombuffer(data, run, 1, offset)[0].tolist())
                    offset += run.itemsize
        except (struct.error, ValueError) as exc:
            raise ValueError(f"ROS 1 message of {len(data)} bytes does not fit its definition: {exc}") from None
        if offset != len(data):
            raise ValueError(f"ROS 1 message of {len(data)} bytes does not fit its definition ({offset} read)")
        for index, convert in self._convert:
            values[index] = convert(values[index])
        return dict(zip(self.names, values))


def _float_list(values: np.ndarray) -> list:
    return floats_or_none(values.tolist())
