"""Kill a critical process of the bench stack while the car accelerates, and time the reaction.

Used by `tests/test_estop_timing.py` (lock-step bound) and `tools/bench_estop.py` (lock-step and
real-time table). The kill happens once the car drives at `speed_mps` or more with the
accelerator pressed. In lock-step every process of the instance is stopped (SIGSTOP) around the
kill until the kernel has torn the process down, so simulated time stands still: the kill time is
exactly the newest record's time of the instance.
In real time it is the monotonic clock at the kill (the stack's clock too).

From the recording: the time from the kill to the latched `estop` record, to the first
`lowlevel.status` in `LowLevelMode.ESTOP_STOP`, and to the first braking command (the low level's pedal < 0, or
the motor driver's failsafe brake in `plant.truth`), and the speed the car gained after the kill.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stack_helpers import Run, pid_of, run_stack
from vilrt.msgs.enums import LowLevelMode

CRITICAL = ("plant", "lowlevel", "planner", "simlink")


@dataclass
class KillTiming:
    process: str
    t_kill_ns: int
    v_kill_mps: float
    latch_s: float  # kill -> estop record latched (nan: never)
    lowlevel_s: float  # kill -> first ego.state in ESTOP_STOP mode
    brake_s: float  # kill -> first braking command (pedal < 0 or motor-driver failsafe)
    speed_gain_mps: float  # highest plant.truth speed after the kill minus the speed at the kill
    teardown_s: float = float("nan")  # wall time from the kill until the kernel could report the death


def newest_t_ns(inst) -> int:
    """The instance's clock now: lock-step, the newest record of any topic; else monotonic."""
    if not inst.lockstep:
        return time.monotonic_ns()
    stamps = [int(rec["t_ns"]) for name in inst.topics if (rec := inst.reader(name).latest()) is not None]
    return max(stamps)


def accelerating_at(speed_mps: float):
    """`run_stack(when=...)`: the car is at `speed_mps` or faster with the accelerator pressed."""
    def when(inst) -> bool:
        truth, status = inst.reader("plant.truth").latest(), inst.reader("lowlevel.status").latest()
        return (truth is not None and status is not None and truth["v_mps"] >= speed_mps and status["pedal"] > 0.05
                and status["mode"] == LowLevelMode.NORMAL and not inst.estop()["latched"])
    return when


class TimedKill:
    """`run_stack(fault=...)`: SIGKILL `process` and remember the instance's clock at the kill."""

    def __init__(self, process: str):
        self.process = process
        self.t_kill_ns = 0
        self.teardown_s = float("nan")

    def __call__(self, inst) -> None:
        pid = pid_of(inst, self.process)
        # lock-step: every process of the instance stopped, so no turn runs and simulated time
        # stands still (with one worker the processes hand turns over without the supervisor)
        frozen = [inst.manifest.supervisor_pid, *(r.pid for r in inst.processes() if r.pid)] if inst.lockstep else []
        for other in frozen:
            os.kill(other, signal.SIGSTOP)
        try:
            for other in frozen:
                _wait_stopped(other)
            self.t_kill_ns = newest_t_ns(inst)
            killed_ns = time.monotonic_ns()
            os.kill(pid, signal.SIGKILL)
            if pid in frozen:
                os.kill(pid, signal.SIGCONT)  # a stopped process dies only once it runs again
            while not _dead(pid) and time.monotonic_ns() - killed_ns < 10e9:
                time.sleep(0.0002)
            self.teardown_s = (time.monotonic_ns() - killed_ns) * 1e-9
        finally:
            for other in frozen:
                if other != pid:
                    os.kill(other, signal.SIGCONT)


def _wait_stopped(pid: int) -> None:
    """Until `pid` is stopped by its SIGSTOP (state T), or gone."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] in ("T", "t", "Z", "X"):
                    return
        except FileNotFoundError:
            return
        time.sleep(0.0002)


def _dead(pid: int) -> bool:
    """True once `pid` is a zombie its parent can reap (or gone): the kernel tore down all its
    threads (a zombie thread-group leader is not reported to waitpid while others still exit)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            zombie = fh.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
        return zombie and len(os.listdir(f"/proc/{pid}/task")) <= 1
    except FileNotFoundError:
        return True


def _first_after(t: np.ndarray, mask: np.ndarray, t0_s: float) -> float:
    hits = t[(t >= t0_s) & mask]
    return float(hits[0] - t0_s) if len(hits) else float("nan")


def timing(run: Run, process: str, t_kill_ns: int, window_s: float = 3.0) -> KillTiming:
    t0 = t_kill_ns * 1e-9
    t_truth, v = run.times("plant.truth"), run.series("plant.truth", "v_mps")
    t_status = run.times("lowlevel.status")
    t_est, latched = run.times("estop"), run.series("estop", "latched") > 0
    lowlevel = _first_after(t_status, run.series("lowlevel.status", "mode") == LowLevelMode.ESTOP_STOP, t0)
    brake = np.fmin(_first_after(t_status, run.series("lowlevel.status", "pedal") < 0, t0),
                    _first_after(t_truth, run.series("plant.truth", "failsafe") > 0, t0))
    before, after = t_truth < t0, (t_truth > t0) & (t_truth <= t0 + window_s)
    v_kill = float(v[before][-1])
    return KillTiming(process, t_kill_ns, v_kill, _first_after(t_est, latched, t0), lowlevel, float(brake),
                      float(v[after].max() - v_kill))


def kill_while_accelerating(tmp_path: Path, namespace: str, process: str, *, fast: bool = True,
                            speed_mps: float = 8.0) -> tuple[Run, KillTiming]:
    """One bench run (lock-step unless `fast=False`) with `process` killed at `speed_mps`: us06
    reaches 8 m/s after ~18 s of its clock; real time also spends the processes' start-up."""
    seconds = 21.0 if fast else 32.0
    kill = TimedKill(process)
    run = run_stack(tmp_path, namespace, seconds, fault=kill, when=accelerating_at(speed_mps), fast=fast)
    return run, dataclasses.replace(timing(run, process, kill.t_kill_ns), teardown_s=kill.teardown_s)
