#!/usr/bin/env python3
"""Topic latency and throughput: vilrt shm ring vs multiprocessing.Queue, measured in one run.

Setup: one writer and three readers, each in its own OS process, ~100-byte records.
- throughput: the writer sends N records as fast as it can; each reader consumes what it can
  and only counts (a ring record is read in place, a Queue record is turned back into one from its
  bytes; no latency bookkeeping, which used to cost each reader more than the ring's next() itself);
  reported: records/s delivered per reader (and, for the ring, records lost to lapping);
- latency: the writer sends a record every 1 ms stamped with CLOCK_MONOTONIC; readers poll
  (ring; sched_yield() between empty polls) or block in get() (Queue) and record now - stamp.
Readers that lag are lapped on the ring (counted in `lost`); the Queue buffers without bound.
Then the cost of one ring call in one process: publish(), latest(), next() of a waiting record
and next() when caught up (p50 / p99 over batches of 1000 calls).

    .venv/bin/python tools/bench_topics.py [--records 200000] [--latency-samples 3000]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

import numpy as np

from vilrt.formatting import doc_summary
from vilrt.shm.namespace import Namespace, TopicSpec, record_dtype

DTYPE = record_dtype(("index", "<u8"), ("payload", "<f8", (11,)))  # 104 bytes
SPEC = TopicSpec("bench", DTYPE, 4096, "writer", 0.0)
READERS = 3
END = 2**63  # index of the end marker record


def ring_writer(ns, n, period_s, start):
    w = Namespace(ns).writer(SPEC)
    rec = w.record
    start.wait()
    for i in range(n):
        rec["index"] = i
        rec["t_ns"] = time.monotonic_ns()
        w.publish()
        if period_s:
            time.sleep(period_s)
    rec["index"] = END
    for _ in range(3):
        w.publish()


def ring_reader(ns, batch, timed, start, out):
    r = Namespace(ns).reader(SPEC)
    start.wait()
    latencies, got, t0 = [], 0, time.perf_counter()
    yield_cpu, now_ns, end = os.sched_yield, time.monotonic_ns, END
    if not timed and batch:  # throughput: the transport's own per-record cost, no latency bookkeeping
        while True:
            recs = r.next_batch(512)
            if not len(recs):
                yield_cpu()
                continue
            if recs[-1]["index"] == end:
                got += len(recs) - 1
                break
            got += len(recs)
    elif not timed:
        while True:
            rec = r.next()
            if rec is None:
                yield_cpu()
                continue
            if rec["index"] == end:
                break
            got += 1
    elif batch:
        while True:
            recs = r.next_batch(512)
            if not len(recs):
                yield_cpu()  # polling reader: give the CPU away while there is nothing new
                continue
            latencies.append(now_ns() - int(recs[-1]["t_ns"]))
            if recs[-1]["index"] == end:
                got += len(recs) - 1
                break
            got += len(recs)
    else:
        while True:
            rec = r.next()
            if rec is None:
                yield_cpu()
                continue
            latencies.append(now_ns() - rec["t_ns"])
            if rec["index"] == end:
                break
            got += 1
    out.put((got, r.lost, time.perf_counter() - t0, np.array(latencies[:-1], dtype=np.int64)))


def queue_writer(queues, n, period_s, start):
    rec = np.zeros(1, dtype=DTYPE)
    start.wait()
    for i in range(n):
        rec["index"] = i
        rec["t_ns"] = time.monotonic_ns()
        data = rec.tobytes()
        for q in queues:
            q.put(data)
        if period_s:
            time.sleep(period_s)
    for q in queues:
        q.put(None)


def queue_reader(q, timed, start, out):
    start.wait()
    latencies, got, t0 = [], 0, time.perf_counter()
    while (data := q.get()) is not None:
        now = time.monotonic_ns()
        rec = np.frombuffer(data, dtype=DTYPE)[0]  # a usable record, as the ring's next() returns
        if timed:
            latencies.append(now - int(rec["t_ns"]))
        got += 1
    out.put((got, 0, time.perf_counter() - t0, np.array(latencies)))


def run(kind, n, period_s):
    """One measurement: throughput as fast as the writer can (period 0; the readers only count),
    or latency at one record per ``period_s`` (the readers keep now - stamp of every record)."""
    timed = period_s > 0
    ctx = mp.get_context("spawn")
    start, out = ctx.Barrier(READERS + 1), ctx.Queue()
    if kind.startswith("ring"):
        ns = Namespace(f"bench{os.getpid()}")
        ns.create(SPEC)
        batch = kind == "ring-batch"
        readers = [ctx.Process(target=ring_reader, args=(ns.name, batch, timed, start, out)) for _ in range(READERS)]
        writer = ctx.Process(target=ring_writer, args=(ns.name, n, period_s, start))
    else:
        queues = [ctx.Queue() for _ in range(READERS)]
        readers = [ctx.Process(target=queue_reader, args=(q, timed, start, out)) for q in queues]
        writer = ctx.Process(target=queue_writer, args=(queues, n, period_s, start))
    for p in readers + [writer]:
        p.start()
    results = [out.get() for _ in readers]
    for p in readers + [writer]:
        p.join()
    if kind.startswith("ring"):
        ns.remove_all()
    return results


def call_costs(batches: int = 200, calls: int = 1000) -> dict[str, np.ndarray]:
    """Per-call cost [ns] of the ring's calls in one process (p50 over `batches` of `calls` each):
    publish(), latest() of the newest record, next() of a waiting record, next() when caught up."""
    ns = Namespace(f"benchcall{os.getpid()}")
    ns.create(SPEC)
    writer, reader = ns.writer(SPEC), ns.reader(SPEC)
    per_call = {name: [] for name in ("publish()", "latest()", "next(), a record", "next(), caught up")}
    try:
        for _ in range(batches):
            t0 = time.perf_counter_ns()
            for _ in range(calls):
                writer.publish()
            t1 = time.perf_counter_ns()
            for _ in range(calls):
                reader.latest()
            t2 = time.perf_counter_ns()
            reader.cursor = writer.write_count - calls  # the batch just published is waiting
            for _ in range(calls):
                reader.next()
            t3 = time.perf_counter_ns()
            for _ in range(calls):
                reader.next()
            t4 = time.perf_counter_ns()
            for name, dt in zip(per_call, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                per_call[name].append(dt / calls)
    finally:
        ns.remove_all()
    return {name: np.array(v) for name, v in per_call.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--records", type=int, default=200_000, help="records of the throughput run (default %(default)s)")
    ap.add_argument("--latency-samples", type=int, default=3000,
                    help="records of the latency run, one a millisecond (default %(default)s)")
    args = ap.parse_args()
    rows = []
    names = {"ring": "shm ring, next()", "ring-batch": "shm ring, next_batch()", "queue": "multiprocessing.Queue"}
    for kind in names:
        thr = run(kind, args.records, 0.0)
        rate = np.mean([got / secs for got, _, secs, _ in thr])
        lost_pct = 100.0 * np.mean([lost / args.records for _, lost, _, _ in thr])  # per reader
        lat = np.concatenate([l for _, _, _, l in run(kind, args.latency_samples, 0.001)]) * 1e-3
        rows.append((kind, rate, lost_pct, *np.percentile(lat, (50, 99)), lat.max()))
    print(f"\n1 writer, {READERS} readers, {DTYPE.itemsize}-byte records, {args.records} records (throughput), "
          f"{args.latency_samples} at 1 kHz (latency)\n")
    print(f"{'transport':<26}{'recv/s per reader':>18}{'lost/reader':>12}{'lat p50 us':>12}{'lat p99 us':>12}{'lat max us':>12}")
    for kind, rate, lost_pct, p50, p99, mx in rows:
        print(f"{names[kind]:<26}{rate:>18,.0f}{lost_pct:>11.1f}%{p50:>12.1f}{p99:>12.1f}{mx:>12.1f}")
    queue = rows[-1]
    for kind, rate, lost_pct, p50, _, _ in rows[:-1]:
        print(f"{names[kind]}: {rate / queue[1]:.1f}x the Queue's throughput of records delivered "
              f"({lost_pct:.0f} % of the writer's lapped and counted lost: the ring never blocks its writer, "
              f"the Queue buffers without bound), latency p50 {p50 / queue[3]:.2f} of the Queue's")
    print(f"\nring calls in one process, {DTYPE.itemsize}-byte records (p50 / p99 of 200 batches of 1000 calls)\n")
    print(f"{'call':<22}{'p50 us':>10}{'p99 us':>10}")
    for name, ns_per_call in call_costs().items():
        p50, p99 = np.percentile(ns_per_call, (50, 99)) * 1e-3
        print(f"{name:<22}{p50:>10.3f}{p99:>10.3f}")


if __name__ == "__main__":
    main()
