"""JSON Schemas and JSON encoding of topic records: the one source the recorder and the bridge share.

The MCAP recorder (`vilrt.recording`) and the live Foxglove bridge
(`vilrt.processes.foxglove_bridge`) both advertise `json_schema(spec)` and send
`RecordEncoder(spec.dtype).encode(records)`, so a message validates against the schema
advertised with it, live as recorded.

JSON has no NaN or infinity: a float that is not finite (a missing value: no estimate yet, no
preceding vehicle, an unused plan sample) is written as `null`, and the schema says so — every
float field, and every float item of an array, is `{"type": ["number", "null"]}`.
"""

from __future__ import annotations

import json

import numpy as np

from vilrt.shm.topics import TopicSpec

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


def _floats(col: np.ndarray) -> list[str]:
    """JSON text of floats (the `float.__repr__` that `json` writes), `null` for a non-finite one."""
    text = list(map(float.__repr__, col.tolist()))
    for k in np.flatnonzero(~np.isfinite(col)).tolist():
        text[k] = "null"
    return text


def _scalar_text(kind: str):
    """Column -> JSON text of each value, for one scalar dtype kind."""
    if kind == "f":
        return _floats
    if kind == "b":
        return lambda col: ["true" if v else "false" for v in col.tolist()]
    if kind in "iu":
        return lambda col: list(map(str, col.tolist()))
    if kind == "S":
        return lambda col: [json.dumps(v.decode(errors="replace")) for v in col.tolist()]
    return lambda col: [json.dumps(v) for v in col.tolist()]


def _array_text(base_kind: str, shape: tuple[int, ...]):
    """Column of sub-arrays -> JSON text of each (nested lists, row-major), e.g. `[1.5,null,2.5]`."""
    item = _scalar_text(base_kind)

    def text(col: np.ndarray) -> list[str]:
        flat = item(col.reshape(-1))
        for dim in reversed(shape):  # group the innermost dimension first
            flat = ["[" + ",".join(flat[k:k + dim]) + "]" for k in range(0, len(flat), dim)]
        return flat
    return text


class RecordEncoder:
    """Turns records of one dtype into compact JSON bytes, a column at a time.

    Built once per dtype: a `%`-template of the object with the field names in place, and per
    field a converter from a column of the batch to the JSON text of its values (one `tolist()`
    per column, no dict per record). The output is byte for byte what
    `json.dumps(record, separators=(",", ":"), allow_nan=False)` gives for the record with every
    non-finite float replaced by None (tests/test_schemas.py keeps that as the oracle).
    """

    def __init__(self, dtype: np.dtype):
        self.names = dtype.names
        fields = [dtype.fields[name][0] for name in self.names]
        self._text = [_array_text(f.base.kind, f.shape) if f.shape else _scalar_text(f.kind) for f in fields]
        self._template = "{" + ",".join(json.dumps(n).replace("%", "%%") + ":%s" for n in self.names) + "}"

    def encode(self, records: np.ndarray) -> list[bytes]:
        """One compact JSON object per record, valid against `json_schema` of the topic."""
        template = self._template
        columns = [text(records[name]) for name, text in zip(self.names, self._text)]
        return [(template % row).encode() for row in zip(*columns)]
