"""The directory of one `vilrt_shm` CAN channel: which nodes exist, which closed, when, and how much they sent.

One small file in /dev/shm per channel, `/vilrt.<namespace>.can.<channel>.dir`: a header with a
generation counter and a table of `SLOTS` node entries (state, serial, pid, node number,
registration time, close time, frames sent). A node registers after it created its transmit ring,
so a receiver that reads an entry can open the ring it names. Receivers poll the generation (one
atomic load) and re-read the table only when it changed, so a new node is heard at once.

Writers (register, close, reap) hold an exclusive `flock` on the file, which the kernel releases
when a process dies, so a SIGKILL never leaves the channel locked. Readers take no lock: the
generation is the table's seqlock. A writer makes it odd, writes the entry word by word (release
stores) and makes it even again; a reader (`snapshot`) takes the table only if it read the same
even generation before and after it (acquire loads), else it tries again on its next poll. A
writer rewrites live entries (OPEN -> CLOSED -> REAPED, a tombstone's slot reused), so an entry
read while it is written would mix old and new words: a node then read as another node's ring
(before the seqlock: one frame in some thousand short-lived nodes lost and another delivered twice).

Lifetime: a closing node's ring outlives it, so a sender that sends and exits at once still
reaches everybody. Its entry says CLOSED with the number of frames sent; any node's `reap` unlinks
the ring `GRACE_NS` after the close and leaves a REAPED tombstone, from which a receiver that never
opened the ring counts those frames lost. A node whose pid is gone is closed by the next reaper.
When the last live node of a channel closes, it unlinks every ring and the directory itself; an
opener that was waiting for the lock on that file sees it unlinked and starts a fresh one.
"""

from __future__ import annotations

import fcntl
import glob
import mmap
import os
import time
from collections.abc import Callable
from dataclasses import dataclass

from vilrt.shm import _seqlock
from vilrt.shm.instance import pid_alive
from vilrt.shm.namespace import SHM_DIR, Namespace

MAGIC = b"VILRTCHD"
VERSION = 1
SLOTS = 256
GRACE_NS = 5_000_000_000  # a closed node's ring lives this long for receivers that have not opened it
FREE, OPEN, CLOSED, REAPED = 0, 1, 2, 3

_OFF_VERSION, _OFF_GENERATION, _OFF_SERIAL = 8, 16, 24
HEADER_SIZE = 64
# an entry: the state word, then serial, pid, node, open_ns, close_ns, frames (u64 words; times in ns)
_FIELDS = 6
ENTRY_SIZE = 64
SIZE = HEADER_SIZE + SLOTS * ENTRY_SIZE


class ChannelError(RuntimeError):
    """The directory file exists but is not a channel directory of this layout, or is full."""


@dataclass(frozen=True, slots=True)
class Entry:
    """One node of the channel as its directory entry describes it."""

    slot: int
    state: int
    serial: int  # unique per directory, in registration order
    pid: int
    node: int  # the node's number within its process
    open_ns: int  # monotonic ns of registration
    close_ns: int
    frames: int  # frames the node sent (set at close)

    @property
    def ring(self) -> str:
        """Suffix of the node's transmit ring name (`can.<channel>.<ring>`)."""
        return f"{self.pid}-{self.node}"


def ring_topic(channel: str, ring: str) -> str:
    return f"can.{channel}.{ring}"


def reap_due(e: Entry, now_ns: int) -> bool:
    """True if `reap` has work on `e`: its process is gone, or it closed `GRACE_NS` ago."""
    if e.state == OPEN:
        return not pid_alive(e.pid)
    return e.state == CLOSED and now_ns - e.close_ns >= GRACE_NS


