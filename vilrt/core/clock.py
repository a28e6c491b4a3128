"""One clock abstraction, two sources: the real monotonic clock and a lock-step simulated clock.

Process code only calls `clock.now_ns()` and `clock.sleep_until(deadline_ns)`, so the same loop
runs on the car and in a deterministic experiment.

`RealClock`: CLOCK_MONOTONIC, absolute-deadline sleeps with `clock_nanosleep(TIMER_ABSTIME)`, so a
preemption between computing and starting the sleep cannot shift the deadline.

Lock-step: the supervisor's `LockstepScheduler` is a discrete-event scheduler over all processes.
Each process's `LockstepClock.sleep_until(d)` writes its next wake time d into a shared table,
posts its `done` semaphore and waits on its `go` semaphore. The scheduler repeatedly picks the
process with the earliest wake time (ties: process table order), posts that process's `go` and
waits for its `done`. The order depends only on the table and the rates, so a run is
deterministic and as fast as the CPUs allow. Semaphore post/wait are full memory barriers, so
the shared table needs no further atomics.

With one worker (``clock.lockstep_workers = 1``) exactly one process runs at a time. With more,
the supervisor gives turns to processes that do not interact side by side (`vilrt.core.turns`),
and every process also posts the instance's one `ended` semaphore, so the supervisor can wait for
whichever turn ends first. A process's simulated time is the wake time of its own turn (word 0,
the latest time handed out, serves only before its first turn), so turns of different instants
can overlap.
"""

from __future__ import annotations

import ctypes
import errno
import mmap
import os
import time
from typing import Protocol

import numpy as np
import posix_ipc

from vilrt.shm.namespace import Namespace

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1


class Clock(Protocol):
    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int) -> bool:
        """Sleep until `deadline_ns`; False means the process was asked to stop."""
        ...


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(None, use_errno=True)  # the process's own symbols, libc among them (find_library would run ldconfig)
_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
_clock_nanosleep.restype = ctypes.c_int


class StopFlag:
    """Set by a signal handler or a caller; checked by clocks and loops."""

    __slots__ = ("is_set",)

    def __init__(self) -> None:
        self.is_set = False

    def set(self) -> None:
        self.is_set = True


class RealClock:
    """The monotonic clock of the machine."""

    def __init__(self, stop: StopFlag | None = None):
        self.stop = stop or StopFlag()
        self._ts = _Timespec()
        self._ts_ref = ctypes.byref(self._ts)

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> bool:
        ts = self._ts
        ts.tv_sec, ts.tv_nsec = divmod(deadline_ns, 1_000_000_000)
        while not self.stop.is_set:
            rc = _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, self._ts_ref, None)
            if rc == 0:
                return True
            if rc != errno.EINTR:
                raise OSError(rc, os.strerror(rc))
        return False


# --- lock-step ---------------------------------------------------------------------------------

_OFF_TIME, _OFF_STOP, _OFF_WORKERS, _OFF_WAKE = 0, 1, 2, 8  # in u64 words
_MAX_PROCESSES = 120


def _state_name(ns: Namespace) -> str:
    return f"/{ns.prefix}lockstep"


def _sem_name(ns: Namespace, kind: str, process: str) -> str:
    return f"/{ns.prefix}{kind}.{process}"


def _ended_name(ns: Namespace) -> str:
    return f"/{ns.prefix}lockstep.ended"


class _LockstepState:
    """The shared table: word 0 the latest simulated time handed out, word 1 stop flag, word 2 the
    number of workers, words 8.. next wake per process."""

    def __init__(self, ns: Namespace, create: bool):
        size = 8 * (_OFF_WAKE + _MAX_PROCESSES)
        if create:
            try:
                posix_ipc.unlink_shared_memory(_state_name(ns))
            except posix_ipc.ExistentialError:
                pass
        shm = posix_ipc.SharedMemory(_state_name(ns), posix_ipc.O_CREX if create else 0, mode=0o600, size=size if create else 0)
        self._map = mmap.mmap(shm.fd, size)
        shm.close_fd()
        self.words = np.frombuffer(self._map, dtype=np.uint64)


