"""The supervisor: creates the instance's topics, spawns every process, watches and restarts them.

Responsibilities, in order of a run:
1. claim the namespace (removing what a crashed instance left), create every topic of the
   table, write the manifest, spawn each enabled process as a real OS process
   (`python -m vilrt.core.runner`, its output in `<run_dir>/<process>.log`);
2. watch: exit by waitpid, silence by heartbeat age (`health.<process>.mono_ns`), publish its
   view on `sup.<process>` and the e-stop latch on `estop`, serve e-stop/reset commands, ping
   the systemd watchdog;
3. react: a non-critical process is restarted with exponential backoff (restart counter kept);
   a critical one also latches the e-stop with reason, source and time; a silent one is killed
   and handled like an exit; one that exits `MAX_START_FAILURES` times before its first heartbeat is
   given up, and the run ends when it is critical or the clock is lock-step;
4. stop on SIGINT/SIGTERM/SIGHUP (an SSH session ending), after `duration`, or when the simulation
   server reports its scenario finished (`finished` on `sim.server`: the ego drove its laps, or
   its pass of a drive cycle): latch e-stop "shutdown", give processes `shutdown_grace_s` to stop,
   kill the rest, remove every shared-memory object. In real time the vehicle computer's
   processes are stopped first, then the bench's stand-ins for the car and the world
   (`shutdown_waves`). `run()` returns True when the run was clean:
   every process stopped by itself with status 0, none was given up, no critical process was
   restarted and the e-stop latched for no fault (an operator's e-stop is not a fault). Otherwise
   `problems` says what happened.

Before anything exists, the constructor runs the pre-flight (`vilrt.core.preflight`): every entry is
resolved and every config file the processes will read is validated, or ConfigError is raised.
The fork server (`vilrt.core.forkserver`) is started just before it, so that its imports of the
same modules run beside the pre-flight's; it creates nothing (not even its log) until the first
process is asked of it, and is closed when the pre-flight fails or the namespace is taken.

In lock-step mode the supervisor also runs the `LockstepScheduler`: turns in simulated time, one
at a time (the processes hand them over among themselves between the supervisor's 10 Hz records
and come back to it when one of them died, `vilrt.core.clock`) or, with ``clock.lockstep_workers``
> 1, side by side where processes do not interact (`vilrt.core.turns`); housekeeping runs while
it waits. With
``clock.lockstep_cpu = "auto"`` the instance first claims one CPU per worker
(`vilrt.core.cpu_claim`): with one, every process inherits it; with more, the supervisor keeps the
first and each process runs on its lane's (`ProcessConfig.lane`). Simulated time stands still
while a process is being restarted, so a run does not depend on how long a restart takes on the
wall clock. A run ends before the first turn that wakes after the duration, or at the first of
the supervisor's 10 Hz records after the server reported the scenario finished: the same in every
mode. With ``clock.lockstep_processes = "fused"`` there are no child processes: the supervisor
runs every process's loop itself, in the same order (`vilrt.core.fused`), and watches, e-stops and
restarts each as it would a process.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from vilrt.analysis.provenance import use_duration
from vilrt.config import ProcessConfig, RuntimeConfig, use_runtime
from vilrt.core import faults
from vilrt.core.clock import LockstepScheduler, StopFlag
from vilrt.core.cpu_claim import CpuClaim
from vilrt.core.cpu_latency import CpuLatencyRequest
from vilrt.core.estop import CommandQueue, EstopLatch, send_reply
from vilrt.core.estop_rules import RULES, violation
from vilrt.core.forkserver import ForkedProcess, ForkServer, ForkServerError
from vilrt.core.fused import FusedHost, FusedProcess
from vilrt.core.loop import LoopStats, next_on_grid
from vilrt.core.preflight import preflight
from vilrt.core.stack import VEHICLE_COMPUTER, runtime_topics
from vilrt.core.systemd import SystemdNotifier
from vilrt.core.turns import TurnCounts, TurnPlan
from vilrt.msgs.enums import LoopState, ProcState
from vilrt.msgs.topics import ESTOP, SIM_SERVER, SUPERVISOR
from vilrt.shm.instance import InstanceLock, Manifest, write_manifest
from vilrt.shm.namespace import Namespace
from vilrt.shm.ring import RingReader, RingWriter

log = logging.getLogger("vilrt.core.supervisor")

PUBLISH_PERIOD_NS = 100_000_000  # sup.* and estop topics at 10 Hz
MAX_START_FAILURES = 3  # consecutive exits before the first heartbeat: the process cannot start


@dataclass
class Child:
    cfg: ProcessConfig
    health: RingReader
    sup: RingWriter
    log_path: Path
    popen: subprocess.Popen | ForkedProcess | FusedProcess | None = None
    state: ProcState = ProcState.STOPPED
    restarts: int = 0
    last_exit: int = 0
    started_ns: int = 0  # monotonic time of the current spawn
    heartbeat_ns: int = 0  # monotonic time of the last heartbeat of the current pid
    backoff_s: float = 0.0
    restart_at_ns: int = 0
    registered: bool = False  # lock-step: has announced its first wake time
    start_failures: int = 0  # consecutive exits before reaching RUNNING
    turn_started_ns: int = 0  # lock-step: wall time its current turn began

    @property
    def name(self) -> str:
        return self.cfg.name

    @property
    def pid(self) -> int:
        return self.popen.pid if self.popen else 0


def shutdown_waves(children: list[Child]) -> list[list[Child]]:
    """The order in which a real-time shutdown stops the processes: the vehicle computer's (those of
    the `car` profile) first, then the bench's stand-ins for the car and the world (plant,
    simserver). The serial lines, the CAN bus and the simulation link stay up until their users
    have stopped, as a car stays on while its computer shuts down (with one wave, the INS driver saw
    the plant's pty vanish and logged a lost device on every clean bench stop)."""
    computer = [c for c in children if VEHICLE_COMPUTER in c.cfg.profiles]
    stand_ins = [c for c in children if VEHICLE_COMPUTER not in c.cfg.profiles]
    return [wave for wave in (computer, stand_ins) if wave]


class Supervisor:
    def __init__(self, runtime: RuntimeConfig, *, namespace: str | None = None,
                 duration_s: float | None = None, run_dir: Path | None = None):
        self.runtime = runtime
        self.ns = Namespace(namespace or runtime.instance.namespace)
        self.duration_ns = None if duration_s is None else round(duration_s * 1e9)
        self.processes = runtime.enabled_processes()
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.run_dir = (run_dir or Path(os.environ.get("VILRT_RUN_DIR", "runs"))) / f"{stamp}-{self.ns.name}"
        # the fork server imports the processes' modules while the pre-flight imports them here
        # (on two CPUs at once); it creates nothing before its first request. Its processes inherit
        # its environment: this run's sub-config directory and overrides (set again by the pre-flight)
        use_runtime(runtime)
        use_duration(duration_s)  # for the recording's provenance
        self.lockstep = runtime.clock.mode == "lockstep"
        self.fused = self.lockstep and runtime.clock.lockstep_processes == "fused"
        self._fork_server: ForkServer | None = (self._start_fork_server() if runtime.supervisor.fork_server and not self.fused
                                                else None)
        try:
            preflight(runtime)
        except BaseException:
            self._close_fork_server()
            raise
        self.stop = StopFlag()
        self.stop_reason = ""
        self.problems: list[str] = []  # why the run was not clean (filled at shutdown)
        self._fault_latches: list[str] = []  # reasons of the e-stop latches for faults
        self.children: list[Child] = []
        self._lock = InstanceLock(self.ns)
        self._systemd = SystemdNotifier()
        self._next_publish_ns = 0
        self._rules_armed_ns: int | None = None  # clock time from which the e-stop rules apply
        self._rule_readers: list = []
        self._sim_server: RingReader | None = None  # `finished` ends the run (when simserver runs)
        self.estop: EstopLatch
        self._commands: CommandQueue
        self._scheduler: LockstepScheduler | None = None  # lock-step, separate processes
        self._host: FusedHost | None = None  # lock-step, fused processes
        self._turn_plan: TurnPlan | None = None  # lock-step: who may take turns side by side
        self.turns = TurnCounts()
        self.cpu_claim: CpuClaim | None = None  # lock-step: the CPUs the instance runs on
        self.cpu_latency: CpuLatencyRequest | None = None  # real time: idle CPUs kept in shallow idle states
        self.housekeeping_stats = LoopStats(window=4096)  # real time: wake latency and duration of each check
        self._child_signalled = True  # SIGCHLD seen since the children were last polled
        self._turns_began: float | None = None  # lock-step: monotonic time of the first turn (the speed line)

    # --- clock used for the supervisor's own records -----------------------------------------
    def now_ns(self) -> int:
        if self._host:
            return self._host.now_ns
        return self._scheduler.now_ns if self._scheduler else time.monotonic_ns()

    # --- set-up ------------------------------------------------------------------------------
    def start(self) -> None:
        try:
            self._lock.acquire()
        except BaseException:  # the namespace is taken: nothing of this instance runs
            self._close_fork_server()
            raise
        if self._lock.removed_stale:
            log.warning("removed %d stale objects of a crashed instance '%s': %s", len(self._lock.removed_stale),
                        self.ns.name, ", ".join(os.path.basename(p) for p in self._lock.removed_stale))
        try:
            self._create()
        except BaseException:
            self._release()
            raise

    def _create(self) -> None:
        table = runtime_topics(self.runtime)
        for spec in table.values():
            self.ns.create(spec)
        faults.create(self.ns)
        self.estop = EstopLatch(self.ns.writer(ESTOP))
        self._commands = CommandQueue(self.ns)
        if self.lockstep:
            workers = self.runtime.clock.lockstep_workers
            if self.runtime.clock.lockstep_cpu == "auto":
                self.cpu_claim = CpuClaim(count=workers)
                if self.cpu_claim.cpus:
                    log.info("lock-step: the instance runs on CPU %s", ", ".join(map(str, self.cpu_claim.cpus)))
            if self.fused:
                self._host = FusedHost(self.runtime, self.ns, table, self.run_dir)
                log.info("lock-step: every process runs fused in the supervisor's process (pid %d)", os.getpid())
            else:
                self._scheduler = LockstepScheduler(self.ns, [p.name for p in self.processes], workers)
                self._turn_plan = TurnPlan.of(self.processes, table)
                if workers > 1:
                    log.info("lock-step: up to %d turns side by side; processes that may: %s", workers,
                             ", ".join(f"{a}|{b}" for a, b in self._turn_plan.side_by_side()) or "none")
            # every process runs from simulated time 0: arm the rules deterministically
            self._rules_armed_ns = round(self.runtime.experiment.stale_grace_s * 1e9)
        else:
            self._request_cpu_latency()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        writers = {p.name for p in self.processes}
        self._rule_readers = [(rule, self.ns.reader(table[rule.topic])) for rule in RULES
                              if rule.topic in table and table[rule.topic].writer in writers]
        if SIM_SERVER.name in table and table[SIM_SERVER.name].writer in writers:
            self._sim_server = self.ns.reader(table[SIM_SERVER.name])
        for p in self.processes:
            self.children.append(Child(p, self.ns.reader(table[f"health.{p.name}"]),
                                       self.ns.writer(table[f"sup.{p.name}"]), self.run_dir / f"{p.name}.log"))
        write_manifest(self.ns, Manifest(self.ns.name, os.getpid(), self.runtime.source, self.runtime.clock.mode,
                                         time.time_ns(), self.runtime.stack, tuple((p.name, p.rate_hz) for p in self.processes),
                                         tuple(table)))
        self.estop.publish(self.now_ns())
        if self._fork_server is not None:
            log.info("started the fork server (pid %d)", self._fork_server.pid)
            if self.cpu_claim is not None and self.cpu_claim.cpus:  # started before the claim: onto its CPUs
                os.sched_setaffinity(self._fork_server.pid, set(self.cpu_claim.cpus))
        if self._lanes():  # the fork server keeps every claimed CPU; the supervisor takes lane 0's
            os.sched_setaffinity(0, {self.cpu_claim.cpus[0]})
        for child in self.children:
            self._spawn(child)

    def _request_cpu_latency(self) -> None:
        """Real time: hold `supervisor.cpu_latency_us` for the run (`vilrt.core.cpu_latency`)."""
        latency_us = self.runtime.supervisor.cpu_latency_us
        if latency_us < 0:
            return
        try:
            self.cpu_latency = CpuLatencyRequest(latency_us)
        except OSError as exc:
            log.warning("real time: cannot hold the CPU latency at %d us (%s); idle CPUs may sleep deeply and start "
                        "each cycle cold (supervisor.cpu_latency_us = -1 silences this)", latency_us, exc)
            return
        log.info("real time: CPU latency held at %d us for the run (idle CPUs stay in shallow idle states)", latency_us)

    def _start_fork_server(self) -> ForkServer | None:
        modules = sorted({p.entry.partition(":")[0] for p in self.processes})
        try:
            return ForkServer.start(self.ns.name, modules, self.run_dir / "forkserver.log")
        except OSError as exc:
            log.warning("fork server did not start (%s): every process starts a fresh interpreter", exc)
            return None

    def _close_fork_server(self) -> None:
        if self._fork_server is not None:
            self._fork_server.close()
            self._fork_server = None

    def _spawn(self, child: Child) -> None:
        if self._scheduler:
            self._scheduler.reset_process(child.name)
            child.registered = False
        args = ["--namespace", self.ns.name, "--config", self.runtime.source, "--process", child.name,
                "--clock", self.runtime.clock.mode, "--run-dir", str(self.run_dir)]
        for override in self.runtime.overrides:
            args += ["--set", override]
        if lanes := self._lanes():
            args += ["--cpu", str(lanes[child.cfg.lane % len(lanes)])]
        if self._host:
            child.popen = self._host.spawn(child.cfg)
            child.registered = child.popen.poll() is None  # its first turn is at the current time
        else:
            child.popen = self._start_process(args, child.log_path)
        if self._scheduler:
            self._scheduler.set_pid(child.name, child.pid)
        child.state = ProcState.STARTING
        child.started_ns = time.monotonic_ns()
        child.heartbeat_ns = 0
        log.info("started %s (pid %d)", child.name, child.pid)

    def _lanes(self) -> tuple[int, ...]:
        """Lock-step with several workers on claimed CPUs: the CPU of each lane (`ProcessConfig.lane`)."""
        claim = self.cpu_claim
        return claim.cpus if claim is not None and len(claim.cpus) > 1 and self.runtime.clock.lockstep_workers > 1 else ()

    def _start_process(self, args: list[str], log_path: Path) -> subprocess.Popen | ForkedProcess:
        """`vilrt.core.runner ARGS`: forked from the fork server when there is one, else a fresh interpreter."""
        if self._fork_server is not None:
            try:
                return self._fork_server.spawn(args, log_path)
            except ForkServerError as exc:
                log.warning("%s: every process starts a fresh interpreter from now on (log: %s)", exc,
                            self.run_dir / "forkserver.log")
                self._close_fork_server()
        # -P: the working directory is not put on sys.path, so a child runs this installation's
        # vilrt even when started from a directory that holds another checkout's vilrt/ (the fork
        # server is started with -P too)
        cmd = [sys.executable, "-P", "-m", "vilrt.core.runner", *args]
        with open(log_path, "ab") as out:
            return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)

    # --- main loop ---------------------------------------------------------------------------

    def _on_sigchld(self, *_) -> None:
        """A child stopped, continued or exited: the lock-step loop polls the children before its
        next turn (it wakes the real-time wait through the wakeup fd in any case)."""
        self._child_signalled = True

    def run(self) -> bool:
        """Supervise until stopped or the duration elapsed; returns True on a clean shutdown."""
        previous = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        previous[signal.SIGCHLD] = signal.signal(signal.SIGCHLD, self._on_sigchld)
        wake_r, wake_w = os.pipe()
        for fd in (wake_r, wake_w):
            os.set_blocking(fd, False)
        previous_wake = signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
        self._wake_fd = wake_r
        try:
            self._systemd.notify("READY=1")
            if self._host:
                self._run_fused()
            elif self._scheduler:
                self._run_lockstep()
            else:
                self._run_realtime()
        finally:
            clean = self._shutdown()
            for s, handler in previous.items():
                signal.signal(s, handler)
            signal.set_wakeup_fd(previous_wake)
            os.close(wake_r)
            os.close(wake_w)
        return clean

    def _on_signal(self, signum: int, _frame) -> None:
        self.request_stop(f"signal {signal.Signals(signum).name}")

    def request_stop(self, reason: str) -> None:
        if not self.stop.is_set:
            self.stop_reason = reason
        self.stop.set()

    def _run_realtime(self) -> None:
        period = round(self.runtime.supervisor.check_period_s * 1e9)
        t_end = None if self.duration_ns is None else time.monotonic_ns() + self.duration_ns
        next_check = time.monotonic_ns()
        on_grid = True  # this check is the regular one of `next_check` (not an extra one for a signal)
        while not self.stop.is_set:
            t0 = time.monotonic_ns()
            self.housekeeping()
            if on_grid:
                self.housekeeping_stats.add(t0 - next_check, time.monotonic_ns() - t0)
            if self._scenario_finished():
                break
            if t_end is not None and time.monotonic_ns() >= t_end:
                self.request_stop("duration elapsed")
                break
            next_check += period
            delay = next_check - time.monotonic_ns()
            on_grid = True
            if delay > 0:
                if self._wait_signal(delay * 1e-9):
                    next_check -= period  # an extra check now; the regular one stays on its grid
                    on_grid = False
            else:
                next_check = time.monotonic_ns()

    def _wait_signal(self, timeout_s: float) -> bool:
        """Sleep up to `timeout_s`, less when a signal arrives (True): a child's exit (SIGCHLD) is
        handled at once instead of at the next check period, so its e-stop latch is not delayed."""
        if not select.select([self._wake_fd], [], [], timeout_s)[0]:
            return False
        try:
            while os.read(self._wake_fd, 512):
                pass
        except BlockingIOError:
            pass
        return True

    def _run_lockstep(self) -> None:
        """Hand out turns in simulated time: one at a time, or side by side where processes do not
        interact (`vilrt.core.turns`), with the supervisor's records as barriers."""
        sched, plan = self._scheduler, self._turn_plan
        assert sched is not None and plan is not None
        housekeeping_period = round(self.runtime.supervisor.check_period_s * 1e9)
        next_housekeeping = 0
        end_ns = None if self.duration_ns is None else self.duration_ns + 1  # no turn wakes after the duration
        running: dict[int, Child] = {}  # by table index: the processes whose turn runs
        active: tuple[int, ...] | None = None  # who takes turns; None: to be looked at again (states changed)
        self._await_registrations()
        self._turns_began = time.monotonic()
        while not self.stop.is_set:
            wall = time.monotonic_ns()
            if wall >= next_housekeeping:
                self.housekeeping()
                next_housekeeping = wall + housekeeping_period
                active = None
            if self._child_signalled:  # a death latches before the next turn, not a housekeeping later
                self._child_signalled = False
                for child in self.children:
                    self._check_exit(child)
                self._drop_ended(running)
                active = None
            if self.stop.is_set:  # a process was given up: the run ends before another turn
                break
            if active is None:
                if any(c.state is ProcState.BACKOFF or (c.state is ProcState.STARTING and not c.registered)
                       for c in self.children):
                    # a restart takes no simulated time: the world waits for the process to be back
                    if running:
                        self._await_turns(running)
                    else:
                        time.sleep(self.runtime.supervisor.check_period_s)
                    continue
                active = tuple(i for i, c in enumerate(self.children)
                               if c.registered and c.state in (ProcState.STARTING, ProcState.RUNNING))
                active_mask = sum(1 << i for i in active)
            wakes = sched.wakes_ns()
            pending = sorted((wakes[i], i) for i in active if i not in running)
            if not running:
                if not pending:
                    time.sleep(self.runtime.supervisor.check_period_s)
                    continue
                if self._run_ends_at(pending[0][0], end_ns):
                    break
            before = self._next_publish_ns if end_ns is None else min(self._next_publish_ns, end_ns)
            busy = sum(1 << i for i in running)
            for i in plan.startable(pending, busy, sched.workers - len(running), before):
                child = self.children[i]
                child.turn_started_ns = wall
                if sched.workers == 1:  # the processes hand over the turns up to the barrier
                    sched.chain(before, active_mask)
                sched.give_turn(child.name)
                self.turns.given += 1
                self.turns.beside += bool(running)
                running[i] = child
            if running and not self._await_turns(running):
                active = None

    def _run_fused(self) -> None:
        """Give the fused processes their turns in the lock-step order (earliest wake, ties in table
        order; `vilrt.core.fused`), with the supervisor's records as barriers and housekeeping on
        the wall clock between turns."""
        host = self._host
        assert host is not None
        sup = self.runtime.supervisor
        housekeeping_period = round(sup.check_period_s * 1e9)
        next_housekeeping = 0
        end_ns = None if self.duration_ns is None else self.duration_ns + 1  # no turn wakes after the duration
        limits = [c.cfg.heartbeat_timeout_ns(sup) * 1e-9 for c in self.children]
        turns: list[tuple[FusedProcess, float, Child]] = []  # who takes turns; empty: to be looked at again
        monotonic_ns = time.monotonic_ns
        self._turns_began = time.monotonic()
        while not self.stop.is_set:
            if monotonic_ns() >= next_housekeeping:
                self.housekeeping()
                next_housekeeping = monotonic_ns() + housekeeping_period
                turns = []
            if not turns:
                for child in self.children:  # a set-up that failed at a restart is an exit before any turn
                    self._check_exit(child)
                if self.stop.is_set:  # one given up: the run ends here
                    break
                if any(c.state is ProcState.BACKOFF for c in self.children):
                    time.sleep(sup.check_period_s)  # a restart takes no simulated time
                    continue
                turns = [(c.popen, limit, c) for c, limit in zip(self.children, limits)
                         if c.registered and c.state in (ProcState.STARTING, ProcState.RUNNING)]
                if not turns:
                    time.sleep(sup.check_period_s)
                    continue
            member, limit, child = turns[0]
            for entry in turns:  # the earliest wake; ties: the first in table order
                if entry[0].wake_ns < member.wake_ns:
                    member, limit, child = entry
            if self._run_ends_at(member.wake_ns, end_ns):
                break
            if not host.turn(member, limit):
                self._on_silent(child, f"did not finish its lock-step turn within {limit:g} s")
            if member.returncode is not None:
                self._check_exit(child)
                turns = []

    def _run_ends_at(self, first_ns: int, end_ns: int | None) -> bool:
        """Lock-step, no turn running, the next one waking at `first_ns`: the supervisor's records
        up to it (the barrier: every earlier turn has ended). True when the run ends there: the
        scenario finished, or the turn would wake after the duration (`end_ns`)."""
        if first_ns >= self._next_publish_ns:
            self._publish_until(first_ns)
            if self._scenario_finished():
                return True
        if end_ns is not None and first_ns >= end_ns:
            self.request_stop("duration elapsed")
            return True
        return False

    def _scenario_finished(self) -> bool:
        """Request the stop when the simulation server reports the scenario finished."""
        rec = self._sim_server.latest() if self._sim_server is not None else None
        if rec is None or not rec["finished"]:
            return False
        self.request_stop("scenario finished")
        return True

    def _await_registrations(self) -> None:
        """Lock-step: wait until every spawned process announced its first wake time."""
        for child in self.children:
            while not self.stop.is_set and not child.registered and child.state is ProcState.STARTING:
                self._poll_registration(child, timeout_s=0.05)
                self._check_exit(child)
                self._check_silence(child, time.monotonic_ns())

    def _poll_registration(self, child: Child, timeout_s: float) -> None:
        assert self._scheduler is not None
        if self._scheduler.wait_done(child.name, timeout_s):
            child.registered = True

    def _await_turns(self, running: dict[int, Child]) -> bool:
        """Wait until at least one running turn has ended (the process finished it, died or was
        silent too long) and take the ended ones out of `running`. False when it had to look at
        the processes meanwhile (their states may have changed)."""
        sched = self._scheduler
        assert sched is not None
        if sched.workers == 1:
            return self._await_chain(running)
        quiet = True
        while running:
            if sched.wait_ended(0.02):
                ended = [i for i, child in running.items() if sched.wait_done(child.name, 0)]
                for i in ended:
                    del running[i]
                if ended:
                    return quiet
                continue  # the post of a turn taken before
            quiet = False
            now = time.monotonic_ns()
            for i, child in list(running.items()):
                self._check_exit(child)
                if child.state in (ProcState.STARTING, ProcState.RUNNING) and \
                        now - child.turn_started_ns > child.cfg.heartbeat_timeout_ns(self.runtime.supervisor):
                    self._on_silent(child, "did not finish its lock-step turn")
            self._drop_ended(running)
            if self.stop.is_set:
                return False
            self.housekeeping()
        return False

    def _await_chain(self, running: dict[int, Child]) -> bool:
        """One worker: wait until the processes hand the turn back, or until the process whose turn
        it is died or was silent too long (then nobody runs). False when it had to look at the
        processes meanwhile (their states may have changed)."""
        sched = self._scheduler
        assert sched is not None
        seen, since = sched.handovers(), time.monotonic_ns()
        quiet = True
        while True:
            if sched.wait_handback(0.02):
                running.clear()
                # handed back at a barrier, or because a process died: that one latches before the next turn
                states = [c.state for c in self.children]
                for child in self.children:
                    self._check_exit(child)
                return quiet and states == [c.state for c in self.children]
            quiet = False
            now = time.monotonic_ns()
            for child in self.children:
                self._check_exit(child)
            alive = [c.registered and c.state in (ProcState.STARTING, ProcState.RUNNING) for c in self.children]
            if not all(alive):  # the turn comes back at the next hand-over, never to a dead process
                sched.chain(0, sum(1 << i for i, ok in enumerate(alive) if ok))
            if (turns := sched.handovers()) != seen:
                seen, since = turns, now
            runner = sched.runner()
            if runner is not None:
                child = self.children[runner]
                if alive[runner] and now - since > child.cfg.heartbeat_timeout_ns(self.runtime.supervisor):
                    self._on_silent(child, "did not finish its lock-step turn")
                if child.state not in (ProcState.STARTING, ProcState.RUNNING):  # the chain broke at it
                    running.clear()
                    return False
            if self.stop.is_set:
                return False
            self.housekeeping()

    @staticmethod
    def _drop_ended(running: dict[int, Child]) -> None:
        """Take the processes that died or were killed during their turn out of `running`."""
        for i in [i for i, c in running.items() if c.popen is None or c.state not in (ProcState.STARTING, ProcState.RUNNING)]:
            del running[i]

    def _publish_until(self, sim_ns: int) -> None:
        """Lock-step: publish the supervisor's 10 Hz records at their simulated times."""
        while self._next_publish_ns <= sim_ns:
            self._publish(self._next_publish_ns)
            self._next_publish_ns += PUBLISH_PERIOD_NS

    # --- housekeeping ------------------------------------------------------------------------
    def housekeeping(self) -> None:
        now = time.monotonic_ns()
        for cmd in self._commands.poll():
            self._handle_command(cmd)
        for child in self.children:
            self._check_exit(child)
            self._check_heartbeat(child, now)
            self._check_silence(child, now)
            if child.state is ProcState.BACKOFF and now >= child.restart_at_ns and not self.stop.is_set:
                child.restarts += 1
                self._spawn(child)
            if self._scheduler and child.state is ProcState.STARTING and not child.registered:
                self._poll_registration(child, timeout_s=0)
        if not self.lockstep and now >= self._next_publish_ns:
            self._publish(now)
            # on the grid: 10 Hz, not one period plus each check's lateness (the topics ran at 9 Hz)
            self._next_publish_ns, _ = next_on_grid(self._next_publish_ns, now, PUBLISH_PERIOD_NS)
        self._systemd.ping_watchdog()

    def _publish(self, t_ns: int) -> None:
        now = time.monotonic_ns()
        for child in self.children:
            r = child.sup.fields
            r.t_ns, r.pid, r.state, r.restarts, r.last_exit = t_ns, child.pid, child.state, child.restarts, child.last_exit
            r.heartbeat_age_ms = (now - child.heartbeat_ns) * 1e-6 if child.heartbeat_ns else -1.0
            child.sup.publish()
        self._check_rules(t_ns)
        self.estop.publish(t_ns)

    def _check_rules(self, now_ns: int) -> None:
        """Latch the e-stop on the first broken topic rule: a rule `from_start` from the first check,
        the others after the start-up grace (`vilrt.core.estop_rules`)."""
        if self._rules_armed_ns is None and all(c.state is ProcState.RUNNING for c in self.children):
            self._rules_armed_ns = now_ns + round(self.runtime.experiment.stale_grace_s * 1e9)
        if self.estop.latched:
            return
        armed = self._rules_armed_ns is not None and now_ns >= self._rules_armed_ns
        for rule, reader in self._rule_readers:
            if not (armed or rule.from_start):
                continue
            reason = violation(rule, reader.latest(), now_ns, self.runtime.experiment)
            if reason is not None:
                self._latch_fault(reason, "rules", now_ns)
                return

    def _check_heartbeat(self, child: Child, now: int) -> None:
        if child.state not in (ProcState.STARTING, ProcState.RUNNING):
            return
        rec = child.health.latest()
        if rec is None or int(rec["pid"]) != child.pid:
            return
        child.heartbeat_ns = int(rec["mono_ns"])
        if child.state is ProcState.STARTING and int(rec["state"]) == LoopState.RUNNING:
            child.state = ProcState.RUNNING
            child.start_failures = 0
            log.info("%s is running", child.name)

    def _check_silence(self, child: Child, now: int) -> None:
        if child.state is ProcState.STARTING and not child.heartbeat_ns:
            if now - child.started_ns > round(child.cfg.startup_timeout_s * 1e9) and not self._in_turn(child):
                self._on_silent(child, f"sent no heartbeat within {child.cfg.startup_timeout_s:g} s of start")
        elif child.state is ProcState.RUNNING and not self.lockstep:
            age = now - child.heartbeat_ns
            if age > child.cfg.heartbeat_timeout_ns(self.runtime.supervisor):
                self._on_silent(child, f"heartbeat silent for {age / 1e6:.0f} ms")

    def _in_turn(self, child: Child) -> bool:
        return self.lockstep and child.registered

    def _on_silent(self, child: Child, why: str) -> None:
        log.error("%s %s: killing it", child.name, why)
        if child.cfg.critical:
            self._latch_fault(f"{child.name} {why}", SUPERVISOR, self.now_ns())
        if child.popen is not None:
            child.popen.kill()
            child.popen.wait()
            self._on_exit(child, child.popen.returncode)

    def _check_exit(self, child: Child) -> None:
        if child.popen is None or child.state not in (ProcState.STARTING, ProcState.RUNNING):
            return
        rc = child.popen.poll()
        if rc is not None:
            self._on_exit(child, rc)

    def _on_exit(self, child: Child, rc: int) -> None:
        child.last_exit = rc
        child.popen = None
        if self._scheduler:
            self._scheduler.set_pid(child.name, 0)
        child.registered = False
        if self.stop.is_set:
            child.state = ProcState.STOPPED
            return
        how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exited with status {rc}"
        log.error("%s %s (log: %s)", child.name, how, child.log_path)
        if child.cfg.critical:
            self._latch_fault(f"critical process {child.name} {how}", SUPERVISOR, self.now_ns())
        elif not child.cfg.resumes and child.state is ProcState.RUNNING:
            self._latch_fault(f"{child.name} {how}: a restart starts its state over (the run is void from here)",
                              SUPERVISOR, self.now_ns())
        if child.state is ProcState.STARTING:
            child.start_failures += 1
        if child.start_failures >= MAX_START_FAILURES:
            child.state = ProcState.FAILED
            log.error("%s failed to start %d times in a row: giving up (see %s)", child.name,
                      child.start_failures, child.log_path)
            # lock-step: simulated time waits for restarts, a run cannot go on without it; real time:
            # a critical process given up stays dead (under systemd, with no duration, for ever)
            if self.lockstep or child.cfg.critical:
                self.request_stop(f"{child.name} cannot start")
            return
        if child.cfg.restart == "always":
            sup = self.runtime.supervisor
            ran_ns = time.monotonic_ns() - child.started_ns
            if ran_ns > sup.restart_backoff_reset_s * 1e9 or child.backoff_s == 0:
                child.backoff_s = sup.restart_backoff_initial_s
            else:
                child.backoff_s = min(child.backoff_s * 2, sup.restart_backoff_max_s)
            child.restart_at_ns = time.monotonic_ns() + round(child.backoff_s * 1e9)
            child.state = ProcState.BACKOFF
            log.info("restarting %s in %.1f s", child.name, child.backoff_s)
        else:
            child.state = ProcState.FAILED

    def _latch_fault(self, reason: str, source: str, now_ns: int) -> None:
        """Latch the e-stop for a fault (not an operator's request); the run is then not clean."""
        if self.estop.latch(reason, source, now_ns):
            self._fault_latches.append(reason)

    def _handle_command(self, cmd: dict) -> None:
        source = str(cmd.get("source", "operator"))[:32]
        if cmd["cmd"] == "estop":
            self.estop.latch(str(cmd.get("reason", "operator e-stop"))[:160], source, self.now_ns())
            return
        if cmd["cmd"] == "stop":
            self.request_stop(str(cmd.get("reason", f"stop requested by {source}"))[:160])
            return
        blocking = [c.name for c in self.children if c.cfg.critical and c.state is not ProcState.RUNNING]
        if blocking:
            refusal = f"critical processes not running: {', '.join(blocking)}"
            log.warning("e-stop reset by %s refused: %s", source, refusal)
        else:
            self.estop.reset(self.now_ns(), source)
        if isinstance(cmd.get("reply"), int):
            send_reply(self.ns, cmd["reply"], {"ok": False, "reason": refusal} if blocking else {"ok": True})

    # --- shutdown ----------------------------------------------------------------------------
    def _shutdown(self) -> bool:
        reason = self.stop_reason or "supervisor exiting"
        self.stop.set()
        self._systemd.notify("STOPPING=1")
        if self._turns_began is not None:  # before the processes stop: the turns' wall time only
            wall_s, simulated_s = time.monotonic() - self._turns_began, self.now_ns() * 1e-9
            log.info("lock-step: %.1f simulated s in %.1f s wall, %.1fx real time", simulated_s, wall_s,
                     simulated_s / max(wall_s, 1e-9))
        if not self.estop.latched:
            self.estop.latch(f"shutdown: {reason}", SUPERVISOR, self.now_ns(), fault=False)
        if self._scheduler:  # processes wake up, see the stop flag and leave their loops
            self._scheduler.stop_all()
            self._wait_stopped(self.children)
        else:
            for wave in shutdown_waves(self.children):
                for child in wave:
                    if child.popen is not None and child.popen.poll() is None:
                        child.popen.send_signal(signal.SIGTERM)
                self._wait_stopped(wave)
        self.problems += self._run_problems()
        self._release()
        for problem in self.problems:
            log.error("run not clean: %s", problem)
        if self.housekeeping_stats.cycles:
            s = self.housekeeping_stats.summary()
            log.info("housekeeping wake latency p50 %.0f us, p99 %.0f us, max %.0f us (last %d of %d checks)",
                     s["wake_p50_us"], s["wake_p99_us"], s["wake_max_us"],
                     min(self.housekeeping_stats.cycles, self.housekeeping_stats.window), self.housekeeping_stats.cycles)
        if self._host:
            log.info("lock-step: %d turns of fused processes; compute per process (ms per simulated s): %s",
                     self._host.turns, self._host.compute_summary(self.now_ns()))
        if self.turns.given:
            handed = self._scheduler.handovers() if self._scheduler else 0
            log.info("lock-step: %d turns, %d of them begun beside another's, %d handed over by the processes",
                     self.turns.given + handed, self.turns.beside, handed)
        log.info("stopped (%s), shutdown %s", reason, "NOT clean" if self.problems else "clean")
        return not self.problems

    def _wait_stopped(self, children: list[Child]) -> None:
        """Wait up to `shutdown_grace_s` for `children` to exit (SIGKILL after it), noting each exit."""
        deadline = time.monotonic() + self.runtime.supervisor.shutdown_grace_s
        for child in children:
            if child.popen is None:
                continue
            try:
                rc = child.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.error("%s did not stop within %.1f s: killing it", child.name, self.runtime.supervisor.shutdown_grace_s)
                child.popen.kill()
                rc = child.popen.wait()
            if rc != 0:
                self.problems.append(f"{child.name} stopped with status {rc}")
            child.last_exit, child.popen, child.state = rc, None, ProcState.STOPPED

    def _run_problems(self) -> list[str]:
        """What happened during the run that an operator must hear of: given-up processes,
        restarts of critical processes, e-stop latches for faults."""
        problems = []
        failed = [c.name for c in self.children if c.state is ProcState.FAILED]
        if failed:
            problems.append(f"processes that could not be kept running: {', '.join(failed)}")
        for child in self.children:
            if child.cfg.critical and child.restarts:
                problems.append(f"critical process {child.name} was restarted {child.restarts} time(s)")
        if self._fault_latches:
            problems.append(f"e-stop latched {len(self._fault_latches)} time(s) for faults, first: {self._fault_latches[0]}")
        return problems

    def _release(self) -> None:
        self._close_fork_server()
        for child in self.children:
            child.health.close()
            child.sup.close()
        for _, reader in self._rule_readers:
            reader.close()
        if self._sim_server is not None:
            self._sim_server.close()
        if self._scheduler:
            self._scheduler.close()
        if self._host:
            self._host.close()
        if self.cpu_claim is not None:
            self.cpu_claim.release()
        if self.cpu_latency is not None:
            self.cpu_latency.close()
        commands = getattr(self, "_commands", None)
        if commands is not None:
            commands.close()
        self._lock.release()
