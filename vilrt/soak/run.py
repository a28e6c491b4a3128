"""`vilrt soak`: the hardware-free stack for a long run with randomized fault injection.

    vilrt soak [--duration 1h|30m|600s] [--fast] [--seed N] [--fault-interval S] [--namespace N] [--run-dir D]

It starts the default bench stack as a child `vilrt start --no-dashboard` process, attaches to
it through shared memory like any operator tool, and on a seeded schedule (`vilrt.soak.schedule`)
injects faults: kill -9, stalls, pauses, link and bus outages, NaN sensors, bursts of bad CAN
frames and UDP datagrams, forged datagrams (`vilrt.soak.inject`). For each fault it watches a window for the
reaction (e-stop latch and reason, restarts on `sup.<process>`, drop counters, the motor driver's
failsafe), judges it against the fault kind's expectation, clears the fault, waits until every
process runs again and resets the e-stop (retrying until its cause has cleared). Throughout, it
samples every process's RSS (/proc/<pid>/status VmRSS) and loop statistics (`health.<process>`).
At the end it stops the stack, counts lost records (`lost_by_readers` of every topic and the
recorder's `lost.*` metadata), prints the summary and writes it as `soak_summary.json` into the
run directory next to the recording. Exit status 0 only when every fault got its expected
reaction and no record was lost.

Why a child `vilrt start` and not a Supervisor in-process: the supervisor's loop (lock-step turns,
signal handlers on the main thread) stays exactly the product an operator runs, the soak tool's
own work (reading /proc, sending bursts, rendering tables) never delays a housekeeping cycle or a
lock-step turn, and a bug in the soak tool cannot take the supervisor down with it.

The scenario must outlast the soak: `vilrt start` gets `--laps` for `duration` at one lap per
`MIN_LAP_S` (faster than any car laps the track), so the simulation server never ends the run
at its scenario's end (one pass of a drive cycle) before the soak does.

A fault is injected when it is due but never before the previous one has recovered, so a run
ends after its last planned fault, which can be later than `duration` when recoveries were slow.

Time: windows and the schedule are in stack seconds (simulated in lock-step, wall otherwise), read
from the supervisor's `estop` records; every wait also has a wall-clock cap so a frozen stack
ends the run with an error instead of hanging it.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import can
from rich.console import Console

from vilrt.analysis.recording import read_metadata, recordings_in
from vilrt.config import ConfigError, load_runtime
from vilrt.core.estop import send_command
from vilrt.core.faults import Fault, FaultSwitches
from vilrt.ops.attach import Instance
from vilrt.shm.instance import NoInstance
from vilrt.soak.inject import (FOREIGN_VEHICLE_ID, forged_jumps, forged_sim2v, forged_subscriptions, forged_v2sim,
                               journal_entry, send_as, send_bad_can, send_bad_udp, send_udp, udp_ports_of,
                               udp_sockets_of)
from vilrt.soak.schedule import (FORGED_KINDS, Expectation, FaultKind, Observation, PlannedFault, expectation,
                               make_schedule, verdict)
from vilrt.soak.summary import FaultResult, ProcessStats, SoakSummary, print_summary

WINDOW_S = 3.0  # stack seconds a reaction is watched for after the fault (and its hold) ended
STABLE_S = 1.0  # stack seconds the e-stop must stay clear after a reset to count as recovered
WALL_CAP_S = 90.0  # wall seconds any single wait may take before the run is declared stuck
REACTION_CAP_S = 30.0  # wall seconds a missing reaction is waited for beyond the window
POLL_S = 0.02


class StackError(RuntimeError):
    """The stack under test died or froze; the soak cannot go on."""


@dataclass(frozen=True, slots=True)
class SoakOptions:
    duration_s: float
    fast: bool = False
    seed: int | None = None
    interval_s: float = 20.0
    namespace: str = "vilrt-soak"
    run_dir: Path = Path(os.environ.get("VILRT_RUN_DIR", "runs"))
    config: Path | None = None
    kinds: tuple[FaultKind, ...] = tuple(FaultKind)


MIN_LAP_S = 60.0  # a lap of the paper's 3.2 km track in 60 s would be 54 m/s


def laps_outlasting(duration_s: float) -> int:
    """Scenario laps that take longer than `duration_s` of driving (and a spare one)."""
    return int(duration_s // MIN_LAP_S) + 2


# --- the stack as seen from outside --------------------------------------------------------------
class Stack:
    """The child `vilrt start` and an attachment to its instance."""

    def __init__(self, opts: SoakOptions, console: Console):
        opts.run_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = opts.run_dir / f"soak-{opts.namespace}-{time.strftime('%Y%m%d-%H%M%S')}.log"
        args = [sys.executable, "-m", "vilrt.ops.cli", "start", "--no-dashboard", "--namespace", opts.namespace,
                "--run-dir", str(opts.run_dir), "--laps", str(laps_outlasting(opts.duration_s))]
        if opts.fast:
            args.append("--fast")
        if opts.config is not None:
            args += ["--config", str(opts.config)]
        self._log = open(self.log_path, "wb")
        self.popen = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT)
        try:
            self.inst = self._attach(opts.namespace)
            self.run_dir = self._find_run_dir(opts.run_dir, opts.namespace)
        except BaseException:
            self.popen.kill()
            self.popen.wait()
            self._log.close()
            raise
        self.ns = self.inst.ns
        self.lockstep = self.inst.lockstep
        self._t0 = time.monotonic()
        self.estop_reader = self.inst.reader("estop")
        console.print(f"soak: stack '{opts.namespace}' started ({self.inst.manifest.clock_mode}), run dir {self.run_dir}")

    def _attach(self, namespace: str) -> Instance:
        deadline = time.monotonic() + WALL_CAP_S
        while time.monotonic() < deadline:
            self.check_alive()
            try:
                return Instance(namespace)
            except (NoInstance, FileNotFoundError):
                time.sleep(0.1)
        raise StackError("the stack published no manifest")

    @staticmethod
    def _find_run_dir(base: Path, namespace: str) -> Path:
        dirs = sorted(base.glob(f"*-{namespace}"), key=lambda p: p.stat().st_mtime)
        if not dirs:
            raise StackError(f"no run directory of '{namespace}' under {base}")
        return dirs[-1]

    def check_alive(self) -> None:
        if self.popen.poll() is not None:
            raise StackError(f"vilrt start exited with status {self.popen.returncode} (log: {self.log_path})")

    def now_s(self) -> float:
        """Stack time: simulated seconds in lock-step, wall seconds since start otherwise."""
        if not self.lockstep:
            return time.monotonic() - self._t0
        rec = self.estop_reader.latest()
        return 0.0 if rec is None else int(rec["t_ns"]) * 1e-9

    def estop(self) -> tuple[bool, int, str]:
        rec = self.estop_reader.latest()
        if rec is None:
            return False, 0, ""
        return bool(rec["latched"]), int(rec["latch_count"]), rec["reason"].decode(errors="replace")

    def processes(self):
        return {r.name: r for r in self.inst.processes()}

    def restarts(self) -> dict[str, int]:
        return {name: r.restarts for name, r in self.processes().items()}

    def latest_field(self, topic: str, name: str) -> int:
        if topic not in self.inst.topics:
            return 0
        rec = self.inst.reader(topic).latest()
        return 0 if rec is None else int(rec[name])

    def counters(self) -> dict[str, int]:
        return {"server_drops": self.latest_field("sim.server", "drops"),
                "link_drops": self.latest_field("sim.surroundings", "drops"),
                "obd_malformed": self.latest_field("energy", "obd_malformed")}

    def failsafe_records_since(self, t_ns: int) -> list[int]:
        """t_ns of the plant.truth records after `t_ns` with the motor driver in failsafe."""
        if "plant.truth" not in self.inst.topics:
            return []
        recent = self.inst.reader("plant.truth").recent(256)  # recent(): never counts as a lost read
        return [int(t) for t, f in zip(recent["t_ns"], recent["failsafe"]) if t > t_ns and f]

    def stack_ns(self) -> int:
        return round(self.now_s() * 1e9) if self.lockstep else time.monotonic_ns()

    def stop(self, timeout_s: float = 60.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        try:
            rc = self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            rc = self.popen.wait()
        self.inst.close()
        self._log.close()
        return rc


# --- sampling of memory and loop statistics ------------------------------------------------------
def rss_kib(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


class Sampler:
    """RSS of every process (and the supervisor) and their `health.*` loop statistics over time."""

    def __init__(self, stack: Stack, period_s: float):
        self.stack = stack
        self.period_s = period_s
        self.next_s = 0.0
        self.rss: dict[str, list[tuple[float, float]]] = {}  # name -> [(stack s, MiB)]
        self.health: dict[str, dict[int, dict]] = {}  # name -> pid -> newest health record
        self.wake_p99_max_us: dict[str, float] = {}

    def tick(self) -> None:
        now = self.stack.now_s()
        if now < self.next_s:
            return
        self.next_s = now + self.period_s
        pids = {name: r.pid for name, r in self.stack.processes().items()}
        pids["supervisor"] = self.stack.inst.manifest.supervisor_pid
        for name, pid in pids.items():
            kib = rss_kib(pid) if pid else None
            if kib is not None:
                self.rss.setdefault(name, []).append((round(now, 2), round(kib / 1024, 1)))
            if name == "supervisor":
                continue
            rec = self.stack.inst.reader(f"health.{name}").latest()
            if rec is not None and int(rec["pid"]) == pid:
                self.health.setdefault(name, {})[pid] = {
                    k: float(rec[k]) for k in ("cycles", "overruns", "missed", "step_errors", "wake_p99_us", "wake_max_us", "rate_hz")}
                self.wake_p99_max_us[name] = max(self.wake_p99_max_us.get(name, 0.0), float(rec["wake_p99_us"]))


# --- one fault ------------------------------------------------------------------------------------
class Soak:
    def __init__(self, opts: SoakOptions, console: Console):
        self.opts = opts
        self.console = console
        runtime = load_runtime(opts.config)
        if (opts.fast or runtime.clock.mode == "lockstep") and runtime.clock.lockstep_processes == "fused":
            raise ConfigError(runtime.source, "clock.lockstep_processes", '"separate" (the soak\'s faults signal each '
                              "process's pid; fused, every pid is the supervisor's)", '"fused"')
        self.critical = frozenset(p.name for p in runtime.processes if p.critical)
        self.can_channel = runtime.experiment.can_channel
        self.warnings: list[str] = []
        self.stack: Stack
        self.sampler: Sampler
        self.results: list[FaultResult] = []

    # waiting ---------------------------------------------------------------------------------
    def wait_until(self, done, cap_s: float = WALL_CAP_S, on_poll=None) -> bool:
        """Poll (sampling as it goes) until `done()`; False after `cap_s` wall seconds."""
        deadline = time.monotonic() + cap_s
        while True:
            self.stack.check_alive()
            self.sampler.tick()
            if on_poll is not None:
                on_poll()
            if done():
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(POLL_S)

    def wait_stack_time(self, t_s: float, on_poll=None) -> None:
        if not self.wait_until(lambda: self.stack.now_s() >= t_s, on_poll=on_poll):
            raise StackError(f"stack time stuck at {self.stack.now_s():.1f} s (waiting for {t_s:.1f} s)")

    # injection -------------------------------------------------------------------------------
    def _signal(self, target: str, sig: signal.Signals) -> int:
        pid = self.stack.processes()[target].pid
        if pid:
            os.kill(pid, sig)
        return pid

    def inject(self, fault: PlannedFault, watch) -> dict:
        """Inject `fault`, holding it as long as it lasts (polling `watch` meanwhile); returns details."""
        kind = fault.kind
        if kind is FaultKind.KILL:
            return {"pid": self._signal(fault.target, signal.SIGKILL)}
        if kind in (FaultKind.STALL, FaultKind.LINK_OUTAGE):
            return {"pid": self._signal(fault.target, signal.SIGSTOP)}
        if kind is FaultKind.PAUSE:
            pid = self._signal(fault.target, signal.SIGSTOP)
            time.sleep(fault.hold_s)
            os.kill(pid, signal.SIGCONT)
            return {"pid": pid, "stopped_s": fault.hold_s}
        if kind in (FaultKind.BUS_OUTAGE, FaultKind.NAN_SENSORS):
            bits = Fault.CAN_CUT if kind is FaultKind.BUS_OUTAGE else Fault.NAN_INS | Fault.NAN_RTK
            switches = FaultSwitches(self.stack.ns)
            t_end = self.stack.now_s() + fault.hold_s
            switches.set(bits)
            try:
                self.wait_stack_time(t_end, on_poll=watch)
            finally:
                switches.clear(bits)
            return {"held_s": fault.hold_s}
        if kind is FaultKind.BAD_CAN:
            return {"frames": send_bad_can(self.can_bus, fault.seed, fault.size)}
        if kind is FaultKind.BAD_UDP:
            client_pid = self.stack.processes().get("simlink")
            client_ports = udp_ports_of(client_pid.pid) if client_pid and client_pid.pid else []
            state = self.stack.inst.reader("sim.server").latest()  # the embedded server's own port
            server_ports = [int(state["port"])] if state is not None and state["port"] else []
            server = send_bad_udp(server_ports, fault.seed, fault.size)
            link = send_bad_udp(client_ports, fault.seed, fault.size) if client_ports else 0
            return {"server_datagrams": server, "link_datagrams": link, "client_ports": client_ports}
        if kind in FORGED_KINDS:
            return self.inject_forged(fault)
        raise ValueError(f"unknown fault kind {kind}")

    def inject_forged(self, fault: PlannedFault) -> dict:
        """Forged datagrams (see `vilrt.soak.inject`); `skipped` says why none could be sent."""
        procs = self.stack.processes()
        link_pid, server_pid = procs["simlink"].pid, procs["simserver"].pid
        link_sockets = udp_sockets_of(link_pid) if link_pid else {}
        state = self.stack.inst.reader("sim.server").latest()
        server_port = int(state["port"]) if state is not None else 0
        journal = self.stack.inst.reader("sim.messages").recent(256)
        v2sim = journal_entry(journal, sent=True, type_name="V2Sim")
        if len(link_sockets) != 1 or not server_port or v2sim is None:
            return {"skipped": "no simlink socket, server port or V2Sim to forge from"}
        link_port, link_fd = next(iter(link_sockets.items()))
        vid, probe = int(v2sim.get("vehicleId", 0)), v2sim.get("probe", {})
        x, y = float(probe.get("xM", 0.0)), float(probe.get("yM", 0.0))
        kind, count = fault.kind, fault.size
        if kind is FaultKind.FORGED_V2SIM_JUMP:
            header = v2sim["header"]
            datagrams = forged_jumps(forged_v2sim(vid, x + 300.0, y), int(header["sessionId"]),
                                     int(header["sequence"]), count)
            return {"server_datagrams": send_as(link_pid, link_fd, datagrams, server_port)}
        if kind is FaultKind.FORGED_SIM2V_JUMP:
            sim2v = journal_entry(journal, sent=False, type_name="Sim2V")
            server_fd = udp_sockets_of(server_pid).get(server_port) if server_pid else None
            if sim2v is None or server_fd is None:
                return {"skipped": "no Sim2V or server socket to forge from"}
            header = sim2v["header"]
            datagrams = forged_jumps(forged_sim2v(vid), int(header["sessionId"]), int(header["sequence"]), count)
            return {"link_datagrams": send_as(server_pid, server_fd, datagrams, link_port)}
        ids = [vid] * count if kind is FaultKind.FORGED_TAKEOVER else list(range(FOREIGN_VEHICLE_ID, FOREIGN_VEHICLE_ID + count))
        return {"server_datagrams": send_udp([server_port], forged_subscriptions(ids, x, y, fault.seed))}

    def run_fault(self, index: int, fault: PlannedFault) -> FaultResult:
        st = self.stack
        _, latch0, _ = st.estop()
        restarts0, counters0 = st.restarts(), st.counters()
        t0_s, t0_ns = st.now_s(), st.stack_ns()
        obs = Observation()
        failsafe_seen: set[int] = set()

        def watch() -> None:
            latched, count, reason = st.estop()
            now = st.now_s()
            if obs.estop_reason is None and latched and count > latch0:
                obs.estop_reason = reason
                obs.reaction_s = obs.reaction_s if obs.reaction_s is not None else round(now - t0_s, 2)
            restarts = {p: n - restarts0.get(p, 0) for p, n in st.restarts().items() if n > restarts0.get(p, 0)}
            if restarts and obs.reaction_s is None:
                obs.reaction_s = round(now - t0_s, 2)
            obs.restarts = restarts
            counters = st.counters()
            obs.rises = {c: max(0, v - counters0.get(c, 0)) for c, v in counters.items()}
            failsafe_seen.update(st.failsafe_records_since(t0_ns))
            obs.rises["motor_failsafe"] = len(failsafe_seen)

        details = self.inject(fault, watch)
        expected = expectation(fault, self.critical, server_datagrams=details.get("server_datagrams", 0),
                               link_datagrams=details.get("link_datagrams", 0))
        t_window = st.now_s() + WINDOW_S

        def window_over() -> bool:
            return st.now_s() >= t_window and not missing(expected, obs)

        if not self.wait_until(window_over, cap_s=REACTION_CAP_S, on_poll=watch) and st.now_s() < t_window:
            raise StackError(f"stack time stuck during the window of fault #{index}")
        if fault.kind in (FaultKind.STALL, FaultKind.LINK_OUTAGE) and details.get("pid"):
            try:  # not killed by the supervisor (judged below): let it go on rather than leave it stopped
                os.kill(details["pid"], signal.SIGCONT)
            except ProcessLookupError:
                pass
        t_recover = time.monotonic()
        obs.recovered, obs.recovery_note = self.recover()
        problems = verdict(expected, obs)
        return FaultResult(index, round(t0_s, 2), fault, details, expected, obs, problems,
                           round(time.monotonic() - t_recover, 2))

    # recovery --------------------------------------------------------------------------------
    def recover(self) -> tuple[bool, str]:
        """Wait until every process runs, then reset the e-stop until it stays clear."""
        st = self.stack
        if not self.wait_until(lambda: all(r.state == "running" for r in st.processes().values())):
            down = [n for n, r in st.processes().items() if r.state != "running"]
            return False, f"not running again: {', '.join(down)}"
        deadline = time.monotonic() + WALL_CAP_S
        while time.monotonic() < deadline:
            latched, count, _ = st.estop()
            if latched:
                send_command(st.ns, {"cmd": "reset", "source": "soak"})
                self.wait_until(lambda: not st.estop()[0], cap_s=2.0)
                continue
            t_stable = st.now_s() + STABLE_S
            self.wait_until(lambda: st.now_s() >= t_stable or st.estop()[1] != count, cap_s=10.0)
            if st.estop()[1] == count and not st.estop()[0]:
                return True, ""
        latched, _, reason = st.estop()
        return False, f"e-stop would not stay reset ({reason})"

    # the run ---------------------------------------------------------------------------------
    def plan(self, seed: int, processes) -> list[PlannedFault]:
        """The faults of this run: the seeded random schedule (a fixed campaign overrides this)."""
        opts = self.opts
        plan = make_schedule(seed, opts.duration_s, opts.interval_s, processes, kinds=opts.kinds)
        self.console.print(f"soak: seed {seed}, {len(plan)} faults planned over {opts.duration_s:g} s "
                           f"({'simulated' if self.stack.lockstep else 'wall'} time), one every >= {opts.interval_s:g} s")
        return plan

    def run(self) -> SoakSummary:
        opts = self.opts
        seed = opts.seed if opts.seed is not None else random.SystemRandom().randrange(2**31)
        self.stack = st = Stack(opts, self.console)
        self.sampler = Sampler(st, period_s=max(1.0, opts.duration_s / 360))
        # the soak's own bench-bus node, open for the whole run (one node, not one per burst)
        self.can_bus = can.Bus(interface="vilrt_shm", channel=self.can_channel, namespace=st.ns.name)
        error = ""
        lost_by_readers: dict[str, int] = {}
        final_restarts: dict[str, int] = {}
        try:
            if not self.wait_until(lambda: all(r.state == "running" for r in st.processes().values())):
                raise StackError("not every process started")
            plan = self.plan(seed, st.inst.manifest.processes)
            for i, fault in enumerate(plan, 1):
                self.wait_stack_time(fault.at_s)
                result = self.run_fault(i, fault)
                self.results.append(result)
                self.console.print(result.progress_line(), highlight=False)
            self.wait_stack_time(opts.duration_s)
            self.sampler.tick()
            lost_by_readers = {r.name: r.lost for r in st.inst.topic_rows() if r.lost}
        except StackError as exc:
            error = str(exc)
        except KeyboardInterrupt as exc:  # Ctrl-C (or SIGTERM/SIGHUP) ends a soak early, with the summary of what ran
            error = f"interrupted by {exc.args[0]}" if exc.args else "interrupted by the operator"
        finally:
            self.can_bus.shutdown()
            try:
                final_restarts = st.restarts()
            except Exception:  # noqa: BLE001 - the instance is gone; restarts then come from the samples
                pass
            rc = st.stop()
        recorder_lost, recordings = recorder_losses(st.run_dir)
        summary = SoakSummary(
            seed=seed, duration_s=opts.duration_s, clock="lockstep" if st.lockstep else "realtime",
            namespace=st.ns.name, run_dir=str(st.run_dir), faults=self.results,
            processes=process_stats(self.sampler, st.inst.manifest.processes, final_restarts), lost_by_readers=lost_by_readers,
            recorder_lost=recorder_lost, recordings=recordings, stack_exit=rc, error=error, warnings=self.warnings)
        path = st.run_dir / "soak_summary.json"
        path.write_text(json.dumps(summary.to_dict(), indent=2))
        try:
            os.replace(st.log_path, st.run_dir / "soak_stack.log")
        except OSError:
            pass
        return summary


def missing(expected: Expectation, obs: Observation) -> bool:
    """True while a positive part of the expectation (e-stop, restart, rising counter) is unseen."""
    if expected.estop is not None and obs.estop_reason is None:
        return True
    if any(obs.restarts.get(p, 0) < 1 for p in expected.restarts):
        return True
    return any(obs.rises.get(c, 0) < n for c, n in expected.rising)


def recorder_losses(run_dir: Path) -> tuple[dict[str, int], list[dict]]:
    """The recorder's `lost.*` metadata summed over every recording of the run, and one row per file."""
    lost: dict[str, int] = {}
    files = []
    for path in recordings_in(run_dir):
        summary = read_metadata(path).get("vilrt.summary")
        files.append({"file": path.name, "closed": summary is not None,
                      "messages": int(summary["messages"]) if summary else None})
        for key, value in (summary or {}).items():
            if key.startswith("lost.") and int(value):
                lost[key[5:]] = lost.get(key[5:], 0) + int(value)
    return lost, files


