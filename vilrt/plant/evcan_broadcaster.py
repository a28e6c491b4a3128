"""Leaf battery-controller broadcaster of the simulated BEV: 0x1DB every 10 ms, 0x55B every 100 ms."""

from __future__ import annotations

import can

from vilrt.drivers.evcan import LeafCodec

BATTERY_PERIOD_NS = 10_000_000
SOC_PERIOD_NS = 100_000_000


class LeafBroadcaster:
    """Sends 0x1DB / 0x55B on their periods from the battery truth given to :meth:`step`."""

    __slots__ = ("bus", "codec", "tx_errors", "_next_battery_ns", "_next_soc_ns", "_battery_counter", "_soc_counter")

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.codec = LeafCodec()
        self.tx_errors = 0
        self._next_battery_ns = 0
        self._next_soc_ns = 0
        self._battery_counter = 0
        self._soc_counter = 0

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except can.CanError:
            self.tx_errors += 1

    def step(self, now_ns: int, current_a: float, terminal_v: float, soc: float) -> None:
        """Send the frames that are due (``soc`` as a fraction 0..1, current positive = discharge)."""
        if now_ns >= self._next_battery_ns:
            self._send(self.codec.encode_battery(current_a, terminal_v, self._battery_counter))
            self._battery_counter = (self._battery_counter + 1) % 4
            self._next_battery_ns = max(self._next_battery_ns + BATTERY_PERIOD_NS, now_ns - BATTERY_PERIOD_NS)
        if now_ns >= self._next_soc_ns:
            self._send(self.codec.encode_soc(100.0 * soc, self._soc_counter))
            self._soc_counter = (self._soc_counter + 1) % 4
            self._next_soc_ns = max(self._next_soc_ns + SOC_PERIOD_NS, now_ns - SOC_PERIOD_NS)
