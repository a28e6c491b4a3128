"""Attribute access to the numeric fields of a ring's one-record buffer, ~5x faster than numpy's.

A numpy structured scalar (`np.void`) looks the field name up and converts the value on every
`record["v_mps"] = v` or `record["v_mps"]` (0.4-1 us each). A ctypes structure laid over the same
bytes does it in 0.1-0.2 us: `view.v_mps = v`. The 100 Hz loops fill and read 20-30 fields per
cycle, so this is 10-20 us per cycle of each. Values read come back as Python `int` / `float`
(not numpy scalars, whose arithmetic is slower too).

Only fields of a number type are attributes (`NUMERIC`); strings and sub-arrays are left out
(their bytes are padding of the structure): use the numpy record for them. A name that is not a
numeric field raises AttributeError (the structure has no instance dict, so a misspelt name is
never a new attribute), and an integer field refuses a float (TypeError) where numpy would
truncate it. An integer out of the field's range wraps as in C (numpy would refuse it).
"""

from __future__ import annotations

import ctypes
import functools

import numpy as np

RecordView = ctypes.Structure  # the type `record_view` returns (a structure class per dtype)

NUMERIC = {  # numpy type (byte order aside) -> ctypes type of the same size and meaning
    "f8": ctypes.c_double, "f4": ctypes.c_float,
    "i8": ctypes.c_int64, "i4": ctypes.c_int32, "i2": ctypes.c_int16, "i1": ctypes.c_int8,
    "u8": ctypes.c_uint64, "u4": ctypes.c_uint32, "u2": ctypes.c_uint16, "u1": ctypes.c_uint8,
    "b1": ctypes.c_bool,
}


def numeric_fields(dtype: np.dtype) -> tuple[str, ...]:
    """The fields of `dtype` that a view has as attributes: scalars of a NUMERIC type, native order."""
    out = []
    for name in dtype.names:
        ft = dtype.fields[name][0]
        if ft.shape == () and ft.byteorder in "=<|" and ft.str[1:] in NUMERIC:
            out.append(name)
    return tuple(out)


@functools.cache
def _view_class(dtype: np.dtype) -> type[RecordView]:
    numeric = set(numeric_fields(dtype))
    fields, end = [], 0
    for name in sorted(dtype.names, key=lambda n: dtype.fields[n][1]):
        ft, offset = dtype.fields[name][:2]
        if name not in numeric:
            continue  # its bytes become padding
        if offset > end:
            fields.append((f"_pad_{end}", ctypes.c_uint8 * (offset - end)))
        fields.append((name, NUMERIC[ft.str[1:]]))
        end = offset + ft.itemsize
    if dtype.itemsize > end:
        fields.append((f"_pad_{end}", ctypes.c_uint8 * (dtype.itemsize - end)))
    return type("RecordView", (ctypes.Structure,), {"__slots__": (), "_pack_": 1, "_fields_": fields})


def record_view(buffer: np.ndarray) -> RecordView:
    """A view of the numeric fields of the first record of `buffer` (a writable structured array),
    sharing its bytes: what is set through one is seen through the other."""
    if buffer.dtype.names is None or not buffer.flags.writeable or not buffer.flags.c_contiguous:
        raise ValueError("record_view needs a writable, contiguous structured array")
    view = _view_class(buffer.dtype).from_buffer(buffer)
    assert ctypes.sizeof(view) == buffer.dtype.itemsize
    return view
