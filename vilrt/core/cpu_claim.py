"""One CPU per lock-step instance (``clock.lockstep_cpu = "auto"``).

A lock-step instance runs one process at a time (`vilrt.core.clock.LockstepScheduler`), so one
CPU serves it whole: pinned there, the supervisor and all its processes hand over on that CPU,
and parallel instances (a campaign's workers, a soak beside another run) each get a CPU of their
own instead of all competing for every core. Measured on this project's 2-core machine
(`tools/bench_stack.py --fast --pinning`): alone on the machine pinning is within run-to-run noise
(US06 5.4 / 5.3 vs 5.9 / 5.0 simulated s per wall s); beside another heavy job it took a 6 h soak
from 2.4x to 3.4-3.9x.

The claim is an exclusive ``flock`` on ``<tmp>/vilrt-lockstep-cpus/cpu<N>.lock`` held for the
instance's life: the first CPU of the allowed set (``sched_getaffinity``, so ``taskset`` and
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
    """This process pinned to one free CPU of its allowed set (or, with none free, not pinned)."""

    def __init__(self, directory: Path | None = None) -> None:
        self.allowed_cpus: frozenset[int] = frozenset(os.sched_getaffinity(0))  # the set before pinning
        self.cpu: int | None = None
        self._lock_file = None
        if len(self.allowed_cpus) < 2:
            return
        directory = directory or lock_directory()
        try:
            directory.mkdir(mode=0o1777, exist_ok=True)
        except OSError as exc:
            log.warning("lock-step: cannot create %s (%s); processes not pinned to one CPU", directory, exc)
            return
        for cpu in sorted(self.allowed_cpus):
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
            os.sched_setaffinity(0, {cpu})
            self.cpu, self._lock_file = cpu, fh
            return
        log.info("lock-step: every allowed CPU %s is claimed by another instance; processes not pinned",
                 sorted(self.allowed_cpus))

    def release(self) -> None:
        """Unpin this process and give the CPU back (idempotent)."""
        if self._lock_file is None:
            return
        os.sched_setaffinity(0, self.allowed_cpus)
        self._lock_file.close()  # drops the flock
        self._lock_file, self.cpu = None, None
