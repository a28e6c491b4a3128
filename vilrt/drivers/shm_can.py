"""`vilrt_shm`: a python-can interface that connects OS processes through shared memory.

The bench has no CAN hardware and no `vcan` kernel module, and python-can's `virtual` bus only
connects buses inside one process. This interface gives the bench a bus that crosses
processes, so drivers and the simulated plant use `can.Bus(interface="vilrt_shm", ...)` exactly
as they would use `socketcan` on the car.

    bus = can.Bus(interface="vilrt_shm", channel="vehicle", namespace="vilrt", fd=False,
                  receive_own_messages=False, can_filters=[{"can_id": 0x7E8, "can_mask": 0x7F8}])

Design: every bus object is a node with its own transmit ring (`vilrt.shm.ring`, one writer:
the node), named `/vilrt.<namespace>.can.<channel>.<pid>-<n>`, and an entry in the channel's
directory (`vilrt.drivers.can_channel`), written at open. A node receives by polling the rings
of all other nodes of its channel; it checks the directory's generation on every poll, so it
hears a new node at once, and it merges frames in timestamp order. Guarantees: frames of one
sender arrive in the order sent, at every receiver, and every frame a receiver should see is
delivered or counted in `frames_lost`: when the receiver falls more than a ring (`RING_DEPTH`
frames) behind a sender, or when a sender's ring was removed (`can_channel.GRACE_NS` after the
sender closed or died) before the receiver read it. A closed node's ring outlives it, so a sender
that sends and exits at once reaches everybody. A receiver sees only frames sent after it opened.

Frames follow python-can's `Message`: `timestamp` is epoch seconds (the ring orders by the
monotonic clock; a node converts with the wall-clock offset taken at its open, so its timestamps
never go back), a node's own echo (`receive_own_messages=True`) has `is_rx=False`. `send()`
refuses, with `CanOperationError`, what is not a CAN frame (ids beyond 11/29 bits, more than 8
bytes without `is_fd`, FD lengths other than 0-8, 12, 16, 20, 24, 32, 48, 64, FD frames on a
bus opened without `fd=True`) and any call after `shutdown()`. `fd` is honoured (`protocol` is
CAN_FD or CAN_20; a classic node ignores FD frames and counts them in `frames_fd_ignored`), while
`bitrate`, `data_bitrate` and timing are accepted and not emulated: frames are not timed, there
is no arbitration and no bus load. `send()` is thread-safe (`send_periodic` may run beside it).
Receive filters (`can_filters`, `set_filters`) act like a CAN controller's acceptance filter or
socketcan's kernel filter: a frame no filter accepts is dropped before a `Message` is built
(python-can's rule, `BusABC._matches_filters`, applied to the raw id), so a node that needs a
few ids of a busy channel pays nothing for the rest.

The namespace defaults to `$VILRT_NAMESPACE`, else "vilrt"; the supervisor removes every ring of
its namespace at start and exit, and the last node of a channel to close removes the channel.
While the instance's CAN_CUT fault switch (`vilrt.core.faults`) is set, frames are dropped at the
sender, as on a cut bus (counted in `frames_cut`).
"""

from __future__ import annotations

import itertools
import os
import struct
import threading
import time

import can

from vilrt.core.faults import Fault, FaultSwitches
from vilrt.drivers.can_channel import CLOSED, OPEN, REAPED, ChannelDirectory, ChannelError, Entry, reap_due, ring_topic
from vilrt.shm.names import check_name
from vilrt.shm.namespace import Namespace, record_dtype
from vilrt.shm.ring import LayoutError, RingReader, RingWriter, unlink_segment

FRAME_DTYPE = record_dtype(
    ("arbitration_id", "<u4"),
    ("flags", "u1"),  # FLAG_* bits
    ("dlc", "u1"),
    ("data", "u1", (64,)),
)
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, FLAG_FD, FLAG_BRS, FLAG_ESI = 1, 2, 4, 8, 16, 32
FRAME_STRUCT = struct.Struct("<qIBB64s")  # FRAME_DTYPE in one call: packed by send, unpacked by _read
assert FRAME_STRUCT.size == FRAME_DTYPE.itemsize
RING_DEPTH = 4096
HOUSEKEEPING_PERIOD_NS = 100_000_000  # how often a receiving node looks for dead or expired nodes
POLL_SLEEP_S = 0.0002
READ_BATCH = 64  # frames read from one ring at a time
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))

_node_counter = itertools.count()


