"""One receiver: transport -> stream decoder -> epoch assembler -> `sensors.*` record.

`ReceiverDriver.poll(now_ns, record)` reads what arrived, decodes every frame and returns how
many epochs it wrote through `publish(record)`; a reopened transport discards any partial frame.
Everything that goes wrong is in `drops.counts` (by kind) and the process log.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

from vilrt.drivers.gnss.epoch import Epoch, EpochAssembler
from vilrt.drivers.gnss.nmea import NmeaCodec
from vilrt.drivers.gnss.sensors_config import ReceiverConfig
from vilrt.drivers.gnss.stream_framing import DropCounter, StreamDecoder
from vilrt.drivers.gnss.transport import open_transport
from vilrt.drivers.gnss.ubx import UbxCodec
from vilrt.shm.record_view import RecordView

CODECS = {"nmea": NmeaCodec, "ubx": UbxCodec}


class ReceiverDriver:
    def __init__(self, cfg: ReceiverConfig, run_dir: Path, log: logging.Logger, name: str,
                 make_solution: Callable[[DropCounter], object]) -> None:
        self.drops = DropCounter(log, name)
        self.transport = open_transport(cfg, run_dir, self.drops)
        self.decoder = StreamDecoder([CODECS[p]() for p in cfg.protocols], self.drops)
        self.assembler = EpochAssembler()
        self.solution = make_solution(self.drops)
        self._opens = 0

    def poll(self, now_ns: int, record: RecordView, publish: Callable[[], None], data: bytes | None = None) -> int:
        """Read (or take `data` already read), decode, fill `record` (a writer's `fields`) and
        `publish` finished epochs; their count."""
        if data is None:
            data = self.transport.read(now_ns)
        if self.transport.opens != self._opens:
            self._opens = self.transport.opens
            self.decoder.reset()
        published = 0
        for obs in self.decoder.feed(data) if data else ():
            done = self.assembler.push(obs)
            published += self._publish(done, now_ns, record, publish)
        done = self.assembler.flush_complete(self.solution.complete)
        return published + self._publish(done, now_ns, record, publish)

    def _publish(self, epoch: Epoch | None, now_ns: int, record: RecordView, publish: Callable[[], None]) -> int:
        if epoch is None or not self.solution.fill(record, epoch, now_ns):
            return 0
        publish()
        return 1

    def close(self) -> None:
        self.transport.close()
