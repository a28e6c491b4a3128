"""gnss and ins (car and bench): the RTK-GNSS and INS receiver drivers as supervised processes.

Each reads its receiver (`etc/sensors.toml` [gnss] / [ins]: serial, TCP or UDP; NMEA and/or UBX)
every cycle and publishes each finished epoch on `sensors.rtk` / `sensors.ins`. On the bench the
plant's emulated receivers (`vilrt.plant.receivers`) feed them through pty pairs in the run
directory. In lock-step the driver waits (at most `LOCKSTEP_WAIT_S` of wall time) for the bytes
the bench announced on `bench.receivers`, because a pty delivers asynchronously: the same bytes
are then decoded at the same simulated instant in every run.
"""

from __future__ import annotations

import select
import time

from vilrt.config import load_etc
from vilrt.core.clock import LockstepClock
from vilrt.core.runner import ProcessContext
from vilrt.drivers.gnss.driver import ReceiverDriver
from vilrt.drivers.gnss.sensors_config import SensorDriversConfig
from vilrt.drivers.gnss.solution import InsSolution, RtkSolution

LOCKSTEP_WAIT_S = 2.0


class ReceiverProcess:
    def __init__(self, ctx: ProcessContext, kind: str):
        cfg = load_etc(SensorDriversConfig, "sensors.toml")
        gnss = kind == "gnss"
        self.out = ctx.writer("sensors.rtk" if gnss else "sensors.ins")
        solution = (lambda drops: RtkSolution(cfg.geodesy, cfg.rtk, drops)) if gnss else InsSolution
        receiver = cfg.gnss if gnss else cfg.ins
        self.driver = ReceiverDriver(receiver, ctx.run_dir, ctx.log, f"{kind} receiver", solution)
        lockstep = isinstance(ctx.clock, LockstepClock) and receiver.transport == "serial"
        self.bench = ctx.reader("bench.receivers") if lockstep else None
        self._base: tuple[int, int, int] | None = None  # (transport opens, link generation, bytes announced) at open
        self._status_fields = (f"{kind}_link", f"{kind}_bytes")  # this link's in `bench.receivers`

    def __call__(self, now_ns: int) -> None:
        data = self.driver.transport.read(now_ns)
        if self.bench is not None:
            data += self._lockstep_rest(now_ns)
        self.driver.poll(now_ns, self.out.fields, self.out.publish, data)

    def _lockstep_rest(self, now_ns: int) -> bytes:
        """The rest of the bytes the bench wrote to this link up to now (lock-step only)."""
        t = self.driver.transport
        status = self.bench.latest()
        if not t.is_open or status is None:
            return b""
        link_field, bytes_field = self._status_fields
        generation, announced = getattr(self.bench.fields, link_field), getattr(self.bench.fields, bytes_field)
        if self._base is None or self._base[0] != t.opens:
            self._base = (t.opens, generation, announced - t.received)
        if self._base[1] != generation:
            return b""  # the bench replugged: this port is gone, the transport notices
        chunks, deadline = [], time.monotonic() + LOCKSTEP_WAIT_S
        while t.is_open and t.received < announced - self._base[2] and (left := deadline - time.monotonic()) > 0:
            select.select([t.fileno()], [], [], left)
            chunks.append(t.read(now_ns))
        if t.is_open and t.received < announced - self._base[2]:
            self.driver.drops.add("lockstep_short", f"{announced - self._base[2] - t.received} announced bytes missing")
        return b"".join(chunks)

    def close(self) -> None:
        self.driver.close()


def gnss(ctx: ProcessContext) -> ReceiverProcess:
    return ReceiverProcess(ctx, "gnss")


def ins(ctx: ProcessContext) -> ReceiverProcess:
    return ReceiverProcess(ctx, "ins")
