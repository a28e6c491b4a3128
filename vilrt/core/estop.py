"""The e-stop latch and the command queue through which operators and tools reach the supervisor.

Only the supervisor writes the `estop` topic. Anyone else (the dashboard, `vilrt estop`) sends a
JSON command on the POSIX message queue `/vilrt.<namespace>.cmd`:
`{"cmd": "estop", "reason": ..., "source": ...}`, `{"cmd": "reset", "source": ...}` or
`{"cmd": "stop", "reason": ..., "source": ...}` (a clean stop of the instance: the dashboard's `q`
in `vilrt start`).
A latch keeps its first reason until an explicit reset; a reset is refused while its cause
(a critical process not running) persists. A reset that carries ``"reply": PID`` is answered on
the asker's queue `/vilrt.<namespace>.reply.<PID>` (`ask`): `{"ok": true}` or `{"ok": false,
"reason": ...}`.
"""

from __future__ import annotations

import json
import logging
import os

import posix_ipc

from vilrt.shm.instance import NoInstance
from vilrt.shm.namespace import Namespace
from vilrt.shm.ring import RingWriter

log = logging.getLogger(__name__)

MAX_COMMAND_BYTES = 1024


def queue_name(ns: Namespace) -> str:
    return f"/{ns.prefix}cmd"


class CommandQueueError(RuntimeError):
    """The supervisor cannot create its command queue (the instance does not start)."""


class EstopLatch:
    """Latched e-stop state, published on the `estop` topic by its owner (the supervisor)."""

    def __init__(self, writer: RingWriter):
        self._writer = writer
        self.latched = False
        self.reason = ""
        self.source = ""
        self.latch_count = 0
        self.latched_t_ns = 0
        self._published: tuple | None = None  # (t_ns, state) of the newest record

    def latch(self, reason: str, source: str, now_ns: int, fault: bool = True) -> bool:
        """Latch with a reason; True if this call latched it (False: already latched). `fault=False`
        for the supervisor's latch at every shutdown (the car held braked while the processes stop),
        which is logged as information, not as an error."""
        if self.latched:
            log.warning("e-stop already latched (%s); also: %s [%s]", self.reason, reason, source)
            return False
        self.latched, self.reason, self.source = True, reason, source
        self.latched_t_ns = now_ns
        self.latch_count += 1
        if fault:
            log.error("E-STOP latched: %s [source: %s]", reason, source)
        else:
            log.info("e-stop latched to hold the car braked: %s [source: %s]", reason, source)
        self.publish(now_ns)
        return True

    def reset(self, now_ns: int, source: str) -> None:
        if self.latched:
            log.warning("e-stop reset by %s (was: %s)", source, self.reason)
        self.latched, self.reason, self.source = False, "", source
        self.publish(now_ns)

    def publish(self, now_ns: int) -> None:
        """One record of the latch state at `now_ns`; a repeat of the newest record (a latch and the
        periodic record at the same instant) is not published twice."""
        state = (now_ns, self.latched, self.latch_count, self.latched_t_ns, self.reason, self.source)
        if state == self._published:
            return
        self._published = state
        r = self._writer.record
        r["t_ns"] = now_ns
        r["latched"] = self.latched
        r["latch_count"] = self.latch_count
        r["latched_t_ns"] = self.latched_t_ns
        r["reason"] = self.reason.encode()[:160]
        r["source"] = self.source.encode()[:32]
        self._writer.publish()


COMMANDS = ("estop", "reset", "stop")


class CommandQueue:
    """The supervisor's end of the command queue (created and removed by it)."""

    def __init__(self, ns: Namespace):
        self.name = queue_name(ns)
        try:
            posix_ipc.unlink_message_queue(self.name)
        except posix_ipc.ExistentialError:
            pass
        try:
            self._mq = posix_ipc.MessageQueue(self.name, posix_ipc.O_CREX, mode=0o600,
                                              max_messages=8, max_message_size=MAX_COMMAND_BYTES)
        except OSError as exc:  # posix_ipc words RLIMIT_MSGQUEUE's EMFILE as "maximum number of files open"
            raise CommandQueueError(
                f"cannot create the command queue {self.name}: {exc}. If the user's message-queue limit "
                f"(`ulimit -q`, bytes) is used up by the queues of killed instances, `vilrt clean` removes "
                f"them (a queue whose instance left nothing else it finds with /dev/mqueue mounted: "
                f"`mount -t mqueue none /dev/mqueue`)") from None
        self.rejected = 0

    def poll(self) -> list[dict]:
        """All pending well-formed commands; malformed ones are counted and logged."""
        commands = []
        while True:
            try:
                raw, _ = self._mq.receive(0)
            except posix_ipc.BusyError:
                return commands
            try:
                cmd = json.loads(raw)
                if not isinstance(cmd, dict) or cmd.get("cmd") not in COMMANDS:
                    raise ValueError(f"unknown command {cmd!r}")
                commands.append(cmd)
            except ValueError as exc:
                self.rejected += 1
                log.warning("rejected command %r: %s", raw[:80], exc)

    def close(self) -> None:
        self._mq.close()
        try:
            posix_ipc.unlink_message_queue(self.name)
        except posix_ipc.ExistentialError:
            pass


def reply_queue_name(ns: Namespace, pid: int) -> str:
    return f"/{ns.prefix}reply.{pid}"


def send_reply(ns: Namespace, pid: int, answer: dict) -> None:
    """Answer a command on its asker's reply queue; nothing if the asker is gone or its queue is full."""
    try:
        mq = posix_ipc.MessageQueue(reply_queue_name(ns, pid))
    except posix_ipc.ExistentialError:
        return
    try:
        mq.send(json.dumps(answer).encode(), timeout=0)
    except posix_ipc.BusyError:
        pass
    finally:
        mq.close()


def ask(ns: Namespace, cmd: dict, timeout_s: float) -> dict | None:
    """Send a command that the supervisor answers; its answer, None if none came within `timeout_s`."""
    name = reply_queue_name(ns, os.getpid())
    try:
        posix_ipc.unlink_message_queue(name)  # left by a killed asker of the same pid
    except posix_ipc.ExistentialError:
        pass
    mq = posix_ipc.MessageQueue(name, posix_ipc.O_CREX, mode=0o600, max_messages=1, max_message_size=MAX_COMMAND_BYTES)
    try:
        send_command(ns, cmd | {"reply": os.getpid()})
        raw, _ = mq.receive(timeout_s)
        return json.loads(raw)
    except posix_ipc.BusyError:
        return None
    finally:
        mq.close()
        posix_ipc.unlink_message_queue(name)


def send_command(ns: Namespace, cmd: dict) -> None:
    """Send a command to the running supervisor of `ns` (NoInstance if none)."""
    try:
        mq = posix_ipc.MessageQueue(queue_name(ns))
    except posix_ipc.ExistentialError:
        raise NoInstance(f"no running vilrt instance with namespace '{ns.name}'") from None
    try:
        mq.send(json.dumps(cmd).encode(), timeout=1.0)
    finally:
        mq.close()
