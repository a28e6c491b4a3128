"""Run the whole bench stack (`vilrt start --fast`) from a test, inject a fault, read the recording."""

import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from instance_helpers import attach, child_env, wait_for
from vilrt.analysis.recording import read_messages, recordings_in
from vilrt.core.faults import Fault, FaultSwitches


DEFAULT_DRIVE_S = 130.0  # conftest's default_drive; the pedal maps need the US06's second half


@dataclass
class Run:
    returncode: int
    output: str
    topics: dict[str, list[dict]] = field(default_factory=dict)
    recordings: list[Path] = field(default_factory=list)

    def series(self, topic: str, name: str) -> np.ndarray:
        return np.array([np.nan if r[name] is None else r[name] for r in self.topics.get(topic, [])], dtype=float)

    def times(self, topic: str) -> np.ndarray:
        return np.array([r["t_ns"] for r in self.topics.get(topic, [])], dtype=float) * 1e-9

    def estops(self) -> list[dict]:
        """Every distinct latch seen on the estop topic (shutdown excluded)."""
        seen, out = set(), []
        for r in self.topics.get("estop", []):
            key = (r["latch_count"], r["reason"])
            if r["latched"] and key not in seen and not r["reason"].startswith("shutdown"):
                seen.add(key)
                out.append(r)
        return out


def run_stack(tmp_path: Path, namespace: str, seconds: float, *overrides: str, fault=None, fault_at_s: float = 0.0,
              config: Path | None = None, runs: str = "runs", when=None, fast: bool = True) -> Run:
    """Run the default bench stack (or `config`) for `seconds` (lock-step: simulated seconds;
    `fast=False`: real time); `fault(inst)` is called once `when(inst)` holds (default: the simulated
    clock passed `fault_at_s`). Returns the run with all recordings (of `tmp_path / runs`) read."""
    args = [sys.executable, "-m", "vilrt.ops.cli", "start", *(["--fast"] if fast else []), "--no-dashboard",
            "--namespace", namespace, "--duration", str(seconds), "--run-dir", str(tmp_path / runs)]
    if config is not None:
        args += ["--config", str(config)]
    for o in overrides:
        args += ["--set", o]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_env())
    try:
        if fault is not None:
            inst = attach(namespace, proc, timeout_s=60)
            ego = inst.reader("ego.state")

            def sim_time_reached(_inst):
                rec = ego.latest()
                return rec is not None and rec["t_ns"] * 1e-9 >= fault_at_s

            def ready():
                if proc.poll() is not None:
                    raise AssertionError(f"stack exited before the fault:\n{proc.stdout.read()}")
                return (when or sim_time_reached)(inst)

            wait_for(ready, 120, "the fault's moment")
            fault(inst)
            inst.close()
        out, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=30)
    run = Run(proc.returncode, out)
    run.recordings = [r for d in sorted((tmp_path / runs).iterdir()) if d.is_dir() for r in recordings_in(d)]
    for path in run.recordings:
        for topic, _, rec in read_messages(path):
            run.topics.setdefault(topic, []).append(rec)
    for topic, recs in run.topics.items():
        if len(run.recordings) > 1:  # a restarted recorder re-records what its ring still held
            recs = list({json.dumps(r, sort_keys=True): r for r in recs}.values())
        run.topics[topic] = sorted(recs, key=lambda r: r["t_ns"])
    return run


def pid_of(inst, process: str) -> int:
    return next(r.pid for r in inst.processes() if r.name == process)


def kill(process: str):
    return lambda inst: os.kill(pid_of(inst, process), signal.SIGKILL)


def stall(process: str):
    return lambda inst: os.kill(pid_of(inst, process), signal.SIGSTOP)


def switch(fault: Fault):
    return lambda inst: FaultSwitches(inst.ns).set(fault)