def frame_problem(msg: can.Message, fd: bool) -> str | None:
    """Why `msg` is not a CAN frame a bus with CAN FD `fd` may send, or None if it is one."""
    try:
        n = len(msg.data)
        if (n <= 8 and n == msg.dlc and not (msg.is_fd or msg.is_remote_frame or msg.bitrate_switch
                                             or msg.error_state_indicator)
                and 0 <= msg.arbitration_id <= (0x1FFFFFFF if msg.is_extended_id else 0x7FF)):
            return None  # the common case, a classic data frame, in one test
        ident, dlc = int(msg.arbitration_id), int(msg.dlc)
        if msg.is_extended_id and not 0 <= ident <= 0x1FFFFFFF:
            return f"29-bit identifier {ident:#x} is outside 0..0x1FFFFFFF"
        if not msg.is_extended_id and not 0 <= ident <= 0x7FF:
            return f"11-bit identifier {ident:#x} is outside 0..0x7FF (set is_extended_id for a 29-bit id)"
        if msg.is_remote_frame:
            if msg.is_fd or msg.is_error_frame:
                return "a remote frame cannot be a CAN FD or an error frame"
            if n or not 0 <= dlc <= 8:
                return f"a remote frame carries no data and a DLC of 0..8 (data {n} bytes, dlc {dlc})"
            return None
        if dlc != n:
            return f"dlc {dlc} does not match the {n} data bytes"
        if not msg.is_fd:
            if n > 8:
                return f"{n} data bytes: a classic CAN frame carries at most 8 (set is_fd for CAN FD)"
            if msg.bitrate_switch or msg.error_state_indicator:
                return "bitrate_switch and error_state_indicator exist only on CAN FD frames"
            return None
        if not fd:
            return "a CAN FD frame on a bus opened without fd=True"
        if n not in FD_LENGTHS:
            return f"{n} data bytes is not a CAN FD length (0-8, 12, 16, 20, 24, 32, 48, 64)"
        return None
    except (TypeError, ValueError, AttributeError) as exc:
        return f"malformed message ({exc})"


class _Peer:
    """This node's reader of another node's ring; `final` = frames it sent, once it closed."""

    __slots__ = ("reader", "final")

    def __init__(self, reader: RingReader, final: int | None):
        self.reader = reader
        self.final = final


def _accepted(accept: tuple, ident: int, extended: bool) -> bool:
    """Whether one of the compiled filters accepts a frame (python-can's `_matches_filters`)."""
    for want, mask, ext in accept:
        if (ext is None or ext == extended) and ident & mask == want:
            return True
    return False


