"""The supervisor with real OS processes and real shm: restarts, e-stop latching, silence
detection, commands, clean shutdown, namespace ownership and stale-segment recovery."""

import os
import signal

import posix_ipc
import pytest

from demo_stack import enable
from instance_helpers import (DEMO_CONFIG, attach, child_env, start, stop, vilrt, wait_for, wait_restarted, wait_running,
                              write_config)

from vilrt.shm.instance import InstanceLock, InstanceRunning, wait_until_free


def estop_reason(inst):
    rec = inst.estop()
    return rec["reason"].decode() if rec is not None and rec["latched"] else None


@pytest.fixture
def running(tmp_path, ns):
    """A running demo instance: (instance, supervisor process)."""
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    wait_running(inst)
    yield inst, proc
    _, out = stop(proc)
    inst.close()
    print(out)  # the supervisor's log: pytest shows it when the test failed


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])  # SIGHUP: the SSH session of `vilrt start` ended
def test_sigterm_gives_clean_exit_and_leaves_nothing_in_dev_shm(running, ns, sig):
    inst, proc = running
    assert ns.leftovers(), "the running instance has segments"
    proc.send_signal(sig)
    rc, out = stop(proc)
    assert rc == 0, out
    assert f"stopped (signal {sig.name}), shutdown clean" in out
    assert ns.leftovers() == []
    with pytest.raises(posix_ipc.ExistentialError):
        posix_ipc.MessageQueue(f"/{ns.prefix}cmd")


def test_killed_noncritical_process_is_restarted_without_estop(running):
    inst, _ = running
    before = {r.name: r for r in inst.processes()}["demo_monitor"]
    os.kill(before.pid, signal.SIGKILL)
    wait_restarted(inst, before)
    assert estop_reason(inst) is None


