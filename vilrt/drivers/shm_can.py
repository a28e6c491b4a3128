"""`vilrt_shm`: a python-can interface that connects OS processes through shared memory.

The bench has no CAN hardware and no `vcan` kernel module, and python-can's `virtual` bus only
connects buses inside one process. This interface gives the bench a bus that crosses
processes, so drivers and the simulated plant use `can.Bus(interface="vilrt_shm", ...)` exactly
as they would use `socketcan` on the car.

    bus = can.Bus(interface="vilrt_shm", channel="vehicle", namespace="vilrt",
                  receive_own_messages=False, can_filters=[{"can_id": 0x7E8, "can_mask": 0x7F8}])

Design: every bus object is a node with its own transmit ring (`vilrt.shm.ring`, one writer:
the node), named `/vilrt.<namespace>.can.<channel>.<node>`. A node receives by polling the
rings of all other nodes of its channel (found by listing /dev/shm, refreshed every
`DISCOVERY_PERIOD_NS`) and delivers frames in timestamp order. Guarantees: frames of one sender
arrive in the order sent, at every receiver, with nothing lost unless the receiver falls more
than a ring (`RING_DEPTH` frames) behind a sender, which is counted in `frames_lost`; frames
of different senders are merged by their send timestamps. A receiver sees only frames sent
after it opened. The namespace defaults to `$VILRT_NAMESPACE`, else "vilrt"; the supervisor
removes every ring of its namespace at start and exit, and a node unlinks its own ring on
`shutdown()`. While the instance's CAN_CUT fault switch (`vilrt.faults`) is set, frames are
dropped at the sender, as on a cut bus.
"""

from __future__ import annotations

import glob
import itertools
import os
import time

import can
import numpy as np

from vilrt.faults import Fault, FaultSwitches
from vilrt.shm.ring import LayoutError, RingReader, RingWriter
from vilrt.shm.topics import SHM_DIR, Namespace, record_dtype

FRAME_DTYPE = record_dtype(
    ("arbitration_id", "<u4"),
    ("flags", "u1"),  # FLAG_* bits
    ("dlc", "u1"),
    ("data", "u1", (64,)),
)
FLAG_EXTENDED, FLAG_REMOTE, FLAG_ERROR, FLAG_FD, FLAG_BRS, FLAG_ESI = 1, 2, 4, 8, 16, 32
RING_DEPTH = 4096
DISCOVERY_PERIOD_NS = 100_000_000
POLL_SLEEP_S = 0.0002

_node_counter = itertools.count()


