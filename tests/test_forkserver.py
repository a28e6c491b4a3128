"""The fork server: processes forked from it are the supervisor's own children, restarts go
through it, and when it is gone or asked nonsense the supervisor and the server carry on."""

import ctypes
import json
import os
import re
import signal
import socket
import subprocess
import sys

import pytest

from instance_helpers import DEMO_CONFIG, attach, start, stop, wait_for, wait_restarted, wait_running, write_config

from vilrt.core.forkserver import ForkServer

PR_SET_CHILD_SUBREAPER = 36


def cmdline(pid: int) -> list[str]:
    with open(f"/proc/{pid}/cmdline", "rb") as fh:
        return fh.read().decode().split("\0")


def status_field(pid: int, key: str) -> str:
    with open(f"/proc/{pid}/status") as fh:
        return next(line.split(":", 1)[1].strip() for line in fh if line.startswith(key + ":"))


def test_processes_are_forked_children_of_the_supervisor_and_a_lost_server_falls_back(tmp_path, ns):
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        rows = wait_running(inst)
        for row in rows.values():
            assert int(status_field(row.pid, "PPid")) == proc.pid  # re-parented: the supervisor waits for it
            assert status_field(row.pid, "Name") == f"vilrt-{row.name}"[:15]
            assert "vilrt.core.forkserver" in cmdline(row.pid)
        os.kill(rows["demo_monitor"].pid, signal.SIGKILL)
        again = wait_restarted(inst, rows["demo_monitor"])
        assert "vilrt.core.forkserver" in cmdline(again.pid) and int(status_field(again.pid, "PPid")) == proc.pid
        log = next((tmp_path / "runs").glob(f"*-{ns.name}/supervisor.log")).read_text()
        server = int(re.search(r"started the fork server \(pid (\d+)\)", log).group(1))
        assert int(status_field(server, "PPid")) == proc.pid
        assert ns.name in cmdline(server)  # ps shows which instance a server belongs to
        os.kill(server, signal.SIGKILL)
        os.kill(again.pid, signal.SIGKILL)
        fresh = wait_restarted(inst, again)
        assert cmdline(fresh.pid)[1:4] == ["-P", "-m", "vilrt.core.runner"] and "demo_monitor" in cmdline(fresh.pid)
    finally:
        rc, out = stop(proc)
        inst.close()
    assert "fork server" in out and "every process starts a fresh interpreter from now on" in out
    assert rc == 0, out  # a non-critical restart keeps the run clean, the server's loss too


def test_a_stalled_server_costs_a_restart_two_seconds_and_the_supervisor_goes_on(tmp_path, ns):
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        rows = wait_running(inst)
        log = next((tmp_path / "runs").glob(f"*-{ns.name}/supervisor.log")).read_text()
        server = int(re.search(r"started the fork server \(pid (\d+)\)", log).group(1))
        os.kill(server, signal.SIGSTOP)  # alive, but it never answers
        os.kill(rows["demo_monitor"].pid, signal.SIGKILL)
        fresh = wait_restarted(inst, rows["demo_monitor"])
        assert cmdline(fresh.pid)[1:4] == ["-P", "-m", "vilrt.core.runner"]
        wait_for(lambda: not os.path.exists(f"/proc/{server}") or status_field(server, "State").startswith("Z"),
                 what="the stalled server killed")
        assert estop_free(inst)
    finally:
        rc, out = stop(proc)
        inst.close()
    assert "no reply from the fork server within 2 s" in out
    assert rc == 0, out


def estop_free(inst) -> bool:
    rec = inst.estop()
    return rec is None or not rec["latched"]