def process_stats(sampler: Sampler, processes, final_restarts: dict[str, int]) -> list[ProcessStats]:
    """Loop statistics (summed over every pid a process had) and RSS series, one row per process."""
    names = [n for n, _ in processes] + ["supervisor"]
    out = []
    for name in names:
        pids = sampler.health.get(name, {})
        out.append(ProcessStats(
            name=name,
            restarts=final_restarts.get(name, max(len(pids) - 1, 0)) if name != "supervisor" else 0,
            wake_p99_max_us=sampler.wake_p99_max_us.get(name),
            overruns=int(sum(h["overruns"] for h in pids.values())) if pids else None,
            cycles=int(sum(h["cycles"] for h in pids.values())) if pids else None,
            step_errors=int(sum(h["step_errors"] for h in pids.values())) if pids else None,
            rss_mib=sampler.rss.get(name, [])))
    return out


def _interrupt(signum, _frame) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def run_soak(opts: SoakOptions, console: Console | None = None) -> int:
    """Run the soak; SIGTERM and SIGHUP (a CI timeout, a dropped SSH session) end it as Ctrl-C does:
    the stack stopped, its shared memory removed, the summary of what ran written."""
    console = console or Console()
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        summary = Soak(opts, console).run()
    except StackError as exc:
        console.print(f"[bold red]soak: the stack did not start:[/] {exc}")
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print_summary(summary, console)
    return 0 if summary.passed else 1
