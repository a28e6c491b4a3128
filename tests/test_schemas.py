"""The shared record schemas: a missing value (NaN, infinity) is JSON null, and the schema says so."""

import math

import jsonschema
import numpy as np

from foxglove_client import strict_json
from record_samples import json_oracle, random_records
from vilrt.config import load_runtime
from vilrt.core.stack import runtime_topics
from vilrt.msgs.schemas import RecordEncoder, json_schema
from vilrt.msgs.topics import EGO, PLAN


def _missing(spec) -> np.ndarray:
    """One record of `spec` with every float (scalar or array item) a missing value."""
    rec = np.zeros(1, dtype=spec.dtype)
    for i, name in enumerate(spec.dtype.names):
        if spec.dtype.fields[name][0].base.kind == "f":
            rec[name] = (np.nan, np.inf, -np.inf)[i % 3]
    return rec


def test_every_topic_accepts_a_record_of_missing_values_as_null():
    table = runtime_topics(load_runtime(overrides=("process.foxglove.enabled=true",)))
    for spec in table.values():
        [data] = RecordEncoder(spec.dtype).encode(_missing(spec))
        msg = strict_json(data)  # no NaN / Infinity tokens: a browser parses it
        jsonschema.Draft202012Validator(json_schema(spec)).validate(msg)
        floats = [n for n in spec.dtype.names if spec.dtype.fields[n][0].base.kind == "f"]
        for name in floats:
            assert msg[name] is None or set(np.ravel(msg[name]).tolist()) == {None}, (spec.name, name)


def test_plan_arrays_keep_finite_samples_and_null_the_missing_ones():
    spec = PLAN
    rec = np.zeros(1, dtype=spec.dtype)
    rec["plan_v_mps"][0, :3] = (1.5, math.nan, 2.5)
    rec["solve_us"] = 42.0
    msg = strict_json(RecordEncoder(spec.dtype).encode(rec)[0])
    assert msg["plan_v_mps"][:3] == [1.5, None, 2.5] and msg["solve_us"] == 42.0


def test_schema_still_rejects_what_is_not_a_number():
    spec = EGO
    msg = strict_json(RecordEncoder(spec.dtype).encode(np.zeros(1, dtype=spec.dtype))[0])
    validator = jsonschema.Draft202012Validator(json_schema(spec))
    validator.validate(msg)
    assert not validator.is_valid(msg | {"v_mps": "fast"})
    assert not validator.is_valid(msg | {"valid": None})  # integers are never missing


def test_encoder_output_is_byte_identical_to_json_dumps_of_every_topic():
    rng = np.random.default_rng(13)
    table = runtime_topics(load_runtime(overrides=("process.foxglove.enabled=true",)))
    for spec in table.values():
        recs = random_records(spec.dtype, 200, rng)
        assert RecordEncoder(spec.dtype).encode(recs) == json_oracle(recs), spec.name