def test_with_the_fork_server_off_every_process_is_a_fresh_interpreter(tmp_path, ns):
    config = write_config(tmp_path, DEMO_CONFIG.replace("[supervisor]", "[supervisor]\nfork_server = false"))
    proc = start(config, ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        for row in wait_running(inst).values():
            assert cmdline(row.pid)[1:4] == ["-P", "-m", "vilrt.core.runner"]
    finally:
        stop(proc)
        inst.close()


@pytest.fixture
def server(tmp_path):
    """A fork server on a socket pair, spoken to in its protocol: (process, socket file)."""
    ours, theirs = socket.socketpair()
    popen = subprocess.Popen([sys.executable, "-P", "-m", "vilrt.core.forkserver", "--namespace", "unit",
                              "--fd", str(theirs.fileno()), "--log", str(tmp_path / "forkserver.log")],
                             pass_fds=(theirs.fileno(),))
    theirs.close()
    lines = ours.makefile("rwb")
    assert json.loads(lines.readline()) == {"ready": True}
    yield popen, lines
    lines.close()
    ours.close()
    assert popen.wait(timeout=10) == 0  # the supervisor's end closed: the server exits by itself


def ask(lines, request: bytes) -> dict:
    lines.write(request + b"\n")
    lines.flush()
    return json.loads(lines.readline())


def test_the_server_answers_nonsense_with_an_error_and_goes_on_serving(server, tmp_path):
    _, lines = server
    assert "malformed request" in ask(lines, b"{not json")["error"]
    assert "malformed request" in ask(lines, b'{"argv": "plant", "log": "x", "parent": 1}')["error"]
    assert "malformed request" in ask(lines, b'[1, 2]')["error"]
    assert "malformed request" in ask(lines, b'{"argv": [], "log": "x"}')["error"]  # no parent
    libc = ctypes.CDLL(None)
    libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)  # as the supervisor: the forked process becomes ours
    try:
        request = {"argv": ["--help"], "log": str(tmp_path / "help.log"), "parent": os.getpid()}
        pid = ask(lines, json.dumps(request).encode())["pid"]
    finally:
        libc.prctl(PR_SET_CHILD_SUBREAPER, 0, 0, 0, 0)
    assert os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) == 0
    assert "usage: vilrt.core.runner" in (tmp_path / "help.log").read_text()


def test_a_forked_runner_exits_with_its_status_and_writes_its_log(tmp_path):
    server = ForkServer.start("unit", ["vilrt.core.runner"], tmp_path / "forkserver.log")
    try:
        usage = server.spawn(["--help"], tmp_path / "help.log")
        bad = server.spawn(["--process", "plant"], tmp_path / "bad.log")
        assert usage.wait(timeout=20) == 0 and bad.wait(timeout=20) == 2  # our children: their statuses are ours
        assert "usage: vilrt.core.runner" in (tmp_path / "help.log").read_text()
        assert "the following arguments are required: --namespace" in (tmp_path / "bad.log").read_text()
        usage.kill()  # a reaped process is never signalled (its pid may be someone else's by now)
    finally:
        server.close()


def test_the_server_creates_its_log_with_the_first_request_and_reports_a_failed_preload_there(tmp_path):
    """It may start before the run directory exists (beside the supervisor's pre-flight, which a
    bad config ends with nothing created): nothing is written until a process is asked of it."""
    run_dir = tmp_path / "run"
    server = ForkServer.start("unit", ["vilrt.core.runner", "no_such_module_here"], run_dir / "forkserver.log")
    try:  # the first spawn waits for the server's imports; its log's directory is missing: it serves on
        assert server.spawn(["--help"], tmp_path / "help.log").wait(timeout=20) == 0
    finally:
        server.close()
    assert not run_dir.exists()  # the server made no directory
    run_dir.mkdir()
    server = ForkServer.start("unit", ["vilrt.core.runner", "no_such_module_here"], run_dir / "forkserver.log")
    try:
        assert not (run_dir / "forkserver.log").exists()
        usage = server.spawn(["--help"], tmp_path / "help2.log")
        assert usage.wait(timeout=20) == 0
    finally:
        server.close()
    log_text = (run_dir / "forkserver.log").read_text()
    assert "preloading no_such_module_here failed (ModuleNotFoundError" in log_text
