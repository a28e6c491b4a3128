#!/usr/bin/env python3
"""The fault campaign: kill, UDP, forged-datagram, CAN and config faults in bulk against a running
bench instance, with one table of what each campaign injected and how the stack reacted.

    tools/fault_campaign.py [--kills-per-process 10] [--udp-bursts 20] [--can-bursts 20]
                            [--forged-per-kind 3] [--burst 100] [--no-configs] [--fast]
                            [--seed N] [--namespace N] [--run-dir D] [--json FILE]

It is `vilrt soak` with a fixed plan instead of a random one (`vilrt.soak.run.Soak`): the default
bench stack is started as a child `vilrt start --no-dashboard`, every fault is injected once the
previous one has recovered, and each reaction is judged against its kind's expectation
(`vilrt.soak.schedule`): a kill restarts the process and, for the processes the stack cannot drive
without, latches the e-stop with the right reason; every malformed or forged datagram is exactly
one counted drop; a burst of hostile CAN frames puts the motor driver in its failsafe without an
e-stop or a restart. At the end no record may be lost. The config campaign then feeds every case
of the bad-configuration table (`tests/bad_configs.py`) to a real `vilrt start`: each must exit 2
naming file and key, print no traceback and leave nothing in /dev/shm.

Exit status 0 when every fault got its expected reaction, no record was lost and every bad config
was refused as it should be; 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from bad_configs import CASES, prepare, problems  # noqa: E402  (the tests' table, shared)

from vilrt.formatting import doc_summary, table_console  # noqa: E402
from vilrt.shm.namespace import Namespace  # noqa: E402
from vilrt.soak.run import Soak, SoakOptions  # noqa: E402
from vilrt.soak.schedule import FORGED_KINDS, WARMUP_S, FaultKind, PlannedFault  # noqa: E402
from vilrt.soak.summary import print_summary  # noqa: E402


class Campaign(Soak):
    """A soak whose plan is the campaign's fixed list, each fault due as soon as the last recovered."""

    def __init__(self, opts: SoakOptions, console: Console, args: argparse.Namespace):
        super().__init__(opts, console)
        self.args = args

    def plan(self, seed: int, processes) -> list[PlannedFault]:
        a, rng = self.args, random.Random(seed)
        faults = [PlannedFault(WARMUP_S, FaultKind.KILL, target=name, seed=rng.getrandbits(32))
                  for _ in range(a.kills_per_process) for name, _ in processes]
        faults += [PlannedFault(WARMUP_S, FaultKind.BAD_UDP, size=a.burst, seed=rng.getrandbits(32))
                   for _ in range(a.udp_bursts)]
        faults += [PlannedFault(WARMUP_S, kind, size=1, seed=rng.getrandbits(32))
                   for _ in range(a.forged_per_kind) for kind in FORGED_KINDS]
        faults += [PlannedFault(WARMUP_S, FaultKind.BAD_CAN, size=a.burst, seed=rng.getrandbits(32))
                   for _ in range(a.can_bursts)]
        rng.shuffle(faults)
        self.console.print(f"campaign: seed {seed}, {len(faults)} faults")
        return faults


def campaign_rows(results) -> list[dict]:
    """One row per campaign (kill / udp / forged / can): faults, units injected, verdicts."""
    groups: dict[str, list] = defaultdict(list)
    for r in results:
        kind = r.fault.kind
        name = ("kill" if kind is FaultKind.KILL else "udp" if kind is FaultKind.BAD_UDP else
                "can" if kind is FaultKind.BAD_CAN else "forged")
        groups[name].append(r)
    rows = []
    for name, rs in groups.items():
        units = sum(1 if name == "kill" else r.details.get("frames", 0) if name == "can"
                    else r.details.get("server_datagrams", 0) + r.details.get("link_datagrams", 0) for r in rs)
        rows.append({"campaign": name, "faults": len(rs), "injected": units,
                     "expected": sum(r.ok for r in rs), "unexpected": sum(not r.ok for r in rs),
                     "problems": sorted({p for r in rs for p in r.problems}
                                        | {f"not injected: {r.details['skipped']}" for r in rs if "skipped" in r.details})})
    return rows


