"""Which lock-step turns may run side by side (``clock.lockstep_workers`` > 1).

One at a time, lock-step hands out turns in one order: earliest wake time first, ties in stack
table order (`vilrt.core.clock.LockstepScheduler`). The turns of two processes that *interact*
must keep that order. Turns of processes that do not interact may overlap: every process then
still sees exactly what it sees one at a time, so the run's topics are the same byte for byte.

Processes A and B interact when
- one writes a topic the other may read (the run's topic table: `TopicSpec.writer`,
  `ProcessConfig.reads`, where "*" is every topic and so every process's `health.*`), or
- they share a link outside the topics (`ProcessConfig.links`: a CAN bus, a serial line, a UDP
  socket).

A process that reads in order (`ProcessConfig.reads_in_order`: it takes every record with `next()`
and writes no topic from them, like the recorder) gets the same records whenever it runs, so its
reading makes no interaction. Every process interacts with itself.

`TurnPlan.startable` picks the turns that may start now. A pending turn may start when no turn
before it in the one-at-a-time order, of a process it interacts with, is still pending or
running. That keeps the order of every interacting pair:
- an earlier turn of an interacting process is either done, running (this turn waits), or that
  process's pending turn (this one waits too);
- a process's later turns all come after its pending one.

The supervisor's own records at `PUBLISH_PERIOD_NS`, e-stop rules included, read every process's
topics and write the e-stop that the low level reads. So they are a barrier: every turn before
one has ended and none at or after it has started. The supervisor notices the scenario's end there,
so a run ends at the same turn in every mode.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from vilrt.config import ProcessConfig
from vilrt.shm.namespace import TopicSpec


@dataclass
class TurnCounts:
    """What a lock-step run handed out: turns, and those begun while another process's turn ran."""

    given: int = 0
    beside: int = 0


@dataclass(frozen=True)
class TurnPlan:
    """Who interacts with whom, as bit masks over the run's processes (their table order)."""

    names: tuple[str, ...]
    interacts: tuple[int, ...]  # per process: bit j set when it interacts with process j (itself included)

    @classmethod
    def of(cls, processes: Sequence[ProcessConfig], topics: Mapping[str, TopicSpec]) -> TurnPlan:
        """The plan of a run of `processes` (in table order) with topic table `topics`."""
        index = {p.name: i for i, p in enumerate(processes)}
        masks = [1 << i for i in range(len(processes))]

        def link(a: int, b: int) -> None:
            masks[a] |= 1 << b
            masks[b] |= 1 << a

        for spec in topics.values():
            writer = index.get(spec.writer)
            if writer is None:  # the supervisor's topics: its barrier orders them
                continue
            for j, p in enumerate(processes):
                if p.may_read(spec.name) and not p.reads_in_order:
                    link(writer, j)
        for i, a in enumerate(processes):
            for j in range(i + 1, len(processes)):
                if set(a.links) & set(processes[j].links):
                    link(i, j)
        return cls(tuple(index), tuple(masks))

    def startable(self, pending: Iterable[tuple[int, int]], running: int, free: int, before_ns: int) -> list[int]:
        """The processes whose pending turn may start now, at most `free` of them.

        `pending`: (wake_ns, process index) of each waiting process's next turn, in the
        one-at-a-time order (sorted); `running`: the mask of processes whose turn runs; only
        turns that wake before `before_ns` (the next barrier) may start."""
        started: list[int] = []
        blocked = running
        for wake, i in pending:
            if wake >= before_ns or len(started) >= free:
                break
            if self.interacts[i] & blocked:
                blocked |= 1 << i  # it waits, so whoever interacts with it waits behind it
                continue
            started.append(i)
            blocked |= 1 << i
        return started

    def side_by_side(self) -> list[tuple[str, str]]:
        """Every pair of processes that may take turns side by side (the docs' table)."""
        n = len(self.names)
        return [(self.names[i], self.names[j]) for i in range(n) for j in range(i + 1, n)
                if not self.interacts[i] >> j & 1]
