"""Ownership of a namespace by one running supervisor, and its manifest.

The supervisor of namespace N holds an exclusive `flock` on `/dev/shm/vilrt.N.lock` for its whole
life. The kernel drops that lock when the supervisor dies in any way, so a new start that gets
the lock knows every other `vilrt.N.*` object is stale, removes it and says so; a start that
cannot get the lock names the running instance instead of corrupting it.

The manifest (`/dev/shm/vilrt.N.manifest`, JSON) tells attaching tools (`vilrt status`,
`vilrt topics`, `vilrt echo`, the dashboard) which processes and topics the instance runs.
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import time
from dataclasses import dataclass

from vilrt.shm.namespace import SHM_DIR, Namespace, StaleObjectError

log = logging.getLogger(__name__)


class InstanceRunning(RuntimeError):
    """Another live supervisor owns the namespace."""


class NoInstance(RuntimeError):
    """No running instance has this namespace."""


@dataclass(frozen=True)
class Manifest:
    namespace: str
    supervisor_pid: int
    config_path: str
    clock_mode: str
    started_unix_ns: int
    stack: str  # the stack table ("module:ATTR", vilrt.core.stack) whose topics the instance created
    processes: tuple[tuple[str, float], ...]  # (name, rate_hz) in table order
    topics: tuple[str, ...]


def manifest_path(ns: Namespace) -> str:
    return f"{SHM_DIR}/{ns.prefix}manifest"


def lock_path(ns: Namespace) -> str:
    return f"{SHM_DIR}/{ns.prefix}lock"


class InstanceLock:
    """The exclusive claim of one supervisor on a namespace."""

    def __init__(self, ns: Namespace):
        self.ns = ns
        self.path = lock_path(ns)
        self._fd: int | None = None
        self.removed_stale: list[str] = []

    def acquire(self) -> None:
        """Claim the namespace and remove what a crashed instance left behind."""
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise InstanceRunning(f"instance '{self.ns.name}' is already running ({_describe_owner(self.ns)}); "
                                      f"stop it first or choose another namespace") from None
            try:  # the previous owner may have unlinked the file between our open and flock
                if os.fstat(fd).st_ino == os.stat(self.path).st_ino:
                    break
            except FileNotFoundError:
                pass
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        try:
            self.removed_stale = self.ns.remove_all(keep=(self.path,))
        except StaleObjectError:  # a stale object in the way: the namespace cannot be used, nothing claimed
            self._drop_lock(fd)
            raise
        self._fd = fd

    def release(self) -> None:
        """Remove every object of the namespace, the lock file last, then drop the lock."""
        if self._fd is None:
            return
        try:
            self.ns.remove_all(keep=(self.path,))
        except StaleObjectError as exc:  # at shutdown: say so, remove the lock and drop it all the same
            log.warning("%s", exc)
        self._drop_lock(self._fd)
        self._fd = None

    def _drop_lock(self, fd: int) -> None:
        """Unlink the lock file while holding it (a waiting opener sees it unlinked), then drop it."""
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        os.close(fd)


def wait_until_free(ns: Namespace, timeout_s: float, poll_s: float = 0.1) -> bool:
    """Wait until no live supervisor holds `ns` (e.g. one still stopping after its campaign worker
    was lost); False if one still does after `timeout_s`. Creates nothing."""
    deadline = time.monotonic() + timeout_s
    while is_held(ns):
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True


def is_held(ns: Namespace) -> bool:
    """Whether a live supervisor holds `ns` (a crashed owner's lock file is not held). Creates nothing."""
    try:
        fd = os.open(lock_path(ns), os.O_RDWR)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False  # free: the next supervisor (or `vilrt clean`) removes what a crashed owner left
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def _describe_owner(ns: Namespace) -> str:
    try:
        m = read_manifest(ns)
        return f"supervisor pid {m.supervisor_pid}, config {m.config_path}"
    except NoInstance:
        return "starting or stopping"


def write_manifest(ns: Namespace, manifest: Manifest) -> None:
    path = manifest_path(ns)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(manifest.__dict__, fh)
    os.replace(tmp, path)


def read_manifest(ns: Namespace) -> Manifest:
    """The manifest of the running instance of `ns`, or NoInstance."""
    try:
        with open(manifest_path(ns)) as fh:
            raw = json.load(fh)
    except FileNotFoundError:
        raise NoInstance(f"no running vilrt instance with namespace '{ns.name}'") from None
    except (OSError, ValueError) as exc:
        raise NoInstance(f"instance '{ns.name}': unreadable manifest ({exc})") from None
    if not pid_alive(raw.get("supervisor_pid", 0)):
        raise NoInstance(f"instance '{ns.name}' is not running (stale manifest of pid {raw.get('supervisor_pid')}; "
                         f"`vilrt clean -n {ns.name}` removes what it left)")
    raw["processes"] = tuple((n, float(r)) for n, r in raw["processes"])
    raw["topics"] = tuple(raw["topics"])
    return Manifest(**raw)


def pid_alive(pid: int) -> bool:
    """True if a process with this pid exists (one we may not signal exists too); a pid read from
    a damaged or stale file (<= 0, out of range) is not alive."""
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except PermissionError:
        return True
    except (OSError, OverflowError, ValueError):  # ProcessLookupError among them
        return False
    return True
