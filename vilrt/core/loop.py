"""The fixed-rate loop runner, its statistics, and optional real-time OS settings.

Deadlines are absolute on the clock: deadline k = t0 + k * period, so there is no drift. Per
cycle the runner measures wake latency (wake time - deadline) and compute time. A cycle that
ends after the next deadline is an overrun: it is counted, the deadlines it made impossible are
skipped (counted as `missed`) and the schedule re-anchors on the first grid point still ahead,
so one late cycle never causes a burst of catch-up cycles.

With `manual_gc` (config `gc = "disabled"`) the collector never interrupts a cycle: the runner
collects once per statistics period right after a cycle, when the loop has slack; objects from
set-up are frozen (`gc.freeze`) so those collections stay short.

Statistics are kept in preallocated rings of the last `window` cycles; percentiles are computed
once per statistics period (not per cycle) and published with every heartbeat to the process's
`health.<name>` topic. The heartbeat goes out after the first cycle, then every `heartbeat_cycles`
cycles (`ProcessConfig.heartbeat_cycles`: at most 20 Hz), and once more when the loop ends.
"""

from __future__ import annotations

import gc
import logging
import os
import time
import traceback
from collections.abc import Callable

import numpy as np

from vilrt.config import RealtimeConfig
from vilrt.core.clock import Clock
from vilrt.msgs.enums import LoopState
from vilrt.shm.ring import RingWriter

log = logging.getLogger(__name__)

MAX_CONSECUTIVE_ERRORS = 20  # a loop body that keeps raising is a programming error: exit


class LoopStats:
    """Rolling loop statistics (microseconds) over the last `window` cycles."""

    def __init__(self, window: int = 1024):
        self.window = window
        self._us = np.zeros((2, window), dtype=np.float64)  # rows: wake latency, compute time
        self.wake_us, self.compute_us = self._us
        self.cycles = 0
        self.compute_ns_total = 0  # of every cycle so far (a fused run's per-process share)
        self.overruns = 0
        self.missed = 0
        self.step_errors = 0

    def add(self, wake_ns: int, compute_ns: int) -> None:
        i = self.cycles % self.window
        self.wake_us[i] = wake_ns * 1e-3
        self.compute_us[i] = compute_ns * 1e-3
        self.compute_ns_total += compute_ns
        self.cycles += 1

    def summary(self) -> dict[str, float]:
        n = min(self.cycles, self.window)
        if n == 0:
            return dict(wake_p50_us=0.0, wake_p99_us=0.0, wake_max_us=0.0,
                        compute_p50_us=0.0, compute_p99_us=0.0, compute_max_us=0.0)
        # both rows sorted at once; percentiles interpolated as numpy's default ("linear") does,
        # at a fifth of np.percentile's cost (it runs per process once per statistics period)
        ranked = np.sort(self._us[:, :n], axis=1)
        (w50, c50), (w99, c99) = (self._rank(ranked, n, q) for q in (0.50, 0.99))
        return dict(wake_p50_us=w50, wake_p99_us=w99, wake_max_us=float(ranked[0, -1]),
                    compute_p50_us=c50, compute_p99_us=c99, compute_max_us=float(ranked[1, -1]))

    @staticmethod
    def _rank(ranked: np.ndarray, n: int, q: float) -> tuple[float, float]:
        """The q-quantile of each sorted row of its first n columns, linearly interpolated."""
        h = (n - 1) * q
        lo = int(h)
        hi = min(lo + 1, n - 1)
        a, b = ranked[:, lo], ranked[:, hi]
        return tuple((a + (h - lo) * (b - a)).tolist())


