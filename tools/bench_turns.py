#!/usr/bin/env python3
"""What a lock-step turn costs the runtime itself: the bench stack's hand-over floor.

A lock-step instance of `--processes` no-op 100 Hz processes (this module's `STACK`: each loop
body returns at once) runs `--seconds` simulated seconds; every turn is then only the runtime's
work: the loop (statistics, heartbeat), the clock's hand-over to the next process
(`vilrt.core.clock.LockstepClock`) and the kernel's wake-up. Baseline in the same run: two
processes on the same CPU handing one token back and forth on two POSIX semaphores
(`posix_ipc`, the primitive the clock uses), the least one hand-over can cost from Python. The
same processes fused (`clock.lockstep_processes = "fused"`, `vilrt.core.fused`) show what a turn
costs without any hand-over: the loop and the supervisor's choice of the next turn.

    .venv/bin/python tools/bench_turns.py [--seconds 120] [--processes 6] [--repeat 3]

Prints µs per turn (wall, from the supervisor's turn count) against µs per ping-pong hand-over;
multiply by the bench stack's ~4.1 turns per 10 ms (plant, ins, lowlevel at 100 Hz, obdlogger
at 50, gnss at 20, four processes at 10) for its share of `tools/bench_stack.py --fast`.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import posix_ipc  # noqa: E402

from vilrt.config import ProcessConfig  # noqa: E402
from vilrt.core.stack import Stack  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402
from vilrt.msgs.topics import ESTOP  # noqa: E402

MAX_PROCESSES = 32


def noop(ctx):
    """A process whose loop body does nothing."""
    return lambda now_ns: None


STACK = Stack(processes=tuple(ProcessConfig(name=f"noop{i}", entry="bench_turns:noop", rate_hz=100.0)
                              for i in range(MAX_PROCESSES)), topics=(ESTOP,))


def runtime_turns(seconds: float, processes: int, run_dir: str, fused: bool = False) -> tuple[float, int]:
    """(wall s, turns) of one lock-step run of `processes` no-op processes (`fused`: in the supervisor)."""
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    config = Path(run_dir) / "vilrt.toml"
    config.write_text('stack = "bench_turns:STACK"\n[clock]\nmode = "lockstep"\n'
                      + f'lockstep_processes = "{"fused" if fused else "separate"}"\n'
                      + "".join(f"[process.noop{i}]\nenabled = false\n" for i in range(processes, MAX_PROCESSES)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "tools"), os.environ.get("PYTHONPATH", "")]))
    ns = f"benchturns{os.getpid()}"
    t0 = time.monotonic()
    result = subprocess.run([sys.executable, "-m", "vilrt.ops.cli", "start", "--config", str(config), "--no-dashboard",
                             "--duration", str(seconds), "--namespace", ns, "--run-dir", run_dir],
                            env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if result.returncode != 0:
        raise SystemExit(f"vilrt start failed (exit {result.returncode}):\n{result.stderr[-2000:]}")
    logs = sorted(Path(run_dir).glob("*/supervisor.log"))
    turns = re.search(r"lock-step: (\d+) turns", logs[-1].read_text())
    if turns is None:
        raise SystemExit(f"no turn count in {logs[-1]}")
    return wall, int(turns[1])


def _pong(names: tuple[str, str], n: int, cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})
    ping, pong = (posix_ipc.Semaphore(name) for name in names)
    for _ in range(n):
        ping.acquire()
        pong.release()


def ping_pong_us(n: int) -> float:
    """µs per hand-over of a token between two processes on one CPU (posix_ipc semaphores)."""
    names = (f"/benchturns{os.getpid()}.ping", f"/benchturns{os.getpid()}.pong")
    sems = [posix_ipc.Semaphore(name, posix_ipc.O_CREX, initial_value=0) for name in names]
    cpu = min(os.sched_getaffinity(0))
    own = os.sched_getaffinity(0)
    pid = os.fork()
    if pid == 0:
        try:
            _pong(names, n, cpu)
        finally:
            os._exit(0)
    os.sched_setaffinity(0, {cpu})
    t0 = time.perf_counter()
    for _ in range(n):
        sems[0].release()
        sems[1].acquire()
    elapsed = time.perf_counter() - t0
    os.waitpid(pid, 0)
    os.sched_setaffinity(0, own)
    for sem in sems:
        sem.unlink()
        sem.close()
    return elapsed / (2 * n) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per runtime run")
    ap.add_argument("--processes", type=int, default=6, help=f"no-op 100 Hz processes (1..{MAX_PROCESSES})")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each, alternating; the median is printed")
    args = ap.parse_args()
    if not 1 <= args.processes <= MAX_PROCESSES:
        ap.error(f"--processes must be in 1..{MAX_PROCESSES}")
    short = 2.0  # start-up and shutdown: measured apart and subtracted
    runtime, fused, floor = [], [], []
    with tempfile.TemporaryDirectory(prefix="vilrt-turns-") as tmp:
        for k in range(args.repeat):
            for variant, out in ((False, runtime), (True, fused)):
                wall_short, turns_short = runtime_turns(short, args.processes, f"{tmp}/short{k}{variant}", variant)
                wall, turns = runtime_turns(args.seconds, args.processes, f"{tmp}/long{k}{variant}", variant)
                out.append((wall - wall_short) / (turns - turns_short) * 1e6)
            floor.append(ping_pong_us(100_000))
    print(f"lock-step turns of {args.processes} no-op 100 Hz processes, {args.seconds:g} simulated s "
          f"(median of {args.repeat}, alternating with the baseline)\n")
    print(f"{'':34}{'us per turn':>12}")
    print(f"{'runtime (loop + clock hand-over)':34}{statistics.median(runtime):>12.1f}   runs: "
          + ", ".join(f"{v:.1f}" for v in runtime))
    print(f"{'fused (loop, no hand-over)':34}{statistics.median(fused):>12.1f}   runs: "
          + ", ".join(f"{v:.1f}" for v in fused))
    print(f"{'posix_ipc ping-pong, one CPU':34}{statistics.median(floor):>12.1f}   runs: "
          + ", ".join(f"{v:.1f}" for v in floor))
    print(f"{'ratio':34}{statistics.median(runtime) / statistics.median(floor):>12.1f}")


if __name__ == "__main__":
    main()