def run_config_campaign(console: Console) -> dict:
    """Every bad configuration through a real `vilrt start`; returns its row."""
    failures = []
    with tempfile.TemporaryDirectory(prefix="vilrt-config-campaign-") as tmp:
        for i, case in enumerate(CASES):
            work = Path(tmp) / case.id
            work.mkdir()
            config, target = prepare(case, work)
            ns = Namespace(f"cfgcamp{os.getpid()}-{i}")
            result = subprocess.run(
                [sys.executable, "-m", "vilrt.ops.cli", "start", "--fast", "--no-dashboard", "--duration", "1",
                 "--config", str(config), "--namespace", ns.name, "--run-dir", str(work / "runs"), *case.args],
                capture_output=True, text=True, timeout=120)
            found = problems(case, result, target)
            if ns.leftovers():
                found.append(f"left in /dev/shm: {', '.join(ns.leftovers())}")
                ns.remove_all()
            if (work / "runs").exists():
                found.append("a run directory was created")
            if found:
                failures.append(f"{case.id}: {'; '.join(found)}")
            console.print(f"config {i + 1:2d}/{len(CASES)} {case.id:32s} {'ok' if not found else 'UNEXPECTED'}",
                          highlight=False)
    return {"campaign": "config", "faults": len(CASES), "injected": len(CASES),
            "expected": len(CASES) - len(failures), "unexpected": len(failures), "problems": failures}


def print_table(rows: list[dict], lost: int, console: Console) -> None:
    table = Table(title="fault campaign")
    for col in ("campaign", "faults", "injected", "expected", "unexpected", "problems"):
        table.add_column(col, justify="left" if col in ("campaign", "problems") else "right")
    for r in rows:
        table.add_row(r["campaign"], str(r["faults"]), str(r["injected"]), str(r["expected"]),
                      str(r["unexpected"]), "; ".join(r["problems"])[:200] or "-")
    console.print(table)
    console.print(f"records lost: {lost}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--kills-per-process", type=int, default=10, help="SIGKILLs of each process (default 10)")
    ap.add_argument("--udp-bursts", type=int, default=20, help="bursts of malformed datagrams (default 20)")
    ap.add_argument("--can-bursts", type=int, default=20, help="bursts of hostile CAN frames (default 20)")
    ap.add_argument("--forged-per-kind", type=int, default=3, help="forged-datagram attacks of each kind (default 3)")
    ap.add_argument("--burst", type=int, default=100, help="datagrams or frames per burst (default 100)")
    ap.add_argument("--no-configs", action="store_true", help="skip the bad-configuration campaign")
    ap.add_argument("--fast", action="store_true", help="lock-step clock (faster than real time)")
    ap.add_argument("--seed", type=int, default=None, help="seed of the injected faults (default: random, printed)")
    ap.add_argument("--namespace", default="vilrt-campaign", help="namespace of the bench instance (default %(default)s)")
    ap.add_argument("--run-dir", type=Path, default=Path("runs"), help="where the stack's run goes (default %(default)s)")
    ap.add_argument("--json", type=Path, default=None, help="also write the rows as JSON here")
    args = ap.parse_args(argv)
    if min(args.kills_per_process, args.udp_bursts, args.can_bursts, args.forged_per_kind) < 0 or args.burst < 1:
        ap.error("counts must be >= 0 and --burst >= 1")
    console = table_console()
    opts = SoakOptions(duration_s=0.0, fast=args.fast, seed=args.seed, namespace=args.namespace, run_dir=args.run_dir)
    summary = Campaign(opts, console, args).run()
    print_summary(summary, console)
    rows = campaign_rows(summary.faults)
    if not args.no_configs:
        rows.append(run_config_campaign(console))
    print_table(rows, summary.records_lost, console)
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, "records_lost": summary.records_lost,
                                         "soak_passed": summary.passed}, indent=2))
    ok = summary.passed and all(r["unexpected"] == 0 for r in rows)
    console.print("[bold green]CAMPAIGN PASSED[/]" if ok else "[bold red]CAMPAIGN FAILED[/]")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
