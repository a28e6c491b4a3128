"""The lock-step simulated clock: same process code, deterministic, faster than real time."""

import re

import numpy as np
import pytest

from demo_stack import enable
from instance_helpers import DEMO_CONFIG, child_env, vilrt, write_config

DUMP = enable("dump")


def run_lockstep(tmp_path, ns, tag, seconds=4.0, workers=1):
    dump = tmp_path / f"{tag}.npz"
    config = write_config(tmp_path, DEMO_CONFIG + DUMP, clock="lockstep")
    result = vilrt("start", "--config", str(config), "--namespace", ns.name, "--no-dashboard",
                   "--duration", str(seconds), "--run-dir", str(tmp_path / f"runs-{tag}"),
                   "--set", f"clock.lockstep_workers={workers}", env=child_env(VILRT_TEST_DUMP=str(dump)))
    assert result.returncode == 0, result.stderr
    return np.load(dump)


def turns_of(tmp_path, tag) -> tuple[int, int, int]:
    """(turns, turns begun beside another's, turns the processes handed over among themselves)
    from the run's supervisor log."""
    log = next((tmp_path / f"runs-{tag}").glob("*/supervisor.log")).read_text()
    found = re.search(r"lock-step: (\d+) turns, (\d+) of them begun beside another's, (\d+) handed over", log)
    return tuple(map(int, found.groups()))


def test_two_lockstep_runs_give_identical_topic_contents_one_at_a_time_or_side_by_side(tmp_path, ns):
    """Deterministic, and the same with turns side by side (`clock.lockstep_workers`,
    `vilrt.core.turns`): the dump reads in order, so its turns overlap the others'. One at a time,
    the processes hand all turns over among themselves but those at the supervisor's 10 Hz records."""
    a = run_lockstep(tmp_path, ns, "a")
    b = run_lockstep(tmp_path, ns, "b", workers=2)
    for topic in ("demo_signal", "demo_tracked", "demo_stats"):
        assert len(a[topic]) > 0
        assert a[topic].tobytes() == b[topic].tobytes(), topic
    assert a["lost"].tolist() == [0, 0, 0]
    (given_a, beside_a, handed_a), (given_b, beside_b, handed_b) = turns_of(tmp_path, "a"), turns_of(tmp_path, "b")
    assert given_a == given_b and beside_a == 0 and beside_b > 0.05 * given_b
    barriers = 41  # t = 0 .. 4 s at 10 Hz
    assert handed_a >= given_a - barriers and handed_b == 0


def test_lockstep_time_is_simulated_and_rates_are_exact(tmp_path, ns):
    seconds = 4.0
    run = run_lockstep(tmp_path, ns, "c", seconds)
    signal, tracked = run["demo_signal"], run["demo_tracked"]
    assert len(signal) == 41 and len(tracked) == 401  # t = 0 .. 4 s inclusive at 10 Hz and 100 Hz
    assert np.all(np.diff(signal["t_ns"]) == 100_000_000)
    assert np.all(np.diff(tracked["t_ns"]) == 10_000_000)
    # the tracker always sees the newest signal, published earlier in the same tick (table order)
    assert tracked["stale"].sum() == 0 and tracked["input_age_s"].max() < 0.1 + 1e-9


@pytest.mark.parametrize("processes", ["separate", "fused"])
def test_profile_dir_profiles_every_process_loop(tmp_path, ns, processes):
    """`VILRT_PROFILE_DIR` (tools/profile_stack.py): each process leaves the cProfile statistics
    of its loop, holding its own step function and no other's (fused too: a profile per process)."""
    import pstats

    prof = tmp_path / "prof"
    prof.mkdir()
    config = write_config(tmp_path, DEMO_CONFIG, clock="lockstep")
    result = vilrt("start", "--config", str(config), "--namespace", ns.name, "--no-dashboard", "--duration", "2",
                   "--run-dir", str(tmp_path / "runs"), "--set", f'clock.lockstep_processes="{processes}"',
                   env=child_env(VILRT_PROFILE_DIR=str(prof)))
    assert result.returncode == 0, result.stderr
    found = {f.stem.rsplit("-", 1)[0]: pstats.Stats(str(f)) for f in prof.glob("*.pstats")}
    assert set(found) == {"demo_signal", "demo_tracker", "demo_monitor"}
    steps = {name: {line for (path, line, f) in stats.stats if path.endswith("demo_procs.py") and f == "step"}
             for name, stats in found.items()}
    assert all(len(lines) == 1 for lines in steps.values()) and len(set.union(*steps.values())) == 3, steps