class LockstepClock:
    """The process side of the lock-step clock."""

    def __init__(self, ns: Namespace, process: str, index: int, stop: StopFlag | None = None):
        self.stop = stop or StopFlag()
        self._state = _LockstepState(ns, create=False)
        self._words = self._state.words
        self._index = _OFF_WAKE + index
        self._go = posix_ipc.Semaphore(_sem_name(ns, "go", process))
        self._done = posix_ipc.Semaphore(_sem_name(ns, "done", process))
        self._ended = posix_ipc.Semaphore(_ended_name(ns)) if self._words[_OFF_WORKERS] > 1 else None
        self._turn_ns: int | None = None  # the time of its current turn (None before the first)

    def now_ns(self) -> int:
        turn = self._turn_ns
        return int(self._words[_OFF_TIME]) if turn is None else turn

    def sleep_until(self, deadline_ns: int) -> bool:
        self._words[self._index] = deadline_ns
        self._done.release()
        if self._ended is not None:
            self._ended.release()
        while True:
            if self.stop.is_set or self._words[_OFF_STOP]:
                return False
            try:
                self._go.acquire(0.5)
            except posix_ipc.BusyError:
                continue
            except posix_ipc.SignalError:
                continue
            self._turn_ns = deadline_ns
            return not (self.stop.is_set or self._words[_OFF_STOP])


class LockstepScheduler:
    """The supervisor side: owns simulated time and hands out turns (the supervisor decides whose)."""

    def __init__(self, ns: Namespace, processes: list[str], workers: int = 1):
        if len(processes) > _MAX_PROCESSES:
            raise ValueError(f"lock-step supports at most {_MAX_PROCESSES} processes")
        self._ns = ns
        self._state = _LockstepState(ns, create=True)
        self._words = self._state.words
        self.workers = workers
        self._words[_OFF_WORKERS] = workers
        self._ended: posix_ipc.Semaphore | None = None
        if workers > 1:
            try:
                posix_ipc.unlink_semaphore(_ended_name(ns))
            except posix_ipc.ExistentialError:
                pass
            self._ended = posix_ipc.Semaphore(_ended_name(ns), posix_ipc.O_CREX, mode=0o600, initial_value=0)
        self.names = list(processes)
        self._slot = {name: _OFF_WAKE + i for i, name in enumerate(processes)}
        self._go: dict[str, posix_ipc.Semaphore] = {}
        self._done: dict[str, posix_ipc.Semaphore] = {}
        for name in processes:
            self.reset_process(name)

    @property
    def now_ns(self) -> int:
        return int(self._words[_OFF_TIME])

    def reset_process(self, name: str) -> None:
        """Fresh semaphores for a process about to be (re)spawned."""
        for kind, table in (("go", self._go), ("done", self._done)):
            sem_name = _sem_name(self._ns, kind, name)
            try:
                posix_ipc.unlink_semaphore(sem_name)
            except posix_ipc.ExistentialError:
                pass
            table[name] = posix_ipc.Semaphore(sem_name, posix_ipc.O_CREX, mode=0o600, initial_value=0)

    def wakes_ns(self) -> list[int]:
        """Every process's next wake time, in table order."""
        return self._words[_OFF_WAKE:_OFF_WAKE + len(self.names)].tolist()

    def wait_done(self, name: str, timeout_s: float) -> bool:
        """Wait for a process to finish its turn (or to register); False on timeout (0: do not wait)."""
        try:
            self._done[name].acquire(timeout_s)
            return True
        except (posix_ipc.BusyError, posix_ipc.SignalError):
            return False

    def wait_ended(self, timeout_s: float) -> bool:
        """With several workers: wait until some process posts the end of a turn (or registers);
        False on timeout. Which one: `wait_done(name, 0)`; a post may be of a turn already taken that way."""
        assert self._ended is not None
        try:
            self._ended.acquire(timeout_s)
            return True
        except (posix_ipc.BusyError, posix_ipc.SignalError):
            return False

    def give_turn(self, name: str) -> None:
        """Let the process run one cycle at its wake time (word 0: the latest time handed out)."""
        wake = self._words[self._slot[name]]
        if wake > self._words[_OFF_TIME]:
            self._words[_OFF_TIME] = wake
        self._go[name].release()

    def stop_all(self) -> None:
        """Raise the stop flag and wake every process so it can exit its loop."""
        self._words[_OFF_STOP] = 1
        for sem in self._go.values():
            sem.release()

    def close(self) -> None:
        for table in (self._go, self._done):
            for sem in table.values():
                sem.close()
        if self._ended is not None:
            self._ended.close()
