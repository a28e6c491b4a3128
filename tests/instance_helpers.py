"""Start a real `vilrt start` (supervisor + child processes) from a test and attach to it."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from vilrt.ops.attach import Instance
from vilrt.shm.instance import NoInstance

TESTS_DIR = Path(__file__).resolve().parent

DEMO_CONFIG = """
stack = "demo_stack:DEMO"

[supervisor]
check_period_s = 0.01
shutdown_grace_s = 5.0
restart_backoff_initial_s = 0.1
restart_backoff_max_s = 0.4

[clock]
mode = "{clock}"
"""


def write_config(tmp_path: Path, text: str = DEMO_CONFIG, clock: str = "realtime") -> Path:
    path = tmp_path / "vilrt.toml"
    path.write_text(text.replace("{clock}", clock))
    return path


def child_env(**extra: str) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS_DIR), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(extra)
    return env


def vilrt(*args: str, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vilrt.ops.cli", *args], capture_output=True, text=True,
                          env=env or child_env(), timeout=timeout)


def start(config: Path, namespace: str, tmp_path: Path, *extra: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "vilrt.ops.cli", "start", "--config", str(config), "--namespace", namespace,
         "--no-dashboard", "--run-dir", str(tmp_path / "runs"), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env or child_env())


def wait_for(predicate, timeout_s: float = 30.0, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def attach(namespace: str, proc: subprocess.Popen, timeout_s: float = 30.0) -> Instance:
    def try_attach():
        if proc.poll() is not None:
            raise AssertionError(f"vilrt start exited early ({proc.returncode}):\n{proc.stdout.read()}")
        try:
            return Instance(namespace)
        except (NoInstance, FileNotFoundError):
            return None

    return wait_for(try_attach, timeout_s, "the instance's manifest")


def wait_running(inst: Instance, timeout_s: float = 30.0) -> dict:
    """Wait until every process is running; returns {name: ProcessRow}."""
    def all_running():
        rows = {r.name: r for r in inst.processes()}
        return rows if all(r.state == "running" for r in rows.values()) else None

    return wait_for(all_running, timeout_s, "all processes running")


def wait_restarted(inst: Instance, before, timeout_s: float = 30.0):
    """Wait until the process of ProcessRow `before` runs again as a new process with more restarts
    than `before` had (a loaded machine's start-up may have restarted it already); its new row."""
    return wait_for(lambda: next((r for r in inst.processes() if r.name == before.name and r.state == "running"
                                  and r.pid != before.pid and r.restarts > before.restarts), None),
                    timeout_s, f"{before.name} restarted")


def stop(proc: subprocess.Popen, timeout_s: float = 30.0) -> tuple[int, str]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=timeout_s)
    return proc.returncode, out
