"""Lock-step turns side by side (`vilrt.core.turns`): who interacts in the bench stack, and a
dispatch that keeps the one-at-a-time order of every interacting pair for any table."""

from hypothesis import given, settings
from hypothesis import strategies as st

from vilrt.config import load_runtime
from vilrt.core.stack import runtime_topics
from vilrt.core.turns import TurnPlan

BARRIER = 100  # the supervisor's records, in the simulation's time units


def bench_plan(*overrides: str) -> TurnPlan:
    runtime = load_runtime(overrides=overrides)
    return TurnPlan.of(runtime.enabled_processes(), runtime_topics(runtime))


def test_the_bench_stack_overlaps_only_processes_that_share_no_topic_and_no_link():
    pairs = set(bench_plan().side_by_side())
    # the planner's solve beside the next 100 Hz plant step; the server beside the chain
    assert {("plant", "planner"), ("gnss", "ins"), ("lowlevel", "simserver"), ("planner", "obdlogger")} <= pairs
    assert ("plant", "lowlevel") not in pairs  # the CAN bus (and nothing else joins them)
    assert ("lowlevel", "obdlogger") not in pairs  # the CAN bus only
    assert ("plant", "gnss") not in pairs and ("plant", "ins") not in pairs  # serial lines, bench.receivers
    assert ("simlink", "simserver") not in pairs  # the UDP link, sim.server
    assert ("lowlevel", "planner") not in pairs and ("planner", "simlink") not in pairs  # their topics
    recorder = {a if b == "recorder" else b for a, b in pairs if "recorder" in (a, b)}
    assert recorder == set(bench_plan().names) - {"recorder"}  # it reads in order: beside anyone


def test_a_bridge_that_reads_the_newest_records_interacts_with_every_process():
    plan = bench_plan("process.foxglove.enabled=true")
    assert not [pair for pair in plan.side_by_side() if "foxglove" in pair]


def dispatch(plan: TurnPlan, periods: list[int], workers: int, horizon: int, ends) -> list[tuple[str, tuple[int, int]]]:
    """Run the supervisor's dispatch over simulated turns up to `horizon`: start what `startable`
    allows, then end the running turn `ends(running)` picks. The log of ("start" | "end", (t, i))."""
    n = len(periods)
    wake, running, log, barrier = [0] * n, set(), [], 0
    while True:
        pending = sorted((wake[i], i) for i in range(n) if i not in running)
        if not running:
            first = pending[0][0]
            if first >= barrier:
                barrier = first // BARRIER * BARRIER + BARRIER
            if first > horizon:
                return log
        busy = sum(1 << i for i in running)
        for i in plan.startable(pending, busy, workers - len(running), min(barrier, horizon + 1)):
            running.add(i)
            log.append(("start", (wake[i], i)))
        assert 0 < len(running) <= workers
        i = ends(sorted(running))
        running.remove(i)
        log.append(("end", (wake[i], i)))
        wake[i] += periods[i]


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_side_by_side_turns_keep_the_order_of_every_interacting_pair_and_the_barriers(data):
    n = data.draw(st.integers(2, 7), label="processes")
    periods = [data.draw(st.sampled_from([10, 20, 50, 100])) for _ in range(n)]
    masks = [1 << i for i in range(n)]
    for i in range(n):
        for j in range(i + 1, n):
            if data.draw(st.booleans()):
                masks[i] |= 1 << j
                masks[j] |= 1 << i
    plan = TurnPlan(tuple(f"p{i}" for i in range(n)), tuple(masks))
    workers = data.draw(st.integers(1, 4), label="workers")
    horizon = 300
    log = dispatch(plan, periods, workers, horizon, lambda running: data.draw(st.sampled_from(running)))

    one_at_a_time = sorted((t, i) for i in range(n) for t in range(0, horizon + 1, periods[i]))
    starts = {turn: k for k, (what, turn) in enumerate(log) if what == "start"}
    ends = {turn: k for k, (what, turn) in enumerate(log) if what == "end"}
    assert sorted(starts) == one_at_a_time and sorted(ends) == one_at_a_time  # every turn, once
    for a, first in enumerate(one_at_a_time):
        for later in one_at_a_time[a + 1:]:
            if masks[first[1]] >> later[1] & 1:
                assert ends[first] < starts[later], (first, later)
            if later[0] // BARRIER > first[0] // BARRIER:  # a barrier between them
                assert ends[first] < starts[later], (first, later)
    if workers == 1:
        assert [turn for what, turn in log if what == "start"] == one_at_a_time


def test_independent_processes_do_take_their_turns_side_by_side():
    plan = TurnPlan(("a", "b", "c"), (0b001, 0b110, 0b110))  # a interacts with nobody; b with c
    log = dispatch(plan, [10, 10, 50], 2, 100, lambda running: running[-1])
    overlapped = 0
    for k, (what, turn) in enumerate(log):
        if what == "start":
            running_then = {t for w, t in log[:k] if w == "start"} - {t for w, t in log[:k] if w == "end"}
            overlapped += bool(running_then)
            assert not any(plan.interacts[turn[1]] >> other[1] & 1 for other in running_then)
    assert overlapped >= 10
