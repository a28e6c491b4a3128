"""The loop runner's schedule, measured with a scripted clock (no wall-clock assertions)."""

import logging

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from vilrt.config import RealtimeConfig
from vilrt.core.loop import MAX_CONSECUTIVE_ERRORS, LoopRunner, LoopState, LoopStats, apply_realtime, next_on_grid
from vilrt.msgs.topics import HEALTH_DTYPE
from vilrt.shm.namespace import TopicSpec

PERIOD = 10_000_000  # 100 Hz


class ScriptedClock:
    """A clock where sleeping jumps to the deadline (+ a scripted wake latency) and each step
    takes a scripted compute time: the schedule is then exactly checkable."""

    def __init__(self, compute_ns, wake_latency_ns=0, cycles=50):
        self.t = 0
        self.compute_ns, self.wake_latency_ns, self.cycles = compute_ns, wake_latency_ns, cycles
        self.deadlines = []

    def now_ns(self):
        return self.t

    def sleep_until(self, deadline):
        if len(self.deadlines) == self.cycles:
            return False
        self.deadlines.append(deadline)
        self.t = max(self.t, deadline) + self.wake_latency_ns
        return True

    def step(self, now_ns):
        self.t += self.compute_ns(len(self.deadlines) - 1)


def run(clock, health=None, heartbeat_cycles=1):
    runner = LoopRunner(clock, PERIOD, clock.step, health, compute_timer=clock.now_ns, heartbeat_cycles=heartbeat_cycles)
    assert runner.run() is LoopState.STOPPED
    return runner


def test_deadlines_are_absolute_no_drift():
    clock = ScriptedClock(lambda k: 3_000_000, wake_latency_ns=400_000)
    runner = run(clock)
    assert clock.deadlines == [k * PERIOD for k in range(50)]  # latency and compute do not accumulate
    assert runner.stats.overruns == 0 and runner.stats.missed == 0
    assert runner.stats.summary()["wake_p50_us"] == 400.0


def test_late_cycle_is_counted_and_reanchored_without_burst():
    # cycle 10 takes 35 ms: deadlines 11, 12, 13 become impossible and are skipped, not run late
    clock = ScriptedClock(lambda k: 35_000_000 if k == 10 else 1_000_000)
    runner = run(clock)
    d = clock.deadlines
    assert d[:11] == [k * PERIOD for k in range(11)]
    assert d[11] == 14 * PERIOD  # next grid point after the late cycle ended (at 135 ms)
    assert all(b - a >= PERIOD for a, b in zip(d, d[1:]))  # never a burst of catch-up cycles
    assert runner.stats.overruns == 1 and runner.stats.missed == 3


def test_exceptions_in_the_body_are_counted_and_the_loop_keeps_its_rate(caplog):
    clock = ScriptedClock(lambda k: 1_000_000, cycles=10)

    def step(now_ns):
        clock.step(now_ns)
        if len(clock.deadlines) % 2:
            raise ValueError("bad sample")

    runner = LoopRunner(clock, PERIOD, step)
    with caplog.at_level(logging.ERROR):
        assert runner.run() is LoopState.STOPPED
    assert runner.stats.step_errors == 5 and runner.stats.cycles == 10
    assert "bad sample" in caplog.text


def test_a_body_that_always_raises_fails_the_loop():
    clock = ScriptedClock(lambda k: 0, cycles=1000)

    def step(now_ns):
        raise RuntimeError("bug")

    runner = LoopRunner(clock, PERIOD, step)
    assert runner.run() is LoopState.FAILED
    assert len(clock.deadlines) == MAX_CONSECUTIVE_ERRORS and runner.stats.step_errors == MAX_CONSECUTIVE_ERRORS


def test_heartbeat_carries_loop_statistics(ns):
    spec = TopicSpec("health.p", HEALTH_DTYPE, 16, "p", 100.0)
    ns.create(spec)
    clock = ScriptedClock(lambda k: 2_000_000, wake_latency_ns=100_000, cycles=250)
    run(clock, ns.writer(spec))
    rec = ns.reader(spec).latest()
    assert int(rec["cycles"]) == 250 and int(rec["state"]) == LoopState.STOPPED
    assert abs(float(rec["rate_hz"]) - 100.0) < 1e-3
    assert float(rec["wake_p99_us"]) == 100.0
    assert float(rec["compute_p50_us"]) == 2000.0 and float(rec["compute_max_us"]) == 2000.0


def test_a_fast_loop_beats_after_its_first_cycle_then_every_kth_and_at_its_end(ns):
    spec = TopicSpec("health.p", HEALTH_DTYPE, 64, "p", 20.0)
    ns.create(spec)
    reader = ns.reader(spec)
    run(ScriptedClock(lambda k: 1_000_000, cycles=23), ns.writer(spec), heartbeat_cycles=5)
    beats = reader.next_batch(64).copy()
    assert beats["cycles"].tolist() == [1, 6, 11, 16, 21, 23]
    assert beats["state"].tolist() == [LoopState.RUNNING] * 5 + [LoopState.STOPPED]
    assert beats["t_ns"].tolist() == [k * PERIOD + 1_000_000 for k in (0, 5, 10, 15, 20, 22)]


def test_refused_realtime_settings_are_logged_not_raised(caplog):
    with caplog.at_level(logging.WARNING):
        refused = apply_realtime(RealtimeConfig(cpu_affinity=(4096,)), "proc")
    assert len(refused) == 1 and "cpu_affinity" in refused[0]
    assert "refused" in caplog.text


@given(st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 10**9)), min_size=1, max_size=40),
       st.sampled_from([1, 2, 5, 16]))
def test_statistics_are_numpys_percentiles_of_the_window(cycles, window):
    """The summary's own interpolation gives np.percentile's (default "linear") values, over the
    last `window` cycles once the window is full."""
    stats = LoopStats(window)
    for wake_ns, compute_ns in cycles:
        stats.add(wake_ns, compute_ns)
    n = min(len(cycles), window)
    got = stats.summary()
    for kind, column in (("wake", stats.wake_us[:n]), ("compute", stats.compute_us[:n])):
        assert got[f"{kind}_max_us"] == column.max()
        for q in (50, 99):
            assert np.isclose(got[f"{kind}_p{q}_us"], np.percentile(column, q), rtol=1e-12, atol=1e-9), (kind, q)


@given(st.integers(0, 10**12), st.integers(0, 10**10), st.integers(1, 10**9))
def test_the_next_deadline_is_the_first_grid_point_after_now(deadline, late_ns, period_ns):
    """The loop's and the supervisor's publishing schedule (it drifted to 9 Hz when it restarted
    its period at each publish): on the grid, after `now`, with the points passed over counted."""
    now = deadline + late_ns
    nxt, skipped = next_on_grid(deadline, now, period_ns)
    assert nxt > now >= nxt - period_ns   # the first grid point after now
    assert (nxt - deadline) % period_ns == 0 and nxt == deadline + (skipped + 1) * period_ns
    assert skipped == max(0, (now - deadline) // period_ns)
