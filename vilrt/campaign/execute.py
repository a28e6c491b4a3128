"""One run of a campaign, in whatever worker executes it (a local pool thread or a Ray task).

A run is its own OS process tree in its own namespace and run directory: `vilrt start --fast
--fused --no-dashboard` for a stack run (fused: every loop in the supervisor's process, the same
topics as separate processes and faster, `vilrt.core.fused`; a campaign that sets
`clock.lockstep_processes` itself, e.g. to "separate", gets what it sets), `python -m
vilrt.campaign.ring_road` for a ring run. It fails on a
non-zero exit (an e-stop for a fault, a process given up, killed) or when it leaves no result;
it is then retried once, and recorded as failed with its log. A stack run whose simulated time
stands still for the campaign's `stall_s` wall seconds is killed with its process group (a hang
that no watchdog inside the run can see: a fused run's body stuck in native code holds the
supervisor too). Whatever interrupts the worker
(Ctrl-C, a cancelled Ray task) stops the run's process tree with SIGTERM, so its supervisor
shuts down cleanly and removes its shared memory; a tree that was killed outright has its
namespace cleaned here.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from vilrt.campaign.plan import RunSpec, experiment_of
from vilrt.core import stale
from vilrt.core.stack import instance_topics
from vilrt.msgs.topics import ESTOP
from vilrt.shm.instance import InstanceRunning, NoInstance, read_manifest, wait_until_free
from vilrt.shm.namespace import Namespace, StaleObjectError
from vilrt.shm.ring import RingReader

ATTEMPTS = 2  # a failed run is retried once
LOG_TAIL_LINES = 20
STOP_GRACE_S = 30.0  # a stopping supervisor's own grace is 3 s per process
STALL_POLL_S = 1.0  # how often a stack run's simulated time is looked at


PR_SET_PDEATHSIG = 1


class Interrupted(Exception):
    """The campaign is stopping: the run was stopped, not failed (it is not recorded)."""


class Running:
    """The run processes this worker process started, so that an interruption stops them all."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopping = threading.Event()

    def add(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.add(proc)

    def discard(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(proc)

    def stop_all(self) -> None:
        """SIGTERM every run (its supervisor stops cleanly), then wait for each; no new attempt starts."""
        self.stopping.set()
        with self._lock:
            procs = list(self._procs)
        for proc in procs:
            _terminate(proc)


RUNNING = Running()


def namespace_of(key: str, out: Path) -> str:
    """The run's namespace: its key within this results directory (two `--out` trees never share one)."""
    return "cmp-" + hashlib.sha256(f"{Path(out).resolve()}\0{key}".encode()).hexdigest()[:12]


def command(run: RunSpec, ns: str, run_dir: Path) -> list[str]:
    """The run's command line (stack: `vilrt start` in its own namespace; ring: `vilrt.campaign.ring_road`)."""
    if run.kind == "stack":
        cmd = [sys.executable, "-m", "vilrt.ops.cli", "start", "--fast", "--no-dashboard", "--namespace", ns]
        cmd += ["--laps", str(run.laps)] if run.laps is not None else []
        if "clock.lockstep_processes" not in run.settings:  # fused unless the campaign says otherwise: the same topics, faster
            cmd.append("--fused")
    else:
        cmd = [sys.executable, "-m", "vilrt.campaign.ring_road"]
    cmd += ["--run-dir", str(run_dir), "--duration", f"{run.duration_s:g}"]
    if run.config is not None:
        cmd += ["--config", run.config]
    for override in run.overrides:
        cmd += ["--set", override]
    return cmd


def _terminate(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=STOP_GRACE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _die_with_worker() -> None:
    """In the run's process: SIGTERM when the worker that started it dies (a lost Ray worker)."""
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class _SimulatedTime:
    """A stack run's simulated time: its supervisor's latest e-stop record (10 Hz in simulated time)."""

    def __init__(self, ns: str):
        self._ns = Namespace(ns)
        self._reader: RingReader | None = None

    def now_ns(self) -> int | None:
        """None until the instance is up (and after it removed its topics)."""
        if self._reader is None:
            try:
                manifest = read_manifest(self._ns)
                self._reader = self._ns.reader(instance_topics(manifest.stack, manifest.processes)[ESTOP.name])
            except (NoInstance, FileNotFoundError, KeyError, ValueError):
                return None
        record = self._reader.latest()
        return None if record is None else int(record["t_ns"])

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()


def _wait(proc: subprocess.Popen, ns: str, stall_s: float | None, log_path: Path) -> int:
    """The run's exit status. With `stall_s`, a run whose simulated time has not advanced for
    `stall_s` wall seconds (from its start: its set-up counts) is killed with its process group."""
    if stall_s is None:
        return proc.wait()
    clock = _SimulatedTime(ns)
    try:
        seen, since = None, time.monotonic()
        while True:
            try:
                return proc.wait(timeout=STALL_POLL_S)
            except subprocess.TimeoutExpired:
                pass
            now = clock.now_ns()
            if now != seen:
                seen, since = now, time.monotonic()
            elif time.monotonic() - since > stall_s:
                with open(log_path, "a") as log:
                    log.write(f"vilrt campaign: no simulated progress for {stall_s:g} s (simulated time "
                              f"{'-' if seen is None else f'{seen * 1e-9:.1f} s'}): killing the run\n")
                os.killpg(proc.pid, signal.SIGKILL)
                return proc.wait()
    finally:
        clock.close()


def _attempt(cmd: list[str], log_path: Path, ns: str, stall_s: float | None = None) -> int:
    if RUNNING.stopping.is_set():
        raise Interrupted()
    wait_until_free(Namespace(ns), STOP_GRACE_S)  # a lost worker's run may still be stopping (its log says if not)
    with open(log_path, "w") as log:
        # its own session: the terminal's Ctrl-C reaches the campaign, which stops the run cleanly
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True, preexec_fn=_die_with_worker)
    RUNNING.add(proc)
    try:
        rc = _wait(proc, ns, stall_s, log_path)
    except BaseException:  # interrupted (KeyboardInterrupt, a cancelled Ray task): stop the run cleanly
        _terminate(proc)
        raise
    finally:
        RUNNING.discard(proc)
    if rc < 0:  # killed outright: its supervisor could not remove the namespace's objects
        _remove_leftovers(ns)
    if RUNNING.stopping.is_set():
        raise Interrupted()
    return rc


def _remove_leftovers(ns: str) -> None:
    """A killed run's shared memory and command queue (each leaked queue counts against the user's
    RLIMIT_MSGQUEUE: ~90 of them and no further `vilrt start` of that user could make its own)."""
    try:
        stale.remove(ns)
    except (InstanceRunning, StaleObjectError):  # another start took it meanwhile (the objects are its
        pass                                     # own), or one it cannot remove (the next attempt says so)


def result_of(run: RunSpec, run_dir: Path) -> tuple[Path | None, dict | None]:
    """(result file, metrics) of a finished attempt: the recording's `vilrt.analysis.report` metrics with
    the laps the paper's tables score (`paper_laps`; stack) or the ring metrics (ring); (None, None)
    when it left none."""
    if run.kind == "ring":
        path = run_dir / "ring_metrics.json"  # written by the ring run into its run directory
        try:
            return path, json.loads(path.read_text())
        except (OSError, ValueError):  # none, or cut short
            return None, None
    from vilrt.campaign import paper
    from vilrt.analysis.report import RecordingError, load_run, metrics

    found = sorted(run_dir.glob("*/recording.mcap"))
    if not found:
        return None, None
    recording = found[-1]
    try:
        data = load_run(recording)
        result = metrics(data).to_dict()
        scenario, vehicle, _ = experiment_of(run.settings, run.config)
        laps = paper.paper_laps(data, scenario, vehicle)  # the paper's scoring (a drive cycle: its one pass)
        result["paper_laps"] = None if laps is None else [lap.to_dict() for lap in laps]
        return recording, result
    except RecordingError:
        return recording, None


def execute(run: RunSpec, key: str, out: Path) -> dict:
    """Run `run` (retried once) under `out`/runs/; its campaign.json entry."""
    run_dir = out / "runs" / run.name
    t0 = time.monotonic()
    attempts: list[dict] = []
    for attempt in range(1, ATTEMPTS + 1):
        attempt_dir = run_dir / f"attempt-{attempt}"
        shutil.rmtree(attempt_dir, ignore_errors=True)  # nothing of an earlier campaign's run is taken for this one's
        attempt_dir.mkdir(parents=True)
        log_path = attempt_dir / "campaign.log"
        ns = namespace_of(key, out)
        rc = _attempt(command(run, ns, attempt_dir), log_path, ns, run.stall_s if run.kind == "stack" else None)
        result, metrics = result_of(run, attempt_dir)
        attempts.append({"exit": rc, "log": str(log_path)})
        if rc == 0 and metrics is not None:
            return entry(run, key, "done", attempts, time.monotonic() - t0, result, metrics)
    tail = log_path.read_text(errors="replace").splitlines()[-LOG_TAIL_LINES:]
    return entry(run, key, "failed", attempts, time.monotonic() - t0, result, metrics, "\n".join(tail))


def entry(run: RunSpec, key: str, status: str, attempts: list[dict], wall_s: float,
          result: Path | None = None, metrics: dict | None = None, log_tail: str = "") -> dict:
    """A run's record in campaign.json."""
    sim_s = (metrics or {}).get("duration_s")
    return {"name": run.name, "key": key, "status": status, "kind": run.kind, "settings": run.settings,
            "seed": run.seed, "duration_cap_s": run.duration_s, "laps": run.laps, "config": run.config,
            "attempts": attempts, "wall_s": wall_s, "sim_s": sim_s, "result": str(result) if result else None,
            "metrics": metrics, "log_tail": log_tail}