def test_timers_time_named_methods_per_call_in_every_process_that_runs_them(tmp_path, ns):
    """`VILRT_TIMERS` (tools/profile_stack.py --timers): each process times the named methods of
    the modules it imported, per call; the loop's statistics take one sample per cycle. A spec
    naming a missing method is reported, one of a module nobody imports is skipped."""
    import json

    out = tmp_path / "timers"
    out.mkdir()
    config = write_config(tmp_path, DEMO_CONFIG, clock="lockstep")
    specs = "vilrt.core.loop:LoopStats.add,vilrt.core.loop:LoopRunner.no_such_method,vilrt.nowhere:X.y"
    result = vilrt("start", "--config", str(config), "--namespace", ns.name, "--no-dashboard", "--duration", "2",
                   "--run-dir", str(tmp_path / "runs"), env=child_env(VILRT_TIMERS_DIR=str(out), VILRT_TIMERS=specs))
    assert result.returncode == 0, result.stderr
    found = {f.name.split("-")[0]: json.loads(f.read_text()) for f in out.glob("*.timers.json")}
    assert set(found) == {"demo_signal", "demo_tracker", "demo_monitor"}
    for data in found.values():
        calls, total_ns = data["timers"]["vilrt.core.loop:LoopStats.add"]
        assert data["cycles"] > 10 and calls == data["cycles"] and total_ns > 0
        assert data["missing"] == ["vilrt.core.loop:LoopRunner.no_such_method"]
    assert not list(out.glob("*.pstats"))   # timers replace cProfile


class _Timed:
    def method(self, x):
        return x + 1

    @staticmethod
    def static(x):
        return 2 * x

    @classmethod
    def klass(cls, x):
        return (cls.__name__, x)


def test_timers_keep_static_and_class_methods_what_they_were():
    from vilrt.core.runner import install_timers

    totals, missing = install_timers(f"{__name__}:_Timed.method,{__name__}:_Timed.static,{__name__}:_Timed.klass,"
                                     f"{__name__}:_Timed.nothing,{__name__}:no_class")
    t = _Timed()
    assert (t.method(1), t.static(3), _Timed.static(4), t.klass(5)) == (2, 6, 8, ("_Timed", 5))
    assert [totals[f"{__name__}:_Timed.{m}"][0] for m in ("method", "static", "klass")] == [1, 2, 1]
    assert missing == [f"{__name__}:_Timed.nothing", f"{__name__}:no_class"]


def test_a_process_hands_its_next_turn_over_and_back_to_the_supervisor_once_another_has_died(ns):
    """One worker (`LockstepClock._hand_over`, in-process): process a ends its turns; b, which
    wakes first, gets the next turn while its process lives, and the supervisor gets it back once
    b's process has died, so the supervisor latches before any further turn."""
    import subprocess
    import sys
    import threading
    import time

    from vilrt.core.clock import LockstepClock, LockstepScheduler

    names = ["a", "b"]
    sched = LockstepScheduler(ns, names)
    b = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        sched.set_pid("b", b.pid)
        clock = LockstepClock(ns, names, 0)
        ends = threading.Thread(target=lambda: [clock.sleep_until(t) for t in (0, 10, 20)], daemon=True)
        ends.start()
        assert sched.wait_done("a", 5.0)  # registered at 0
        sched.chain(10**15, 0b11)
        sched.give_turn("a")
        for _ in range(500):  # its end of turn: b (wake 0, never run) is next
            if sched.handovers() == 1:
                break
            time.sleep(0.01)
        assert sched.handovers() == 1 and sched.runner() == 1
        b.kill()
        b.wait()
        sched.give_turn("a")  # its next end of turn sees b's pidfd readable
        assert sched.wait_handback(5.0) and sched.handovers() == 1 and sched.runner() is None
    finally:
        b.kill()
        sched.stop_all()
        sched.close()
