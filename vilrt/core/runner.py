"""Entry point of every supervised process: `python -m vilrt.core.runner --namespace N --config F --process P`.

Set-up order: die with the supervisor (PR_SET_PDEATHSIG), stop cleanly on SIGTERM/SIGINT, load
the config, apply real-time settings, open the clock and the health topic, build the loop body
from the process's `entry` factory, then run the fixed-rate loop. A process module only writes
`factory(ctx) -> step(now_ns)`; it knows nothing of this file.

With ``VILRT_PROFILE_DIR`` set, the loop runs under cProfile and its statistics go to
``<dir>/<process>-<pid>.pstats`` at the stop (`tools/profile_stack.py` runs a stack so and
summarises them). With ``VILRT_TIMERS_DIR`` and ``VILRT_TIMERS`` (``module:Class.method,...``)
set instead, the named methods (of modules the process has imported) are timed per call
(`install_timers`; ~1 us per call, where cProfile's overhead scales every call) and the totals
go to ``<dir>/<process>-<pid>.timers.json`` (`tools/profile_stack.py --timers`).

Exit codes: 0 clean stop, 1 the loop body failed repeatedly, 2 set-up failed.
"""

from __future__ import annotations

import argparse
import ctypes
import functools
import importlib
import inspect
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

from vilrt.config import ProcessConfig, RuntimeConfig, load_runtime
from vilrt.core.clock import Clock, LockstepClock, RealClock, StopFlag
from vilrt.core.loop import LoopRunner, LoopState, apply_realtime, settle_gc
from vilrt.core.stack import runtime_topics
from vilrt.shm.namespace import Namespace, TopicSpec
from vilrt.shm.ring import RingReader, RingWriter

PR_SET_PDEATHSIG = 1


class ProcessContext:
    """What a loop body factory gets: its config, the clock, and access by name to the topics its
    stack-table entry writes and reads."""

    def __init__(self, runtime: RuntimeConfig, process: ProcessConfig, ns: Namespace, clock: Clock,
                 topics: dict[str, TopicSpec], run_dir: Path):
        self.runtime = runtime
        self.run_dir = run_dir
        self.process = process
        self.ns = ns
        self.clock = clock
        self.topics = topics
        self.log = logging.getLogger(f"vilrt.{process.name}")
        self._readers: list[RingReader] = []
        self._writers: list[RingWriter] = []

    def writer(self, topic: str) -> RingWriter:
        spec = self._spec(topic)
        if spec.writer != self.process.name:
            raise PermissionError(f"process '{self.process.name}' may not write topic '{topic}' (its writer is '{spec.writer}')")
        writer = self.ns.writer(spec)
        self._writers.append(writer)
        return writer

    def reader(self, topic: str) -> RingReader:
        spec = self._spec(topic)
        if not self.process.may_read(topic):
            raise PermissionError(f"process '{self.process.name}' may not read topic '{topic}' (not in its reads in the stack table)")
        reader = self.ns.reader(spec)
        self._readers.append(reader)
        return reader

    def lost_records(self) -> int:
        return sum(r.lost for r in self._readers)

    def close(self) -> None:
        """Unmap every topic it opened (a process that exits need not: a fused one does, `vilrt.core.fused`)."""
        for ring in (*self._readers, *self._writers):
            ring.close()
        self._readers, self._writers = [], []

    def _spec(self, topic: str) -> TopicSpec:
        try:
            return self.topics[topic]
        except KeyError:
            raise KeyError(f"unknown topic '{topic}'; known: {', '.join(sorted(self.topics))}") from None


PROFILE_ENV = "VILRT_PROFILE_DIR"  # set: every process profiles its loop with cProfile into this directory
TIMERS_DIR_ENV, TIMERS_ENV = "VILRT_TIMERS_DIR", "VILRT_TIMERS"  # set: per-call timers of named methods