class LoopRunner:
    """Runs `step(now_ns)` every `period_ns` on `clock` until the clock says stop."""

    def __init__(
        self,
        clock: Clock,
        period_ns: int,
        step: Callable[[int], None],
        health: RingWriter | None = None,
        lost_counter: Callable[[], int] | None = None,
        stats_period_ns: int = 1_000_000_000,
        manual_gc: bool = False,
        stats_window: int = 1024,
        compute_timer: Callable[[], int] = time.perf_counter_ns,
        heartbeat_cycles: int = 1,
    ):
        self.clock = clock
        self.period_ns = period_ns
        self.step = step
        self.health = health
        self.lost_counter = lost_counter
        self.stats = LoopStats(stats_window)
        self.manual_gc = manual_gc
        self.compute_timer = compute_timer  # CPU-side time of the body (real ns even in lock-step)
        self._stats_every = max(1, stats_period_ns // period_ns)
        self.heartbeat_cycles = heartbeat_cycles
        self._summary = self.stats.summary()
        self._rate_hz = 0.0
        self._window_start_ns = 0
        self._window_cycles = 0
        self._consecutive_errors = 0
        self.state = LoopState.STARTING

    def run(self) -> LoopState:
        """Run until stopped; returns the final state (STOPPED, or FAILED after repeated errors)."""
        clock = self.clock
        deadline = self.begin(clock.now_ns())
        while clock.sleep_until(deadline):
            deadline = self.cycle(deadline)
            if self.state is LoopState.FAILED:
                break
        return self.finish()

    def begin(self, now_ns: int) -> int:
        """Start the loop at `now_ns`; returns the first deadline. `run` calls it, or a host that
        drives the cycles itself (`vilrt.core.fused`)."""
        self._window_start_ns = now_ns
        self._consecutive_errors = 0
        self.state = LoopState.RUNNING
        return now_ns

    def cycle(self, deadline: int) -> int:
        """One cycle of the body, woken for `deadline`; returns the next deadline. A body that
        kept raising leaves the state FAILED (the caller ends the loop)."""
        clock, period, stats, timer = self.clock, self.period_ns, self.stats, self.compute_timer
        woke = clock.now_ns()
        t0 = timer()
        try:
            self.step(woke)
            self._consecutive_errors = 0
        except Exception:  # a programming error: count it, log it, keep the rate
            stats.step_errors += 1
            self._consecutive_errors += 1
            if stats.step_errors <= 5 or self._consecutive_errors == MAX_CONSECUTIVE_ERRORS:
                log.error("loop body raised (error %d):\n%s", stats.step_errors, traceback.format_exc())
            if self._consecutive_errors >= MAX_CONSECUTIVE_ERRORS:
                self.state = LoopState.FAILED
                return deadline
        compute = timer() - t0
        stats.add(woke - deadline, compute)
        end = clock.now_ns()
        deadline, skipped = next_on_grid(deadline, end, period)
        if skipped:
            stats.overruns += 1
            stats.missed += skipped
        if stats.cycles % self._stats_every == 0:
            self._refresh_summary(end)
            if self.manual_gc:  # automatic gc is off: collect here, in slack time, once per window
                gc.collect()
        if stats.cycles % self.heartbeat_cycles == 1 % self.heartbeat_cycles:  # cycles 1, 1 + k, 1 + 2k, ...
            self._heartbeat()
        return deadline

    def finish(self) -> LoopState:
        """End the loop: STOPPED unless it FAILED, and a last heartbeat saying so."""
        if self.state is not LoopState.FAILED:
            self.state = LoopState.STOPPED
        self._heartbeat()
        return self.state

    def _refresh_summary(self, now_ns: int) -> None:
        self._summary = self.stats.summary()
        elapsed = now_ns - self._window_start_ns
        if elapsed > 0:
            self._rate_hz = (self.stats.cycles - self._window_cycles) * 1e9 / elapsed
        self._window_start_ns, self._window_cycles = now_ns, self.stats.cycles

    def _heartbeat(self) -> None:
        if self.health is None:
            return
        r = self.health.fields
        s = self.stats
        r.t_ns = self.clock.now_ns()
        r.mono_ns = time.monotonic_ns()
        r.pid = os.getpid()
        r.state = self.state
        r.cycles, r.overruns, r.missed, r.step_errors = s.cycles, s.overruns, s.missed, s.step_errors
        r.rate_hz = self._rate_hz
        for key, value in self._summary.items():
            setattr(r, key, value)
        if self.lost_counter is not None:
            r.lost = self.lost_counter()
        self.health.publish()


def next_on_grid(deadline: int, now_ns: int, period_ns: int) -> tuple[int, int]:
    """The first deadline of the grid ``deadline + k period`` (k >= 1) after `now_ns`, and how many
    grid points it passed over (0: on time): a late cycle skips to the next slot, with no drift and
    no burst of catch-up cycles."""
    deadline += period_ns
    if now_ns < deadline:
        return deadline, 0
    skipped = (now_ns - deadline) // period_ns + 1
    return deadline + skipped * period_ns, skipped


def apply_realtime(rt: RealtimeConfig, name: str) -> list[str]:
    """Apply real-time settings; each refusal is logged once and returned, never raised."""
    refused = []
    if rt.cpu_affinity:
        try:
            os.sched_setaffinity(0, set(rt.cpu_affinity))
        except (OSError, ValueError) as exc:
            refused.append(f"cpu_affinity {list(rt.cpu_affinity)}: {exc}")
    if rt.sched_fifo_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt.sched_fifo_priority))
        except (OSError, AttributeError) as exc:
            refused.append(f"SCHED_FIFO priority {rt.sched_fifo_priority}: {exc}")
    for message in refused:
        log.warning("%s: real-time setting refused, running on without it: %s", name, message)
    return refused


def settle_gc(rt: RealtimeConfig) -> None:
    """After set-up: with gc = "disabled", move all set-up objects out of gc and stop automatic gc."""
    if rt.gc == "disabled":
        gc.collect()
        gc.freeze()
        gc.disable()