def test_a_killed_process_whose_restart_starts_over_latches_the_estop_and_is_restarted(tmp_path, ns):
    """A restarted simulation server starts its scenario over (review: the PV from its start 0.2 m
    ahead, the simulation clock back to 0): the run is void from there, so its death is a fault
    latch with that reason, though it is not critical; it still restarts (the link comes back)."""
    proc = start(write_config(tmp_path, DEMO_CONFIG + enable("world")), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        wait_running(inst)
        world = {r.name: r for r in inst.processes()}["world"]
        os.kill(world.pid, signal.SIGKILL)
        reason = wait_for(lambda: estop_reason(inst), what="e-stop latched")
        assert reason.startswith("world killed by SIGKILL: a restart starts its state over"), reason
        wait_restarted(inst, world)
    finally:
        _, out = stop(proc)
        inst.close()
    assert proc.returncode == 1 and "e-stop latched 1 time(s) for faults" in out, out


def test_killed_critical_process_latches_estop_with_reason(running):
    inst, _ = running
    tracker = {r.name: r for r in inst.processes()}["demo_tracker"]
    os.kill(tracker.pid, signal.SIGKILL)
    reason = wait_for(lambda: estop_reason(inst), what="e-stop latched")
    assert "demo_tracker" in reason and "SIGKILL" in reason
    rec = inst.estop()
    assert rec["source"].decode() == "supervisor" and int(rec["latched_t_ns"]) > 0
    # it stays latched after the process is back, until an explicit reset
    wait_restarted(inst, tracker)
    assert estop_reason(inst) is not None
    result = vilrt("estop", "--reset", "--namespace", inst.ns.name)
    assert result.returncode == 0, result.stderr
    wait_for(lambda: estop_reason(inst) is None, what="e-stop reset")
    assert int(inst.estop()["latch_count"]) == 1


def test_a_refused_reset_exits_1_with_the_supervisors_reason(tmp_path, ns):
    """The supervisor refuses a reset while a critical process is down (here: in a long restart
    back-off); `vilrt estop --reset` says so, it does not report a request sent."""
    slow = DEMO_CONFIG.replace("restart_backoff_initial_s = 0.1", "restart_backoff_initial_s = 60.0").replace(
        "restart_backoff_max_s = 0.4", "restart_backoff_max_s = 60.0")
    proc = start(write_config(tmp_path, slow), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        wait_running(inst)
        os.kill({r.name: r for r in inst.processes()}["demo_tracker"].pid, signal.SIGKILL)
        wait_for(lambda: estop_reason(inst), what="e-stop latched")
        result = vilrt("estop", "--reset", "--namespace", ns.name)
        assert result.returncode == 1, result.stdout + result.stderr
        assert "reset refused" in result.stderr and "critical processes not running: demo_tracker" in result.stderr
        assert estop_reason(inst) is not None
    finally:
        stop(proc)
        inst.close()


def test_operator_estop_command_latches(running):
    inst, _ = running
    result = vilrt("estop", "--reason", "operator test", "--namespace", inst.ns.name)
    assert result.returncode == 0, result.stderr
    assert wait_for(lambda: estop_reason(inst), what="e-stop") == "operator test"
    assert inst.estop()["source"].decode() == "cli"


def run_and_stop(tmp_path, ns, action) -> tuple[int, str]:
    """Run the demo instance, call `action(inst, rows)` once it runs, stop it: (exit status, output)."""
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        action(inst, wait_running(inst))
    finally:
        rc, out = stop(proc)
        inst.close()
    return rc, out


def kill_and_await_restart(inst, row):
    os.kill(row.pid, signal.SIGKILL)
    wait_restarted(inst, row)


def test_a_run_whose_critical_process_was_restarted_is_not_clean(tmp_path, ns):
    rc, out = run_and_stop(tmp_path, ns, lambda inst, rows: kill_and_await_restart(inst, rows["demo_tracker"]))
    assert rc == 1, out
    assert "shutdown NOT clean" in out
    assert "critical process demo_tracker was restarted 1 time(s)" in out
    assert "e-stop latched 1 time(s) for faults, first: critical process demo_tracker killed by SIGKILL" in out


def test_an_operator_estop_and_a_noncritical_restart_keep_the_run_clean(tmp_path, ns):
    def operator_estop_and_kill_monitor(inst, rows):
        assert vilrt("estop", "--reason", "operator test", "--namespace", ns.name).returncode == 0
        wait_for(lambda: estop_reason(inst), what="e-stop")
        kill_and_await_restart(inst, rows["demo_monitor"])

    rc, out = run_and_stop(tmp_path, ns, operator_estop_and_kill_monitor)
    assert rc == 0, out
    assert "shutdown clean" in out


def test_silent_critical_process_is_detected_killed_and_estopped(tmp_path, ns):
    flag = tmp_path / "stall"
    config = DEMO_CONFIG + enable("staller")
    proc = start(write_config(tmp_path, config), ns.name, tmp_path, env=child_env(VILRT_TEST_STALL_FILE=str(flag)))
    inst = attach(ns.name, proc)
    try:
        first = wait_running(inst)["staller"]
        flag.touch()
        reason = wait_for(lambda: estop_reason(inst), what="stall detected")
        assert "staller" in reason and "heartbeat silent" in reason
        flag.unlink()
        wait_restarted(inst, first)
    finally:
        stop(proc)
        inst.close()


def test_second_instance_in_same_namespace_is_refused(running, tmp_path):
    inst, _ = running
    result = vilrt("start", "--config", str(write_config(tmp_path)), "--namespace", inst.ns.name,
                   "--no-dashboard", "--duration", "1")
    assert result.returncode == 1
    assert "already running" in result.stderr and str(inst.manifest.supervisor_pid) in result.stderr
    wait_running(inst)  # the running instance is undisturbed


def test_crashed_instance_leftovers_are_removed_by_next_start(tmp_path, ns):
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    wait_running(inst)
    inst.close()
    proc.kill()  # supervisor dies without cleaning up; children follow it (PDEATHSIG)
    proc.wait()
    assert ns.leftovers(), "a crashed supervisor leaves its segments"
    lock = InstanceLock(ns)
    lock.acquire()
    try:
        assert any("demo.signal" in p for p in lock.removed_stale)
        assert ns.leftovers() == [f"/dev/shm/{ns.prefix}lock"]
        with pytest.raises(InstanceRunning):
            InstanceLock(ns).acquire()
    finally:
        lock.release()
    assert ns.leftovers() == []


def test_waiting_for_a_namespace_to_be_free_of_a_live_supervisor(ns):
    assert wait_until_free(ns, 0.0) and ns.leftovers() == []  # never used: free, and nothing created
    lock = InstanceLock(ns)
    lock.acquire()
    try:
        assert not wait_until_free(ns, 0.3)  # held by a live owner until the timeout
    finally:
        lock.release()
    assert wait_until_free(ns, 0.0)


def test_duration_stops_cleanly_and_config_errors_exit_2(tmp_path, ns):
    result = vilrt("start", "--config", str(write_config(tmp_path)), "--namespace", ns.name,
                   "--no-dashboard", "--duration", "1.5", "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 0, result.stderr
    assert "duration elapsed" in result.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('stack = "demo_stack:DEMO"\n[process.demo_signal]\nrate_hz = 0\n')
    result = vilrt("start", "--config", str(bad), "--namespace", ns.name)
    assert result.returncode == 2
    assert "process.demo_signal.rate_hz" in result.stderr and str(bad) in result.stderr


def test_a_real_time_shutdown_stops_the_vehicle_computer_before_the_benchs_stand_ins(tmp_path, ns):
    """The plant's ptys and CAN bus outlive the drivers that read them (a driver stopping after its
    device had vanished logged a lost device on every clean bench stop): the stand-in is signalled
    only once the vehicle-computer process has exited, even one that takes 0.5 s to close."""
    exits = tmp_path / "exits"
    result = vilrt("start", "--config", str(write_config(tmp_path, DEMO_CONFIG + enable("car_stand_in", "driver"))),
                   "--namespace", ns.name, "--no-dashboard", "--duration", "1.5", "--run-dir", str(tmp_path / "runs"),
                   env=child_env(VILRT_TEST_EXITS=str(exits), VILRT_TEST_EXIT_DELAY_S="0.5"))
    assert result.returncode == 0, result.stderr
    stamps = dict(line.split() for line in exits.read_text().splitlines())
    assert int(stamps["car_stand_in"]) > int(stamps["driver"]), stamps
    assert ns.leftovers() == []


@pytest.mark.parametrize("gap_m", [-0.5, 1.0])
def test_a_collision_with_the_virtual_pv_latches_from_the_first_check_not_after_the_start_up_grace(tmp_path, ns, gap_m):
    """The collision rule is judged on fresh data only, so it is armed from the start: a car
    placed into its PV (or driving into it in second 1, stop 33's start-up collision) is stopped
    long before `stale_grace_s`; a car close behind is not. In lock-step: the same at every run."""
    config = DEMO_CONFIG + enable("surroundings") + "\n[experiment]\nstale_grace_s = 30.0\n"
    result = vilrt("start", "--config", str(write_config(tmp_path, config, clock="lockstep")), "--namespace", ns.name,
                   "--no-dashboard", "--duration", "3", "--run-dir", str(tmp_path / "runs"),
                   env=child_env(VILRT_TEST_GAP_M=str(gap_m)))
    if gap_m < 0:
        assert result.returncode == 1, result.stderr
        assert "collision with the virtual PV: sim.surroundings.gap_m = -0.5" in result.stderr
    else:
        assert result.returncode == 0, result.stderr
        assert "collision with the virtual PV" not in result.stderr and "shutdown clean" in result.stderr
    assert ns.leftovers() == []


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_run_ends_cleanly_when_the_simulation_server_reports_its_scenario_finished(tmp_path, ns, clock):
    finishing = DEMO_CONFIG + enable("simserver")
    result = vilrt("start", "--config", str(write_config(tmp_path, finishing, clock=clock)), "--namespace", ns.name,
                   "--no-dashboard", "--duration", "60", "--run-dir", str(tmp_path / "runs"),
                   env=child_env(VILRT_TEST_FINISH_S="1.0"))
    assert result.returncode == 0, result.stderr
    assert "stopped (scenario finished); shutdown clean" in result.stderr
    assert ns.leftovers() == []


def test_a_process_that_cannot_start_is_given_up_and_a_lockstep_run_ends(tmp_path, ns):
    broken = DEMO_CONFIG + enable("broken")
    result = vilrt("start", "--config", str(write_config(tmp_path, broken, clock="lockstep")), "--namespace", ns.name,
                   "--no-dashboard", "--duration", "30", "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 1
    assert "broken failed to start 3 times in a row" in result.stderr
    assert "stopped (broken cannot start)" in result.stderr
    assert " turns, " not in result.stderr, "the world waited for it, and no turn followed giving it up"
    assert ns.leftovers() == []


def test_a_critical_process_that_cannot_start_ends_a_realtime_run(tmp_path, ns):
    """Given up, a critical process stays dead: the run ends there instead of at --duration (under
    systemd there is none), not clean (review: the car's lowlevel without CAN hardware)."""
    broken = DEMO_CONFIG + enable("broken") + "critical = true\n"
    result = vilrt("start", "--config", str(write_config(tmp_path, broken)), "--namespace", ns.name,
                   "--no-dashboard", "--duration", "30", "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 1
    assert "broken failed to start 3 times in a row" in result.stderr
    assert "stopped (broken cannot start), shutdown NOT clean" in result.stderr
    assert ns.leftovers() == []


def test_a_latch_and_the_periodic_record_at_one_instant_are_one_record(ns):
    """A rule that latches inside the periodic publish used to give two identical `estop` records."""
    from vilrt.core.estop import EstopLatch
    from vilrt.msgs.topics import ESTOP

    ns.create(ESTOP)
    latch, reader = EstopLatch(ns.writer(ESTOP)), ns.reader(ESTOP)
    latch.publish(100)
    latch.latch("stale plan", "rules", 200)
    latch.publish(200)  # the periodic record of the same instant
    latch.reset(200, "cli")  # a different state at that instant is a record of its own
    latch.publish(300)
    records = reader.next_batch(16)
    assert [(int(r["t_ns"]), int(r["latched"])) for r in records] == [(100, 0), (200, 1), (200, 0), (300, 0)]
