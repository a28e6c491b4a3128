"""JSON Schemas and JSON encoding of topic records: what the live Foxglove bridge sends.

The bridge (`vilrt.processes.foxglove_bridge`) advertises `json_schema(spec)` and sends
`RecordEncoder(spec.dtype).encode(records)`, so a message validates against the schema advertised
with it. The recorder writes the same records as ROS 1 (`vilrt.msgs.ros1`), whose decoder gives
the values this encoding gives; recordings made before it hold this JSON.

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


def finite_or_none(value: float) -> float | None:
    """A float as JSON has it: None when it is not finite (a missing value)."""
    return value if math.isfinite(value) else None


def floats_or_none(values: list) -> list:
    """Nested lists of floats with every non-finite value replaced by None."""
    return [floats_or_none(v) if isinstance(v, list) else finite_or_none(v) for v in values]


def _text_converter(field: np.dtype):
    """value of `tolist()` -> its JSON text, for a field `%s` of the value would not render right
    (None for ints and floats: a float's `str` is the `repr` that `json` writes)."""
    if field.shape:  # a sub-array comes out of tolist() as an ndarray
        if field.base.kind == "f":
            return lambda v: json.dumps(floats_or_none(v.tolist()), separators=(",", ":"))
        return lambda v: json.dumps(v.tolist(), separators=(",", ":"))
    if field.kind == "S":
        return lambda v: json.dumps(v.decode(errors="replace"))
    if field.kind == "b":
        return lambda v: "true" if v else "false"
    if field.kind in "iuf":
        return None
    return json.dumps


class RecordEncoder:
    """Turns records of one dtype into compact JSON bytes with a template built once per dtype.

    The template is the JSON object with the field names in place and `%s` for each value; ints
    and finite floats go in as they are (`str(float)` is the shortest round-trip repr `json`
    writes), other fields through a converter, a non-finite float as `null` (one `sum` over the
    record's floats tells whether it has any). The output is byte for byte what
    `json.dumps(record, separators=(",", ":"), allow_nan=False)` gives for the record with every
    non-finite float replaced by None (tests/test_schemas.py keeps that as the oracle).
    """

    def __init__(self, dtype: np.dtype):
        self.names = dtype.names
        fields = [dtype.fields[name][0] for name in self.names]
        self._template = "{" + ",".join(json.dumps(n).replace("%", "%%") + ":%s" for n in self.names) + "}"
        self._floats = tuple(i for i, f in enumerate(fields) if f.kind == "f")
        self._convert = tuple((i, c) for i, f in enumerate(fields) if (c := _text_converter(f)) is not None)

    def _text_values(self, values: tuple) -> tuple:
        values = list(values)
        for i in self._floats:
            if not math.isfinite(values[i]):
                values[i] = "null"
        for i, convert in self._convert:
            values[i] = convert(values[i])
        return tuple(values)

    def encode(self, records: np.ndarray) -> list[bytes]:
        """One compact JSON object per record, valid against `json_schema` of the topic."""
        template, floats, isfinite = self._template, self._floats, math.isfinite
        out = []
        for values in records.tolist():
            if self._convert or not isfinite(sum([values[i] for i in floats])):  # inf + -inf: nan
                values = self._text_values(values)
            out.append((template % values).encode())
        return out
