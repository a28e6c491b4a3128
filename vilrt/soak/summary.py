"""The summary of a soak run: its data (JSON-ready dataclasses) and its rich tables.

Tables: every fault with its reaction and verdict; loop statistics per process (wake latency p99
at its worst sample, overruns and cycles summed over the last sample of every pid the process had,
so what a killed pid did after its last sample is missing; restarts); memory
per process (RSS at the first sample after warm-up, at the end, the maximum, and a growth flag);
records lost (topic `lost_by_readers` counters and the recorder's `lost.*` metadata).

Growth rule (a flag, not a failure: a restart resets a process's RSS, and a short run's numbers
are noisy): end RSS > `GROWTH_FACTOR` x start RSS and more than `GROWTH_MIN_MIB` above it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from rich.console import Console
from rich.table import Table

from vilrt.formatting import value_or_dash
from vilrt.soak.schedule import WARMUP_S, Expectation, Observation, PlannedFault

GROWTH_FACTOR = 1.25
GROWTH_MIN_MIB = 20.0


@dataclass(slots=True)
class FaultResult:
    index: int
    t_s: float  # stack time of the injection
    fault: PlannedFault
    details: dict
    expected: Expectation
    observed: Observation
    problems: list[str]
    recovery_wall_s: float

    @property
    def ok(self) -> bool:
        return not self.problems

    def what(self) -> str:
        f = self.fault
        if f.target:
            return f"{f.kind} {f.target}" + (f" {f.hold_s:g} s" if f.hold_s else "")
        if f.hold_s:
            return f"{f.kind} {f.hold_s:g} s"
        return f"{f.kind} x{f.size}" if f.size else str(f.kind)

    def expected_text(self) -> str:
        e = self.expected
        parts = ["no e-stop" if e.estop is None else "e-stop: " + " / ".join(e.estop)]
        parts += [f"restart {p}" for p in e.restarts] + [f"{c} +>={n}" for c, n in e.rising]
        parts += [f"{c} +<={n}" for c, n in e.at_most]
        return "; ".join(parts)

    def progress_line(self) -> str:
        verdict = "OK" if self.ok else "UNEXPECTED: " + "; ".join(self.problems)
        return (f"[{self.t_s:8.1f} s] #{self.index:<3} {self.what():<24} -> {self.observed.describe()}  "
                f"[{verdict}] (recovered in {self.recovery_wall_s:.1f} s wall)")


@dataclass(slots=True)
class ProcessStats:
    name: str
    restarts: int
    wake_p99_max_us: float | None
    overruns: int | None
    cycles: int | None
    step_errors: int | None
    rss_mib: list[tuple[float, float]] = field(default_factory=list)  # (stack s, MiB)

    def memory(self) -> tuple[float | None, float | None, float | None]:
        """(start, end, max) RSS [MiB]; start = first sample after warm-up (else the first)."""
        if not self.rss_mib:
            return None, None, None
        after = [m for t, m in self.rss_mib if t >= WARMUP_S] or [m for _, m in self.rss_mib]
        return after[0], self.rss_mib[-1][1], max(m for _, m in self.rss_mib)

    @property
    def growth(self) -> bool:
        start, end, _ = self.memory()
        return start is not None and end > start * GROWTH_FACTOR and end - start > GROWTH_MIN_MIB


@dataclass(slots=True)
class SoakSummary:
    seed: int
    duration_s: float
    clock: str
    namespace: str
    run_dir: str
    faults: list[FaultResult]
    processes: list[ProcessStats]
    lost_by_readers: dict[str, int]
    recorder_lost: dict[str, int]
    recordings: list[dict]
    stack_exit: int | None
    error: str = ""
    warnings: list[str] = field(default_factory=list)

    @property
    def unexpected(self) -> list[FaultResult]:
        return [r for r in self.faults if not r.ok]

    @property
    def records_lost(self) -> int:
        return sum(self.lost_by_readers.values()) + sum(self.recorder_lost.values())

    @property
    def passed(self) -> bool:
        return not self.error and not self.unexpected and self.records_lost == 0

    def to_dict(self) -> dict:
        out = asdict(self)
        for row, result in zip(out["faults"], self.faults):
            row["ok"] = result.ok
        for row, proc in zip(out["processes"], self.processes):
            row["rss_start_mib"], row["rss_end_mib"], row["rss_max_mib"] = proc.memory()
            row["rss_growth"] = proc.growth
        out["records_lost"] = self.records_lost
        out["passed"] = self.passed
        return out


def fault_table(summary: SoakSummary) -> Table:
    table = Table(title=f"faults injected ({len(summary.faults)}, {len(summary.unexpected)} unexpected)")
    for col in ("#", "t s", "fault", "expected", "observed", "react s", "recovery s", "verdict"):
        table.add_column(col, justify="right" if col in ("#", "t s", "react s", "recovery s") else "left")
    for r in summary.faults:
        table.add_row(str(r.index), f"{r.t_s:.1f}", r.what(), r.expected_text(), r.observed.describe(),
                      value_or_dash(r.observed.reaction_s, ".2f"), f"{r.recovery_wall_s:.1f}",
                      "[green]OK[/]" if r.ok else "[bold red]" + "; ".join(r.problems) + "[/]")
    return table


def loop_table(summary: SoakSummary) -> Table:
    table = Table(title="loop statistics")
    for col in ("process", "cycles", "wake p99 max µs", "overruns", "step errors", "restarts"):
        table.add_column(col, justify="left" if col == "process" else "right")
    for p in summary.processes:
        if p.name == "supervisor":
            continue
        table.add_row(p.name, value_or_dash(p.cycles, "d"), value_or_dash(p.wake_p99_max_us, ".0f"), value_or_dash(p.overruns, "d"),
                      value_or_dash(p.step_errors, "d"), str(p.restarts))
    return table


def memory_table(summary: SoakSummary) -> Table:
    table = Table(title="memory (RSS MiB)")
    for col in ("process", "start", "end", "max", "samples", "growth"):
        table.add_column(col, justify="left" if col in ("process", "growth") else "right")
    for p in summary.processes:
        start, end, peak = p.memory()
        table.add_row(p.name, value_or_dash(start, ".1f"), value_or_dash(end, ".1f"), value_or_dash(peak, ".1f"), str(len(p.rss_mib)),
                      "[bold yellow]GROWTH[/]" if p.growth else "no")
    return table


def lost_table(summary: SoakSummary) -> Table:
    table = Table(title=f"records lost ({summary.records_lost})")
    for col in ("source", "topic", "lost"):
        table.add_column(col, justify="right" if col == "lost" else "left")
    for topic, n in sorted(summary.lost_by_readers.items()):
        table.add_row("lost_by_readers", topic, str(n))
    for topic, n in sorted(summary.recorder_lost.items()):
        table.add_row("recorder metadata", topic, str(n))
    if not table.row_count:
        table.add_row("-", "-", "0")
    return table


def print_summary(summary: SoakSummary, console: Console) -> None:
    for table in (fault_table(summary), loop_table(summary), memory_table(summary), lost_table(summary)):
        console.print(table)
    for rec in summary.recordings:  # cut short is not lost: every record written before the kill is read by a scan
        if not rec["closed"]:
            console.print(f"note: {rec['file']} was cut short by a killed recorder (no summary index; "
                          "`vilrt report` reads every record in it by a scan)")
    for warning in summary.warnings:
        console.print(f"[bold yellow]warning:[/] {warning}")
    if summary.error:
        console.print(f"[bold red]soak aborted:[/] {summary.error}")
    files = ", ".join(r["file"] for r in summary.recordings) or "none"
    console.print(f"soak: seed {summary.seed}, {summary.clock}, {len(summary.faults)} faults, "
                  f"{len(summary.unexpected)} unexpected, {summary.records_lost} records lost; recordings: {files}; "
                  f"summary: {summary.run_dir}/soak_summary.json")
    console.print("[bold green]SOAK PASSED[/]" if summary.passed else "[bold red]SOAK FAILED[/]")
