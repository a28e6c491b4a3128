#!/usr/bin/env python3
"""Where each process of the bench stack spends its loop time: a lock-step run with every process
under cProfile (``VILRT_PROFILE_DIR``, `vilrt.core.runner`), then per process its share of the
profiled time and the functions with the most own time.

    .venv/bin/python tools/profile_stack.py [--scenario us06|udds|microsim] [--duration 120] [--top 8]
                                            [--process plant,lowlevel] [--out DIR]

Time in the lock-step hand-over (`posix_ipc.Semaphore` acquire / release: waiting for the turn,
and giving the CPU to the woken supervisor) is reported apart from the compute. cProfile's
overhead grows with the number of calls, so read shares, not absolute times; compare with the
loops' own compute times (`tools/bench_stack.py --fast`).
"""

from __future__ import annotations

import argparse
import os
import pstats
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


HANDOVER = ("<method 'acquire' of 'posix_ipc.Semaphore' objects>", "<method 'release' of 'posix_ipc.Semaphore' objects>")


def handover_and_compute(stats: pstats.Stats) -> tuple[float, float, list]:
    """(hand-over s, compute s, the compute rows by own time, largest first) of one profile."""
    rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)
    handover = sum(v[2] for k, v in rows if k[2] in HANDOVER)
    compute_rows = [(k, v) for k, v in rows if k[2] not in HANDOVER]
    return handover, stats.total_tt - handover, compute_rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="us06", choices=("us06", "udds", "microsim"))
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds")
    ap.add_argument("--top", type=int, default=8, help="functions shown per process")
    ap.add_argument("--process", default="", help="only these processes (comma-separated)")
    ap.add_argument("--out", type=Path, default=None, help="keep the run and the .pstats here (default: a temp dir)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="vilrt-profile-"))
    prof = out / "pstats"
    prof.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "vilrt.ops.cli", "start", "--fast", "--no-dashboard", "--namespace",
           f"profile{os.getpid()}", "--duration", str(args.duration), "--scenario", args.scenario,
           "--run-dir", str(out / "runs")]
    print(f"profiling: {' '.join(cmd[2:])}", flush=True)
    run = subprocess.run(cmd, env=dict(os.environ, VILRT_PROFILE_DIR=str(prof)), capture_output=True, text=True)
    if run.returncode != 0:
        print(run.stderr[-3000:], file=sys.stderr)
        return 1
    wanted = {p for p in args.process.split(",") if p}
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
