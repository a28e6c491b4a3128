"""Read-only attachment to a running instance, for `vilrt status`, `topics`, `echo` and views.

Attaching only opens readers: it never writes a topic, so any number of tools may attach without
disturbing the loops.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from rich.table import Table

from vilrt.core.stack import instance_topics
from vilrt.core.supervisor import ProcState
from vilrt.formatting import value_or_dash
from vilrt.msgs.topics import ESTOP
from vilrt.shm.instance import Manifest, NoInstance, read_manifest
from vilrt.shm.namespace import Namespace, TopicSpec
from vilrt.shm.ring import RingReader


@dataclass(frozen=True)
class ProcessRow:
    name: str
    state: str
    pid: int
    rate_hz: float
    nominal_hz: float
    wake_p50_us: float
    wake_p99_us: float
    overruns: int
    restarts: int
    heartbeat_age_s: float | None


@dataclass(frozen=True)
class TopicRow:
    name: str
    writer: str
    nominal_hz: float
    measured_hz: float | None
    records: int
    last_t_ns: int | None
    age_s: float | None
    lost: int


class Instance:
    """An attached running instance."""

    def __init__(self, namespace: str):
        self.ns = Namespace(namespace)
        self.manifest: Manifest = read_manifest(self.ns)
        self.topics: dict[str, TopicSpec] = instance_topics(self.manifest.stack, self.manifest.processes)
        self._readers: dict[str, RingReader] = {}

    @property
    def lockstep(self) -> bool:
        return self.manifest.clock_mode == "lockstep"

    def reader(self, topic: str) -> RingReader:
        if topic not in self._readers:
            try:
                spec = self.topics[topic]
            except KeyError:
                raise KeyError(f"unknown topic '{topic}'; known: {', '.join(sorted(self.topics))}") from None
            try:
                self._readers[topic] = self.ns.reader(spec)
            except FileNotFoundError:  # the supervisor removed its topics: it stopped
                raise NoInstance(f"instance '{self.ns.name}' stopped (its topic {topic} is gone)") from None
        return self._readers[topic]

    def processes(self) -> list[ProcessRow]:
        rows = []
        now = time.monotonic_ns()
        for name, nominal in self.manifest.processes:
            health = self.reader(f"health.{name}").latest()
            sup = self.reader(f"sup.{name}").latest()
            state = ProcState(int(sup["state"])).name.lower() if sup is not None else "unknown"
            alive = health is not None and sup is not None and int(health["pid"]) == int(sup["pid"])
            rows.append(ProcessRow(
                name=name, state=state, pid=int(sup["pid"]) if sup is not None else 0,
                rate_hz=float(health["rate_hz"]) if alive else 0.0, nominal_hz=nominal,
                wake_p50_us=float(health["wake_p50_us"]) if alive else 0.0,
                wake_p99_us=float(health["wake_p99_us"]) if alive else 0.0,
                overruns=int(health["overruns"]) if alive else 0,
                restarts=int(sup["restarts"]) if sup is not None else 0,
                # a heartbeat published after `now` was read is fresh, not from the future
                heartbeat_age_s=max(0.0, (now - int(health["mono_ns"])) * 1e-9) if alive else None,
            ))
        return rows

    def topic_rows(self) -> list[TopicRow]:
        """One row per topic; ages are against the monotonic clock (lock-step: the newest record)."""
        rows = []
        for name, spec in self.topics.items():
            reader = self.reader(name)
            recent = reader.recent(32)
            measured = None
            if len(recent) >= 2:
                span = int(recent["t_ns"][-1]) - int(recent["t_ns"][0])
                measured = (len(recent) - 1) * 1e9 / span if span > 0 else None
            last = int(recent["t_ns"][-1]) if len(recent) else None
            rows.append(TopicRow(name, spec.writer, spec.rate_hz, measured, reader.write_count, last, None,
                                 reader.lost_by_readers))
        stamps = [r.last_t_ns for r in rows if r.last_t_ns is not None]
        now = max(stamps, default=0) if self.lockstep else time.monotonic_ns()
        return [dataclasses.replace(r, age_s=(now - r.last_t_ns) * 1e-9) if r.last_t_ns is not None else r
                for r in rows]

    def check_running(self) -> None:
        """NoInstance once the attached instance has stopped (its supervisor gone, or another one
        started in the namespace since)."""
        if read_manifest(self.ns).supervisor_pid != self.manifest.supervisor_pid:
            raise NoInstance(f"instance '{self.ns.name}' stopped (another one runs in its namespace now)")

    def estop(self) -> np.void | None:
        return self.reader(ESTOP.name).latest()

    def now_ns(self, estop: np.void | None) -> int:
        """The instance's clock: monotonic, or in lock-step the newest e-stop record's stamp."""
        return int(estop["t_ns"]) if self.lockstep and estop is not None else time.monotonic_ns()

    def close(self) -> None:
        for reader in self._readers.values():
            reader.close()


def topics_table(inst: Instance) -> Table:
    table = Table(title=f"topics of '{inst.ns.name}'")
    for col in ("topic", "writer", "nominal Hz", "measured Hz", "records", "age s", "lost by readers"):
        table.add_column(col, justify="left" if col in ("topic", "writer") else "right")
    for r in inst.topic_rows():
        table.add_row(r.name, r.writer, f"{r.nominal_hz:g}", value_or_dash(r.measured_hz, ".1f"), str(r.records),
                      value_or_dash(r.age_s, ".3f"), str(r.lost))
    return table


def record_to_dict(rec: np.void) -> dict:
    out = {}
    for name in rec.dtype.names:
        value = rec[name]
        if isinstance(value, bytes):
            out[name] = value.decode(errors="replace")
        elif isinstance(value, np.ndarray):
            out[name] = value.tolist()
        else:
            out[name] = value.item()
    return out
