"""OBD-II logger driver (paper section "OBD-II energy measurement methods": 8 Hz on the ICEV,
4 Hz on the EV): polls mode 01 PIDs over ISO-TP and decodes Leaf EV-CAN broadcasts.

Call :meth:`ObdLogger.step` from the owning loop (at least a few times per poll period); it returns
the samples completed since the last call. Behaviour:
- every ``1/rate_hz`` one single-PID functional request per configured PID is sent (all at once:
  replies name their PID, so they can be matched regardless of order);
- a request without reply after ``reply_timeout_s`` (or still open when the next cycle starts)
  counts in ``timeouts`` and is dropped - the logger never waits;
- Leaf mode (``leaf_evcan = true``): 0x1DB / 0x55B frames are decoded (CRC checked); one
  :class:`LeafSample` with the latest values is emitted per poll period, if they are fresh;
- malformed replies (bad ISO-TP, wrong service, unknown or unrequested PID, wrong length, bad CRC)
  are counted in ``malformed`` and ignored; frames of other ids are ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import can

from vilrt.config import FieldError
from vilrt.drivers.canbus import drain
from vilrt.drivers.evcan import LEAF_BATTERY_ID, LEAF_SOC_ID, LeafCodec
from vilrt.drivers.isotp_link import IsoTpLink
from vilrt.drivers.obd_addressing import is_extended, tester_address
from vilrt.drivers.obd_pids import PIDS, decode_pid


@dataclass(frozen=True, slots=True)
class ObdLoggerParams:
    addressing: str = "11bit"
    pids: tuple[int, ...] = (0x0C, 0x0D, 0x10, 0x44, 0x06, 0x07)
    rate_hz: float = 8.0  # paper: 8 Hz (Mazda), 4 Hz (Leaf)
    reply_timeout_s: float = 0.1
    ecu_index_11bit: int = 0
    ecu_address_29bit: int = 0x10
    leaf_evcan: bool = False
    leaf_max_age_s: float = 0.25

    def __post_init__(self) -> None:
        unknown = [p for p in self.pids if p not in PIDS]
        if unknown:
            raise FieldError("pids", f"no decoder for PIDs {unknown}")


# The paper's Nissan Leaf set-up: 4 Hz, battery values from EV-CAN, speed over OBD (etc/obd/ev.toml).
LEAF_OBD_LOGGER = ObdLoggerParams(pids=(0x0D,), rate_hz=4.0, leaf_evcan=True)


class ObdSample(NamedTuple):
    t_ns: int  # reception time of the reply
    pid: int
    name: str
    value: float  # SAE units (see vilrt.drivers.obd_pids)


class LeafSample(NamedTuple):
    t_ns: int
    current_a: float  # positive = discharge
    voltage_v: float  # NaN if the BMS flagged it invalid
    soc_pct: float  # NaN until the first 0x55B


class ObdLogger:
    """Polling OBD-II client on one bus (its own bus object: it drains every queued frame)."""

    __slots__ = (
        "params",
        "bus",
        "link",
        "leaf",
        "requests",
        "replies",
        "timeouts",
        "malformed",
        "leaf_frames",
        "leaf_stale",
        "_period_ns",
        "_timeout_ns",
        "_leaf_age_ns",
        "_next_poll_ns",
        "_pending",
        "_extended",
        "_rx_id",
        "_leaf_battery",
        "_leaf_battery_ns",
        "_soc_pct",
    )

    def __init__(self, bus: can.BusABC, params: ObdLoggerParams = ObdLoggerParams()) -> None:
        self.params = params
        self.bus = bus
        ecu = params.ecu_index_11bit if params.addressing == "11bit" else params.ecu_address_29bit
        address = tester_address(params.addressing, ecu)
        self.link = IsoTpLink(bus, address)
        self.leaf = LeafCodec() if params.leaf_evcan else None
        self.requests = self.replies = self.timeouts = self.malformed = 0
        self.leaf_frames = self.leaf_stale = 0
        self._period_ns = round(1e9 / params.rate_hz)
        self._timeout_ns = round(params.reply_timeout_s * 1e9)
        self._leaf_age_ns = round(params.leaf_max_age_s * 1e9)
        self._next_poll_ns: int | None = None
        self._pending: dict[int, int] = {}  # pid -> request time
        self._extended = is_extended(params.addressing)
        self._rx_id = address.get_rx_arbitration_id()
        self._leaf_battery = None
        self._leaf_battery_ns = -1
        self._soc_pct = math.nan

    def receive_filters(self) -> list[dict]:
        """python-can receive filters for exactly the frames this logger reads: the ECU's ISO-TP
        replies and, with EV-CAN, the Leaf's battery and SOC broadcasts. Its own bus node should
        take them (``bus.set_filters``): on socketcan they become kernel filters, on ``vilrt_shm``
        the node's acceptance filter, so the rest of a busy vehicle bus costs the loop nothing."""
        width = 0x1FFFFFFF if self._extended else 0x7FF
        filters = [{"can_id": self._rx_id, "can_mask": width, "extended": self._extended}]
        if self.leaf is not None:
            filters += [{"can_id": ident, "can_mask": 0x7FF, "extended": False} for ident in (LEAF_BATTERY_ID, LEAF_SOC_ID)]
        return filters

    def step(self, now_ns: int) -> list[ObdSample | LeafSample]:
        """Read queued frames, expire open requests, send the requests that are due; returns the
        samples completed in this call (``now_ns``: the caller's clock, also the sample stamp)."""
        samples: list[ObdSample | LeafSample] = []
        for msg in drain(self.bus):
            self._on_frame(msg, now_ns)
        errors_before = self.link.errors
        for payload in self.link.process():
            self._on_reply(payload, now_ns, samples)
        self.malformed += self.link.errors - errors_before
        for pid, sent in list(self._pending.items()):
            if now_ns - sent > self._timeout_ns:
                del self._pending[pid]
                self.timeouts += 1
        if self._next_poll_ns is None or now_ns >= self._next_poll_ns:
            self._poll(now_ns, samples)
            base = now_ns if self._next_poll_ns is None else self._next_poll_ns
            self._next_poll_ns = max(base + self._period_ns, now_ns - self._period_ns)
        return samples

    def _poll(self, now_ns: int, samples: list) -> None:
        self.timeouts += len(self._pending)  # still open from the previous cycle
        self._pending.clear()
        for pid in self.params.pids:
            self.link.send(bytes((0x01, pid)))
            self._pending[pid] = now_ns
            self.requests += 1
        self.link.process()
        if self.leaf is not None:
            fresh = self._leaf_battery is not None and now_ns - self._leaf_battery_ns <= self._leaf_age_ns
            if fresh:
                b = self._leaf_battery
                samples.append(LeafSample(self._leaf_battery_ns, b.current_a, b.voltage_v, self._soc_pct))
            else:
                self.leaf_stale += 1

    def _on_frame(self, msg: can.Message, now_ns: int) -> None:
        if msg.is_error_frame or msg.is_remote_frame:
            return
        if msg.is_extended_id == self._extended and msg.arbitration_id == self._rx_id:
            self.link.feed(msg)
            return
        if self.leaf is None or msg.is_extended_id:
            return
        if msg.arbitration_id == LEAF_BATTERY_ID:
            decoded = self.leaf.decode_battery(msg.data)
            if decoded is None:
                self.malformed += 1
            else:
                self.leaf_frames += 1
                self._leaf_battery, self._leaf_battery_ns = decoded, now_ns
        elif msg.arbitration_id == LEAF_SOC_ID:
            soc = self.leaf.decode_soc(msg.data)
            if soc is None:
                self.malformed += 1
            else:
                self.leaf_frames += 1
                self._soc_pct = soc

    def _on_reply(self, payload: bytes, now_ns: int, samples: list) -> None:
        if len(payload) < 2 or payload[0] != 0x41:
            self.malformed += 1
            return
        pid = payload[1]
        spec = PIDS.get(pid)
        if spec is None or pid not in self._pending or len(payload) != 2 + spec.n_bytes:
            self.malformed += 1
            return
        del self._pending[pid]
        self.replies += 1
        samples.append(ObdSample(now_ns, pid, spec.name, decode_pid(pid, payload[2:])))
