"""Fused lock-step: every process's loop inside the supervisor's own process, one turn after another.

``clock.lockstep_processes = "fused"`` (`vilrt start --fast --fused`). Lock-step hands out turns
one at a time in a fixed order (`vilrt.core.clock`): earliest wake time first, ties in stack table
order, the supervisor's 10 Hz records as barriers. Run as separate processes, each turn costs a
hand-over (a semaphore post, a context switch, and on a VM a cold wake of the next process's
CPU state). Fused, the supervisor calls each process's loop body directly, in the same order at
the same simulated times, so every process reads and writes exactly what it would as a process of
its own and the topics are the same byte for byte; only the hand-overs are gone.

A `FusedProcess` stands in for the OS process of one stack entry. It has the part of the
`subprocess.Popen` interface the supervisor uses (pid, poll, wait, send_signal, kill), so the
supervisor watches, e-stops and restarts it as it would a process: a body that keeps raising ends
it with status 1 (as the runner's loop does), a set-up that fails with status 2, a stop request
with 0 after its `close()`; a turn that runs longer than the process's heartbeat timeout is
interrupted and the process is killed (-SIGKILL): a watchdog thread, which looks at the turn
count every `WATCH_PERIOD_S`, sends the supervisor's thread SIGALRM, whose handler raises
`TurnOverrun` into the body (arming a timer per turn instead costs a VM two timer exits per turn,
~5 % of a fused run).

What is given up against separate processes: isolation (a crash in native code ends the whole
run; the supervisor cannot preempt a body stuck in native code: a campaign's `stall_s`
guard kills such a run from outside), per-process real-time settings
(CPU affinity, SCHED_FIFO, gc: the collector runs as in the supervisor) and per-process CPU time
from /proc (the compute time per process is in its health records and in the supervisor's log).
Logs stay per process: what is logged during a process's set-up, turns and close goes to
``<run dir>/<process>.log`` as well as to the supervisor's log (`ProcessLogs`). The soak refuses
fused processes: its faults signal process pids, and here every pid is the supervisor's.

With ``VILRT_PROFILE_DIR`` set (`tools/profile_stack.py --fused`), each process's turns run under a
cProfile of its own, saved at its end as ``<dir>/<process>-<pid>.<start>.pstats``.
"""

from __future__ import annotations

import cProfile
import logging
import os
import signal
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path
from typing import TextIO

from vilrt.config import ProcessConfig, RuntimeConfig
from vilrt.core.clock import StopFlag
from vilrt.core.loop import LoopRunner
from vilrt.core.runner import PROFILE_ENV, ProcessContext, load_factory
from vilrt.msgs.enums import LoopState
from vilrt.shm.namespace import Namespace, TopicSpec

log = logging.getLogger("vilrt.core.fused")

WATCH_PERIOD_S = 0.05  # the watchdog's look at the running turn: a hung turn is interrupted this late at most


class TurnOverrun(BaseException):
    """Raised into a fused process's body that ran past its turn's limit (not an `Exception`: the
    loop's per-cycle error handling must not swallow it)."""


class TurnClock:
    """A fused process's clock: the time of its current turn. Its host drives the loop, so it
    never sleeps."""

    __slots__ = ("stop", "turn_ns")

    def __init__(self, stop: StopFlag, turn_ns: int):
        self.stop = stop
        self.turn_ns = turn_ns

    def now_ns(self) -> int:
        return self.turn_ns

    def sleep_until(self, deadline_ns: int) -> bool:
        raise RuntimeError("a fused process's loop is driven by its host (vilrt.core.fused), it does not sleep")


class ProcessLogs(logging.Handler):
    """Copies every log record made while a fused process has the supervisor's thread (its set-up,
    its turns, its close) into that process's ``<run dir>/<process>.log``, as its own process would
    have written it; records of the supervisor's own work stay in the supervisor's log only."""

    def __init__(self, run_dir: Path):
        super().__init__()
        self.run_dir = run_dir
        self.current: str | None = None  # the process that has the thread
        self._files: dict[str, TextIO] = {}
        self.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        name = self.current
        if name is None or threading.current_thread() is not threading.main_thread():
            return
        try:
            out = self._files.get(name)
            if out is None:
                out = self._files[name] = open(self.run_dir / f"{name}.log", "a")
            out.write(self.format(record) + "\n")
            out.flush()
        except Exception:
            self.handleError(record)

    def close(self) -> None:
        for out in self._files.values():
            out.close()
        self._files = {}
        super().close()


