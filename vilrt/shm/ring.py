"""A lock-free one-writer / many-reader ring of fixed-size records in POSIX shared memory.

Layout of a segment (all offsets 8-byte aligned, little-endian):

    header (HEADER_SIZE bytes)
      0   magic            8 bytes  b"VILRTRNG"
      8   layout version   u32
      12  depth            u32      number of slots
      16  record size      u64      bytes of one record (numpy itemsize)
      24  dtype hash       u64      first 8 bytes of sha256(dtype descr)
      32  write count      u64      records published so far (release-stored by the writer)
      40  reader lost      u64      records lost by all readers together (atomic add)
      48  writer pid       u64
      56  created ns       u64      CLOCK_REALTIME at creation
      64  descr length     u32      then the dtype descr text, for error messages
    slot k (k = 0 .. depth-1) at HEADER_SIZE + k * stride
      0   sequence word    u64      2n+1 while record n is being written, 2n+2 once complete
      8   record           record-size bytes, padded to a multiple of 8

Record n lives in slot n % depth. The writer (`_seqlock.Publisher.publish`) writes record n by
the seqlock protocol and then release-stores write count = n + 1, so a reader that acquires count
c sees every record < c complete (unless overwritten since). A reader (`_seqlock.Cursor`) copies
a record and checks the sequence word it observed: the copy is valid iff that equals 2n+2; a
larger value means the writer lapped the reader and the record is gone. Ordering is explicit C11
acquire/release (see `_seqlock.c`), so this holds on weakly ordered CPUs too.

The writer never blocks and never waits for readers. Each reader keeps its own cursor, so any
number of readers (in any processes) read independently; a lapped reader skips ahead to the
oldest record still intact and counts exactly the records it skipped.
"""

from __future__ import annotations

import hashlib
import mmap
import os
import time

import numpy as np
import posix_ipc

from vilrt.shm import _seqlock
from vilrt.shm.record_view import record_view

MAGIC = b"VILRTRNG"
LAYOUT_VERSION = 1
HEADER_SIZE = 1024
_OFF_VERSION, _OFF_DEPTH, _OFF_RECSIZE, _OFF_HASH = 8, 12, 16, 24
_OFF_COUNT, _OFF_LOST, _OFF_PID, _OFF_CREATED, _OFF_DESCR = 32, 40, 48, 56, 64
_MAX_DESCR = HEADER_SIZE - _OFF_DESCR - 4


class LayoutError(RuntimeError):
    """A segment exists but does not hold the layout the caller expects."""


def describe_dtype(dtype: np.dtype) -> str:
    """A stable text form of a record dtype (field names, types, shapes, offsets)."""
    return repr(dtype.descr) + f" itemsize={dtype.itemsize}"


def dtype_hash(dtype: np.dtype) -> int:
    return int.from_bytes(hashlib.sha256(describe_dtype(dtype).encode()).digest()[:8], "little")


def _stride(dtype: np.dtype) -> int:
    return 8 + (dtype.itemsize + 7) // 8 * 8


def segment_size(dtype: np.dtype, depth: int) -> int:
    return HEADER_SIZE + depth * _stride(dtype)


class _Segment:
    """An opened, mapped POSIX shared-memory segment."""

    def __init__(self, name: str, *, create: bool, size: int = 0):
        flags = posix_ipc.O_CREX if create else 0
        try:
            shm = posix_ipc.SharedMemory(name, flags, mode=0o600, size=size if create else 0)
        except posix_ipc.ExistentialError as exc:
            raise FileNotFoundError(f"shared-memory segment {name} does not exist") from exc
        try:
            self.map = mmap.mmap(shm.fd, shm.size)
        finally:
            shm.close_fd()
        self.name = name

    def close(self) -> None:
        try:
            self.map.close()
        except BufferError:  # a numpy view still references the map; the OS unmaps at exit
            pass


def unlink_segment(name: str) -> bool:
    """Remove a segment by name; True if it existed."""
    try:
        posix_ipc.unlink_shared_memory(name)
        return True
    except posix_ipc.ExistentialError:
        return False


