"""The channel directory of `vilrt_shm` (vilrt/drivers/can_channel.py) read lock-free while another
process rewrites live entries: a reader takes whole entries or nothing (the generation seqlock).

Found by the conformance suite's many-short-lived-nodes test (about one run in fifty under load): a
receiver read a node's entry while its sender closed it; the rewrite had zeroed the node number
for an instant, so the receiver opened the ring of that process's node 0 instead, delivered its
frame twice and lost the closing node's frame without counting it."""

import fcntl
import multiprocessing as mp
import os

from vilrt.drivers.can_channel import CLOSED, OPEN, ChannelDirectory, _closed
from vilrt.shm import _seqlock

REWRITES = 20_000


def rewriter(namespace: str, ready, result) -> None:
    """Register one node, then close it over and over (a new frame count each time), as a
    closing or reaping node rewrites a live entry."""
    from vilrt.shm.namespace import Namespace

    d = ChannelDirectory(Namespace(namespace), "c")
    entry, _, _ = d.register(node=7)
    ready.set()
    for frames in range(1, REWRITES + 1):
        fcntl.flock(d._fd, fcntl.LOCK_EX)
        try:
            d._write(_closed(entry, entry.open_ns + frames, frames))
        finally:
            fcntl.flock(d._fd, fcntl.LOCK_UN)
    result.put((entry.serial, entry.open_ns))


def test_a_reader_takes_whole_entries_while_another_process_rewrites_them(ns):
    ctx = mp.get_context("spawn")
    ready, result = ctx.Event(), ctx.Queue()
    d = ChannelDirectory(ns, "c")
    proc = ctx.Process(target=rewriter, args=(ns.name, ready, result))
    proc.start()
    try:
        assert ready.wait(30)
        seen = []
        while proc.is_alive() or not seen:
            snapshot = d.snapshot()
            if snapshot is None:
                continue
            seen += snapshot[1]
        serial, open_ns = result.get(timeout=30)
        proc.join(30)
    finally:
        if proc.is_alive():
            proc.kill()
    assert len(seen) > 100  # the reader read the entry many times during the rewrites
    torn = [e for e in seen if (e.serial, e.pid, e.node, e.open_ns) != (serial, proc.pid, 7, open_ns)
            or (e.state == CLOSED) != (e.frames > 0) or (e.frames and e.close_ns != open_ns + e.frames)]
    assert torn == [], f"{len(torn)} of {len(seen)} reads mixed two versions of the entry, e.g. {torn[:3]}"
    assert {e.state for e in seen} <= {OPEN, CLOSED}


def test_a_generation_left_odd_by_a_writer_that_died_mid_write_is_passed_over(ns):
    d = ChannelDirectory(ns, "c")
    d.register(node=0)
    generation = d.generation
    assert generation % 2 == 0 and d.snapshot() is not None
    _seqlock.store_u64(d._map, 16, generation + 1)  # a writer killed between its two generation stores
    assert d.snapshot() is None  # no reader takes a table that may be half written
    _, _, after = d.register(node=1)  # the next writer (under the lock) goes on
    assert after % 2 == 0 and after > generation + 1
    snapshot = d.snapshot()
    assert snapshot is not None and snapshot[0] == after
    assert [(e.node, e.pid) for e in snapshot[1]] == [(0, os.getpid()), (1, os.getpid())]
