"""Fault injection switches of a bench instance, for fault tests and `vilrt soak`.

One 8-byte word in shared memory (`/vilrt.<namespace>.faults`), created empty by the supervisor
with the topics. Bench components read it on their hot path with one atomic load and misbehave
on purpose while a bit is set; anyone (a test, the soak tool) may set or clear bits. A process
that finds no segment runs without fault injection. On the car nothing reads it.
"""

from __future__ import annotations

import enum
import mmap

import posix_ipc

from vilrt.shm import _seqlock
from vilrt.shm.namespace import Namespace

SIZE = 8


class Fault(enum.IntFlag):
    NAN_INS = 1  # the plant's INS samples are NaN
    NAN_RTK = 2  # the plant's RTK fixes are NaN
    CAN_CUT = 4  # the vilrt_shm bus drops every frame (a cut bus)


def _name(ns: Namespace) -> str:
    return f"/{ns.prefix}faults"


def create(ns: Namespace) -> None:
    try:
        posix_ipc.unlink_shared_memory(_name(ns))
    except posix_ipc.ExistentialError:
        pass
    posix_ipc.SharedMemory(_name(ns), posix_ipc.O_CREX, mode=0o600, size=SIZE).close_fd()


class FaultSwitches:
    """The fault word of one instance (all bits clear when the instance has none)."""

    def __init__(self, ns: Namespace):
        try:
            shm = posix_ipc.SharedMemory(_name(ns))
        except posix_ipc.ExistentialError:
            self._map = None
            return
        self._map = mmap.mmap(shm.fd, SIZE)
        shm.close_fd()

    def active(self) -> Fault:
        return Fault(_seqlock.load_u64(self._map, 0)) if self._map is not None else Fault(0)

    def is_set(self, fault: Fault) -> bool:
        """True while `fault` is switched on (integer test: for per-frame checks)."""
        return self._map is not None and bool(_seqlock.load_u64(self._map, 0) & fault.value)

    def set(self, fault: Fault) -> None:
        """Set the bits of `fault` (one atomic fetch-or: bits set or cleared meanwhile by others stay)."""
        _seqlock.fetch_or_u64(self._word(), 0, int(fault))

    def clear(self, fault: Fault) -> None:
        """Clear the bits of `fault` (one atomic fetch-and)."""
        _seqlock.fetch_and_u64(self._word(), 0, ~int(fault) & 0xFFFF_FFFF_FFFF_FFFF)

    def _word(self) -> mmap.mmap:
        if self._map is None:
            raise FileNotFoundError("this instance has no fault switches")
        return self._map