class _Ring:
    """Shared state of a writer or a reader: the mapping and its geometry."""

    def __init__(self, segment: _Segment, topic: str, dtype: np.dtype, depth: int):
        self._seg = segment
        self._buf = segment.map
        self.topic = topic
        self.dtype = dtype
        self.depth = depth
        self.stride = _stride(dtype)

    @property
    def write_count(self) -> int:
        """Records published so far (acquire load)."""
        return _seqlock.load_u64(self._buf, _OFF_COUNT)

    @property
    def lost_by_readers(self) -> int:
        """Records lost by all readers of this topic together."""
        return _seqlock.load_u64(self._buf, _OFF_LOST)

    def close(self) -> None:
        self.detach()  # the C side (Publisher / Cursor) lets go of the mapping first
        self._seg.close()


class RingWriter(_seqlock.Publisher, _Ring):
    """The single writer of a topic. Fill `rec` in place, then `publish()` it (no allocation).

    `record` is `rec[0]`, a numpy record; `fields` is a view of its numeric fields as attributes
    (`vilrt.shm.record_view`: `fields.v_mps = v`, ~5x faster than `record["v_mps"] = v`), for the
    loops that fill a record every cycle.

    `publish(data=None)` comes from `_seqlock.Publisher`: it writes `data` (default: `rec`) as
    the next record and returns its index, in one C call.
    """

    def __init__(self, name: str, topic: str, dtype: np.dtype, depth: int, *, create: bool):
        if depth < 2:
            raise ValueError(f"topic '{topic}': depth must be >= 2, got {depth}")
        if create:
            segment = _Segment(name, create=True, size=segment_size(dtype, depth))
            _init_header(segment.map, dtype, depth)
        else:
            segment = _Segment(name, create=False)
            _check_header(segment.map, name, topic, dtype, depth)
        super().__init__(segment, topic, dtype, depth)
        _seqlock.store_u64(self._buf, _OFF_PID, os.getpid())
        self.rec = np.zeros(1, dtype=dtype)
        self.record = self.rec[0]
        self.fields = record_view(self.rec)
        self.attach(self._buf, HEADER_SIZE, self.stride, depth, _OFF_COUNT, self.rec)  # continues the sequence

class RingReader(_seqlock.Cursor, _Ring):
    """One reader's cursor on a topic.

    `latest()` returns the newest complete record (controllers); `next()` returns every record
    in order (recorders). Returned records are views into the reader's own buffer, valid until
    its next call; copy them to keep them. `lost` counts records skipped because the writer
    lapped this reader; every record index is either returned once by `next()` or counted lost.

    `next()`, `latest()` and the fields `cursor` (index of the next record `next()` returns),
    `lost` and `last_index` (of the record most recently returned, -1 before any) come from
    `_seqlock.Cursor`: a read is one C call that copies the record into the reader's buffer.
    `fields` views that buffer's numeric fields as attributes (`vilrt.shm.record_view`): after a
    `latest()` or `next()` that returned a record, `fields.a_d_mps2` is its value as a Python
    float, ~3x faster than `record["a_d_mps2"]`. Like the returned record, it holds until the
    reader's next `latest()`, `next()` or `recent()`.
    """

    def __init__(self, name: str, topic: str, dtype: np.dtype, depth: int):
        segment = _Segment(name, create=False)
        _check_header(segment.map, name, topic, dtype, depth)
        super().__init__(segment, topic, dtype, depth)
        self._out = np.zeros(1, dtype=dtype)
        self._rec = self._out[0]
        self.fields = record_view(self._out)
        self.attach(self._buf, HEADER_SIZE, self.stride, depth, _OFF_COUNT, _OFF_LOST, self._out, self._rec,
                    LayoutError, topic)
        self.cursor = self.write_count
        self._batch: np.ndarray | None = None
        self._none = np.zeros(0, dtype=dtype)  # what next_batch returns when caught up
        self._none.flags.writeable = False

    def _read(self, n: int) -> int:
        return _seqlock.read_slot(self._buf, HEADER_SIZE + (n % self.depth) * self.stride, 2 * n + 2, self._out)

    def next_batch(self, max_records: int = 256) -> np.ndarray:
        """Every record not yet returned, in order, up to `max_records`, in one call (recorders).

        Returns a view into the reader's batch buffer (valid until the next call); an empty array
        when caught up. Lapping is handled and counted exactly as in `next()`.
        """
        r = self.cursor
        if r >= self.write_count:  # caught up (most calls of a recorder): no view to make
            return self._none
        batch = self._batch
        if batch is None or len(batch) < max_records:
            batch = self._batch = np.zeros(max_records, dtype=self.dtype)
        while True:
            count = self.write_count
            if r >= count:
                self.cursor = r
                return self._none
            oldest = count - self.depth + 1
            if r < oldest:
                self._skip(oldest - r)
                r = oldest
            want = min(max_records, count - r)
            view = batch[:want]
            copied, seen = _seqlock.read_batch(self._buf, HEADER_SIZE, self.stride, self.depth, r,
                                               self.dtype.itemsize, view)
            if copied:
                self.cursor = r + copied
                self.last_index = r + copied - 1
                return view if copied == want else batch[:copied]
            if seen < 2 * r + 2:
                raise LayoutError(f"topic '{self.topic}': slot of record {r} holds older sequence {seen}")
            newer = max(r + 1, self.write_count - self.depth + 1)
            self._skip(newer - r)
            r = newer

    def _skip(self, n: int) -> None:
        self.lost += n
        _seqlock.fetch_add_u64(self._buf, _OFF_LOST, n)

    def backlog(self) -> int:
        """Records published but not yet returned by next()."""
        return max(0, self.write_count - self.cursor)

    def recent(self, k: int) -> np.ndarray:
        """Up to k newest intact records, oldest first (a copy; does not move the cursor)."""
        count = self.write_count
        k = min(k, count, self.depth - 1)
        out = np.zeros(k, dtype=self.dtype)
        got = 0
        for n in range(count - k, count):
            if self._read(n) == 2 * n + 2:
                out[got] = self._out[0]
                got += 1
        return out[:got]


