#!/usr/bin/env python3
"""The full bench stack on this machine: real-time loop quality, CPU and memory, and --fast speed-up.

1. Real time: `vilrt start --no-dashboard` on the default config for `--seconds` (default 600),
   with cyclictest (Debian rt-tests, if installed) measuring the same machine at 100 Hz in the
   same run. Every 5 s it samples each process's CPU time (/proc/<pid>/stat), RSS (VmRSS) and
   its `health.<process>` record (windowed wake-latency percentiles, compute p50, overruns); the
   supervisor's CPU counts in the total. `--cpu-latency` first runs it with
   `supervisor.cpu_latency_us = -1` (the kernel's idle states; cyclictest with `--laptop`), then
   with the default request (idle CPUs poll, `vilrt.core.cpu_latency`).
2. Lock-step: `vilrt start --fast --duration D` per scenario (US06 ICEV MPC-U, SUMO microsim):
   simulated seconds per wall second, and per process the CPU time it took (sampled from /proc)
   against the wall time; what no process spent on a CPU is hand-over (a woken process waiting
   to be scheduled). `--baseline CHECKOUT` runs another checkout (its own .venv) in the same run;
   `--pinning` runs this checkout twice, on any CPU (`clock.lockstep_cpu = "off"`) and on the one
   CPU the instance claims (`"auto"`, the default); `--workers N` runs it one turn at a time and
   with N turns side by side (`clock.lockstep_workers`, on N claimed CPUs) and counts the turns
   that began beside another; `--fused` runs it with separate processes and fused into the
   supervisor (`clock.lockstep_processes`; per process there: its loop's compute time, from
   the supervisor's log). `--repeat K` runs every variant K times, alternating, and adds the
   median of each.
3. `--set KEY=VALUE` (repeatable) goes to every run, e.g. the stack without the GNSS / INS driver
   processes (`--set process.gnss.enabled=false --set process.ins.enabled=false`: the plant then
   publishes the sensor topics itself, as before the drivers existed).

    .venv/bin/python tools/bench_stack.py [--seconds 600] [--fast-seconds 120] [--fast] [--baseline ../main]
                                          [--pinning | --workers N | --fused] [--repeat K] [--cpu-latency] [--set K=V ...]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_loop import parse_cyclictest  # noqa: E402  (same cyclictest parsing as the loop benchmark)

from vilrt.analysis.recording import read_messages  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402
from vilrt.ops.attach import Instance  # noqa: E402
from vilrt.shm.instance import NoInstance  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def attach(namespace: str, proc: subprocess.Popen) -> Instance:
    for _ in range(600):
        if proc.poll() is not None:
            raise SystemExit(f"vilrt start exited early:\n{proc.stdout.read()}")
        try:
            inst = Instance(namespace)
            if all(r.state == "running" for r in inst.processes()):
                return inst
            inst.close()
        except (NoInstance, FileNotFoundError):
            pass
        time.sleep(0.1)
    raise SystemExit("the stack did not come up")


# run by the checkout's own interpreter: a baseline's topic layout (ring depths) may differ from this one's
RUNNING_PIDS = """
import json, sys, time
from vilrt.ops.attach import Instance
from vilrt.shm.instance import NoInstance
for _ in range(600):
    try:
        inst = Instance(sys.argv[1])
        rows = inst.processes()
        inst.close()
        if all(r.state == "running" for r in rows):
            print(json.dumps({r.name: r.pid for r in rows}))
            break
    except (NoInstance, FileNotFoundError):
        pass
    time.sleep(0.1)
