"""One CPU per lock-step instance (``clock.lockstep_cpu = "auto"``), or one per worker.

A lock-step instance with one worker runs one process at a time (`vilrt.core.clock.LockstepScheduler`),
so one CPU serves it whole: pinned there, the supervisor and all its processes hand over on that CPU,
and parallel instances (a campaign's workers, a soak beside another run) each get a CPU of their
own instead of all competing for every core. Measured on this project's 2-core machine
(`tools/bench_stack.py --fast --pinning`): alone on the machine pinning is within run-to-run noise
(US06 5.4 / 5.3 vs 5.9 / 5.0 simulated s per wall s); beside another heavy job it took a 6 h soak
from 2.4x to 3.4-3.9x.

An instance with ``clock.lockstep_workers = N`` claims N CPUs (as many as are free).

The claim is an exclusive ``flock`` per CPU on ``<tmp>/vilrt-lockstep-cpus/cpu<N>.lock`` held for the
instance's life: the first CPUs of the allowed set (``sched_getaffinity``, so ``taskset`` and
cgroups are respected) that no other live instance holds. The kernel drops the lock when the
holder dies, so a crashed instance never keeps its CPU. When every allowed CPU is claimed, or
only one is allowed, nothing is pinned. Children inherit the supervisor's affinity at spawn
(a process's own ``realtime.cpu_affinity`` still wins); clients that are not turn-taking
processes (the dashboard) get `allowed_cpus`, the set before pinning, back.
"""

from __future__ import annotations

import fcntl
import logging
import os
import tempfile
from pathlib import Path

log = logging.getLogger(__name__)


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity: `taskset`, cgroups), not the machine's count."""
    return len(os.sched_getaffinity(0))


def lock_directory() -> Path:
    return Path(tempfile.gettempdir()) / "vilrt-lockstep-cpus"


class CpuClaim:
    """This process pinned to `count` free CPUs of its allowed set, or to as many as are free (with
    none free, or only one allowed, not pinned: `cpus` is empty)."""

    def __init__(self, directory: Path | None = None, count: int = 1) -> None:
        self.allowed_cpus: frozenset[int] = frozenset(os.sched_getaffinity(0))  # the set before pinning
        self.cpus: tuple[int, ...] = ()
        self._lock_files: list = []
        if len(self.allowed_cpus) < 2:
            return
        directory = directory or lock_directory()
        try:
            directory.mkdir(mode=0o1777, exist_ok=True)
        except OSError as exc:
            log.warning("lock-step: cannot create %s (%s); processes not pinned", directory, exc)
            return
        for cpu in sorted(self.allowed_cpus):
            if len(self.cpus) == count:
                break
            try:
                fh = open(directory / f"cpu{cpu}.lock", "a+b")
            except OSError as exc:
                log.warning("lock-step: cannot open the CPU %d lock (%s)", cpu, exc)
                continue
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:  # held by another live instance
                fh.close()
                continue
            self.cpus += (cpu,)
            self._lock_files.append(fh)
        if self.cpus:
            os.sched_setaffinity(0, set(self.cpus))
            if len(self.cpus) < count:
                log.warning("lock-step: %d CPUs asked for, %d free: the instance runs on %s", count, len(self.cpus),
                            ", ".join(map(str, self.cpus)))
        else:
            log.info("lock-step: every allowed CPU %s is claimed by another instance; processes not pinned",
                     sorted(self.allowed_cpus))

    def release(self) -> None:
        """Unpin this process and give the CPUs back (idempotent)."""
        if not self._lock_files:
            return
        os.sched_setaffinity(0, self.allowed_cpus)
        for fh in self._lock_files:
            fh.close()  # drops the flock
        self._lock_files, self.cpus = [], ()
