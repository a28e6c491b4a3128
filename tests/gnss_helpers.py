"""A real receiver link for driver tests: the bench's pty pair (`PtyLink`) read by the serial
transport, plus NMEA / UBX sentence builders (valid, or corrupted on purpose)."""

import logging
import select
import struct

import numpy as np

from vilrt.drivers.gnss.driver import ReceiverDriver
from vilrt.drivers.gnss.sensors_config import GeodesyConfig, ReceiverConfig, RtkGateConfig
from vilrt.drivers.gnss.solution import InsSolution, RtkSolution
from vilrt.msgs.topics import INS, RTK
from vilrt.plant.receivers import PtyLink, ubx_frame
from vilrt.shm.record_view import record_view

S = 1_000_000_000


def nmea(body: str) -> bytes:
    """`$body*hh\\r\\n` with the right checksum."""
    ck = 0
    for b in body.encode():
        ck ^= b
    return f"${body}*{ck:02X}\r\n".encode()


def ubx(cls: int, msg_id: int, fmt: str, *values) -> bytes:
    return ubx_frame(cls, msg_id, struct.pack(fmt, *values))


class Rig:
    """A driver on a real pty: `send(bytes)` writes the master; `poll()` reads until all arrived."""

    def __init__(self, tmp_path, kind="gnss", protocols=("nmea", "ubx"), geodesy=GeodesyConfig(), gate=RtkGateConfig(),
                 link=None, **cfg):
        self.link = link or PtyLink(tmp_path / f"{kind}.pty")  # given: the emulator's link (it closes it)
        self._own_link = link is None
        rcfg = ReceiverConfig(device=f"{kind}.pty", protocols=protocols, **cfg)
        make = (lambda d: RtkSolution(geodesy, gate, d)) if kind == "gnss" else InsSolution
        self.driver = ReceiverDriver(rcfg, tmp_path, logging.getLogger("test.gnss"), f"test {kind}", make)
        self.buffer = np.zeros(1, (RTK if kind == "gnss" else INS).dtype)
        self.record, self.fields = self.buffer[0], record_view(self.buffer)  # the driver fills the fields
        self.records: list[np.void] = []
        self.now_ns = S
        self._pending = 0  # bytes written to the link and not read yet
        self.driver.transport.read(self.now_ns)  # open the port (the pty only passes bytes once it is open)
        assert self.driver.transport.is_open

    @property
    def drops(self):
        return self.driver.drops.counts

    def send(self, data: bytes) -> None:
        before = self.link.written
        self.link.write(data)
        assert self.link.written - before == len(data)
        self.expect(len(data))

    def expect(self, n: int) -> None:
        """`n` more bytes were written to the link (by the test or the bench emulator)."""
        self._pending += n

    def poll(self, advance_s: float = 0.1) -> list[np.void]:
        """Advance the clock, read every byte sent so far and decode it; the new records."""
        self.now_ns += round(advance_s * 1e9)
        t = self.driver.transport
        want, data = t.received + self._pending, bytearray()
        self._pending = 0
        while t.is_open and t.received < want:
            select.select([t.fileno()], [], [], 2.0)
            data += t.read(self.now_ns)
        new: list[np.void] = []
        self.driver.poll(self.now_ns, self.fields, lambda: new.append(self.record.copy()), bytes(data))
        self.records += new
        return new

    def close(self) -> None:
        self.driver.close()
        if self._own_link:
            self.link.close()