def install_timers(specs: str) -> tuple[dict[str, list[int]], list[str]]:
    """Wrap every ``module:Class.method`` of the comma-separated ``specs`` whose module this process
    has imported (it imports nothing itself; with the fork server every process has every process
    module) with a ``perf_counter_ns`` accumulator. Returns ({spec: [calls, total ns]}, the specs not found: module
    imported but no such class or method). Callers that bound the method before (``f = obj.method``)
    are not timed."""
    totals: dict[str, list[int]] = {}
    missing = []
    for spec in filter(None, (x.strip() for x in specs.split(","))):
        module_name, _, qualname = spec.partition(":")
        module = sys.modules.get(module_name)
        if module is None:
            continue
        cls_name, _, method = qualname.rpartition(".")
        cls = getattr(module, cls_name, None)
        raw = inspect.getattr_static(cls, method, None) if isinstance(cls, type) else None
        if raw is None:
            missing.append(spec)
            continue
        kind = type(raw) if isinstance(raw, (staticmethod, classmethod)) else None
        original = raw.__func__ if kind is not None else raw
        acc = totals[spec] = [0, 0]

        @functools.wraps(original)
        def timed(*args, _original=original, _acc=acc, **kwargs):
            t0 = time.perf_counter_ns()
            try:
                return _original(*args, **kwargs)
            finally:
                _acc[0] += 1
                _acc[1] += time.perf_counter_ns() - t0

        setattr(cls, method, kind(timed) if kind is not None else timed)  # a static method stays static
    return totals, missing


def load_factory(entry: str) -> Callable[[ProcessContext], Callable[[int], None]]:
    module_name, _, attr = entry.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def _die_with_parent() -> None:
    """SIGTERM when the supervisor dies; exit now if it already died before we got here."""
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM) != 0:
            raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
    except (OSError, AttributeError) as exc:  # not Linux: the process outlives a killed supervisor
        logging.getLogger("vilrt.core.runner").warning("PR_SET_PDEATHSIG unavailable (%s): this process will not "
                                                  "stop by itself if the supervisor is killed", exc)
    if parent == 1 or os.getppid() != parent:
        sys.exit(2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="vilrt.core.runner")
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--config", required=True)
    parser.add_argument("--process", required=True)
    parser.add_argument("--clock", choices=("realtime", "lockstep"), required=True)
    parser.add_argument("--run-dir", required=True, help="this run's directory (logs, recordings)")
    parser.add_argument("--set", action="append", default=[], help="config override section.key=value")
    parser.add_argument("--cpu", type=int, default=None, help="run on this CPU (lock-step lanes; realtime.cpu_affinity wins)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {args.process}[%(process)d] %(levelname)s %(message)s")
    _die_with_parent()
    stop = StopFlag()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    log = logging.getLogger("vilrt.core.runner")
    try:
        runtime = load_runtime(args.config, tuple(args.set))
        processes = runtime.enabled_processes()
        index, process = next((i, p) for i, p in enumerate(processes) if p.name == args.process)
        ns = Namespace(args.namespace)
        os.environ["VILRT_NAMESPACE"] = ns.name  # the vilrt_shm CAN bench bus joins this instance
        if args.cpu is not None:
            os.sched_setaffinity(0, {args.cpu})
        apply_realtime(process.realtime, process.name)
        clock: Clock
        if args.clock == "lockstep":
            clock = LockstepClock(ns, [p.name for p in processes], index, stop)
        else:
            clock = RealClock(stop)
        topics = runtime_topics(runtime)
        ctx = ProcessContext(runtime, process, ns, clock, topics, Path(args.run_dir))
        health = ctx.writer(f"health.{process.name}")
        step = load_factory(process.entry)(ctx)
    except Exception:
        log.exception("set-up failed")
        return 2
    settle_gc(process.realtime)
    runner = LoopRunner(clock, process.period_ns, step, health, ctx.lost_records,
                        manual_gc=process.realtime.gc == "disabled", heartbeat_cycles=process.heartbeat_cycles)
    profile_dir, timers_dir = os.environ.get(PROFILE_ENV), os.environ.get(TIMERS_DIR_ENV)
    if profile_dir:  # a developer's profile of the loop (not the set-up): tools/profile_stack.py
        import cProfile

        profiler = cProfile.Profile()
        state = profiler.runcall(runner.run)
        profiler.dump_stats(Path(profile_dir) / f"{process.name}-{os.getpid()}.pstats")
    elif timers_dir:
        totals, missing = install_timers(os.environ.get(TIMERS_ENV, ""))
        state = runner.run()
        with open(Path(timers_dir) / f"{process.name}-{os.getpid()}.timers.json", "w") as fh:
            json.dump({"cycles": runner.stats.cycles, "timers": totals, "missing": missing}, fh)
    else:
        state = runner.run()
    close = getattr(step, "close", None)
    if close is not None:
        close()
    return 0 if state is LoopState.STOPPED else 1


def exit_now(code: int) -> None:
    """End the process with `code` without the interpreter's teardown, once logs and stdio are
    flushed. Tearing down every module costs a process ~0.1 s of CPU, ~1 s per stack stop on one
    CPU; nothing is lost by skipping it, because every process closes what it writes in its step's
    `close()` (the recorder its MCAP file) and vilrt registers no atexit hooks or finalizers."""
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    exit_now(main())
