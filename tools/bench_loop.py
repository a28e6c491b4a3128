#!/usr/bin/env python3
"""100 Hz loop timing: vilrt's LoopRunner next to a bare clock_nanosleep loop and cyclictest.

All three run at the same time for the same duration (so they see the same machine noise):
- `LoopRunner`: the real runner with RealClock and heartbeats on a real health topic, and a loop
  body that does nothing (this measures the runtime's own overhead);
- bare loop: absolute clock_nanosleep(TIMER_ABSTIME) via ctypes, nothing else;
- cyclictest (Debian rt-tests), if installed: the C reference.

    .venv/bin/python tools/bench_loop.py [--seconds 60] [--fifo PRIORITY]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import re
import shutil
import subprocess
import time

import numpy as np

from vilrt.config import RealtimeConfig
from vilrt.core.clock import RealClock
from vilrt.core.loop import LoopRunner, apply_realtime
from vilrt.formatting import doc_summary
from vilrt.msgs.topics import health_topic
from vilrt.shm.namespace import Namespace

PERIOD_NS = 10_000_000


def runner_main(ns_name, seconds, fifo, out):
    apply_realtime(RealtimeConfig(sched_fifo_priority=fifo), "bench")
    ns = Namespace(ns_name)
    health = ns.writer(health_topic("bench", 100.0))
    clock = RealClock()
    cycles = int(seconds * 100)
    runner = None

    def step(now_ns):
        if runner.stats.cycles >= cycles - 1:
            clock.stop.set()

    runner = LoopRunner(clock, PERIOD_NS, step, health, stats_window=cycles)
    runner.run()
    s = runner.stats
    n = min(s.cycles, s.window)
    lat = s.wake_us[:n]  # the runner's own measurement of every cycle
    out.put(("LoopRunner (vilrt)", s.cycles, s.overruns, s.missed, lat))


def bare_main(seconds, fifo, out):
    apply_realtime(RealtimeConfig(sched_fifo_priority=fifo), "bench")
    clock = RealClock()
    cycles = int(seconds * 100)
    lat = np.zeros(cycles, dtype=np.float64)
    deadline = time.monotonic_ns()
    overruns = 0
    for i in range(cycles):
        clock.sleep_until(deadline)
        now = time.monotonic_ns()
        lat[i] = (now - deadline) * 1e-3
        deadline += PERIOD_NS
        if now >= deadline:
            overruns += 1
            deadline += ((now - deadline) // PERIOD_NS + 1) * PERIOD_NS
    out.put(("bare clock_nanosleep", cycles, overruns, 0, lat))


def cyclictest(seconds, fifo):
    exe = shutil.which("cyclictest")
    if exe is None:
        return None
    cmd = [exe, "-q", "-m", "-i", str(PERIOD_NS // 1000), "-D", f"{int(seconds)}s", "-h", "60000", "-p", str(fifo)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def parse_cyclictest(text):
    hist = [(int(a), int(b)) for a, b in re.findall(r"^(\d+)\s+(\d+)\s*$", text, re.M)]
    total = sum(c for _, c in hist)
    if not total:
        return None
    us = np.array([u for u, _ in hist], dtype=float)
    counts = np.array([c for _, c in hist])
    cdf = np.cumsum(counts) / total
    p50, p99 = (us[np.searchsorted(cdf, q)] for q in (0.5, 0.99))
    mx = re.search(r"# Max Latencies:\s+(\d+)", text)
    overflow = re.search(r"# Histogram Overflows:\s+(\d+)", text)
    return total, p50, p99, float(mx.group(1)) if mx else us[counts > 0].max(), int(overflow.group(1)) if overflow else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--seconds", type=float, default=60.0, help="how long all three loops run (default %(default)s)")
    ap.add_argument("--fifo", type=int, default=0, help="SCHED_FIFO priority for all three (0 = SCHED_OTHER)")
    args = ap.parse_args()
    ns = Namespace(f"benchloop{os.getpid()}")
    ns.create(health_topic("bench", 100.0))
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    procs = [ctx.Process(target=runner_main, args=(ns.name, args.seconds, args.fifo, out)),
             ctx.Process(target=bare_main, args=(args.seconds, args.fifo, out))]
    ct = cyclictest(args.seconds, args.fifo)
    for p in procs:
        p.start()
    results = [out.get() for _ in procs]
    for p in procs:
        p.join()
    ns.remove_all()
    policy = f"SCHED_FIFO {args.fifo}" if args.fifo else "SCHED_OTHER"
    print(f"\n100 Hz for {args.seconds:g} s, {policy}, all loops concurrently on {os.cpu_count()} CPUs\n")
    print(f"{'loop':<24}{'cycles':>8}{'wake p50 us':>13}{'wake p99 us':>13}{'wake max us':>13}{'overruns':>10}")
    for name, cycles, overruns, missed, lat in sorted(results):
        p50, p99 = np.percentile(lat, (50, 99))
        print(f"{name:<24}{cycles:>8}{p50:>13.0f}{p99:>13.0f}{lat.max():>13.0f}{overruns:>10}")
    if ct is not None:
        text, _ = ct.communicate()
        parsed = parse_cyclictest(text)
        if parsed:
            total, p50, p99, mx, overflow = parsed
            print(f"{'cyclictest (C)':<24}{total:>8}{p50:>13.0f}{p99:>13.0f}{mx:>13.0f}{'-':>10}")
        else:
            print(f"cyclictest output not understood:\n{text[-500:]}")
    else:
        print("cyclictest: not installed (apt-get install rt-tests)")


if __name__ == "__main__":
    main()
