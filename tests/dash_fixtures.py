"""A synthetic vehicle-stack instance for dashboard tests and tools/bench_dashboard.py.

Creates every topic of a vehicle-stack process table in a namespace, writes the manifest (owned
by the calling process, so attaching tools see a live instance) and publishes records with
known values, standing in for processes that may not be wired yet.
"""

import os
import time

from vilrt.config import load_runtime
from vilrt.core.stack import runtime_topics
from vilrt.shm.instance import Manifest, write_manifest

PROCESSES = (("lowlevel", 100.0), ("planner", 10.0), ("obdlogger", 50.0))


class SyntheticInstance:
    """The topics of a bench instance (the default config's) in a test namespace, written by the
    test itself; `processes` ((name, rate_hz)) are shown running, the others never started."""

    def __init__(self, ns, processes: tuple[tuple[str, float], ...] = PROCESSES):
        self.ns = ns
        runtime = load_runtime()
        self.table = runtime_topics(runtime)
        for spec in self.table.values():
            ns.create(spec)
        self.writers = {}
        write_manifest(ns, Manifest(ns.name, os.getpid(), "synthetic.toml", "realtime", 0, runtime.stack,
                                    tuple((p.name, p.rate_hz) for p in runtime.enabled_processes()), tuple(self.table)))
        for name, rate in processes:  # every process running with a fresh heartbeat
            self.publish(f"sup.{name}", pid=os.getpid(), state=2, restarts=1)
            self.publish(f"health.{name}", pid=os.getpid(), rate_hz=rate, wake_p99_us=123.0, overruns=4,
                         mono_ns=time.monotonic_ns())

    def publish(self, topic: str, **fields) -> None:
        if topic not in self.writers:
            self.writers[topic] = self.ns.writer(self.table[topic])
        w = self.writers[topic]
        w.rec[0] = 0
        w.record["t_ns"] = time.monotonic_ns()
        for key, value in fields.items():
            w.record[key] = value
        w.publish()

    def close(self) -> None:
        for w in self.writers.values():
            w.close()
