"""Campaign throughput on this machine: the same run list with 1 local worker, with N local
workers and with the Ray backend (N CPUs, a local Ray), as simulated seconds per wall second.

    tools/bench_campaign.py                                   # the paper campaign, N = the cores
    tools/bench_campaign.py etc/campaigns/smoke.toml --limit 2 --duration 6   # a reduced plan

Each mode runs into a fresh results directory (nothing is skipped) under --out. The target
(issue 12): the pool and Ray both within 10 % of N times the 1-worker throughput.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rich.console import Console  # noqa: E402

from vilrt.campaign.plan import load_plan  # noqa: E402
from vilrt.campaign.results import load_results  # noqa: E402
from vilrt.core.cpu_claim import usable_cpus  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402
from vilrt.ops.campaign_command import run_plan  # noqa: E402


def measure(plan, out: Path, jobs: int, backend: str) -> tuple[float, float, int]:
    """(simulated seconds, wall seconds, runs done) of the plan in a fresh `out`."""
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.monotonic()
    run_plan(plan, out, jobs, backend, None, Console(stderr=True))
    wall = time.monotonic() - t0
    runs = load_results(out).values()
    return sum(r["sim_s"] or 0.0 for r in runs if r["status"] == "done"), wall, sum(r["status"] == "done" for r in runs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("file", nargs="?", default=str(ROOT / "etc" / "campaigns" / "paper.toml"),
                    help="campaign file whose runs are timed (default: etc/campaigns/paper.toml)")
    ap.add_argument("--jobs", type=int, default=usable_cpus(), help="N: workers of the pool and Ray CPUs")
    ap.add_argument("--limit", type=int, default=None, help="only the first K runs of the plan")
    ap.add_argument("--duration", type=float, default=None, help="cap every run at S simulated seconds")
    ap.add_argument("--out", default="runs/bench_campaign",
                    help="parent of each mode's fresh results directory (default: %(default)s)")
    args = ap.parse_args(argv)
    plan = load_plan(args.file)
    runs = plan.runs[: args.limit]
    if args.duration is not None:
        runs = tuple(dataclasses.replace(r, duration_s=args.duration) for r in runs)
    plan = dataclasses.replace(plan, runs=runs)
    out = Path(args.out)
    rows = []
    for label, jobs, backend in (("1 worker", 1, "local"), (f"{args.jobs} local workers", args.jobs, "local"),
                                 (f"Ray, {args.jobs} CPUs", args.jobs, "ray")):
        sim_s, wall_s, done = measure(plan, out / f"{backend}-{jobs}", jobs, backend)
        rows.append((label, jobs, done, sim_s, wall_s, sim_s / wall_s if wall_s > 0 else 0.0))
    base = rows[0][5]
    print(f"\n{Path(args.file).name}: {len(runs)} runs on {usable_cpus()} usable CPUs (of {os.cpu_count()})\n")
    print("| mode | workers | runs done | simulated s | wall s | sim-s / wall-s | vs N x 1 worker | target (>= 90 %) |")
    print("|---|---|---|---|---|---|---|---|")
    for label, jobs, done, sim_s, wall_s, rate in rows:
        share = rate / (jobs * base) if base > 0 else 0.0
        verdict = "-" if jobs == 1 else ("met" if share >= 0.9 else "missed")
        print(f"| {label} | {jobs} | {done}/{len(runs)} | {sim_s:.0f} | {wall_s:.1f} | {rate:.2f} | {100 * share:.0f} % | {verdict} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
