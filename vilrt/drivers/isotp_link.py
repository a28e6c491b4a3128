"""ISO-TP (ISO 15765-2) link over an existing python-can bus, driven explicitly (no threads).

Wraps ``isotp.TransportLayerLogic`` (can-isotp) so that the owner decides when frames go in and
when the state machine runs: the owner feeds received frames with :meth:`feed` and calls
:meth:`process` from its own loop, which keeps library code free of threads and lets one process
share one bus between several consumers.
"""

from __future__ import annotations

from collections import deque

import can
import isotp


class IsoTpLink:
    """One ISO-TP address pair on a bus; counts protocol errors (``errors``) and send failures."""

    __slots__ = ("bus", "address", "errors", "tx_errors", "_rx", "_layer")

    def __init__(self, bus: can.BusABC, address: isotp.Address, tx_padding: int = 0xCC) -> None:
        self.bus = bus
        self.address = address
        self.errors = 0
        self.tx_errors = 0
        self._rx: deque[isotp.CanMessage] = deque()
        self._layer = isotp.TransportLayerLogic(
            rxfn=self._rxfn,
            txfn=self._txfn,
            address=address,
            error_handler=self._on_error,
            params={"tx_padding": tx_padding, "blocking_send": False, "tx_data_min_length": 8},
        )

    def _rxfn(self, timeout: float) -> isotp.CanMessage | None:
        return self._rx.popleft() if self._rx else None

    def _txfn(self, msg: isotp.CanMessage) -> None:
        try:
            self.bus.send(
                can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=msg.is_extended_id)
            )
        except can.CanError:
            self.tx_errors += 1

    def _on_error(self, error: Exception) -> None:
        self.errors += 1

    def feed(self, msg: can.Message, arbitration_id: int | None = None) -> None:
        """Queue a received frame (optionally re-addressed, e.g. a functional request onto the
        physical id) for the next :meth:`process`."""
        self._rx.append(
            isotp.CanMessage(
                arbitration_id=msg.arbitration_id if arbitration_id is None else arbitration_id,
                data=bytes(msg.data),
                extended_id=msg.is_extended_id,
                dlc=len(msg.data),
            )
        )

    def send(self, payload: bytes) -> None:
        self._layer.send(payload)

    def process(self) -> list[bytes]:
        """Run the ISO-TP state machines on the queued frames; returns the complete payloads received.

        An idle link (no frame queued either way, no transfer under way) returns at once: the
        state machines would find nothing to do (their timers run only during a transfer), and
        the OBD loops call this every cycle, mostly idle."""
        layer = self._layer
        if not self._rx and not layer.transmitting() and not layer.is_rx_active():
            return []
        layer.process(rx_timeout=0.0)
        out = []
        while layer.available():
            payload = layer.recv()
            if payload is not None:
                out.append(bytes(payload))
        return out