def _init_header(buf: mmap.mmap, dtype: np.dtype, depth: int) -> None:
    descr = describe_dtype(dtype).encode()[:_MAX_DESCR]
    buf[8:HEADER_SIZE] = bytes(HEADER_SIZE - 8)
    buf[_OFF_VERSION:_OFF_VERSION + 4] = LAYOUT_VERSION.to_bytes(4, "little")
    buf[_OFF_DEPTH:_OFF_DEPTH + 4] = depth.to_bytes(4, "little")
    buf[_OFF_RECSIZE:_OFF_RECSIZE + 8] = dtype.itemsize.to_bytes(8, "little")
    buf[_OFF_HASH:_OFF_HASH + 8] = dtype_hash(dtype).to_bytes(8, "little")
    buf[_OFF_CREATED:_OFF_CREATED + 8] = time.time_ns().to_bytes(8, "little")
    buf[_OFF_DESCR:_OFF_DESCR + 4] = len(descr).to_bytes(4, "little")
    buf[_OFF_DESCR + 4:_OFF_DESCR + 4 + len(descr)] = descr
    buf[0:8] = MAGIC  # last: a half-initialised segment is never taken for a valid one


def _stored_descr(buf: mmap.mmap) -> str:
    n = int.from_bytes(buf[_OFF_DESCR:_OFF_DESCR + 4], "little")
    return bytes(buf[_OFF_DESCR + 4:_OFF_DESCR + 4 + min(n, _MAX_DESCR)]).decode(errors="replace")


def _check_header(buf: mmap.mmap, name: str, topic: str, dtype: np.dtype, depth: int) -> None:
    if len(buf) < HEADER_SIZE or bytes(buf[0:8]) != MAGIC:
        raise LayoutError(f"topic '{topic}' ({name}): not a vilrt ring (bad magic)")
    version = int.from_bytes(buf[_OFF_VERSION:_OFF_VERSION + 4], "little")
    if version != LAYOUT_VERSION:
        raise LayoutError(f"topic '{topic}' ({name}): layout version {version}, this vilrt reads {LAYOUT_VERSION}")
    stored_hash = int.from_bytes(buf[_OFF_HASH:_OFF_HASH + 8], "little")
    if stored_hash != dtype_hash(dtype):
        raise LayoutError(
            f"topic '{topic}' ({name}): record layout mismatch:\n"
            f"  segment holds: {_stored_descr(buf)}\n  caller expects: {describe_dtype(dtype)}"
        )
    stored_depth = int.from_bytes(buf[_OFF_DEPTH:_OFF_DEPTH + 4], "little")
    if stored_depth != depth or len(buf) < segment_size(dtype, depth):
        raise LayoutError(f"topic '{topic}' ({name}): segment has depth {stored_depth}, caller expects {depth}")