class ShmBus(can.BusABC):
    """A python-can bus node on a shared-memory CAN channel."""

    def __init__(self, channel: str = "can0", namespace: str | None = None, receive_own_messages: bool = False,
                 can_filters=None, fd: bool = False, **kwargs):
        try:
            check_name("vilrt_shm: channel", channel)
        except ValueError as exc:
            raise can.CanInitializationError(str(exc)) from None
        ns_name = namespace or os.environ.get("VILRT_NAMESPACE", "vilrt")
        try:
            self._ns = Namespace(ns_name)
        except ValueError as exc:
            raise can.CanInitializationError(f"vilrt_shm: {exc}") from exc
        self._channel = str(channel)
        self._fd = bool(fd)
        self._can_protocol = can.CanProtocol.CAN_FD if self._fd else can.CanProtocol.CAN_20
        self.channel_info = (f"vilrt_shm {ns_name}/{channel} ({'CAN FD' if self._fd else 'classic CAN'}, "
                             "bitrate not emulated)")
        node = next(_node_counter)
        self._tx_name = self._ns.segment(ring_topic(self._channel, f"{os.getpid()}-{node}"))
        try:
            self._tx = RingWriter(self._tx_name, self._tx_name, FRAME_DTYPE, RING_DEPTH, create=True)
        except Exception as exc:
            raise can.CanInitializationError(f"vilrt_shm: cannot create {self._tx_name}: {exc}") from exc
        try:
            self._dir = ChannelDirectory(self._ns, self._channel)
            self._entry, before, self._generation = self._dir.register(node)
        except (ChannelError, OSError) as exc:
            self._tx.close()
            unlink_segment(self._tx_name)
            raise can.CanInitializationError(f"vilrt_shm: channel {self._channel!r}: {exc}") from exc
        try:
            self._open_receiver(receive_own_messages, before)
            super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        except BaseException:
            self._dir.close_node(self._entry, 0)
            self._tx.close()
            raise

    def _open_receiver(self, receive_own_messages: bool, before: list[Entry]) -> None:
        self._opened_ns = self._entry.open_ns
        self._epoch_offset_ns = time.time_ns() - time.monotonic_ns()
        self._send_lock = threading.Lock()
        self._own = RingReader(self._tx_name, "own", FRAME_DTYPE, RING_DEPTH) if receive_own_messages else None
        self._peers: dict[int, _Peer] = {}  # by directory serial
        self._closing = 0  # peers whose node closed: dropped once read to their last frame
        self._known: set[int] = {self._entry.serial}  # serials attached, skipped or counted lost
        self._entries: list[Entry] = []
        self._pending: list[can.Message] = []
        self._accept: tuple | None = None  # acceptance filter (_apply_filters); None = every frame
        self._next_housekeeping = 0
        self.frames_lost = 0
        self.frames_cut = 0  # dropped while the CAN_CUT fault switch was set
        self.frames_fd_ignored = 0  # CAN FD frames a classic node does not see
        self.frames_malformed = 0  # records no send() writes (a damaged or foreign ring)
        self.peers_rejected = 0  # rings that could not be opened (foreign or damaged segments)
        self._faults = FaultSwitches(self._ns)
        self._scan(before, at_open=True)

    # --- transmit ----------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._is_shutdown:
            raise can.CanOperationError("vilrt_shm: send() on a bus that is shut down")
        problem = frame_problem(msg, self._fd)
        if problem is not None:
            raise can.CanOperationError(f"vilrt_shm: not a valid CAN frame: {problem}")
        if self._faults.is_set(Fault.CAN_CUT):
            self.frames_cut += 1  # a cut bus: the frame never reaches anyone
            return
        flags = ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame else 0)
                 | (FLAG_ERROR if msg.is_error_frame else 0) | (FLAG_FD if msg.is_fd else 0)
                 | (FLAG_BRS if msg.bitrate_switch else 0) | (FLAG_ESI if msg.error_state_indicator else 0))
        with self._send_lock:
            if self._is_shutdown:
                raise can.CanOperationError("vilrt_shm: send() on a bus that is shut down")
            self._tx.publish(FRAME_STRUCT.pack(time.monotonic_ns(), msg.arbitration_id, flags, msg.dlc, bytes(msg.data)))

    # --- discovery -----------------------------------------------------------------------------
    def _scan(self, entries: list[Entry], at_open: bool) -> None:
        """Attach to nodes not seen yet and note which attached ones closed. At open, nodes
        already closed are skipped (nothing they sent is ours); later ones are read from their
        oldest frame, and what they sent that is gone already is counted lost."""
        self._entries = entries
        present = {e.serial for e in entries}
        for e in entries:
            peer = self._peers.get(e.serial)
            if peer is not None:
                if e.state != OPEN:
                    peer.final = e.frames
            elif e.serial not in self._known:
                self._known.add(e.serial)
                if not (at_open and e.state != OPEN):
                    self._attach(e, at_open)
        for serial, peer in self._peers.items():
            if serial not in present:  # its slot was reused: the node is long gone
                peer.final = peer.reader.write_count
        self._known &= present | {self._entry.serial}
        self._closing = sum(1 for p in self._peers.values() if p.final is not None)

    def _attach(self, e: Entry, at_open: bool) -> None:
        if e.state == REAPED:
            self.frames_lost += e.frames  # its ring was removed before we read it
            return
        name = self._ns.segment(ring_topic(self._channel, e.ring))
        try:
            reader = RingReader(name, name, FRAME_DTYPE, RING_DEPTH)
        except FileNotFoundError:
            if e.state == CLOSED:
                self.frames_lost += e.frames  # removed between our reading the entry and opening it
            else:
                self.peers_rejected += 1
            return
        except (LayoutError, ValueError, OSError):
            self.peers_rejected += 1
            return
        reader.cursor = max(0, reader.write_count - RING_DEPTH + 1)
        if not at_open:
            self.frames_lost += reader.cursor  # overwritten before we opened it, all sent after our open
        self._peers[e.serial] = _Peer(reader, e.frames if e.state == CLOSED else None)

    def _housekeeping(self, now_ns: int) -> None:
        """Let the directory close dead nodes and remove expired rings, when there are any."""
        self._next_housekeeping = now_ns + HOUSEKEEPING_PERIOD_NS
        if any(reap_due(e, now_ns) for e in self._entries):
            self._dir.reap(now_ns, self._frames_sent)

    def _frames_sent(self, e: Entry) -> int:
        """Frames in the ring of node `e` (for a node that died without closing)."""
        peer = self._peers.get(e.serial)
        if peer is not None:
            return peer.reader.write_count
        name = self._ns.segment(ring_topic(self._channel, e.ring))
        try:
            reader = RingReader(name, name, FRAME_DTYPE, RING_DEPTH)
        except (FileNotFoundError, LayoutError, ValueError, OSError):
            return 0
        count = reader.write_count
        reader.close()
        return count

    # --- receive -----------------------------------------------------------------------------
    def _apply_filters(self, filters) -> None:
        """python-can's hardware-filter hook: each filter as (can_id & can_mask, can_mask, extended
        or None), tested on the raw frame in `_read`."""
        self._accept = None if not filters else tuple(
            (int(f["can_id"]) & int(f["can_mask"]), int(f["can_mask"]), f.get("extended")) for f in filters)
        if self._accept is not None:  # frames collected before the change are held to it too
            self._pending = [m for m in self._pending if _accepted(self._accept, m.arbitration_id, m.is_extended_id)]

    def _read(self, reader: RingReader, is_rx: bool) -> bool:
        """Queue the next frames of one ring; True if there may be more (a full batch was read)."""
        lost = reader.lost
        batch = reader.next_batch(READ_BATCH)
        if lost != reader.lost:
            self.frames_lost += reader.lost - lost
        if not len(batch):
            return False
        accept = self._accept
        for t_ns, ident, flags, dlc, data in FRAME_STRUCT.iter_unpack(batch.tobytes()):  # one C call per batch
            if t_ns < self._opened_ns:
                continue
            if accept is not None and not _accepted(accept, ident, bool(flags & FLAG_EXTENDED)):
                continue
            if flags & FLAG_FD and not self._fd:
                self.frames_fd_ignored += 1
                continue
            if dlc > 64:  # only a foreign writer of the ring can put this there
                self.frames_malformed += 1
                continue
            self._pending.append(can.Message(
                timestamp=(t_ns + self._epoch_offset_ns) * 1e-9,
                arbitration_id=ident,
                is_extended_id=bool(flags & FLAG_EXTENDED),
                is_remote_frame=bool(flags & FLAG_REMOTE),
                is_error_frame=bool(flags & FLAG_ERROR),
                is_fd=bool(flags & FLAG_FD),
                bitrate_switch=bool(flags & FLAG_BRS),
                error_state_indicator=bool(flags & FLAG_ESI),
                is_rx=is_rx,
                dlc=dlc,  # python-can's dlc is the payload length in bytes, FD included
                data=None if flags & FLAG_REMOTE else data[:dlc],
                channel=self._channel,
                check=False,
            ))
        return len(batch) == READ_BATCH

    def _collect(self) -> bool:
        """Queue the next frames of every ring; True if a ring may hold more."""
        more = self._read(self._own, False) if self._own is not None else False
        for peer in self._peers.values():
            more = self._read(peer.reader, True) or more
        if self._closing:
            for serial in [s for s, p in self._peers.items() if p.final is not None and p.reader.cursor >= p.final]:
                self._peers.pop(serial).reader.close()  # a closed node, read to its last frame
                self._closing -= 1
        if len(self._pending) > 1:
            self._pending.sort(key=lambda m: m.timestamp)
        return more

    def _refresh_and_collect(self) -> bool:
        """Attach to new nodes, let dead ones be reaped when due, queue the next frames; True if a
        ring may hold more."""
        if self._dir.generation != self._generation:
            snapshot = self._dir.snapshot()
            if snapshot is not None:  # else a writer is changing the table: the next poll reads it
                self._generation, entries = snapshot
                self._scan(entries, at_open=False)
        now = time.monotonic_ns()
        if now >= self._next_housekeeping:
            self._housekeeping(now)
        return self._collect()

    def drain_queued(self, max_frames: int) -> list[can.Message]:
        """Every frame already queued, up to `max_frames`, filters applied: what
        `vilrt.drivers.canbus.drain` returns, with each ring read once per call instead of once more
        to find it empty (the bench's 100 Hz loops drain every cycle)."""
        if self._is_shutdown:
            raise can.CanOperationError("vilrt_shm: drain_queued() on a bus that is shut down")
        while len(self._pending) < max_frames and self._refresh_and_collect():
            pass  # a full batch was read from some ring: it may hold more
        frames, self._pending = self._pending[:max_frames], self._pending[max_frames:]
        return frames

    def _recv_internal(self, timeout: float | None):
        if self._is_shutdown:
            raise can.CanOperationError("vilrt_shm: recv() on a bus that is shut down")
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if not self._pending:
                self._refresh_and_collect()
            if self._pending:
                return self._pending.pop(0), self._accept is not None
            if deadline is not None and time.monotonic() >= deadline:
                return None, False
            time.sleep(POLL_SLEEP_S)

    def shutdown(self) -> None:
        """Close the node: its ring stays for receivers that have not read it (see `can_channel`)."""
        if self._is_shutdown:
            return
        super().shutdown()
        with self._send_lock:
            self._dir.close_node(self._entry, self._tx.write_count)
            self._tx.close()
        for peer in self._peers.values():
            peer.reader.close()
        self._peers.clear()
        if self._own is not None:
            self._own.close()

    @staticmethod
    def _detect_available_configs():
        return [{"interface": "vilrt_shm", "channel": "can0"}]