def live_node_pids(ns: Namespace) -> set[int]:
    """The pids of the live OPEN nodes of every channel of `ns` (python-can buses, with or without a
    supervisor), read from a snapshot of each directory file: nothing is created, locked or mapped."""
    pids = set()
    for path in glob.glob(f"{SHM_DIR}/{glob.escape(ns.prefix)}can.*.dir"):
        raw = _settled_read(path)
        if raw is None or len(raw) != SIZE or raw[0:8] != MAGIC:
            continue  # gone, or not a directory of this layout: no node of it can be alive and of this version
        for slot in range(SLOTS):
            off = HEADER_SIZE + slot * ENTRY_SIZE
            if int.from_bytes(raw[off:off + 8], "little") == OPEN:
                pid = int.from_bytes(raw[off + 16:off + 24], "little")
                if pid_alive(pid):
                    pids.add(pid)
    return pids


def _settled_read(path: str, tries: int = 100) -> bytes | None:
    """The directory file's bytes with no write in progress or in between (an even generation and
    the same bytes read twice), or None if it is gone; after `tries`, the last read as it is."""
    raw = None
    for _ in range(tries):
        try:
            with open(path, "rb") as fh:
                first = fh.read(SIZE)
                fh.seek(0)
                raw = fh.read(SIZE)
        except FileNotFoundError:  # the channel's last node removed it meanwhile
            return None
        if raw == first and not int.from_bytes(raw[_OFF_GENERATION:_OFF_GENERATION + 8], "little") & 1:
            return raw
        time.sleep(0.001)
    return raw


