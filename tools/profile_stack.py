#!/usr/bin/env python3
"""Where each process of the bench stack spends its loop time: a lock-step run with every process
under cProfile (``VILRT_PROFILE_DIR``, `vilrt.core.runner`), then per process its share of the
profiled time and the functions with the most own time.

    .venv/bin/python tools/profile_stack.py [--scenario us06|udds|microsim] [--duration 120] [--top 8]
                                            [--process plant,lowlevel] [--out DIR] [--timers SPECS] [--fused]

`--fused` profiles a fused run (`vilrt start --fast --fused`, `vilrt.core.fused`): each process's
turns under a cProfile of its own, no hand-over to report.

Time in the lock-step hand-over (`posix_ipc.Semaphore` acquire / release: waiting for the turn,
and giving the CPU to the woken supervisor) is reported apart from the compute. cProfile's
overhead grows with the number of calls, so read shares, not absolute times; compare with the
loops' own compute times (`tools/bench_stack.py --fast`).

`--timers module:Class.method,...` runs without cProfile and times only the named methods, per
call, in every process that calls them (`vilrt.core.runner.install_timers`, ~1 us per timed
call): what a cycle costs in the running stack, where every process's caches are cold
after the other processes' turns (hot micro-benchmarks, `tools/bench_vehicle_side.py`, read
lower). Per process: calls per cycle, us per call, us per cycle.
"""

from __future__ import annotations

import argparse
import json
import os
import pstats
import subprocess
import sys
import tempfile
from pathlib import Path

from vilrt.formatting import doc_summary

ROOT = Path(__file__).resolve().parents[1]


HANDOVER = ("<method 'acquire' of 'posix_ipc.Semaphore' objects>", "<method 'release' of 'posix_ipc.Semaphore' objects>")


def handover_and_compute(stats: pstats.Stats) -> tuple[float, float, list]:
    """(hand-over s, compute s, the compute rows by own time, largest first) of one profile."""
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)
    handover = sum(v[2] for k, v in rows if k[2] in HANDOVER)
    compute_rows = [(k, v) for k, v in rows if k[2] not in HANDOVER]
    return handover, stats.total_tt - handover, compute_rows


def timers_table(files: list[Path], wanted: set[str]) -> str:
    """Per process (all, or those in `wanted`), each timed method it called: calls per cycle, us per
    call, us per cycle, largest first; then the specs that named a missing class or method."""
    rows = []
    for f in files:
        name = f.name.split(".timers.json")[0].rsplit("-", 1)[0]
        data = json.loads(f.read_text())
        called = {spec: t for spec, t in data["timers"].items() if t[0]}
        if (wanted and name not in wanted) or not called:
            continue
        cycles = max(1, data["cycles"])
        rows.append(f"\n{name}: {data['cycles']} cycles")
        rows.append(f"  {'calls/cycle':>11} {'us/call':>9} {'us/cycle':>9}  method")
        for spec, (calls, ns) in sorted(called.items(), key=lambda kv: -kv[1][1]):
            rows.append(f"  {calls / cycles:11.2f} {ns / max(1, calls) / 1e3:9.1f} {ns / cycles / 1e3:9.1f}  {spec}")
        rows.extend(f"  not found: {spec}" for spec in data["missing"])
    return "\n".join(rows) if rows else "no timed method ran (check the specs: module:Class.method)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--scenario", default="us06", choices=("us06", "udds", "microsim"),
                    help="traffic of the run: a drive cycle or the SUMO ring (default %(default)s)")
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds")
    ap.add_argument("--top", type=int, default=8, help="functions shown per process")
    ap.add_argument("--process", default="", help="only these processes (comma-separated)")
    ap.add_argument("--out", type=Path, default=None, help="keep the run and the .pstats here (default: a temp dir)")
    ap.add_argument("--timers", default="", help="time these module:Class.method (comma-separated) instead of cProfile")
    ap.add_argument("--fused", action="store_true", help="profile a fused run (every loop in the supervisor's process)")
    args = ap.parse_args(argv)
    if args.fused and args.timers:
        ap.error("--timers times methods per OS process: not with --fused (every process is the supervisor)")
    out = args.out or Path(tempfile.mkdtemp(prefix="vilrt-profile-"))
    prof = out / "pstats"
    prof.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "vilrt.ops.cli", "start", "--fast", "--no-dashboard", "--namespace",
           f"profile{os.getpid()}", "--duration", str(args.duration), "--scenario", args.scenario,
           "--run-dir", str(out / "runs"), *(["--fused"] if args.fused else [])]
    print(f"profiling: {' '.join(cmd[2:])}", flush=True)
    env = dict(os.environ, **({"VILRT_TIMERS_DIR": str(prof), "VILRT_TIMERS": args.timers} if args.timers
                              else {"VILRT_PROFILE_DIR": str(prof)}))
    run = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if run.returncode != 0:
        print(run.stderr[-3000:], file=sys.stderr)
        return 1
    wanted = {p for p in args.process.split(",") if p}
    if args.timers:
        print(timers_table(sorted(prof.glob("*.timers.json")), wanted))
        print(f"run and timers kept in {out}")
        return 0
    files = sorted(prof.glob("*.pstats"))
    split = {f: handover_and_compute(pstats.Stats(str(f))) for f in files}
    grand = sum(c for _, c, _ in split.values())
    print(f"\n{args.scenario}, {args.duration:g} simulated s; per process, profiled compute (share of all) and hand-over:")
    order = sorted(files, key=lambda f: split[f][1], reverse=True)
    for f in order:
        handover, compute, _ = split[f]
        print(f"  {f.stem.rsplit('-', 1)[0]:<12}compute {compute:7.2f} s {100 * compute / grand:5.1f} %   hand-over {handover:7.2f} s")
    for f in order:
        name = f.stem.rsplit("-", 1)[0]
        if wanted and name not in wanted:
            continue
        _, compute, rows = split[f]
        print(f"\n{name}: {compute:.2f} s of compute; top {args.top} by own time")
        print(f"  {'own s':>7} {'own %':>6} {'calls':>9}  function")
        for (path, line, func), (_, calls, own, _cum, _) in rows[: args.top]:
            where = path.replace(str(ROOT) + "/", "").replace(sys.prefix + "/", "")
            print(f"  {own:7.2f} {100 * own / compute:6.1f} {calls:9d}  {func} ({where}:{line})")
    print(f"\nrun and statistics kept in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