class FusedProcess:
    """One stack entry run inside the supervisor: its loop body, its loop runner and its next wake."""

    def __init__(self, host: FusedHost, process: ProcessConfig):
        self.name = process.name
        self.pid = os.getpid()
        self.args = [process.name]  # for subprocess.TimeoutExpired
        self.returncode: int | None = None
        self.wake_ns = host.now_ns  # a (re)started process takes its first turn at the current time
        self._step = None
        self._runner: LoopRunner | None = None
        self._clock = TurnClock(StopFlag(), self.wake_ns)
        self._start = host.starts[process.name]  # how many times it was started before
        host.starts[process.name] += 1
        self._profile = cProfile.Profile() if os.environ.get(PROFILE_ENV) else None
        self._logs = host.logs
        self._compute_ns = host.compute_ns  # its loop's compute time is added at its end
        self._ctx = ProcessContext(host.runtime, process, host.ns, self._clock, host.topics, host.run_dir)
        self._logs.current = self.name
        try:
            health = self._ctx.writer(f"health.{process.name}")
            self._step = load_factory(process.entry)(self._ctx)
        except Exception:
            log.exception("%s: set-up failed", self.name)
            self._end(2)
            return
        finally:
            self._logs.current = None
        self._runner = LoopRunner(self._clock, process.period_ns, self._step, health, self._ctx.lost_records,
                                  heartbeat_cycles=process.heartbeat_cycles)
        self._runner.begin(self.wake_ns)

    def turn(self) -> None:
        """Run one cycle at its wake time. A body that kept raising ends the process with status 1."""
        runner = self._runner
        self._clock.turn_ns = self.wake_ns
        if self._profile is None:
            self.wake_ns = runner.cycle(self.wake_ns)
        else:
            self._profile.enable()
            try:
                self.wake_ns = runner.cycle(self.wake_ns)
            finally:
                self._profile.disable()
        if runner.state is LoopState.FAILED:
            self._stop(1)

    # --- the part of subprocess.Popen the supervisor uses ---------------------------------------
    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if self.returncode is None:  # nothing ends it while the supervisor waits: only a signal
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        """SIGKILL ends it at once; any other signal stops it as SIGTERM stops a process: its
        loop ends (a last heartbeat) and its body is closed, status 0."""
        if self.returncode is not None:
            return
        if sig == signal.SIGKILL:
            self._end(-signal.SIGKILL)
        else:
            self._stop(0)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    # --- its end --------------------------------------------------------------------------------
    def _stop(self, status: int) -> None:
        self._runner.finish()
        self._end(status)

    def _end(self, status: int) -> None:
        """Close what it holds (its body's `close()`, best effort after a kill) and set its status."""
        self.returncode = status
        self._logs.current = self.name
        try:
            self._close()
        finally:
            self._logs.current = None

    def _close(self) -> None:
        if self._runner is not None:
            self._compute_ns[self.name] += self._runner.stats.compute_ns_total
        if self._profile is not None:
            self._profile.dump_stats(Path(os.environ[PROFILE_ENV]) / f"{self.name}-{self.pid}.{self._start}.pstats")
        close = getattr(self._step, "close", None)
        if close is not None:
            try:
                close()
            except Exception:
                log.exception("%s: close() failed", self.name)
        self._ctx.close()


class FusedHost:
    """What fused processes share: the run's config, namespace and topics, and simulated time."""

    def __init__(self, runtime: RuntimeConfig, ns: Namespace, topics: dict[str, TopicSpec], run_dir: Path):
        self.runtime = runtime
        self.ns = ns
        self.topics = topics
        self.run_dir = run_dir
        self.now_ns = 0  # the latest turn's time
        self.turns = 0
        self.compute_ns: Counter[str] = Counter()  # per process: its loop's compute time, added at its end
        self.starts: Counter[str] = Counter()  # per process: how many times it was started
        os.environ["VILRT_NAMESPACE"] = ns.name  # the vilrt_shm CAN bench bus joins this instance
        self.logs = ProcessLogs(run_dir)
        logging.getLogger().addHandler(self.logs)
        self._limit_s = 0.0  # of the running turn; 0: none runs
        self._overrun_turn = -1  # the turn (count) the watchdog found past its limit
        self._closed = threading.Event()
        self._previous_alarm = signal.signal(signal.SIGALRM, self._on_alarm)
        self._watchdog = threading.Thread(target=self._watch, args=(threading.main_thread().ident,),
                                          name="vilrt-fused-watchdog", daemon=True)
        self._watchdog.start()

    def spawn(self, process: ProcessConfig) -> FusedProcess:
        return FusedProcess(self, process)

    def turn(self, member: FusedProcess, limit_s: float) -> bool:
        """Give `member` its turn (the caller picked it: earliest wake, ties in table order); False
        when the turn ran past `limit_s` and was interrupted (the caller kills the process)."""
        self.now_ns = max(self.now_ns, member.wake_ns)
        self.turns += 1
        try:
            self._limit_s = limit_s
            self.logs.current = member.name
            try:
                member.turn()
            finally:
                self._limit_s = 0.0
                self.logs.current = None
        except TurnOverrun:
            return False
        return True

    def compute_summary(self, simulated_ns: int) -> str:
        """Each ended process's compute (its loop's own measurement) in ms per simulated second,
        the largest first."""
        seconds = max(simulated_ns, 1) * 1e-9
        return ", ".join(f"{name} {ns * 1e-6 / seconds:.1f}" for name, ns in self.compute_ns.most_common())

    def _watch(self, main_thread: int) -> None:
        """The watchdog thread: SIGALRM to the supervisor's thread once a turn has run past its limit."""
        seen, since = -1, time.monotonic()
        while not self._closed.wait(WATCH_PERIOD_S):
            turn, now = self.turns, time.monotonic()
            if turn != seen or not self._limit_s:
                seen, since = turn, now
            elif now - since > self._limit_s and self._overrun_turn != turn:
                self._overrun_turn = turn
                signal.pthread_kill(main_thread, signal.SIGALRM)

    def _on_alarm(self, *_) -> None:
        if self._overrun_turn == self.turns and self._limit_s:  # still in the turn the watchdog found overrunning
            raise TurnOverrun

    def close(self) -> None:
        self._closed.set()
        self._watchdog.join()
        signal.signal(signal.SIGALRM, self._previous_alarm)
        logging.getLogger().removeHandler(self.logs)
        self.logs.close()