class ChannelDirectory:
    """One node's handle on the directory of its channel."""

    def __init__(self, ns: Namespace, channel: str):
        self._ns = ns
        self.channel = channel
        self.path = f"{SHM_DIR}/{ns.prefix}can.{channel}.dir"
        self._fd, self._map = self._open_locked()
        fcntl.flock(self._fd, fcntl.LOCK_UN)

    # --- lock-free reading -------------------------------------------------------------------
    @property
    def generation(self) -> int:
        """Changes with every write of the table; odd while a writer is writing it."""
        return _seqlock.load_u64(self._map, _OFF_GENERATION)

    def snapshot(self) -> tuple[int, list[Entry]] | None:
        """(generation, every used slot) read without the lock, or None if a writer changed the
        table meanwhile (try again later)."""
        generation = self.generation
        if generation & 1:
            return None
        entries = self.entries()
        return (generation, entries) if self.generation == generation else None

    def entries(self) -> list[Entry]:
        """Every used slot, in slot order: consistent under the lock (writers) or inside `snapshot`."""
        out = []
        m = self._map
        for slot in range(SLOTS):
            off = HEADER_SIZE + slot * ENTRY_SIZE
            state = _seqlock.load_u64(m, off)
            if state != FREE:
                out.append(Entry(slot, state, *(_seqlock.load_u64(m, off + 8 + 8 * i) for i in range(_FIELDS))))
        return out

    # --- writing (under the lock) ------------------------------------------------------------
    def register(self, node: int) -> tuple[Entry, list[Entry], int]:
        """Enter node `node` of this process as OPEN (its ring must exist already).

        Returns its entry, the table as it was just before (every node registered later has a
        later `open_ns`) and the generation just after, read together under the lock.
        """
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        try:
            if os.fstat(self._fd).st_nlink == 0:  # the channel's last node removed it since our open
                self._reopen_locked()
            before = self.entries()
            serial = _seqlock.load_u64(self._map, _OFF_SERIAL) + 1
            _seqlock.store_u64(self._map, _OFF_SERIAL, serial)
            entry = Entry(self._free_slot(before), OPEN, serial, os.getpid(), node, time.monotonic_ns(), 0, 0)
            self._write(entry)
            return entry, before, self.generation
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)

    def close_node(self, entry: Entry, frames: int) -> None:
        """Mark `entry` CLOSED after `frames` frames; the last live node removes the whole channel."""
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        try:
            if os.fstat(self._fd).st_nlink == 0:
                return  # the channel was removed under us (the supervisor's clean-up): nothing to mark
            current = {e.slot: e for e in self.entries()}.get(entry.slot)
            if current is None or current.serial != entry.serial:
                return
            self._write(_closed(current, time.monotonic_ns(), frames))
            others = [e for e in self.entries() if e.state == OPEN and pid_alive(e.pid)]
            if not others:
                self._remove_channel()
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            self._unmap()

    def reap(self, now_ns: int, frames_of: Callable[[Entry], int]) -> None:
        """Close nodes whose process is gone (`frames_of(entry)` = frames in its ring) and unlink the
        rings of nodes closed `GRACE_NS` ago. Does nothing if another node holds the lock (the
        caller's next round tries again)."""
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return
        try:
            for e in self.entries():
                if not reap_due(e, now_ns):
                    continue
                if e.state == OPEN:
                    self._write(_closed(e, now_ns, frames_of(e)))
                else:
                    self._unlink_ring(e)
                    self._write(Entry(e.slot, REAPED, e.serial, e.pid, e.node, e.open_ns, e.close_ns, e.frames))
        finally:
            fcntl.flock(self._fd, fcntl.LOCK_UN)

    # --- internals ---------------------------------------------------------------------------
    def _open_locked(self) -> tuple[int, mmap.mmap]:
        """Open (creating if needed) the directory file and return it locked and mapped."""
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                st = os.fstat(fd)
                if st.st_nlink == 0:  # unlinked by the channel's last node while we waited: start over
                    os.close(fd)
                    continue
                if st.st_size == 0:
                    os.ftruncate(fd, SIZE)
                    buf = mmap.mmap(fd, SIZE)
                    buf[_OFF_VERSION:_OFF_VERSION + 4] = VERSION.to_bytes(4, "little")
                    buf[0:8] = MAGIC
                    return fd, buf
                if st.st_size != SIZE:
                    raise ChannelError(f"{self.path}: not a vilrt_shm channel directory ({st.st_size} bytes, "
                                       f"expected {SIZE})")
                buf = mmap.mmap(fd, SIZE)
                version = int.from_bytes(buf[_OFF_VERSION:_OFF_VERSION + 4], "little")
                if bytes(buf[0:8]) != MAGIC or version != VERSION:
                    buf.close()
                    raise ChannelError(f"{self.path}: not a vilrt_shm channel directory of version {VERSION}")
                return fd, buf
            except BaseException:
                os.close(fd)
                raise

    def _reopen_locked(self) -> None:
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        self._unmap()
        self._fd, self._map = self._open_locked()

    def _free_slot(self, entries: list[Entry]) -> int:
        used = {e.slot: e for e in entries}
        for slot in range(SLOTS):
            if slot not in used:
                return slot
        tombstones = [e for e in entries if e.state == REAPED]
        if not tombstones:
            raise ChannelError(f"{self.path}: all {SLOTS} node entries are in use")
        return min(tombstones, key=lambda e: e.serial).slot

    def _write(self, e: Entry) -> None:
        """Write entry `e` inside the seqlock (release stores: the odd generation is seen before
        any word of the entry, the entry before the even one). A generation left odd by a writer
        that died mid-write is passed over to the next odd value."""
        m = self._map
        generation = _seqlock.load_u64(m, _OFF_GENERATION)
        generation += 2 if generation & 1 else 1
        _seqlock.store_u64(m, _OFF_GENERATION, generation)
        off = HEADER_SIZE + e.slot * ENTRY_SIZE
        for i, word in enumerate((e.serial, e.pid, e.node, e.open_ns, e.close_ns, e.frames)):
            _seqlock.store_u64(m, off + 8 + 8 * i, word)
        _seqlock.store_u64(m, off, e.state)
        _seqlock.store_u64(m, _OFF_GENERATION, generation + 1)

    def _unlink_ring(self, e: Entry) -> None:
        try:
            os.unlink(f"{SHM_DIR}{self._ns.segment(ring_topic(self.channel, e.ring))}")
        except FileNotFoundError:
            pass

    def _remove_channel(self) -> None:
        for e in self.entries():
            if e.state in (OPEN, CLOSED):
                self._unlink_ring(e)
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass

    def _unmap(self) -> None:
        try:
            self._map.close()
        except BufferError:
            pass
        os.close(self._fd)


def _closed(e: Entry, close_ns: int, frames: int) -> Entry:
    return Entry(e.slot, CLOSED, e.serial, e.pid, e.node, e.open_ns, close_ns, frames)
