"""OBD-II ECU emulator: answers SAE J1979 mode 01 requests over ISO-TP from the plant's truth.

The emulator is given a mapping PID -> zero-argument callable returning the physical value (e.g.
``lambda: plant.powertrain.engine_rpm``). Supported-PID bitmaps (0x00, 0x20, 0x40, ...) are derived
from that mapping, including the "next range supported" bits of the chain. A request may carry up to
six PIDs; the reply carries those that are supported, in request order. Requests with only
unsupported PIDs, other modes and malformed payloads get no answer (as a real ECU on a functional
request), and are counted in ``unanswered``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import can

from vilrt.drivers.canbus import drain
from vilrt.drivers.isotp_link import IsoTpLink
from vilrt.drivers.obd_addressing import ecu_address, ecu_physical_request_id, functional_request_id
from vilrt.drivers.obd_pids import BITMAP_PIDS, PIDS, encode_pid, encode_supported_bitmap

MODE_01 = 0x01


@dataclass(frozen=True, slots=True)
class EcuParams:
    addressing: str = "11bit"  # "11bit" (Mazda CX-7 in the paper) or "29bit"
    ecu_index_11bit: int = 0  # replies on 0x7E8 + index
    ecu_address_29bit: int = 0x10  # replies on 0x18DAF1xx


def obd_sources(plant) -> dict[int, Callable[[], float]]:
    """PID sources of a :class:`~vilrt.plant.vehicle.VehiclePlant` (engine PIDs only for an ICEV)."""
    st = plant.state
    sources: dict[int, Callable[[], float]] = {0x0D: lambda: st.v_mps * 3.6}
    pt = plant.powertrain
    if hasattr(pt, "maf_gps"):
        sources.update(
            {
                0x0C: lambda: pt.engine_rpm,
                0x10: lambda: pt.maf_gps,
                0x44: lambda: pt.lambda_cmd,
                0x06: lambda: pt.stft_pct,
                0x07: lambda: pt.ltft_pct,
            }
        )
    return sources


class ObdEcuEmulator:
    """One emulated engine ECU on one addressing (11- or 29-bit), answering from ``sources``."""

    __slots__ = (
        "params",
        "bus",
        "link",
        "sources",
        "requests",
        "answered",
        "unanswered",
        "_functional_id",
        "_physical_id",
        "_extended",
        "_bitmaps",
    )

    def __init__(
        self, bus: can.BusABC, sources: Mapping[int, Callable[[], float]], params: EcuParams = EcuParams()
    ) -> None:
        unknown = set(sources) - set(PIDS)
        if unknown:
            raise ValueError(f"no scaling for PIDs {sorted(unknown)}")
        self.params = params
        self.bus = bus
        ecu = params.ecu_index_11bit if params.addressing == "11bit" else params.ecu_address_29bit
        self.link = IsoTpLink(bus, ecu_address(params.addressing, ecu))
        self.sources = dict(sources)
        self.requests = 0
        self.answered = 0
        self.unanswered = 0
        self._functional_id = functional_request_id(params.addressing)
        self._physical_id = ecu_physical_request_id(params.addressing, ecu)
        self._extended = params.addressing == "29bit"
        supported = set(sources)
        top = max(supported, default=0)
        chain = {b for b in BITMAP_PIDS if 0 < b < top}  # "next range supported" bits
        self._bitmaps = {b: encode_supported_bitmap(b, supported | chain) for b in BITMAP_PIDS if b < top}

    def on_frame(self, msg: can.Message) -> None:
        """Accept a request frame (functional requests are mapped onto the physical link)."""
        if msg.is_extended_id != self._extended:
            return
        if msg.arbitration_id == self._functional_id:
            self.link.feed(msg, arbitration_id=self._physical_id)
        elif msg.arbitration_id == self._physical_id:
            self.link.feed(msg)

    def step(self, frames: Iterable[can.Message] | None = None) -> None:
        """Handle request frames (``frames``, or everything queued on the own bus if None) and reply."""
        for msg in drain(self.bus) if frames is None else frames:
            self.on_frame(msg)
        for payload in self.link.process():
            self.requests += 1
            reply = self._answer(payload)
            if reply is None:
                self.unanswered += 1
            else:
                self.answered += 1
                self.link.send(reply)
        self.link.process()

    def _answer(self, payload: bytes) -> bytes | None:
        if len(payload) < 2 or len(payload) > 7 or payload[0] != MODE_01:
            return None
        out = bytearray((MODE_01 + 0x40,))
        for pid in payload[1:]:
            if pid in self._bitmaps:
                out += bytes((pid,)) + self._bitmaps[pid]
            elif pid in self.sources:
                out += bytes((pid,)) + encode_pid(pid, self.sources[pid]())
        return bytes(out) if len(out) > 1 else None
