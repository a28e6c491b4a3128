"""One writer and three readers in separate OS processes, at full speed, on real POSIX shm.

Every record a reader returns must be intact (its checksum matches) and in order, and the
records it did not return must be exactly the ones it reported lost. One reader starts only when
the writer is half-way (so it is lapped whatever the scheduling) and is slowed down after that;
one reads in batches (`next_batch`).
"""

import multiprocessing as mp
import time
import zlib

import numpy as np

from vilrt.shm.namespace import Namespace, TopicSpec, record_dtype

DTYPE = record_dtype(("index", "<u8"), ("payload", "u1", (64,)), ("checksum", "<u8"))
N_RECORDS = 60_000
DEPTH = 64
SPEC = TopicSpec("stress", DTYPE, DEPTH, "writer", 0.0)
_BASE = np.arange(64, dtype=np.uint64)


def _payload(i: int) -> np.ndarray:
    return ((_BASE * 2654435761 + i * 40503) % 251).astype(np.uint8)


def _checksum(payload: np.ndarray, i: int) -> int:
    return zlib.crc32(payload.tobytes()) ^ (i * 0x9E3779B97F4A7C15 & 0xFFFFFFFFFFFFFFFF)


def writer_main(namespace: str, start, half) -> None:
    writer = Namespace(namespace).writer(SPEC)
    start.wait()
    rec = writer.record
    for i in range(N_RECORDS):
        if i == N_RECORDS // 2:
            half.set()
        payload = _payload(i)
        rec["index"] = i
        rec["payload"] = payload
        rec["checksum"] = _checksum(payload, i)
        rec["t_ns"] = time.monotonic_ns()
        writer.publish()


def _records(reader, batch: bool):
    """Yield (record, lost before it) from next() or from next_batch()."""
    while True:
        lost_before = reader.lost
        if batch:
            recs = reader.next_batch(16)
            for k, rec in enumerate(recs):
                yield rec, lost_before if k == 0 else reader.lost
        else:
            rec = reader.next()
            if rec is not None:
                yield rec, lost_before


def reader_main(namespace: str, slow: bool, batch: bool, start, half, results) -> None:
    reader = Namespace(namespace).reader(SPEC)
    start.wait()
    if slow:
        half.wait()  # N_RECORDS / 2 written into DEPTH slots: this reader has been lapped
    expected, returned, torn, out_of_order, unexplained_gaps = 0, 0, 0, 0, 0
    for rec, lost_before in _records(reader, batch):
        i = int(rec["index"])
        if int(rec["checksum"]) != _checksum(rec["payload"], i) or not np.array_equal(rec["payload"], _payload(i)):
            torn += 1
        if i < expected:
            out_of_order += 1
        elif i - expected != reader.lost - lost_before:
            unexplained_gaps += 1  # skipped records must be exactly the ones counted lost
        expected = i + 1
        returned += 1
        if slow and returned % 200 == 0:
            time.sleep(0.002)
        if expected == N_RECORDS:
            break
    results.put(dict(slow=slow, returned=returned, lost=reader.lost, torn=torn,
                     out_of_order=out_of_order, unexplained_gaps=unexplained_gaps))


def test_one_writer_three_readers_intact_in_order_and_losses_exact(ns):
    ns.create(SPEC)
    ctx = mp.get_context("spawn")
    start, half, results = ctx.Barrier(4), ctx.Event(), ctx.Queue()
    modes = ((False, False), (False, True), (True, False))  # (slow, batch): plain, batched, lapped
    readers = [ctx.Process(target=reader_main, args=(ns.name, slow, batch, start, half, results)) for slow, batch in modes]
    writer = ctx.Process(target=writer_main, args=(ns.name, start, half))
    for p in readers + [writer]:
        p.start()
    outcomes = [results.get(timeout=120) for _ in readers]
    for p in readers + [writer]:
        p.join(timeout=30)
        assert p.exitcode == 0
    for o in outcomes:
        assert o["torn"] == 0, o
        assert o["out_of_order"] == 0, o
        assert o["unexplained_gaps"] == 0, o
        assert o["returned"] + o["lost"] == N_RECORDS, o
    slow = next(o for o in outcomes if o["slow"])
    assert slow["lost"] >= N_RECORDS // 2 - DEPTH  # lapped before its first read, whatever the scheduling
    total_lost = sum(o["lost"] for o in outcomes)
    assert ns.reader(SPEC).lost_by_readers == total_lost
