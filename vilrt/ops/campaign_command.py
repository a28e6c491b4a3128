"""`vilrt campaign`: a campaign file run to its results, or the results of a finished campaign
rebuilt (`--report`).

Every run of the plan is keyed (`keys.run_key`); those already finished under `--out` with the
same key are skipped, the others run on the chosen backend with the live progress display, and
each finished run is recorded in campaign.json at once. Then tables.md and the figures are built
from the recorded runs. Exit 0 when every run finished, 1 when one failed or the campaign was
interrupted (Ctrl-C: every running run is stopped cleanly first) or the Ray cluster of
`--address` cannot be reached (nothing run), 2 when `--out` cannot be written (nothing run).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from rich.console import Console

from vilrt.campaign.execute import RUNNING
from vilrt.campaign.keys import run_key
from vilrt.campaign.plan import Plan, load_plan
from vilrt.campaign.progress import Progress
from vilrt.campaign.results import Results, plan_results
from vilrt.core.cpu_claim import usable_cpus
from vilrt.output_paths import output_problem


def run_campaign(path: Path, out: Path, jobs: int | None, backend: str, address: str | None,
                 console: Console) -> int:
    return run_plan(load_plan(path), out, jobs, backend, address, console)


def run_plan(plan: Plan, out: Path, jobs: int | None, backend: str, address: str | None, console: Console) -> int:
    """Run what of `plan` is not finished under `out`, then build the report; the exit status (2,
    nothing run, when `out` cannot be written)."""
    if problem := output_problem(out, directory=True):
        print(f"vilrt campaign: {problem}", file=sys.stderr)
        return 2
    if address:
        from vilrt.campaign.ray_backend import unreachable

        if problem := unreachable(address):
            print(f"vilrt campaign: {problem}", file=sys.stderr)
            return 1
    out.mkdir(parents=True, exist_ok=True)
    jobs = jobs or usable_cpus()
    results = Results(out, plan.path, [run.name for run in plan.runs])
    keyed = [(run, run_key(run)) for run in plan.runs]
    todo = [(run, key) for run, key in keyed if not results.finished(run.name, key)]
    console.print(f"vilrt campaign: {plan.path.name}: {len(keyed)} runs, {len(keyed) - len(todo)} already finished, "
                  f"{len(todo)} to run on {backend} ({jobs} at a time), results in {out}", highlight=False, soft_wrap=True)
    if backend == "local" and jobs > usable_cpus():
        console.print(f"vilrt campaign: {jobs} workers on {usable_cpus()} usable CPU(s) (of {os.cpu_count()}): "
                      "runs will share CPUs and each go slower", style="yellow", highlight=False, soft_wrap=True)
    with Progress(len(keyed), len(keyed) - len(todo), jobs, console) as progress:
        if backend == "ray":
            from vilrt.campaign.ray_backend import run_ray

            ended = run_ray(todo, out, jobs, address, progress.started)
        else:
            from vilrt.campaign.local import run_local

            ended = run_local(todo, out, jobs, progress.started)
        try:
            for entry in ended:
                results.record(entry)
                progress.finished(entry)
        except KeyboardInterrupt:
            ended.close()  # the backend stops what it runs (local: SIGTERM; Ray: tasks cancelled)
            RUNNING.stop_all()
            console.print("vilrt campaign: interrupted; running runs stopped, finished ones kept (re-run to resume)")
            return 1
    entries = results.current()
    report(entries, out, console, min(jobs, usable_cpus()), len(results.runs) - len(entries))  # Ray's jobs may be a cluster's
    failed = [e["name"] for e in entries if e["status"] != "done"]
    if failed:
        console.print(f"vilrt campaign: {len(failed)} run(s) failed: {', '.join(failed)} (logs in campaign.json)",
                      highlight=False, soft_wrap=True)
    return 1 if failed else 0


def report(entries: list[dict], out: Path, console: Console, jobs: int = 1, left_out: int = 0) -> None:
    """tables.md and the figures of these runs (their recordings read `jobs` at a time), into `out`;
    `left_out`: how many runs of earlier plans campaign.json also holds."""
    from vilrt.campaign.figures import write_figures
    from vilrt.campaign.tables import write_tables

    write_tables(entries, out / "tables.md")
    figures = write_figures(entries, out / "figures", jobs)
    older = f" ({left_out} run(s) of an earlier campaign file in campaign.json left out)" if left_out else ""
    console.print(f"vilrt campaign: {out / 'tables.md'}, {len(figures)} figures in {out / 'figures'}, "
                  f"{len(entries)} runs{older}", highlight=False, soft_wrap=True)


def rebuild_report(out: Path, console: Console, jobs: int | None = None) -> int:
    """`vilrt campaign --report DIR [--jobs N]`: tables and figures of the runs of the campaign file the
    directory was last run with, nothing run."""
    entries, left_out = plan_results(out)
    report(entries, out, console, jobs or usable_cpus(), left_out)
    return 0
