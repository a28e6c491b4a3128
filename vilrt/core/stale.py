"""What crashed instances left in shared memory, and its removal (`vilrt clean`).

A supervisor removes its namespace's objects when it stops. One killed outright (SIGKILL, the OOM
killer) leaves them in /dev/shm: ring segments, CAN rings, the lock-step state and semaphores,
the fault switches, manifest and lock file, and its command queue. The next start in the same
namespace removes them (`InstanceLock.acquire`, `CommandQueue`), but a namespace that is never
started again (a benchmark's, a test's, a crashed campaign worker's) keeps them until reboot: 2-4 MiB
of tmpfs each, and a message queue that counts against the user's RLIMIT_MSGQUEUE (819200 bytes by
default: after ~90 leaked queues no `vilrt start` of that user can create its own).

`namespaces_present` finds every namespace that has objects in /dev/shm (or /dev/mqueue), `survey`
what they are and whether a live supervisor holds the namespace; `remove` takes the namespace's
lock as a starting supervisor would (so a start cannot race it, and a running instance is
refused), removes every object and releases the lock. A namespace in use without a supervisor
(python-can tools on a `vilrt_shm` channel) counts as in use while a node of it lives; other
processes that open a namespace's rings without an instance (the project's benchmarks and tests)
are not seen: do not clean every namespace while they run.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import posix_ipc

from vilrt.core.estop import queue_name
from vilrt.drivers.can_channel import live_node_pids
from vilrt.shm.instance import InstanceLock, NoInstance, is_held, read_manifest
from vilrt.shm.namespace import SHM_DIR, Namespace

MQUEUE_DIR = "/dev/mqueue"  # the message queues, where that file system is mounted (not needed to remove one)
_PREFIXES = ("vilrt.", "sem.vilrt.")  # shared-memory objects, (POSIX) named semaphores, message queues


@dataclass(frozen=True)
class Leftovers:
    """One namespace's objects: those in /dev/shm and its command queue."""

    namespace: str
    paths: tuple[str, ...]  # in /dev/shm
    tmpfs_bytes: int  # memory they take (allocated blocks, not their nominal sizes)
    queue: bool  # its command queue exists
    owner: str | None  # who uses it: a live supervisor ("supervisor pid N") or live CAN bus nodes; None if stale

    @property
    def stale(self) -> bool:
        return self.owner is None

    @property
    def objects(self) -> int:
        return len(self.paths) + self.queue


def namespaces_present(dirs: tuple[str, ...] = (SHM_DIR, MQUEUE_DIR)) -> list[str]:
    """Every namespace with at least one object in `dirs` (those that exist), sorted; names that are
    not a valid namespace are not vilrt's and are ignored. Without /dev/mqueue mounted, a namespace
    that left only its command queue is not found (`remove` by name still removes it)."""
    found = set()
    entries = [e for d in dirs if os.path.isdir(d) for e in os.listdir(d)]
    for entry in entries:
        for prefix in _PREFIXES:
            if entry.startswith(prefix):
                name = entry[len(prefix):].split(".", 1)[0]
                try:
                    found.add(Namespace(name).name)
                except ValueError:
                    pass
    return sorted(found)


def survey(name: str) -> Leftovers:
    """The objects of namespace `name` and who uses it (a live supervisor, live bus nodes), if anyone."""
    ns = Namespace(name)
    paths, size = [], 0
    for path in ns.leftovers():
        try:
            size += os.stat(path).st_blocks * 512
            paths.append(path)
        except FileNotFoundError:  # removed by its owner meanwhile
            pass
    return Leftovers(name, tuple(paths), size, _queue_exists(ns), _owner(ns))


def remove(name: str) -> list[str]:
    """Remove every object of the stale namespace `name` (InstanceRunning if a live supervisor holds
    it; the caller checks `survey(name).stale` for bus nodes without one); returns what was removed,
    its command queue included."""
    ns = Namespace(name)
    before = ns.leftovers()
    lock = InstanceLock(ns)
    lock.acquire()
    lock.release()  # removes every object, the lock file last
    removed = [path for path in before if not os.path.exists(path)]
    try:
        posix_ipc.unlink_message_queue(queue_name(ns))
        removed.append(f"message queue {queue_name(ns)}")
    except posix_ipc.ExistentialError:
        pass
    return removed


def _queue_exists(ns: Namespace) -> bool:
    try:
        posix_ipc.MessageQueue(queue_name(ns)).close()
        return True
    except posix_ipc.ExistentialError:
        return False


def _owner(ns: Namespace) -> str | None:
    """Who uses `ns`: a live supervisor (its lock), else live `vilrt_shm` bus nodes (a python-can tool
    on the namespace without an instance); None when nobody does."""
    if is_held(ns):
        try:
            return f"supervisor pid {read_manifest(ns).supervisor_pid}"
        except NoInstance:
            return "a supervisor starting or stopping"
    nodes = live_node_pids(ns)
    if nodes:
        return f"vilrt_shm bus nodes, pid {', '.join(map(str, sorted(nodes)))}"
    return None
