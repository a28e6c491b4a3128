"""The shm ring in one process: API behaviour, layout checks, and ring arithmetic properties."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vilrt.shm.namespace import Namespace, TopicSpec, record_dtype
from vilrt.shm.ring import HEADER_SIZE, LayoutError

DTYPE = record_dtype(("index", "<u8"), ("value", "<f8"), ("tag", "S5"))


def spec(depth=8, dtype=DTYPE, name="x"):
    return TopicSpec(name, dtype, depth, "writer", 100.0)


def test_latest_and_next_on_empty_ring(ns):
    ns.create(spec())
    reader = ns.reader(spec())
    assert reader.latest() is None and reader.next() is None and reader.lost == 0


def test_latest_returns_newest_and_next_returns_in_order(ns):
    s = spec()
    ns.create(s)
    writer, reader = ns.writer(s), ns.reader(s)
    for i in range(5):
        writer.record["index"] = i
        writer.record["t_ns"] = 1000 + i
        writer.publish()
    assert int(reader.latest()["index"]) == 4
    got = [int(r["index"]) for r in iter(reader.next, None)]
    assert got == [0, 1, 2, 3, 4]
    late = ns.reader(s)  # a reader starts at the write position it finds when it opens
    writer.record["index"] = 5
    writer.publish()
    assert [int(r["index"]) for r in iter(late.next, None)] == [5]
    assert int(late.latest()["t_ns"]) == 1004  # the timestamp travels with the record


def test_lapped_reader_counts_exactly_what_it_lost(ns):
    s = spec(depth=8)
    ns.create(s)
    writer = ns.writer(s)
    reader = ns.reader(s)
    for i in range(30):
        writer.record["index"] = i
        writer.publish()
    got = [int(r["index"]) for r in iter(reader.next, None)]
    assert got == list(range(23, 30))  # depth - 1 intact records survive a full lap
    assert reader.lost == 23
    assert writer.lost_by_readers == 23  # shared counter for `vilrt topics`


def test_restarted_writer_continues_the_sequence(ns):
    s = spec()
    ns.create(s)
    w1 = ns.writer(s)
    reader = ns.reader(s)
    for i in range(3):
        w1.record["index"] = i
        w1.publish()
    w1.close()
    w2 = ns.writer(s)
    w2.record["index"] = 3
    w2.publish()
    assert [int(r["index"]) for r in iter(reader.next, None)] == [0, 1, 2, 3]


def test_a_corrupt_slot_is_named_and_closed_ends_refuse_reads_and_writes(ns):
    s = spec(depth=8)
    ns.create(s)
    writer, reader = ns.writer(s), ns.reader(s)
    writer.publish()
    assert reader.last_index == -1 and reader.cursor == 0
    writer._buf[HEADER_SIZE:HEADER_SIZE + 8] = (0).to_bytes(8, "little")  # record 0's sequence word: older
    with pytest.raises(LayoutError, match="topic 'x': slot of record 0 holds an older sequence"):
        reader.next()
    assert reader.cursor == 0 and reader.lost == 0
    with pytest.raises(OverflowError):
        reader.cursor = -1
    reader.cursor = np.uint64(1)  # any integer type moves the cursor (the recorder's replay start)
    assert reader.next() is None and reader.backlog() == 0
    reader.close()
    with pytest.raises(ValueError, match="closed"):
        reader.next()
    with pytest.raises(ValueError, match="closed"):
        reader.latest()
    with pytest.raises(ValueError, match="does not fit"):
        writer.publish(bytes(writer.stride))  # a record longer than a slot is refused, nothing written
    assert writer.write_count == 1
    assert writer.publish(bytes(4)) == 1  # a shorter buffer is a record's first bytes (the CAN frames)
    writer.close()
    with pytest.raises(ValueError, match="closed"):
        writer.publish()


def test_dtype_mismatch_names_topic_and_both_layouts(ns):
    ns.create(spec())
    other = record_dtype(("index", "<u4"))
    with pytest.raises(LayoutError) as err:
        ns.reader(spec(dtype=other))
    message = str(err.value)
    assert "topic 'x'" in message and "('index', '<u8')" in message and "('index', '<u4')" in message


def test_depth_mismatch_and_missing_segment(ns):
    ns.create(spec(depth=8))
    with pytest.raises(LayoutError, match="depth 8"):
        ns.reader(spec(depth=16))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ns.reader(spec(name="absent"))


def test_not_a_ring_is_rejected(ns):
    import posix_ipc

    posix_ipc.SharedMemory(ns.segment("junk"), posix_ipc.O_CREX, size=4096).close_fd()
    with pytest.raises(LayoutError, match="bad magic"):
        ns.reader(spec(name="junk"))


def test_namespaces_are_isolated(ns):
    other = Namespace(ns.name + "-b")
    try:
        for n, value in ((ns, 1.0), (other, 2.0)):
            n.create(spec())
            w = n.writer(spec())
            w.record["value"] = value
            w.publish()
        assert float(ns.reader(spec()).latest()["value"]) == 1.0
        assert float(other.reader(spec()).latest()["value"]) == 2.0
    finally:
        other.remove_all()
    assert other.leftovers() == []


def test_topic_spec_requires_timestamp_first():
    with pytest.raises(ValueError, match="t_ns"):
        TopicSpec("bad", np.dtype([("x", "<f8")]), 4, "w", 1.0)


# --- ring arithmetic as a property -------------------------------------------------------------

_NS = Namespace("prop")


@settings(max_examples=60, deadline=None)
@given(depth=st.integers(2, 12), ops=st.lists(st.tuples(st.sampled_from(["write", "next", "batch", "latest"]), st.integers(1, 30)), max_size=25))
def test_every_index_is_returned_once_in_order_or_counted_lost(depth, ops):
    s = spec(depth=depth, name="p")
    _NS.create(s)
    try:
        writer, reader = _NS.writer(s), _NS.reader(s)
        written, returned = 0, []
        for op, k in ops:
            if op == "write":
                for _ in range(k):
                    writer.record["index"] = written
                    writer.publish()
                    written += 1
            elif op == "next":
                for _ in range(k):
                    rec = reader.next()
                    if rec is None:
                        break
                    returned.append(int(rec["index"]))
            elif op == "batch":
                returned += [int(i) for i in reader.next_batch(k)["index"]]
            else:
                rec = reader.latest()
                assert (rec is None) == (written == 0)
                if rec is not None:
                    assert int(rec["index"]) == written - 1
            # invariant after every operation
            assert returned == sorted(set(returned))
            assert len(returned) + reader.lost + reader.backlog() == written
        returned += [int(r["index"]) for r in iter(reader.next, None)]
        assert len(returned) + reader.lost == written
        assert len(set(range(written)) - set(returned)) == reader.lost
        if written:  # the newest record always survives
            assert returned and returned[-1] == written - 1
    finally:
        _NS.remove_all()
