"""Loop bodies used only by tests (children find this module through PYTHONPATH)."""

import os
import time
from pathlib import Path

import numpy as np

from demo_stack import DEMO_TOPICS
from vilrt.core.stack import BENCH


def staller(ctx):
    """Heartbeats normally until the file named by VILRT_TEST_STALL_FILE exists, then hangs."""
    flag = os.environ["VILRT_TEST_STALL_FILE"]

    def step(now_ns):
        if os.path.exists(flag):
            time.sleep(3600)

    return step


def gil_holder(ctx):
    """Runs normally until VILRT_TEST_HOLD_AT_S (its clock), then sleeps in libc holding the GIL: a hang
    that nothing inside its process can interrupt (ctypes.PyDLL keeps the GIL across the call)."""
    import ctypes

    hold_at_ns = round(float(os.environ["VILRT_TEST_HOLD_AT_S"]) * 1e9)

    def step(now_ns):
        if now_ns >= hold_at_ns:
            ctypes.PyDLL(None).sleep(3600)

    return step


def raiser(ctx):
    """Runs 5 cycles, then its body raises every cycle (the loop gives up after 20: exit 1)."""
    cycles = [0]

    def step(now_ns):
        cycles[0] += 1
        if cycles[0] > 5:
            raise ValueError("this body fails from its 6th cycle on")

    return step


def broken_setup(ctx):
    """A process whose set-up always fails (its entry resolves: only the child finds the fault)."""
    raise RuntimeError("this process cannot set up")


class TopicDump:
    """Reads every record of the demo topics in order; on close saves them for comparison."""

    TOPICS = DEMO_TOPICS

    def __init__(self, ctx):
        self.path = os.environ["VILRT_TEST_DUMP"]
        self.readers = {t: ctx.reader(t) for t in self.TOPICS}
        self.records = {t: [] for t in self.TOPICS}

    def __call__(self, now_ns):
        for topic, reader in self.readers.items():
            while (rec := reader.next()) is not None:
                self.records[topic].append(rec.copy())

    def close(self):
        self(0)
        np.savez(self.path, **{t.replace(".", "_"): np.array(r) for t, r in self.records.items()},
                 lost=np.array([r.lost for r in self.readers.values()]))


class ExitStamp:
    """Appends "<process name> <CLOCK_MONOTONIC ns>" to VILRT_TEST_EXITS when it stops (its close),
    after VILRT_TEST_EXIT_DELAY_S when it is a vehicle-computer process: the order the processes
    of one shutdown ended in."""

    def __init__(self, ctx):
        self.name, self.path = ctx.process.name, Path(os.environ["VILRT_TEST_EXITS"])
        self.delay_s = 0.0 if ctx.process.profiles == BENCH else float(os.environ.get("VILRT_TEST_EXIT_DELAY_S", "0"))

    def __call__(self, now_ns):
        pass

    def close(self):
        time.sleep(self.delay_s)
        with open(self.path, "a") as f:
            f.write(f"{self.name} {time.monotonic_ns()}\n")


def colliding_surroundings(ctx):
    """Fresh `sim.surroundings` with a leader at VILRT_TEST_GAP_M from the first cycle (a car placed
    into its PV, or one driving into it at once)."""
    out, gap_m = ctx.writer("sim.surroundings"), float(os.environ["VILRT_TEST_GAP_M"])

    def step(now_ns):
        out.record["t_ns"], out.record["fresh"], out.record["has_leader"], out.record["gap_m"] = now_ns, 1, 1, gap_m
        out.publish()

    return step


def idle(ctx):
    """Does nothing each cycle."""
    return lambda now_ns: None


def affinity_probe(ctx):
    """Writes the CPUs it may run on to VILRT_TEST_AFFINITY (one line, comma-separated) at set-up."""
    Path(os.environ["VILRT_TEST_AFFINITY"]).write_text(",".join(map(str, sorted(os.sched_getaffinity(0)))))
    return lambda now_ns: None


class FinishingSimServer:
    """Stands in for `simserver` on `sim.server`: reports its scenario finished
    VILRT_TEST_FINISH_S seconds (process clock) after its first cycle."""

    def __init__(self, ctx):
        self.out = ctx.writer("sim.server")
        self.finish_after_ns = round(float(os.environ["VILRT_TEST_FINISH_S"]) * 1e9)
        self.first_ns = None

    def __call__(self, now_ns):
        self.first_ns = now_ns if self.first_ns is None else self.first_ns
        self.out.record["t_ns"] = now_ns
        self.out.record["finished"] = now_ns - self.first_ns >= self.finish_after_ns
        self.out.publish()
