"""Fused lock-step (`clock.lockstep_processes = "fused"`, `vilrt.core.fused`): every process's loop
inside the supervisor, the same topics as separate processes, and faults handled as a process's."""

import re

import numpy as np

from demo_stack import enable
from instance_helpers import DEMO_CONFIG, child_env, vilrt, write_config

FUSED = 'clock.lockstep_processes="fused"'


def run_demo(tmp_path, ns, tag, *overrides, seconds=4.0, extra_config="", env=None):
    config = write_config(tmp_path, DEMO_CONFIG + enable("dump") + extra_config, clock="lockstep")
    args = ["start", "--config", str(config), "--namespace", ns.name, "--no-dashboard", "--duration", str(seconds),
            "--run-dir", str(tmp_path / f"runs-{tag}")]
    for override in overrides:
        args += ["--set", override]
    dump = tmp_path / f"{tag}.npz"
    result = vilrt(*args, env=child_env(VILRT_TEST_DUMP=str(dump), **(env or {})))
    log = next((tmp_path / f"runs-{tag}").glob("*/supervisor.log")).read_text()
    return result, dump, log


def test_fused_processes_give_the_topics_of_separate_ones_in_as_many_turns(tmp_path, ns):
    separate, separate_dump, separate_log = run_demo(tmp_path, ns, "separate")
    fused, fused_dump, fused_log = run_demo(tmp_path, ns, "fused", FUSED)
    assert separate.returncode == 0 and fused.returncode == 0, fused.stderr
    a, b = np.load(separate_dump), np.load(fused_dump)
    for topic in ("demo_signal", "demo_tracked", "demo_stats"):
        assert len(a[topic]) > 0 and a[topic].tobytes() == b[topic].tobytes(), topic
    assert b["lost"].tolist() == [0, 0, 0]
    separate_turns = int(re.search(r"lock-step: (\d+) turns, 0 of them begun beside another's", separate_log)[1])
    fused_turns = int(re.search(r"lock-step: (\d+) turns of fused processes", fused_log)[1])
    assert fused_turns == separate_turns == 41 + 401 + 21 + 81  # 4 s: 10, 100, 5 and 20 Hz, t = 0 included
    assert "every process runs fused in the supervisor's process" in fused_log
    for log in (separate_log, fused_log):  # the run's speed, over its turns
        assert re.search(r"lock-step: 4\.0 simulated s in \d+\.\d s wall, \d+\.\dx real time", log), log[-2000:]
    assert ns.leftovers() == []


def test_a_fused_body_that_keeps_raising_ends_with_status_1_and_is_restarted(tmp_path, ns):
    result, dump, log = run_demo(tmp_path, ns, "raiser", FUSED, seconds=6.0, extra_config=enable("raiser"))
    assert result.returncode == 0, result.stderr  # not critical: restarting it keeps the run clean
    assert "ValueError: this body fails from its 6th cycle on" in log
    assert "raiser exited with status 1" in log and "restarting raiser in" in log
    [own] = (tmp_path / "runs-raiser").glob("*/raiser.log")  # what it logged, as a process of its own would
    assert "ValueError: this body fails from its 6th cycle on" in own.read_text()
    assert "restarting raiser" not in own.read_text(), "the supervisor's own records stay in its log"
    tracked = np.load(dump)["demo_tracked"]
    assert len(tracked) == 601 and np.all(np.diff(tracked["t_ns"]) == 10_000_000), "the others ran on, at their rates"


def test_a_fused_turn_that_hangs_is_interrupted_and_the_process_killed(tmp_path, ns):
    flag = tmp_path / "stall"
    flag.touch()  # the staller hangs in its first turn, every time it is started
    result, _, log = run_demo(tmp_path, ns, "stall", FUSED, seconds=30.0, extra_config=enable("staller"),
                              env={"VILRT_TEST_STALL_FILE": str(flag)})
    assert result.returncode == 1
    assert log.count("staller did not finish its lock-step turn within 0.5 s: killing it") == 3
    assert "staller killed by SIGKILL" in log and "stopped (staller cannot start)" in log
    assert "e-stop latched" in log.lower() and "Traceback" not in result.stderr
    assert ns.leftovers() == []


def test_a_fused_process_whose_set_up_fails_is_given_up(tmp_path, ns):
    result, _, log = run_demo(tmp_path, ns, "broken", FUSED, seconds=30.0, extra_config=enable("broken"))
    assert result.returncode == 1
    assert "broken: set-up failed" in log and "RuntimeError: this process cannot set up" in log
    assert "broken exited with status 2" in log and "broken failed to start 3 times in a row" in log
    [own] = (tmp_path / "runs-broken").glob("*/broken.log")
    assert own.read_text().count("RuntimeError: this process cannot set up") == 3
    assert "lock-step: 0 turns of fused processes" in log, "the world waits for a process being restarted"
    assert ns.leftovers() == []


def test_fused_needs_one_worker_and_the_lockstep_clock(tmp_path, ns):
    config = write_config(tmp_path, DEMO_CONFIG, clock="lockstep")
    result = vilrt("start", "--config", str(config), "--namespace", ns.name, "--no-dashboard", "--duration", "1",
                   "--set", FUSED, "--set", "clock.lockstep_workers=2", "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 2 and "clock.lockstep_processes" in result.stderr and "lockstep_workers must be 1" in result.stderr
    realtime = write_config(tmp_path, DEMO_CONFIG, clock="realtime")
    result = vilrt("start", "--config", str(realtime), "--namespace", ns.name, "--no-dashboard", "--duration", "1",
                   "--fused", "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 2 and "--fused" in result.stderr and "--fast" in result.stderr
    assert ns.leftovers() == []


def test_the_soak_refuses_fused_processes(tmp_path, ns):
    """Its faults signal process pids; fused, each is the supervisor's."""
    config = write_config(tmp_path, DEMO_CONFIG + 'lockstep_processes = "fused"\n', clock="lockstep")  # [clock] is last
    result = vilrt("soak", "--config", str(config), "--fast", "--duration", "10s", "--namespace", ns.name,
                   "--run-dir", str(tmp_path / "soak"))
    assert result.returncode == 2, result.stderr
    assert "clock.lockstep_processes" in result.stderr and "Traceback" not in result.stderr
    assert ns.leftovers() == []
