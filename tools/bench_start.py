#!/usr/bin/env python3
"""Start-to-stop cost of a bench stack: the fork server against fresh interpreters, in one run.

Runs `vilrt start --fast --no-dashboard --duration D` (the default config: nine processes and the
supervisor) N times with `supervisor.fork_server = true` and N times with `false`, alternating,
and prints per variant the median wall time and the median CPU time of the whole process tree
(user + system, from wait4's rusage of the `vilrt start` process and everything it waited for).
Pin it to see the one-CPU case the test suite runs in: `taskset -c 1 .venv/bin/python tools/bench_start.py`.

    .venv/bin/python tools/bench_start.py [--runs 5] [--duration 0.5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vilrt.formatting import doc_summary


def one_start(fork_server: bool, duration_s: float, run_dir: str) -> tuple[float, float]:
    """(wall s, CPU s of the tree) of one start-run-stop."""
    cmd = [sys.executable, "-m", "vilrt.ops.cli", "start", "--fast", "--no-dashboard", "--duration", str(duration_s),
           "--namespace", f"benchstart{os.getpid()}", "--run-dir", run_dir,
           "--set", f"supervisor.fork_server={'true' if fork_server else 'false'}"]
    log_path = Path(run_dir) / "start.log"  # a file, not a pipe: a chatty run cannot block on a full pipe
    t0 = time.monotonic()
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        _, status, usage = os.wait4(proc.pid, 0)
    wall = time.monotonic() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"vilrt start exited with {proc.returncode}:\n{log_path.read_text()[-2000:]}")
    return wall, usage.ru_utime + usage.ru_stime


def main() -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--runs", type=int, default=5, help="starts per variant")
    ap.add_argument("--duration", type=float, default=0.5, help="simulated seconds per run")
    args = ap.parse_args()
    results: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
    with tempfile.TemporaryDirectory(prefix="vilrt-bench-start-") as run_dir:
        for k in range(args.runs):
            for fork_server in (False, True):
                results[fork_server].append(one_start(fork_server, args.duration, run_dir))
                print(f"  run {k + 1}/{args.runs} fork_server={str(fork_server).lower()}: "
                      f"{results[fork_server][-1][0]:.2f} s", file=sys.stderr)
    cpus = len(os.sched_getaffinity(0))
    print(f"\nvilrt start --fast --duration {args.duration:g}, {args.runs} runs per variant, {cpus} CPU(s); medians\n")
    print("| process start | wall s | CPU s (whole tree) |\n|---|---|---|")
    for fork_server, name in ((False, "fresh interpreters (fork_server = false)"), (True, "fork server (default)")):
        wall = statistics.median(w for w, _ in results[fork_server])
        cpu = statistics.median(c for _, c in results[fork_server])
        print(f"| {name} | {wall:.2f} | {cpu:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
