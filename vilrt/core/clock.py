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

With one worker (``clock.lockstep_workers = 1``) exactly one process runs at a time, and the
processes hand the turns over among themselves: at the end of its turn a process picks the next
the same way (earliest wake among the `active` processes, ties in table order) and posts its
`go` directly, one context switch instead of two through the supervisor. It hands the turn back
to the supervisor (the `handback` semaphore) when the next turn wakes at or after `before`: the
supervisor's next record (a barrier), the end of the run, or 0 when the supervisor wants the
turn back. A process also hands the turn back when another has died (a pidfd of every other
process, polled at each hand-over): the supervisor then latches and restarts before the next
turn, as it would between turns of its own. The supervisor watches the chain through `runner`
(whose turn it is) and the hand-over count. A process's semaphores are created afresh when it is
respawned, and their generation tells the others to open them again.

With more workers the supervisor gives turns to processes that do not interact side by side
(`vilrt.core.turns`), and every process also posts the instance's one `ended` semaphore, so the
supervisor can wait for whichever turn ends first. A process's simulated time is the wake time
of its own turn (word 0, the latest time handed out, serves only before its first turn), so turns
of different instants can overlap.
"""

from __future__ import annotations

import ctypes
import errno
import mmap
import os
import select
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

# in u64 words: time, stop flag, workers; one worker: `before`, the `active` mask, `runner`,
# hand-overs, the roster's version (bumped with every pid)
_OFF_TIME, _OFF_STOP, _OFF_WORKERS, _OFF_BEFORE, _OFF_ACTIVE, _OFF_RUNNER, _OFF_HANDOVERS, _OFF_ROSTER = range(8)
_MAX_PROCESSES = 64  # the `active` mask is one word
_OFF_WAKE = 8  # next wake per process
_OFF_GEN = _OFF_WAKE + _MAX_PROCESSES  # generation of its semaphores per process
_OFF_PID = _OFF_GEN + _MAX_PROCESSES  # its pid (0: none running)
_SUPERVISOR_TURN = _MAX_PROCESSES  # `runner` while a process hands the turn back


def _state_name(ns: Namespace) -> str:
    return f"/{ns.prefix}lockstep"


def _sem_name(ns: Namespace, kind: str, process: str) -> str:
    return f"/{ns.prefix}{kind}.{process}"


def _ended_name(ns: Namespace) -> str:
    return f"/{ns.prefix}lockstep.ended"


def _handback_name(ns: Namespace) -> str:
    return f"/{ns.prefix}lockstep.handback"


def _acquire(sem: posix_ipc.Semaphore, timeout_s: float) -> bool:
    """Take a post of `sem` within `timeout_s` (0: only if one is there); False on timeout or a signal."""
    try:
        sem.acquire(timeout_s)
        return True
    except (posix_ipc.BusyError, posix_ipc.SignalError):
        return False


class _LockstepState:
    """The shared table: word 0 the latest simulated time handed out, word 1 stop flag, word 2 the
    number of workers, words 3-7 the one-worker hand-over (`before`, `active`, `runner`, count,
    roster version), words 8.. next wake per process, then the generation of each process's
    semaphores, then each process's pid."""

    def __init__(self, ns: Namespace, create: bool):
        size = 8 * (_OFF_PID + _MAX_PROCESSES)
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

    def __init__(self, ns: Namespace, processes: list[str], index: int, stop: StopFlag | None = None):
        self.stop = stop or StopFlag()
        self._ns = ns
        self._state = _LockstepState(ns, create=False)
        self._words = self._state.words
        self._index = _OFF_WAKE + index
        self._go = posix_ipc.Semaphore(_sem_name(ns, "go", processes[index]))
        self._done = posix_ipc.Semaphore(_sem_name(ns, "done", processes[index]))
        self._turn_ns: int | None = None  # the time of its current turn (None before the first)
        self._registered = False  # its first sleep registers with the supervisor
        one_worker = self._words[_OFF_WORKERS] == 1
        self._ended = None if one_worker else posix_ipc.Semaphore(_ended_name(ns))
        self._handback = posix_ipc.Semaphore(_handback_name(ns)) if one_worker else None
        self._names = processes
        self._peers: list[posix_ipc.Semaphore | None] = [None] * len(processes)  # their `go`, opened on first use
        self._peer_gens = [-1] * len(processes)
        self._roster = -1  # the roster version its pidfds are of
        self._pidfds: list[int] = []
        self._deaths = select.poll()  # the other processes' pidfds: readable once one has exited
        self._peer_gone = False  # one had exited before its pidfd could be opened (or the kernel has no pidfds)

    def now_ns(self) -> int:
        turn = self._turn_ns
        return int(self._words[_OFF_TIME]) if turn is None else turn

    def sleep_until(self, deadline_ns: int) -> bool:
        self._words[self._index] = deadline_ns
        if self._handback is not None and self._registered:
            self._hand_over()
        else:
            self._registered = True
            self._done.release()
            if self._ended is not None:
                self._ended.release()
        while True:
            if self.stop.is_set or self._words[_OFF_STOP]:
                return False
            if not _acquire(self._go, 0.5):  # a timeout or a signal: look at the stop flags again
                continue
            self._turn_ns = deadline_ns
            return not (self.stop.is_set or self._words[_OFF_STOP])

    def _hand_over(self) -> None:
        """One worker: give the next turn to its process, or back to the supervisor when it wakes
        at or after `before`."""
        words = self._words
        if words[_OFF_ROSTER] != self._roster:
            self._watch_peers()
        best, best_wake = -1, 0
        if not (self._peer_gone or self._deaths.poll(0)):  # after a death the supervisor takes the next turn
            n = len(self._names)
            wakes = words[_OFF_WAKE:_OFF_WAKE + n].tolist()
            active = int(words[_OFF_ACTIVE])
            for i in range(n):
                if active >> i & 1 and (best < 0 or wakes[i] < best_wake):
                    best, best_wake = i, wakes[i]
        if best < 0 or best_wake >= words[_OFF_BEFORE]:
            words[_OFF_RUNNER] = _SUPERVISOR_TURN
            self._handback.release()
            return
        gen = int(words[_OFF_GEN + best])
        if gen != self._peer_gens[best]:  # first use, or the process was respawned
            if self._peers[best] is not None:
                self._peers[best].close()
            self._peers[best] = posix_ipc.Semaphore(_sem_name(self._ns, "go", self._names[best]))
            self._peer_gens[best] = gen
        if best_wake > words[_OFF_TIME]:
            words[_OFF_TIME] = best_wake
        words[_OFF_RUNNER] = best
        words[_OFF_HANDOVERS] += 1
        self._peers[best].release()

    def _watch_peers(self) -> None:
        """A pidfd of every other running process, as the roster now lists them."""
        for fd in self._pidfds:
            self._deaths.unregister(fd)
            os.close(fd)
        self._pidfds, self._peer_gone = [], False
        self._roster = int(self._words[_OFF_ROSTER])
        own = self._index - _OFF_WAKE
        for i, pid in enumerate(self._words[_OFF_PID:_OFF_PID + len(self._names)].tolist()):
            if pid and i != own:
                try:
                    fd = os.pidfd_open(pid)
                except OSError:  # it has exited already (or no pidfds: every turn goes back to the supervisor)
                    self._peer_gone = True
                    continue
                self._pidfds.append(fd)
                self._deaths.register(fd, select.POLLIN)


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
        # several workers: any process's end of turn; one: the turn handed back
        self._ended = self._fresh(_ended_name(ns)) if workers > 1 else None
        self._handback = self._fresh(_handback_name(ns)) if workers == 1 else None
        self.names = list(processes)
        self._slot = {name: _OFF_WAKE + i for i, name in enumerate(processes)}
        self._go: dict[str, posix_ipc.Semaphore] = {}
        self._done: dict[str, posix_ipc.Semaphore] = {}
        for name in processes:
            self.reset_process(name)

    @property
    def now_ns(self) -> int:
        return int(self._words[_OFF_TIME])

    @staticmethod
    def _fresh(sem_name: str) -> posix_ipc.Semaphore:
        try:
            posix_ipc.unlink_semaphore(sem_name)
        except posix_ipc.ExistentialError:
            pass
        return posix_ipc.Semaphore(sem_name, posix_ipc.O_CREX, mode=0o600, initial_value=0)

    def reset_process(self, name: str) -> None:
        """Fresh semaphores for a process about to be (re)spawned: a post meant for its previous
        instance goes to the old ones, and the new generation tells the others to open these."""
        for kind, table in (("go", self._go), ("done", self._done)):
            if name in table:
                table[name].close()
            table[name] = self._fresh(_sem_name(self._ns, kind, name))
        self._words[_OFF_GEN + self._slot[name] - _OFF_WAKE] += 1

    def set_pid(self, name: str, pid: int) -> None:
        """The pid of a process just spawned, or 0 once it has exited (the others watch it)."""
        self._words[_OFF_PID + self._slot[name] - _OFF_WAKE] = pid
        self._words[_OFF_ROSTER] += 1

    def wakes_ns(self) -> list[int]:
        """Every process's next wake time, in table order."""
        return self._words[_OFF_WAKE:_OFF_WAKE + len(self.names)].tolist()

    def wait_done(self, name: str, timeout_s: float) -> bool:
        """Wait for a process to finish its turn (or to register); False on timeout (0: do not wait)."""
        return _acquire(self._done[name], timeout_s)

    def wait_ended(self, timeout_s: float) -> bool:
        """With several workers: wait until some process posts the end of a turn (or registers);
        False on timeout. Which one: `wait_done(name, 0)`; a post may be of a turn already taken that way."""
        assert self._ended is not None
        return _acquire(self._ended, timeout_s)

    def give_turn(self, name: str) -> None:
        """Let the process run one cycle at its wake time (word 0: the latest time handed out)."""
        wake = self._words[self._slot[name]]
        if wake > self._words[_OFF_TIME]:
            self._words[_OFF_TIME] = wake
        self._words[_OFF_RUNNER] = self._slot[name] - _OFF_WAKE
        self._go[name].release()

    # --- one worker: the processes hand the turns over among themselves -----------------------
    def chain(self, before_ns: int, active: int) -> None:
        """Processes may hand over turns that wake before `before_ns` (0: none, the next comes back
        to the supervisor), to the processes of the mask `active`."""
        self._words[_OFF_ACTIVE] = active
        self._words[_OFF_BEFORE] = before_ns

    def wait_handback(self, timeout_s: float) -> bool:
        """Wait until a process hands the turn back; False on timeout."""
        assert self._handback is not None
        return _acquire(self._handback, timeout_s)

    def runner(self) -> int | None:
        """The index of the process whose turn it is; None while one hands the turn back."""
        runner = int(self._words[_OFF_RUNNER])
        return None if runner == _SUPERVISOR_TURN else runner

    def handovers(self) -> int:
        """Turns the processes handed over among themselves so far."""
        return int(self._words[_OFF_HANDOVERS])

    def stop_all(self) -> None:
        """Raise the stop flag and wake every process so it can exit its loop."""
        self._words[_OFF_STOP] = 1
        for sem in self._go.values():
            sem.release()

    def close(self) -> None:
        for table in (self._go, self._done):
            for sem in table.values():
                sem.close()
        for sem in (self._ended, self._handback):
            if sem is not None:
                sem.close()