class ShmBus(can.BusABC):
    """A python-can bus node on a shared-memory CAN channel."""

    def __init__(self, channel: str = "can0", namespace: str | None = None, receive_own_messages: bool = False,
                 can_filters=None, **kwargs):
        if not channel or not all(c.isalnum() or c in "_-" for c in str(channel)):
            raise can.CanInitializationError(f"vilrt_shm: channel must be letters, digits, '_' or '-', got {channel!r}")
        self.channel_info = f"vilrt_shm {namespace or os.environ.get('VILRT_NAMESPACE', 'vilrt')}/{channel}"
        self._ns = Namespace(namespace or os.environ.get("VILRT_NAMESPACE", "vilrt"))
        self._channel = str(channel)
        self._node = f"{os.getpid()}-{next(_node_counter)}"
        self._prefix = f"can.{self._channel}."
        self._tx_name = self._ns.segment(self._prefix + self._node)
        try:
            self._tx = RingWriter(self._tx_name, self._prefix + self._node, FRAME_DTYPE, RING_DEPTH, create=True)
        except Exception as exc:
            raise can.CanInitializationError(f"vilrt_shm: cannot create {self._tx_name}: {exc}") from exc
        self._receive_own = receive_own_messages
        self._opened_ns = time.monotonic_ns()
        self._peers: dict[str, RingReader] = {}
        self._pending: list[can.Message] = []
        self._next_discovery = 0
        self.frames_lost = 0
        self.peers_rejected = 0
        self.frames_cut = 0  # dropped while the CAN_CUT fault switch was set
        self._faults = FaultSwitches(self._ns)
        if receive_own_messages:
            self._peers[self._tx_name] = RingReader(self._tx_name, "own", FRAME_DTYPE, RING_DEPTH)
        self._discover(self._opened_ns, at_open=True)
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # --- transmit ----------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.dlc > 64 or len(msg.data) > 64:
            raise can.CanOperationError(f"vilrt_shm: frame data too long ({len(msg.data)} bytes)")
        if self._faults.active() & Fault.CAN_CUT:
            self.frames_cut += 1  # a cut bus: the frame never reaches anyone
            return
        r = self._tx.record
        r["t_ns"] = time.monotonic_ns()
        r["arbitration_id"] = msg.arbitration_id
        r["flags"] = ((FLAG_EXTENDED if msg.is_extended_id else 0) | (FLAG_REMOTE if msg.is_remote_frame else 0)
                      | (FLAG_ERROR if msg.is_error_frame else 0) | (FLAG_FD if msg.is_fd else 0)
                      | (FLAG_BRS if msg.bitrate_switch else 0) | (FLAG_ESI if msg.error_state_indicator else 0))
        r["dlc"] = msg.dlc
        data = r["data"]
        n = len(msg.data)
        data[:n] = msg.data
        data[n:] = 0
        self._tx.publish()

    # --- receive -----------------------------------------------------------------------------
    def _discover(self, now_ns: int, at_open: bool = False) -> None:
        """Open the rings of nodes not seen yet. Nodes present at open are read from their
        current end; nodes that appear later from their oldest frame (sent after our open)."""
        self._next_discovery = now_ns + DISCOVERY_PERIOD_NS
        pattern = f"{SHM_DIR}/{self._ns.prefix}{self._prefix}*"
        for path in glob.glob(pattern):
            name = "/" + os.path.basename(path)
            if name == self._tx_name or name in self._peers:
                continue
            try:
                reader = RingReader(name, name, FRAME_DTYPE, RING_DEPTH)
            except (FileNotFoundError, LayoutError, ValueError, OSError):
                self.peers_rejected += 1  # half-created or foreign segment: try again next time
                continue
            if not at_open:
                reader.cursor = max(0, reader.write_count - RING_DEPTH + 1)
            self._peers[name] = reader

    def _collect(self) -> None:
        opened = self._opened_ns
        for reader in self._peers.values():
            lost_before = reader.lost
            for rec in reader.next_batch(64):
                if int(rec["t_ns"]) >= opened:
                    self._pending.append(_to_message(rec, self._channel))
            self.frames_lost += reader.lost - lost_before
        if len(self._pending) > 1:
            self._pending.sort(key=lambda m: m.timestamp)

    def _recv_internal(self, timeout: float | None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            if not self._pending:
                now = time.monotonic_ns()
                if now >= self._next_discovery:
                    self._discover(now)
                self._collect()
            if self._pending:
                return self._pending.pop(0), False
            if deadline is not None and time.monotonic() >= deadline:
                return None, False
            time.sleep(POLL_SLEEP_S)

    def shutdown(self) -> None:
        super().shutdown()
        for reader in self._peers.values():
            reader.close()
        self._peers.clear()
        self._tx.close()
        try:
            os.unlink(f"{SHM_DIR}{self._tx_name}")
        except FileNotFoundError:
            pass

    @staticmethod
    def _detect_available_configs():
        return [{"interface": "vilrt_shm", "channel": "can0"}]


def _to_message(rec: np.void, channel: str) -> can.Message:
    flags = int(rec["flags"])
    dlc = int(rec["dlc"])  # python-can's dlc is the payload length in bytes, FD included
    return can.Message(
        timestamp=int(rec["t_ns"]) * 1e-9,
        arbitration_id=int(rec["arbitration_id"]),
        is_extended_id=bool(flags & FLAG_EXTENDED),
        is_remote_frame=bool(flags & FLAG_REMOTE),
        is_error_frame=bool(flags & FLAG_ERROR),
        is_fd=bool(flags & FLAG_FD),
        bitrate_switch=bool(flags & FLAG_BRS),
        error_state_indicator=bool(flags & FLAG_ESI),
        dlc=dlc,
        data=None if flags & FLAG_REMOTE else bytes(rec["data"][:dlc]),
        channel=channel,
        check=False,
    )
