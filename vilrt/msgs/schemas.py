"""JSON Schemas and JSON encoding of topic records: the one source the recorder and the bridge share.

The MCAP recorder (`vilrt.analysis.recording`) and the live Foxglove bridge
(`vilrt.processes.foxglove_bridge`) both advertise `json_schema(spec)` and send
`RecordEncoder(spec.dtype).encode(records)`, so a message validates against the schema
advertised with it, live as recorded.

JSON has no NaN or infinity: a float that is not finite (a missing value: no estimate yet, no
preceding vehicle, an unused plan sample) is written as `null`, and the schema says so — every
float field, and every float item of an array, is `{"type": ["number", "null"]}`.
"""

from __future__ import annotations

import json
import math

import numpy as np

from vilrt.shm.namespace import TopicSpec

NULLABLE_NUMBER = {"type": ["number", "null"], "description": "null: missing (NaN or infinite)"}


def _json_type(dt: np.dtype) -> dict:
    base = dt.base
    if base.kind in "SU":
        item: dict = {"type": "string"}
    elif base.kind in "iu":
        item = {"type": "integer"}
    elif base.kind == "b":
        item = {"type": "boolean"}
    else:
        item = dict(NULLABLE_NUMBER)
    for dim in reversed(dt.shape):
        item = {"type": "array", "items": item, "minItems": dim, "maxItems": dim}
    return item


def json_schema(spec: TopicSpec) -> dict:
    """A JSON Schema for the records of `spec` (field names, types, array shapes, nullable floats)."""
    props = {name: _json_type(spec.dtype.fields[name][0]) for name in spec.dtype.names}
    return {"title": spec.name, "description": spec.doc, "type": "object", "properties": props,
            "required": list(spec.dtype.names)}


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _float_array(values: list) -> list:
    """Nested lists of floats with every non-finite value replaced by None."""
    return [_float_array(v) if isinstance(v, list) else _finite_or_none(v) for v in values]


class RecordEncoder:
    """Turns records of one dtype into JSON bytes with per-field converters built once."""

    def __init__(self, dtype: np.dtype):
        self.names = dtype.names
        self._convert = []
        for name in self.names:
            field = dtype.fields[name][0]
            if field.shape:  # a sub-array comes out of tolist() as an ndarray
                self._convert.append((lambda v: _float_array(v.tolist())) if field.base.kind == "f"
                                     else (lambda v: v.tolist()))
            elif field.kind == "S":
                self._convert.append(lambda v: v.decode(errors="replace"))
            elif field.kind == "f":
                self._convert.append(_finite_or_none)
            else:
                self._convert.append(None)

    def encode(self, records: np.ndarray) -> list[bytes]:
        """One compact JSON object per record, valid against `json_schema` of the topic."""
        out = []
        dumps, names, convert = json.dumps, self.names, self._convert
        for values in records.tolist():
            out.append(dumps({n: (c(v) if c else v) for n, c, v in zip(names, convert, values)},
                             separators=(",", ":"), allow_nan=False).encode())
        return out
