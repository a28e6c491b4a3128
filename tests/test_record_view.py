"""The attribute view of a ring record (`vilrt.shm.record_view`): the same bytes as numpy's record."""

import math

import numpy as np
import pytest

from vilrt.msgs.enums import LowLevelMode
from vilrt.msgs.topics import HEALTH_DTYPE, LOWLEVEL_STATUS, PLAN, SUPERVISION_DTYPE, TOPICS
from vilrt.shm.record_view import numeric_fields, record_view

DTYPES = {**{spec.name: spec.dtype for spec in TOPICS}, "health.*": HEALTH_DTYPE, "sup.*": SUPERVISION_DTYPE}


def _random_value(rng, ft: np.dtype):
    if ft.kind == "f":
        return float(rng.normal() * 1e3)
    if ft.kind == "b":
        return bool(rng.integers(2))
    info = np.iinfo(ft)
    return int(rng.integers(info.min, info.max, endpoint=True, dtype=np.int64 if ft.kind == "i" else np.uint64))


@pytest.mark.parametrize("topic", list(DTYPES))
def test_every_numeric_field_set_through_the_view_is_numpys_value_and_no_other_byte_changes(topic):
    dt = DTYPES[topic]
    rng = np.random.default_rng(len(topic))
    buffer = np.frombuffer(rng.bytes(dt.itemsize), dtype=dt).copy()  # random bytes everywhere
    before = buffer.tobytes()
    view, record = record_view(buffer), buffer[0]
    names = numeric_fields(dt)
    assert names, "every topic has numeric fields"
    values = {name: _random_value(rng, dt.fields[name][0]) for name in names}
    for name, value in values.items():
        setattr(view, name, value)
    expected = np.frombuffer(before, dtype=dt).copy()
    for name, value in values.items():
        expected[0][name] = value
    assert buffer.tobytes() == expected.tobytes()  # strings, sub-arrays and padding untouched
    for name in names:  # and what numpy writes, the view reads, as Python numbers
        record[name] = values[name]
        got = getattr(view, name)
        assert type(got) in (int, float, bool) and got == record[name].item()


def test_strings_and_sub_arrays_are_not_attributes_and_a_misspelt_name_is_an_error():
    plan = np.zeros(1, PLAN.dtype)
    view = record_view(plan)
    array_fields = [n for n in PLAN.dtype.names if PLAN.dtype.fields[n][0].shape != ()]
    assert array_fields and not set(array_fields) & set(numeric_fields(PLAN.dtype))
    with pytest.raises(AttributeError):
        getattr(view, array_fields[0])
    with pytest.raises(AttributeError):
        view.a_d_mpss = 1.0  # never a new attribute
    assert plan.tobytes() == bytes(PLAN.dtype.itemsize)


def test_an_integer_field_refuses_a_float_and_takes_an_int_enum():
    status = np.zeros(1, LOWLEVEL_STATUS.dtype)
    view = record_view(status)
    view.mode = LowLevelMode.ESTOP_STOP
    assert status[0]["mode"] == LowLevelMode.ESTOP_STOP
    with pytest.raises(TypeError):
        view.t_ns = 1.5e9
    view.a_d_mps2 = math.nan
    assert math.isnan(status[0]["a_d_mps2"])


def test_a_record_published_through_the_writers_fields_is_what_the_readers_fields_read(ns):
    ns.create(LOWLEVEL_STATUS)
    writer, reader = ns.writer(LOWLEVEL_STATUS), ns.reader(LOWLEVEL_STATUS)
    for k in range(3):
        writer.fields.t_ns, writer.fields.pedal = 100 + k, 0.25 * k
        writer.publish()
    latest = reader.latest()
    assert (latest["t_ns"], latest["pedal"]) == (102, 0.5)
    assert (reader.fields.t_ns, reader.fields.pedal) == (102, 0.5)
    first = reader.next()
    assert reader.fields.t_ns == first["t_ns"] == 100


def test_a_read_only_or_unstructured_buffer_is_refused():
    with pytest.raises(ValueError):
        record_view(np.zeros(3))
    frozen = np.zeros(1, LOWLEVEL_STATUS.dtype)
    frozen.flags.writeable = False
    with pytest.raises(ValueError):
        record_view(frozen)
