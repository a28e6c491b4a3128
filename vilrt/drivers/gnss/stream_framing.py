"""Cutting a byte stream into protocol frames, and counting every byte or frame that is dropped.

A `Codec` knows one protocol's frame marker (`sync`), how long the frame starting at a marker is
(`frame_length`) and how to decode it (`decode`). `StreamDecoder` scans a stream for the earliest
marker of any of its codecs, so one port may carry NMEA and UBX interleaved (as u-blox receivers
send them); bytes between frames are counted as garbage. Adding a vendor binary protocol means
writing one more `Codec`.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import Protocol

from vilrt.drivers.gnss.epoch import Observation

MAX_BUFFER = 1 << 16  # an unframed backlog beyond this is dropped (a stream of pure noise)


class DropCounter:
    """Counts drops by kind; logs the 1st, 10th, 100th, ... drop of each kind with its detail."""

    def __init__(self, log: logging.Logger, source: str) -> None:
        self.counts: Counter[str] = Counter()
        self.log, self._source = log, source

    def add(self, kind: str, detail: str = "", n: int = 1) -> None:
        before = self.counts[kind]
        self.counts[kind] += n
        after = before + n
        if len(str(after)) > len(str(before)) or before == 0:  # crossed a power of ten
            self.log.warning("%s: dropped %s (%d so far)%s", self._source, kind, after, f": {detail}" if detail else "")

    def total(self) -> int:
        return sum(self.counts.values())


class Codec(Protocol):
    """One protocol: its frame marker, frame length and decoder."""

    name: str
    sync: bytes

    def frame_length(self, buf: bytearray, start: int) -> int:
        """Length of the frame at `start` (which holds `sync`): > 0 complete, 0 need more bytes,
        < 0 not a frame (truncated or corrupt: the decoder resynchronises after the marker)."""
        ...

    def decode(self, frame: bytes, drops: DropCounter) -> list[Observation] | None:
        """Observations of a complete frame; None when its checksum fails (resynchronise after
        the marker, since a corrupt length may have swallowed the next frames). Other bad
        frames return [] after counting their kind in `drops`."""
        ...


class StreamDecoder:
    """Feed it bytes as they arrive; get back the observations of every complete frame."""

    def __init__(self, codecs: list[Codec], drops: DropCounter) -> None:
        self.codecs = codecs
        self.drops = drops
        self._buf = bytearray()
        self._keep = max(len(c.sync) for c in codecs) - 1  # a marker may be split across reads

    def reset(self) -> None:
        """Forget a partial frame (the transport was reopened)."""
        self._buf.clear()

    def feed(self, data: bytes) -> list[Observation]:
        buf = self._buf
        buf += data
        out: list[Observation] = []
        pos = 0
        while True:
            start, codec = self._next_marker(pos)
            if codec is None:
                tail = max(pos, len(buf) - self._keep)
                if tail > pos:
                    self.drops.add("garbage", f"{tail - pos} bytes without a frame marker", tail - pos)
                pos = tail
                break
            if start > pos:
                self.drops.add("garbage", f"{start - pos} bytes between frames", start - pos)
            n = codec.frame_length(buf, start)
            if n == 0:
                pos = start
                break
            if n < 0:
                self.drops.add("truncated", f"{codec.name} frame cut short at byte {start}")
                pos = start + 1
                continue
            obs = codec.decode(bytes(buf[start:start + n]), self.drops)
            if obs is None:
                pos = start + 1
                continue
            out += obs
            pos = start + n
        del buf[:pos]
        if len(buf) > MAX_BUFFER:
            self.drops.add("garbage", "unframed backlog over 64 KiB", len(buf))
            buf.clear()
        return out

    def _next_marker(self, pos: int) -> tuple[int, Codec | None]:
        best, found = len(self._buf), None
        for codec in self.codecs:
            i = self._buf.find(codec.sync, pos)
            if 0 <= i < best:
                best, found = i, codec
        return best, found
