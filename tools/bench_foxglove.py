#!/usr/bin/env python3
"""The Foxglove bridge's cost: its CPU with one client at the default rates, and the other processes'
wake-latency p99 with and without it, on the default bench stack in real time.

Two runs of `--seconds` each (default 40, plus start-up), the same config: (A) without the bridge,
(B) with `--foxglove PORT` and one WebSocket client (tests/foxglove_client.py) subscribed to every
channel and reading everything. Every 5 s it samples each process's `health.<process>` record
(windowed wake-latency p99); the bridge's CPU is from /proc/<pid>/stat over the run.

    .venv/bin/python tools/bench_foxglove.py [--seconds 40]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "tests"))
from bench_stack import attach, cpu_seconds  # noqa: E402  (same attach and /proc CPU as the stack benchmark)
from foxglove_client import Session, free_port, open_client, read_until_closed, subscribe_all  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402

SAMPLE_S = 5.0


class Client(threading.Thread):
    """One Foxglove client reading every channel until the server goes away."""

    def __init__(self, port: int, proc: subprocess.Popen):
        super().__init__(daemon=True)
        self.port, self.proc, self.session = port, proc, Session()

    def run(self) -> None:
        async def main():
            ws = await open_client(self.port, lambda: self.proc.poll() is None)
            await subscribe_all(ws, self.session)
            await read_until_closed(ws, self.session)
        asyncio.run(main())

    def received(self) -> int:
        return sum(len(m) for m in self.session.messages.values())


def run(seconds: float, run_dir: str, bridge: bool) -> dict:
    ns = f"benchfox{'b' if bridge else 'a'}{os.getpid()}"
    port = free_port()
    cmd = [sys.executable, "-m", "vilrt.ops.cli", "start", "--no-dashboard", "--namespace", ns,
           "--duration", str(seconds + 30), "--run-dir", run_dir] + (["--foxglove", str(port)] if bridge else [])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = Client(port, proc) if bridge else None
    if client:
        client.start()
    inst = attach(ns, proc)
    names = [name for name, _ in inst.manifest.processes]
    pids = {r.name: r.pid for r in inst.processes()}
    cpu0 = {n: cpu_seconds(p) for n, p in pids.items()}
    got0 = client.received() if client else 0
    own0 = _own_cpu_s()
    p99 = {n: [] for n in names}
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        time.sleep(SAMPLE_S)
        for n in names:
            rec = inst.reader(f"health.{n}").latest()
            if rec is not None and int(rec["pid"]) == pids[n]:
                p99[n].append(float(rec["wake_p99_us"]))
    elapsed = time.monotonic() - t0
    cpu = {n: (cpu_seconds(pids[n]) - cpu0[n]) / elapsed * 100 for n in names}
    rate = ((client.received() - got0) / elapsed) if client else 0.0
    client_cpu = (_own_cpu_s() - own0) / elapsed * 100  # this process: the client thread (and sampling)
    inst.close()
    proc.terminate()
    proc.communicate(timeout=60)
    if client:
        client.join(timeout=10)
    return {"p99": p99, "cpu": cpu, "rate": rate, "client_cpu": client_cpu}


def _own_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--seconds", type=float, default=40.0, help="measured seconds per run (<= 60)")
    args = ap.parse_args()
    run_dir = tempfile.mkdtemp(prefix="vilrt-bench-foxglove-")
    without = run(args.seconds, run_dir, bridge=False)
    with_ = run(args.seconds, run_dir, bridge=True)
    print(f"\nbench stack in real time, {args.seconds:g} s per run on {os.cpu_count()} CPUs; wake p99 = windowed "
          f"p99 of health.<process>, sampled every {SAMPLE_S:g} s (median / max of the samples)\n")
    print(f"{'process':<12}{'CPU % without':>14}{'CPU % with':>12}{'p99 us without':>22}{'p99 us with':>20}")
    for n in with_["cpu"]:
        def cell(r):
            s = r["p99"].get(n) or []
            return f"{np.median(s):.0f} / {max(s):.0f}" if s else "-"
        before = f"{without['cpu'][n]:.1f}" if n in without["cpu"] else "-"
        print(f"{n:<12}{before:>14}{with_['cpu'][n]:>12.1f}{cell(without):>22}{cell(with_):>20}")
    print(f"{'total':<12}{sum(without['cpu'].values()):>14.1f}{sum(with_['cpu'].values()):>12.1f}")
    print(f"\nbridge: {with_['cpu'].get('foxglove', float('nan')):.1f} % CPU, one client received "
          f"{with_['rate']:.0f} messages/s (default max_rate_hz = 50 per topic) using {with_['client_cpu']:.1f} % CPU "
          f"of the same machine (without: {without['client_cpu']:.1f} % for sampling alone)")
    print(f"runs kept in {run_dir}")


if __name__ == "__main__":
    main()
