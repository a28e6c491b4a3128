"""The recorder's ROS 1 encoding: mcap-ros1-support (genpy) decodes every topic from the written
definition to the record's values and re-serializes it to the same bytes, and vilrt's own decoder
gives what the JSON encoding gives."""

import io
import json
import math

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros1.decoder import DecoderFactory

from record_samples import json_oracle, random_records
from vilrt.config import load_runtime
from vilrt.core.stack import runtime_topics
from vilrt.msgs.ros1 import Ros1Decoder, Ros1Encoder, message_definition, schema_name
from vilrt.shm.namespace import TopicSpec, record_dtype

TABLE = runtime_topics(load_runtime(overrides=("process.foxglove.enabled=true",)))


def genpy_decoder(spec: TopicSpec, schema_id: int = 1):
    schema = Schema(id=schema_id, name=schema_name(spec), encoding="ros1msg", data=message_definition(spec).encode())
    return DecoderFactory().decoder_for("ros1", schema)


def same(a, b) -> bool:
    """Equal, NaN equal to NaN, element by element for sequences."""
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def expected_value(value):
    """What a ROS 1 reader sees of a record field: text as str, arrays as tuples."""
    if isinstance(value, bytes):
        return value.decode(errors="replace")
    if isinstance(value, np.ndarray):
        return tuple(value.tolist())
    return value


@pytest.mark.parametrize("name", sorted(TABLE))
def test_an_independent_ros1_reader_decodes_every_field_of_every_topic(name):
    spec = TABLE[name]
    recs = random_records(spec.dtype, 60, np.random.default_rng(len(name)))
    decode = genpy_decoder(spec)
    for rec, data in zip(recs.tolist(), Ros1Encoder(spec.dtype).encode(recs)):
        msg = decode(data)
        for field, value in zip(spec.dtype.names, rec):
            assert same(expected_value(value), getattr(msg, field)), (name, field)
        texts = [v for v in rec if isinstance(v, bytes)]
        if all(t.decode(errors="replace").encode() == t for t in texts):  # genpy re-encodes text as UTF-8
            out = io.BytesIO()
            msg.serialize(out)
            assert out.getvalue() == data, name


def test_vilrt_decoder_gives_what_the_json_encoding_gives_for_every_topic():
    rng = np.random.default_rng(5)
    for spec in TABLE.values():
        recs = random_records(spec.dtype, 100, rng)
        decoder = Ros1Decoder(message_definition(spec))
        decoded = [decoder.decode(data) for data in Ros1Encoder(spec.dtype).encode(recs)]
        assert decoded == [json.loads(text) for text in json_oracle(recs)], spec.name


def test_a_record_without_text_is_its_own_bytes_and_text_is_length_prefixed():
    spec = TABLE["ego.state"]
    recs = random_records(spec.dtype, 3, np.random.default_rng(0))
    assert Ros1Encoder(spec.dtype).encode(recs) == [r.tobytes() for r in recs]
    obd = TABLE["obd.samples"]
    rec = np.zeros(1, obd.dtype)
    rec["pid"], rec["name"], rec["value"] = 12, b"rpm", 800.0
    [data] = Ros1Encoder(obd.dtype).encode(rec)
    assert data == (rec["t_ns"].tobytes() + rec["pid"].tobytes() + (3).to_bytes(4, "little") + b"rpm"
                    + rec["value"].tobytes())


def test_a_message_that_does_not_fit_its_definition_is_a_clear_error():
    spec = TABLE["obd.samples"]
    decoder = Ros1Decoder(message_definition(spec))
    [data] = Ros1Encoder(spec.dtype).encode(np.zeros(1, spec.dtype))
    assert decoder.decode(data)["name"] == ""
    for bad in (data[:-1], data + b"\0", data[:10], data[:12] + (1000).to_bytes(4, "little") + data[16:]):
        with pytest.raises(ValueError, match="does not fit its definition"):
            decoder.decode(bad)


@pytest.mark.parametrize("definition", ["Header header", "float64[] x", "string[2] names", "float128 x",
                                        "time stamp", "uint8 1bad"])
def test_a_definition_vilrt_does_not_write_is_refused(definition):
    with pytest.raises(ValueError, match="not a field vilrt writes"):
        Ros1Decoder("int64 t_ns\n" + definition)


@pytest.mark.parametrize("field, why", [
    (("grid", "<f8", (2, 3)), "one dimension"),
    (("big", ">f8"), "no ROS 1 type"),
    (("names", "S8", (2,)), "array of text"),
    (("c", "<c16"), "no ROS 1 type"),
])
def test_a_record_dtype_without_a_ros1_layout_is_refused(field, why):
    with pytest.raises(ValueError, match=why):
        message_definition(TopicSpec("bad.topic", record_dtype(field), 8, "", 0.0))


def test_a_padded_record_dtype_is_refused():
    padded = np.dtype([("t_ns", "<i8"), ("flag", "u1"), ("x", "<f8")], align=True)
    with pytest.raises(ValueError, match="not packed"):
        message_definition(TopicSpec("bad.topic", padded, 8, "", 0.0))
    with pytest.raises(ValueError, match="not packed"):
        Ros1Encoder(padded)
