"""Topics: named rings of typed records, and the namespace that keeps instances apart.

A `TopicSpec` declares one topic (name, record dtype, ring depth, writer process, nominal rate).
The project's declarative table of all topics is `vilrt.msgs.topics`; the supervisor creates every
segment from it before any process starts, processes open writers and readers by name, and the
CLI, health checks and (later) recorder and dashboard read the same table.

Segments are named `/vilrt.<namespace>.<topic>`, so two instances (or parallel tests) with
different namespaces never collide.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass

import numpy as np

from vilrt.shm.names import check_name
from vilrt.shm.ring import RingReader, RingWriter, unlink_segment

SHM_DIR = "/dev/shm"
TIMESTAMP_FIELD = ("t_ns", "<i8")


def record_dtype(*fields: tuple) -> np.dtype:
    """A topic record dtype: the writer's timestamp `t_ns` (clock ns) followed by `fields`."""
    return np.dtype([TIMESTAMP_FIELD, *fields])


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the table."""

    name: str
    dtype: np.dtype
    depth: int
    writer: str  # name of the only process allowed to write it ("supervisor" for the supervisor)
    rate_hz: float  # nominal publish rate (0 = event-driven)
    doc: str = ""

    def __post_init__(self) -> None:
        if self.dtype.names is None or self.dtype.names[0] != "t_ns":
            raise ValueError(f"topic '{self.name}': record dtype must start with t_ns (use record_dtype)")
        if "/" in self.name or not self.name:
            raise ValueError(f"topic name {self.name!r} must be non-empty and contain no '/'")


class StaleObjectError(RuntimeError):
    """An object of a namespace that this process cannot remove."""


class Namespace:
    """The shared-memory names of one running instance."""

    def __init__(self, name: str):
        check_name("namespace", name)
        self.name = name
        self.prefix = f"vilrt.{name}."

    def segment(self, topic: str) -> str:
        return f"/{self.prefix}{topic}"

    def create(self, spec: TopicSpec) -> None:
        """Create (or recreate) the segment of `spec`, empty."""
        unlink_segment(self.segment(spec.name))
        RingWriter(self.segment(spec.name), spec.name, spec.dtype, spec.depth, create=True).close()

    def writer(self, spec: TopicSpec) -> RingWriter:
        return RingWriter(self.segment(spec.name), spec.name, spec.dtype, spec.depth, create=False)

    def reader(self, spec: TopicSpec) -> RingReader:
        return RingReader(self.segment(spec.name), spec.name, spec.dtype, spec.depth)

    def leftovers(self) -> list[str]:
        """Paths in /dev/shm that belong to this namespace (segments, semaphores, lock)."""
        patterns = (f"{SHM_DIR}/{self.prefix}*", f"{SHM_DIR}/sem.{self.prefix}*")
        return sorted(p for pattern in patterns for p in glob.glob(pattern))

    def remove_all(self, keep: tuple[str, ...] = ()) -> list[str]:
        """Remove every segment and semaphore of this namespace; returns what was removed.
        StaleObjectError, once every other object is gone, names those it could not remove (another
        user's, a directory)."""
        removed, refused = [], []
        for path in self.leftovers():
            if path in keep:
                continue
            try:
                os.unlink(path)
                removed.append(path)
            except FileNotFoundError:
                pass
            except OSError as exc:
                refused.append(f"{path} ({exc.strerror or exc})")
        if refused:
            raise StaleObjectError(f"namespace '{self.name}': cannot remove {', '.join(refused)}; remove "
                                   f"{'them' if len(refused) > 1 else 'it'} by hand or choose another namespace")
        return removed