"""


def running_pids(checkout: Path, namespace: str, proc: subprocess.Popen) -> dict[str, int]:
    """The pid of every process of `checkout`'s instance once all run (read with that checkout's code)."""
    out = subprocess.run([str(checkout / ".venv" / "bin" / "python"), "-c", RUNNING_PIDS, namespace], cwd=checkout,
                         capture_output=True, text=True).stdout
    if not out.strip():
        exited = proc.poll() is not None
        raise SystemExit(f"the stack did not come up (exit {proc.poll()}):\n{proc.stdout.read() if exited else ''}")
    return json.loads(out)


def realtime(seconds: float, run_dir: str, idle_states_left: bool = False, settings: tuple[str, ...] = ()) -> None:
    """One real-time run; `idle_states_left`: with `supervisor.cpu_latency_us = -1` (and cyclictest
    with `--laptop`, which makes it skip its own 0 us request), else with the default request;
    `settings`: `vilrt start` arguments (the benchmark's `--set`s)."""
    ns = f"benchstack{os.getpid()}"
    setting = (*settings, *(("--set", "supervisor.cpu_latency_us=-1") if idle_states_left else ()))
    proc = subprocess.Popen([sys.executable, "-m", "vilrt.ops.cli", "start", "--no-dashboard", "--namespace", ns,
                             "--duration", str(seconds + 30), "--run-dir", run_dir, *setting],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    inst = attach(ns, proc)
    exe = shutil.which("cyclictest")
    ct = (subprocess.Popen([exe, "-q", "-m", "-i", "10000", "-D", f"{int(seconds)}s", "-h", "60000",
                            *(("--laptop",) if idle_states_left else ())],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) if exe else None)
    names = [name for name, _ in inst.manifest.processes]
    rates = dict(inst.manifest.processes)
    pids = {r.name: r.pid for r in inst.processes()}
    cpu0 = {n: cpu_seconds(p) for n, p in pids.items()}
    supervisor_cpu0 = cpu_seconds(proc.pid)
    rss = {n: [rss_mb(p)] for n, p in pids.items()}
    p50 = {n: [] for n in names}
    p99 = {n: [] for n in names}
    compute = {n: [] for n in names}
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        time.sleep(5.0)
        for n in names:
            rec = inst.reader(f"health.{n}").latest()
            if rec is not None and int(rec["pid"]) == pids[n]:
                p50[n].append(float(rec["wake_p50_us"]))
                p99[n].append(float(rec["wake_p99_us"]))
                compute[n].append(float(rec["compute_p50_us"]))
            rss[n].append(rss_mb(pids[n]))
    elapsed = time.monotonic() - t0
    final = {r.name: r for r in inst.processes()}
    health = {n: inst.reader(f"health.{n}").latest() for n in names}
    cpu = {n: (cpu_seconds(pids[n]) - cpu0[n]) / elapsed * 100 for n in names}
    supervisor_cpu = (cpu_seconds(proc.pid) - supervisor_cpu0) / elapsed * 100
    estop = inst.estop()
    inst.close()
    ct_text = ct.communicate()[0] if ct else ""
    proc.terminate()
    proc.communicate(timeout=60)
    print(f"\nfull bench stack in real time for {elapsed:.0f} s on {os.cpu_count()} CPUs, "
          f"{'idle states left to the kernel (cpu_latency_us = -1)' if idle_states_left else 'CPU latency held (default)'} "
          f"(windowed wake latency and compute: median of the 5-s p50s, max of the p99s)\n")
    print(f"{'process':<12}{'Hz':>6}{'CPU %':>8}{'compute p50 us':>16}{'wake p50 us':>13}{'wake p99 us':>13}{'overruns':>10}"
          f"{'restarts':>10}{'RSS MB start':>14}{'RSS MB end':>12}")
    for n in names:
        h = health[n]
        print(f"{n:<12}{rates[n]:>6g}{cpu[n]:>8.1f}{np.median(compute[n]) if compute[n] else float('nan'):>16.0f}"
              f"{np.median(p50[n]) if p50[n] else float('nan'):>13.0f}"
              f"{max(p99[n]) if p99[n] else float('nan'):>13.0f}{int(h['overruns']) if h is not None else -1:>10}"
              f"{final[n].restarts:>10}{rss[n][0]:>14.1f}{rss[n][-1]:>12.1f}")
    print(f"{'supervisor':<12}{'':>6}{supervisor_cpu:>8.1f}")
    print(f"{'total':<12}{'':>6}{sum(cpu.values()) + supervisor_cpu:>8.1f}")
    parsed = parse_cyclictest(ct_text) if ct_text else None
    if parsed:
        total, c50, c99, cmax, _ = parsed
        print(f"{'cyclictest':<12}{100:>6}{'':>8}{c50:>13.0f}{c99:>13.0f}   (max {cmax:.0f} us)")
    else:
        print("cyclictest: not installed (apt-get install rt-tests)")
    latched = estop is not None and bool(estop["latched"])
    print(f"e-stop at the end: {'LATCHED: ' + estop['reason'].decode() if latched else 'clear'}")


SCENARIOS = {"us06": ("--scenario", "us06", "--controller", "mpc-u", "--vehicle", "icev"),
             "microsim": ("--scenario", "microsim", "--controller", "mpc-u", "--vehicle", "icev")}


def fast_run(checkout: Path, scenario: str, seconds: float, run_dir: str,
             extra: tuple[str, ...] = ()) -> tuple[float, dict[str, float], str]:
    """One `vilrt start --fast` of `checkout` (its own venv): (wall s, CPU s per process incl. the
    supervisor, status), both from the moment every process is running to the end, so start-up
    (imports, set-up) is not counted. CPU times are sampled from /proc every 0.1 s. The status
    says how many turns began beside another's when the supervisor logged it (several workers)."""
    ns = f"benchfast{os.getpid()}"
    cmd = [str(checkout / ".venv" / "bin" / "python"), "-m", "vilrt.ops.cli", "start", "--fast", "--no-dashboard",
           "--namespace", ns, "--duration", str(seconds), "--run-dir", run_dir, *SCENARIOS[scenario], *extra]
    proc = subprocess.Popen(cmd, cwd=checkout, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pids = {"supervisor": proc.pid} | running_pids(checkout, ns, proc)
    pids = {n: pid for n, pid in pids.items() if n == "supervisor" or pid != proc.pid}  # fused: all in the supervisor
    t0 = time.monotonic()
    cpu0 = {name: cpu_seconds(pid) for name, pid in pids.items()}
    cpu = dict(cpu0)
    while proc.poll() is None:
        for name, pid in pids.items():
            try:
                cpu[name] = cpu_seconds(pid)
            except (FileNotFoundError, ProcessLookupError, IndexError):
                pass  # exited: keep its last sample
        time.sleep(0.1)
    wall = time.monotonic() - t0
    output = proc.communicate()[0]
    status = "clean" if proc.returncode == 0 else f"exit {proc.returncode}"
    turns = re.search(r"lock-step: (\d+) turns, (\d+) of them begun beside", output)
    if turns and int(turns[2]):
        status += f", {100 * int(turns[2]) / int(turns[1]):.0f} % of turns begun beside another"
    cpu = {n: cpu[n] - cpu0[n] for n in pids}
    fused = re.search(r"compute per process \(ms per simulated s\): (.*)", output)
    if fused:  # one process: split its CPU by each process's compute (its loop's own measurement, the supervisor's log)
        turns_s = {name: float(ms) * seconds * 1e-3 for name, ms in (item.rsplit(" ", 1) for item in fused[1].split(", "))}
        # the supervisor's own share: its CPU less the processes' compute (wall time: preemptions count), at least 0
        cpu = {"supervisor": max(0.0, cpu["supervisor"] - sum(turns_s.values())), **turns_s}
        status += ", fused (per process: its loop's compute)"
    return wall, cpu, status


def compute_p50_us(run_dir: str) -> dict[str, float]:
    """Per process, the compute p50 of its last health record (last 1024 cycles) in the newest
    recording under `run_dir`."""
    newest = max(Path(run_dir).glob("*/recording.mcap"), key=lambda p: p.stat().st_mtime)
    return {topic[len("health."):]: rec["compute_p50_us"] for topic, _, rec in read_messages(newest)
            if topic.startswith("health.")}


def fast(seconds: float, run_dir: str, variants: dict[str, tuple[Path, tuple[str, ...]]], repeat: int = 1) -> None:
    """Lock-step speed per scenario and variant (a checkout and its extra `vilrt start` options), and
    where the wall time goes per process; with `repeat` > 1 every variant runs that many times,
    alternating, and a median row follows each."""
    results, p50 = {}, {}
    for sc in SCENARIOS:
        for k in range(repeat):
            for label, (path, extra) in variants.items():
                key = label if repeat == 1 else f"{label}#{k + 1}"
                results[key, sc] = fast_run(path, sc, seconds, run_dir, extra)
                p50[key, sc] = compute_p50_us(run_dir)
        if repeat > 1:
            for label in variants:
                runs = [results[f"{label}#{k + 1}", sc] for k in range(repeat)]
                names = {n for _, cpu, _ in runs for n in cpu}
                results[f"{label}-med", sc] = (float(np.median([r[0] for r in runs])),
                                               {n: float(np.median([r[1].get(n, np.nan) for r in runs])) for n in names},
                                               "median")
                p50[f"{label}-med", sc] = {n: float(np.median([p50[f"{label}#{k + 1}", sc].get(n, np.nan)
                                                               for k in range(repeat)])) for n in p50[f"{label}#1", sc]}
    print(f"\n--fast, {seconds:g} simulated s per run (wall and CPU from all processes running to the end); load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs\n")
    print(f"{'scenario':<10}{'variant':<14}{'wall s':>8}{'sim s / wall s':>16}{'CPU s':>8}{'hand-over s':>13}  status")
    for (label, sc), (wall, cpu, status) in results.items():
        total = sum(cpu.values())
        print(f"{sc:<10}{label:<14}{wall:>8.1f}{seconds / wall:>16.1f}{total:>8.1f}{max(0.0, wall - total):>13.1f}  {status}")
    names = sorted({n for _, cpu, _ in results.values() for n in cpu}, key=lambda n: (n != "supervisor", n))
    print("\nCPU ms per simulated second, per process (compute + its side of the hand-over); "
          "hand-over = wall - all CPU (waiting for a woken process to be scheduled)")
    cols = list(results)
    print(f"{'process':<12}" + "".join(f"{sc + '/' + label:>22}" for label, sc in cols))
    for n in names:
        print(f"{n:<12}" + "".join(f"{1e3 * results[c][1].get(n, float('nan')) / seconds:>22.1f}" for c in cols))
    print(f"{'hand-over':<12}" + "".join(f"{1e3 * max(0.0, results[c][0] - sum(results[c][1].values())) / seconds:>22.1f}"
                                       for c in cols))
    print("\ncompute p50 us per cycle (the loop's own measurement, last 1024 cycles of each run)")
    print(f"{'process':<12}" + "".join(f"{sc + '/' + label:>22}" for label, sc in cols))
    for n in names[1:]:
        print(f"{n:<12}" + "".join(f"{p50[c].get(n, float('nan')):>22.0f}" for c in cols))


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--seconds", type=float, default=600.0, help="length of the real-time run [s] (default %(default)s)")
    ap.add_argument("--fast-seconds", type=float, default=120.0,
                    help="simulated seconds of each --fast (lock-step) run (default %(default)s)")
    ap.add_argument("--fast", action="store_true", help="only the lock-step runs (no real-time run)")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout with its own .venv (e.g. the main branch) run beside this one in --fast")
    ap.add_argument("--pinning", action="store_true",
                    help="--fast also on any CPU (clock.lockstep_cpu off) beside the default one-CPU claim")
    ap.add_argument("--workers", type=int, default=None,
                    help="--fast one turn at a time and with N turns side by side (clock.lockstep_workers)")
    ap.add_argument("--fused", action="store_true",
                    help="--fast with separate processes and fused into the supervisor (clock.lockstep_processes)")
    ap.add_argument("--repeat", type=int, default=1, help="run every --fast variant this many times, alternating")
    ap.add_argument("--cpu-latency", action="store_true",
                    help="real time also with supervisor.cpu_latency_us = -1 (idle states left to the kernel), first")
    ap.add_argument("--run-dir", default=None, help="keep the runs (logs, recordings) here (default: a new temp dir)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override for every run (vilrt start --set), e.g. process.ins.enabled=false")
    args = ap.parse_args()
    run_dir = args.run_dir or tempfile.mkdtemp(prefix="vilrt-bench-")
    settings = tuple(arg for override in args.set for arg in ("--set", override))
    if not args.fast:
        if args.cpu_latency:
            realtime(args.seconds, run_dir, idle_states_left=True, settings=settings)
        realtime(args.seconds, run_dir, settings=settings)
    this = Path(__file__).resolve().parents[1]
    variants = {"this": (this, ())}
    if args.pinning:
        variants = {"any-cpu": (this, ("--set", 'clock.lockstep_cpu="off"')), "one-cpu": (this, ())}
    elif args.fused:
        variants = {"separate": (this, ()), "fused": (this, ("--fused",))}
    elif args.workers is not None:
        variants = {"1-worker": (this, ()), f"{args.workers}-workers": (this, ("--set", f"clock.lockstep_workers={args.workers}"))}
    if args.baseline is not None:
        variants = {"baseline": (args.baseline.resolve(), ()), **variants}
    variants = {label: (path, (*settings, *extra)) for label, (path, extra) in variants.items()}
    fast(args.fast_seconds, run_dir, variants, args.repeat)
    print(f"runs kept in {run_dir} (vilrt report <run>/recording.mcap)")


if __name__ == "__main__":
    main()
