"""`vilrt status`, `topics`, `echo` and `estop` against a running instance; systemd notify."""

import json
import socket
import subprocess
import sys
from pathlib import Path

import posix_ipc
import pytest

from instance_helpers import attach, child_env, start, stop, vilrt, wait_for, wait_running, write_config
from vilrt.core.estop import queue_name


@pytest.fixture
def instance(tmp_path, ns):
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    wait_running(inst)
    yield inst
    stop(proc)
    inst.close()


def test_status_shows_every_process_with_statistics(instance):
    result = vilrt("status", "--namespace", instance.ns.name)
    assert result.returncode == 0, result.stderr
    for name in ("demo_signal", "demo_tracker", "demo_monitor"):
        assert name in result.stdout
    assert "running" in result.stdout and "wake p99" in result.stdout and "e-stop clear" in result.stdout


def test_topics_lists_the_table_with_measured_rates(instance):
    result = vilrt("topics", "--namespace", instance.ns.name)
    assert result.returncode == 0, result.stderr
    for topic in ("estop", "demo.signal", "demo.tracked", "health.demo_tracker", "sup.demo_monitor"):
        assert topic in result.stdout
    rows = {r.name: r for r in instance.topic_rows()}
    assert rows["demo.tracked"].measured_hz == pytest.approx(100.0, rel=0.5)
    assert rows["demo.signal"].records > 0 and rows["demo.signal"].age_s < 5.0


def test_echo_prints_records_as_json_lines(instance):
    result = vilrt("echo", "demo.signal", "--count", "3", "--namespace", instance.ns.name)
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert len(lines) == 3
    assert [l["index"] for l in lines] == list(range(lines[0]["index"], lines[0]["index"] + 3))
    assert set(lines[0]) == {"t_ns", "value", "rate", "index"}


def test_echo_waiting_for_a_record_exits_3_once_the_instance_stops(tmp_path, ns):
    """An echo waiting for records that no longer come (the instance stopped, its objects removed;
    or their writer failed before) ends with exit 3."""
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    wait_running(inst)
    echo = subprocess.Popen([sys.executable, "-m", "vilrt.ops.cli", "echo", "demo.signal", "--count", "1000000",
                             "--namespace", ns.name], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=child_env())
    segment = f"/dev/shm{ns.segment('demo.signal')}"
    try:
        wait_for(lambda: echo.poll() is None and segment in Path(f"/proc/{echo.pid}/maps").read_text(),
                 what="the echo reading its topic")
        stop(proc)
        inst.close()
        _, err = echo.communicate(timeout=30)
    finally:
        echo.kill()
        stop(proc)
    assert echo.returncode == 3, err
    assert f"no running vilrt instance with namespace '{ns.name}'" in err and "Traceback" not in err


def test_unknown_topic_and_missing_instance_are_clear_errors(instance):
    result = vilrt("echo", "no.such", "--count", "1", "--namespace", instance.ns.name)
    assert result.returncode == 2 and "unknown topic 'no.such'" in result.stderr
    result = vilrt("status", "--namespace", "nobody-runs-this")
    assert result.returncode == 3 and "no running vilrt instance" in result.stderr
    result = vilrt("estop", "--namespace", "nobody-runs-this")
    assert result.returncode == 3


def test_estop_on_a_dead_instance_exits_3_even_with_its_command_queue_left(tmp_path, ns):
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    wait_running(inst)
    inst.close()
    proc.kill()  # the supervisor dies without cleaning up: its manifest and command queue stay
    proc.wait()
    posix_ipc.MessageQueue(queue_name(ns)).close()  # the leftover queue a request would go into (`ns` removes it)
    result = vilrt("estop", "--namespace", ns.name)
    assert result.returncode == 3, result.stdout + result.stderr
    assert "is not running" in result.stderr and "request sent" not in result.stdout
    result = vilrt("estop", "--reset", "--namespace", ns.name)
    assert result.returncode == 3


def test_systemd_ready_watchdog_and_stopping_notifications(tmp_path, ns):
    sock_path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(30)
    proc = start(write_config(tmp_path), ns.name, tmp_path, "--duration", "2",
                 env=child_env(NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="200000"))
    try:
        messages = {sock.recv(256).decode() for _ in range(3)}
        assert "READY=1" in messages and "WATCHDOG=1" in messages
        stop(proc)
        sock.setblocking(False)
        rest = []
        while True:  # everything it sent is queued on the socket once it has exited
            try:
                rest.append(sock.recv(256).decode())
            except BlockingIOError:
                break
        assert "STOPPING=1" in rest
    finally:
        stop(proc)
        sock.close()


def test_sim_server_subcommand_loads_its_config_and_runs(tmp_path):
    import socket as _socket

    with _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    result = vilrt("sim-server", "--duration", "0.5", "--port", str(port))
    assert result.returncode == 0, result.stderr
    assert f"drive_cycle world on 127.0.0.1:{port}" in result.stdout
    bad = tmp_path / "sim.toml"
    bad.write_text("rate_hz = 'fast'\n")
    result = vilrt("sim-server", "--config", str(bad))
    assert result.returncode == 2 and "rate_hz" in result.stderr and str(bad) in result.stderr
