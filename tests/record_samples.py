"""Topic records for the encoders' tests: random values in every field, and the JSON reference."""

import json
import math

import numpy as np


def json_oracle(records: np.ndarray) -> list[bytes]:
    """The reference encoding: json.dumps of each record as a dict, non-finite floats as None."""
    def clean(v):
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, list):
            return [clean(x) for x in v]
        if isinstance(v, bytes):
            return v.decode(errors="replace")
        return None if isinstance(v, float) and not math.isfinite(v) else v
    return [json.dumps({n: clean(v) for n, v in zip(records.dtype.names, rec)}, separators=(",", ":"),
                       allow_nan=False).encode() for rec in records.tolist()]


def random_records(dtype: np.dtype, n: int, rng: np.random.Generator) -> np.ndarray:
    """Random values in every field: floats of all magnitudes with NaN / infinities among them,
    full-range integers, booleans, byte strings with non-ASCII, quotes and invalid UTF-8."""
    recs = np.zeros(n, dtype=dtype)
    specials = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 1e16, 1e-7, 123456789.125])
    for name in dtype.names:
        field = dtype.fields[name][0]
        shape = (n, *field.shape)
        if field.base.kind == "f":
            v = rng.normal(size=shape) * 10.0 ** rng.integers(-8, 12, size=shape)
            pick = rng.random(size=shape) < 0.2
            v[pick] = rng.choice(specials, size=int(pick.sum()))
            recs[name] = v
        elif field.base.kind in "iu":
            info = np.iinfo(field.base)
            recs[name] = rng.integers(info.min, info.max, size=shape, dtype=field.base, endpoint=True)
        elif field.base.kind == "b":
            recs[name] = rng.random(size=shape) < 0.5
        elif field.base.kind == "S":
            pool = [b"", b"rtk", b'quote " and \\\\', "\u00e9t\u00e9".encode(), b"\xff\xfebad", b"x" * field.base.itemsize]
            recs[name] = [pool[k] for k in rng.integers(0, len(pool), size=n)]
    return recs
