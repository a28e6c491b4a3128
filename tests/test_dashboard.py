"""The dashboard: rendering from records on real shm topics, degraded terminals, and live under tmux."""

import io
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import posix_ipc
import pytest
from rich.console import Console

from dash_fixtures import PROCESSES, SyntheticInstance
from instance_helpers import (TESTS_DIR, attach, child_env, start, stop, vilrt, wait_for, wait_running,
                              write_config)
from vilrt.control.interface import Flag
from vilrt.core.estop import MAX_COMMAND_BYTES, queue_name, send_reply
from vilrt.msgs.topics import EGO, ENERGY, ESTOP, LOWLEVEL_STATUS, PLAN, SIM_SERVER, SURROUNDINGS
from vilrt.ops.attach import Instance
from vilrt.ops.dashboard import Dashboard, app, flag_names, headway_s, read_snapshot, render

REPO = TESTS_DIR.parent


@pytest.fixture
def synthetic(ns):
    inst = SyntheticInstance(ns)
    yield inst
    inst.close()


def screen(inst: Instance, width: int = 140, height: int = 60, **console_kw) -> str:
    console = Console(file=io.StringIO(), width=width, height=height, record=True, color_system=None, **console_kw)
    console.print(render(read_snapshot(inst), console, width, height))
    return console.export_text()


def field_value(text: str, key: str) -> str:
    """The value next to `key` in a panel row like '│ speed    12.50 m/s   │'."""
    match = re.search(rf"│ {re.escape(key)}\s+(.+?)\s*│", text)
    assert match, f"no '{key}' row in:\n{text}"
    return match.group(1)


def test_panels_show_the_published_vehicle_values(synthetic):
    synthetic.publish(EGO.name, v_mps=12.5, a_mps2=-0.75, valid=1)
    synthetic.publish(LOWLEVEL_STATUS.name, mode=0)
    synthetic.publish(SURROUNDINGS.name, fresh=1, has_leader=1, gap_m=25.0, pv_v_mps=11.25, age_s=0.04,
                      clock_offset_s=0.0021, delay_s=0.0035, drops=7)
    synthetic.publish(PLAN.name, controller=b"mpc_c", mode=b"mpc_u", flags=int(Flag.PLAN_STALE | Flag.SOLVER_FAILED),
                      solver_status=b"PIQP_MAX_ITER_REACHED", iterations=9, solve_us=2345.0, a_d_mps2=0.5,
                      v_d_mps=13.0, inputs_ok=1)
    synthetic.publish(ENERGY.name, fuel_l=0.4321, fuel_rate_lph=1.5)
    synthetic.publish(SIM_SERVER.name, sim_time_s=42.0)
    synthetic.publish(ESTOP.name, latched=0, latch_count=2)
    text = screen(Instance(synthetic.ns.name))

    assert field_value(text, "speed") == "12.50 m/s"
    assert field_value(text, "accel") == "-0.75 m/s²"
    assert field_value(text, "PV gap") == "25.0 m"
    assert field_value(text, "headway") == "2.00 s"  # 25 m / 12.5 m/s
    assert field_value(text, "lowlevel") == "NORMAL"
    assert field_value(text, "controller") == "mpc_c"
    assert field_value(text, "mode") == "mpc_u"
    assert field_value(text, "flags") == "PLAN_STALE|SOLVER_FAILED"
    assert field_value(text, "solve") == "2.35 ms, 9 it"
    assert field_value(text, "fuel") == "0.432 L"
    assert field_value(text, "offset/delay") == "+2.1 / 3.5 ms"
    assert field_value(text, "drops") == "7"
    assert field_value(text, "sim time") == "42.0 s"
    assert "e-stop clear" in text and "latched 2x" in text
    for name, rate in PROCESSES:
        assert re.search(rf"{name}\s+running\s+\d+\s+{rate:.1f}/{rate:g}\s+123\s+4\s+1\s", text), text


def test_missing_topics_nan_and_slow_speed_show_dashes(synthetic):
    text = screen(Instance(synthetic.ns.name))  # nothing published on the vehicle topics
    for key in ("speed", "accel", "PV gap", "headway", "controller", "flags", "energy", "link"):
        assert field_value(text, key) == "-", key
    assert "e-stop: unknown" in text

    synthetic.publish(EGO.name, v_mps=0.05, a_mps2=math.nan, valid=1)
    synthetic.publish(SURROUNDINGS.name, fresh=0, has_leader=1, gap_m=8.0, age_s=math.inf)
    synthetic.publish(PLAN.name, controller=b"idm", mode=b"idm", solve_us=math.nan, inputs_ok=0)
    text = screen(Instance(synthetic.ns.name))
    assert field_value(text, "speed") == "0.05 m/s"
    assert field_value(text, "accel") == "-"
    assert field_value(text, "headway") == "-"  # v < 0.1 m/s: no headway
    assert field_value(text, "link") == "STALE, age -"
    assert field_value(text, "mode") == "idm (inputs stale)"
    assert field_value(text, "solve") == "-"


def test_estop_stop_shows_the_plan_as_not_applied_and_no_made_up_values(synthetic):
    synthetic.publish(EGO.name, v_mps=-0.01, valid=1)
    synthetic.publish(LOWLEVEL_STATUS.name, mode=0)
    synthetic.publish(PLAN.name, controller=b"mpc_u", mode=b"mpc_u", a_d_mps2=2.06, v_d_mps=3.0, inputs_ok=1)
    synthetic.publish(SURROUNDINGS.name, fresh=0, age_s=math.inf)  # no Sim2V yet
    synthetic.publish(ESTOP.name, latched=0)
    text = screen(Instance(synthetic.ns.name))
    assert field_value(text, "plan a/v") == "+2.06 m/s² / 3.00 m/s"
    assert field_value(text, "speed") == "0.00 m/s"  # standstill noise, not reversing
    assert field_value(text, "offset/delay") == "-"
    assert field_value(text, "solve") == "-"  # the planner never solved

    synthetic.publish(LOWLEVEL_STATUS.name, mode=2)  # ESTOP_STOP
    synthetic.publish(ESTOP.name, latched=1, latched_t_ns=time.monotonic_ns(), reason=b"operator e-stop", source=b"cli")
    text = screen(Instance(synthetic.ns.name))
    assert field_value(text, "plan a/v") == "not applied: e-stop +2.06/3.00"
    assert field_value(text, "lowlevel") == "ESTOP_STOP"


def test_latched_estop_shows_reason_and_source(synthetic):
    synthetic.publish(ESTOP.name, latched=1, latch_count=1, latched_t_ns=time.monotonic_ns(),
                      reason=b"critical process planner exited with status 1", source=b"supervisor")
    for width, height in ((140, 60), (60, 15)):
        text = screen(Instance(synthetic.ns.name), width, height)
        assert "E-STOP LATCHED" in text
        assert "critical process planner exited with status 1" in text
        assert "source: supervisor" in text


def test_ev_energy_in_kwh(synthetic):
    synthetic.publish(ENERGY.name, battery_kwh=0.75, battery_out_kwh=0.9, regen_kwh=0.15, power_kw=-12.0)
    text = screen(Instance(synthetic.ns.name))
    assert field_value(text, "energy") == "0.750 kWh (regen 0.150)"
    assert field_value(text, "power") == "-12.0 kW"
    assert "fuel" not in text


def test_flag_names_and_headway():
    assert flag_names(0) == "ok"
    assert flag_names(int(Flag.NO_PV | Flag.COLLISION_SLACK)) == "NO_PV|COLLISION_SLACK"
    assert flag_names(1 << 30) == f"0x{1 << 30:x}"  # an unknown bit is shown, not dropped
    assert headway_s(20.0, 10.0) == 2.0
    assert headway_s(20.0, 0.099) is None and headway_s(None, 5.0) is None and headway_s(math.nan, 5.0) is None


@pytest.mark.parametrize("width,height", [(60, 15), (40, 10), (20, 4), (80, 24), (200, 60)])
def test_small_terminals_fit_without_wrapping(synthetic, width, height):
    synthetic.publish(EGO.name, v_mps=30.0, a_mps2=1.0, valid=1)
    synthetic.publish(PLAN.name, controller=b"w99", mode=b"A", flags=0xFFF, solver_status=b"x" * 24)
    synthetic.publish(ESTOP.name, latched=1, reason=b"r" * 64, source=b"s" * 32)
    text = screen(Instance(synthetic.ns.name), width, height)
    lines = text.splitlines()
    assert len(lines) <= height
    assert all(len(line) <= width for line in lines), text
    assert "E-STOP" in text  # the e-stop is the last thing to go


@pytest.mark.parametrize("latched", [0, 1])
def test_80x24_keeps_the_title_processes_and_a_readable_link_and_sensors_line(synthetic, latched):
    synthetic.publish(EGO.name, v_mps=12.5, valid=1)
    synthetic.publish(SURROUNDINGS.name, fresh=1, age_s=0.04, clock_offset_s=0.0021, delay_s=0.0035)
    synthetic.publish(SIM_SERVER.name, sim_time_s=42.0)
    synthetic.publish("sensors.rtk", fix_type=5, sats=17)
    synthetic.publish(ESTOP.name, latched=latched, latched_t_ns=time.monotonic_ns(), reason=b"simulation link lost",
                      source=b"supervisor")
    text = screen(Instance(synthetic.ns.name), 80, 24)
    assert len(text.splitlines()) <= 24
    assert f"vilrt '{synthetic.ns.name}' (realtime)" in text
    assert ("E-STOP LATCHED" if latched else "e-stop clear") in text
    assert re.search(r"planner\s+running", text), text
    assert re.search(r"sim time 42\.0 s\s+link fresh, age 0\.04 s", text), text
    assert "fix RTK fixed, 17 sats" in text


@pytest.mark.parametrize("env", [{"NO_COLOR": "1"}, {"TERM": "dumb"}])
def test_no_colour_terminals_get_no_colour_codes(synthetic, monkeypatch, env):
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    synthetic.publish(ESTOP.name, latched=1, reason=b"operator e-stop", source=b"cli")
    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=60, height=15)
    console.print(render(read_snapshot(Instance(synthetic.ns.name)), console, 60, 15))
    ansi = re.findall(r"\x1b\[([0-9;]*)m", out.getvalue())
    colour = [code for code in ansi if re.search(r"(^|;)(3[0-9]|4[0-9]|9[0-7]|10[0-7])(;|$)", code)]
    assert not colour, colour
    assert "E-STOP LATCHED" in out.getvalue() and "operator e-stop" in out.getvalue()


def test_dash_to_a_file_prints_plain_frames(synthetic, tmp_path):
    synthetic.publish(ESTOP.name, latched=0, latch_count=1)
    out = tmp_path / "dash.txt"
    with out.open("w") as stdout:
        proc = subprocess.Popen([sys.executable, "-m", "vilrt.ops.cli", "dash", "-n", synthetic.ns.name],
                                stdin=subprocess.DEVNULL, stdout=stdout, stderr=subprocess.PIPE, env=child_env())
    try:
        wait_for(lambda: out.read_text().count("e-stop clear") >= 2, 20, "two frames in the file")
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0, proc.stderr.read()
    text = out.read_text()
    assert f"vilrt '{synthetic.ns.name}'" in text and re.search(r"planner\s+running", text)
    assert "\x1b" not in text  # plain text, no escape sequences


def test_readme_dash_row_says_its_keys_send_commands():
    row = next(line for line in (REPO / "README.md").read_text(encoding="utf-8").splitlines()
               if line.startswith("| `vilrt dash"))
    assert "read-only" not in row
    assert "`e` and `r` send the supervisor e-stop and reset commands" in row


def test_dash_without_an_instance_is_a_clear_error():
    result = vilrt("dash", "--namespace", "nobody-runs-this")
    assert result.returncode == 3 and "no running vilrt instance" in result.stderr


# --- live, under tmux -------------------------------------------------------------------------

class Tmux:
    """A private tmux server (own socket) with fixed-size sessions, killed by close()."""

    def __init__(self):
        self.socket = f"vilrt-test-{uuid.uuid4().hex[:10]}"
        self.env = child_env()
        self.env.pop("TMUX", None)
        for name in ("COLUMNS", "LINES"):  # the pane's size is the dashboard's (pytest-xdist sets 80 x 24)
            self.env.pop(name, None)

    def run(self, *args: str) -> str:
        result = subprocess.run(["tmux", "-L", self.socket, *args], capture_output=True, text=True, env=self.env,
                                timeout=10)
        assert result.returncode == 0, result.stderr
        return result.stdout

    def session(self, name: str, *command: str, width: int = 100, height: int = 30) -> str:
        """Run `command` in a new session; when it ends, its exit status and the terminal's line
        mode are printed ('icanon' once restored, '-icanon' if left in cbreak mode)."""
        shell = f"{shlex.join(command)}; echo \"[exit status $?] [tty $(stty -a | grep -o -- '-*icanon')]\"; sleep 60"
        self.run("new-session", "-d", "-s", name, "-x", str(width), "-y", str(height), "-c", str(REPO), shell)
        return name

    def capture(self, target: str) -> str:
        return self.run("capture-pane", "-p", "-t", target)

    def wait_screen(self, target: str, *needles: str, timeout_s: float = 20.0) -> str:
        def shows():
            text = self.capture(target)
            return text if all(n in text for n in needles) else None

        try:
            return wait_for(shows, timeout_s, f"{needles} on the screen")
        except AssertionError:
            raise AssertionError(f"{needles} not on the screen:\n{self.capture(target)}") from None

    def keys(self, target: str, *keys: str) -> None:
        self.run("send-keys", "-t", target, *keys)

    def close(self) -> None:
        subprocess.run(["tmux", "-L", self.socket, "kill-server"], capture_output=True, env=self.env)


needs_tmux = pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not on PATH (apt-get install tmux)")


@pytest.fixture
def tmux():
    t = Tmux()
    try:
        yield t
    finally:
        t.close()


@needs_tmux
def test_dash_under_tmux_latches_and_resets_the_estop_and_quits(tmp_path, ns, tmux):
    proc = start(write_config(tmp_path), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        wait_running(inst)
        dash = tmux.session("dash", sys.executable, "-m", "vilrt.ops.cli", "dash", "--namespace", ns.name)
        tmux.wait_screen(dash, "demo_tracker", "demo_monitor", "e-stop clear", "q quit")
        wait_for(lambda: re.search(r"demo_tracker\s+running", tmux.capture(dash)), 20,
                 "demo_tracker running (no longer starting) on the screen")
        again = tmux.session("again", sys.executable, "-m", "vilrt.ops.cli", "dash", "--namespace", ns.name,
                             width=60, height=15)  # a second dashboard, attached at the same time
        tmux.wait_screen(again, "demo_tracker", "e-stop clear")

        tmux.keys(dash, "e")
        wait_for(lambda: inst.estop()["latched"], 10, "e-stop latched")
        rec = inst.estop()
        assert rec["source"] == b"dashboard" and b"dashboard" in rec["reason"]
        tmux.wait_screen(dash, "E-STOP LATCHED", "source: dashboard")
        tmux.wait_screen(again, "E-STOP LATCHED", "source: dashboard")

        tmux.keys(dash, "r")  # every critical process runs: the supervisor accepts the reset
        wait_for(lambda: not inst.estop()["latched"], 10, "e-stop reset")
        tmux.wait_screen(dash, "e-stop clear", "reset accepted at")

        tmux.keys(dash, "q")
        tmux.wait_screen(dash, "[exit status 0] [tty icanon]")
        assert proc.poll() is None  # `vilrt dash` quitting leaves the instance running

        interrupted = tmux.session("interrupted", sys.executable, "-m", "vilrt.ops.cli", "dash", "--namespace", ns.name)
        tmux.wait_screen(interrupted, "demo_tracker")
        tmux.keys(interrupted, "C-c")  # Ctrl-C also leaves cleanly and restores the terminal
        tmux.wait_screen(interrupted, "[exit status 0] [tty icanon]")

        rc, out = stop(proc)
        assert rc == 0, out
        tmux.wait_screen(again, f"instance '{ns.name}' stopped", "[exit status 0] [tty icanon]")
    finally:
        stop(proc)
        inst.close()


def dashboard_clients(parent_pid: int) -> int:
    """Child processes of `parent_pid` that run `vilrt dash`."""
    count = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue  # a process that ended meanwhile
        count += ppid == parent_pid and b"dash" in cmdline
    return count


@needs_tmux
def test_start_shows_the_dashboard_and_q_stops_the_instance_cleanly(tmp_path, ns, tmux):
    config = write_config(tmp_path)
    run = tmux.session("start", sys.executable, "-m", "vilrt.ops.cli", "start", "--config", str(config), "--namespace",
                       ns.name, "--run-dir", str(tmp_path / "runs"))
    try:
        tmux.wait_screen(run, "demo_tracker", "q stop instance", timeout_s=30)
        inst = Instance(ns.name)
        wait_running(inst)
        assert dashboard_clients(inst.manifest.supervisor_pid) == 1  # rendering is not in the supervisor
        inst.close()
        tmux.keys(run, "q")
        text = tmux.wait_screen(run, "[exit status 0] [tty icanon]", timeout_s=30)
        assert "stopped (operator quit (dashboard)); shutdown clean" in text, text
    finally:  # a failed test must still stop the supervisor and its children cleanly
        if "[exit status" not in tmux.capture(run):
            tmux.keys(run, "C-c")
            tmux.wait_screen(run, "[exit status", timeout_s=30)


def test_the_sensors_panel_shows_fix_type_corrections_age_and_std_devs(synthetic):
    synthetic.publish("sensors.rtk", fix_type=4, sats=17, corr_age_s=2.5, std_e_m=0.034, std_n_m=0.012, fix_lost=1)
    synthetic.publish("sensors.ins", speed_std_mps=0.05, heading_std_rad=math.radians(0.25))
    text = screen(Instance(synthetic.ns.name), height=80)
    assert field_value(text, "fix") == "RTK float LOST, 17 sats"
    assert field_value(text, "corrections") == "2.5 s old"
    assert field_value(text, "std E/N") == "3.4 / 1.2 cm"
    assert field_value(text, "INS std v/hdg") == "0.05 m/s / 0.25°"
    assert re.match(r"0\.\d\d s", field_value(text, "RTK age"))


def test_a_restarted_process_without_a_rate_yet_shows_starting(synthetic):
    synthetic.publish("sup.planner", pid=os.getpid(), state=2, restarts=2)  # running again after a restart
    synthetic.publish("health.planner", pid=os.getpid(), rate_hz=0.0, mono_ns=time.monotonic_ns())
    text = screen(Instance(synthetic.ns.name))
    assert re.search(r"planner\s+starting\s", text), text
    assert re.search(r"lowlevel\s+running\s", text), text


def process_cells(text: str) -> dict[str, list[str]]:
    """The process table's rows by process name, without the heartbeat age (it ages between views)."""
    names = {name for name, _ in PROCESSES}
    rows = (line.split() for line in text.splitlines())
    return {cells[0]: cells[:-2] for cells in rows if cells and cells[0] in names}


def test_status_shows_the_dashboards_process_table_and_estop_line(synthetic):
    synthetic.publish(ESTOP.name, latched=0, latch_count=3)
    status = vilrt("status", "--namespace", synthetic.ns.name)
    assert status.returncode == 0, status.stderr
    dash = screen(Instance(synthetic.ns.name))
    assert process_cells(status.stdout) == process_cells(dash) and len(process_cells(dash)) == len(PROCESSES)
    assert "wake p99 µs" in status.stdout and "e-stop clear  (latched 3x since start)" in status.stdout

    synthetic.publish(ESTOP.name, latched=1, latch_count=4, latched_t_ns=time.monotonic_ns() - 5_000_000_000,
                      reason=b"operator e-stop", source=b"cli")
    status = vilrt("status", "--namespace", synthetic.ns.name)
    assert re.search(r"E-STOP LATCHED operator e-stop \[cli\] \d+\.\d s ago", status.stdout), status.stdout


class FakeSupervisor:
    """The command queue of `ns`, each reset answered with the next of `answers` (None: not answered)."""

    def __init__(self, ns, answers):
        self.mq = posix_ipc.MessageQueue(queue_name(ns), posix_ipc.O_CREX, max_message_size=MAX_COMMAND_BYTES)
        self.thread = threading.Thread(target=self._serve, args=(ns, list(answers)), daemon=True)
        self.thread.start()

    def _serve(self, ns, answers):
        for answer in answers:
            cmd = json.loads(self.mq.receive()[0])
            if answer is not None:
                send_reply(ns, cmd["reply"], answer)

    def close(self):
        self.mq.close()
        self.mq.unlink()


def test_reset_key_shows_the_supervisors_answer(synthetic, monkeypatch):
    monkeypatch.setattr(app, "RESET_ANSWER_S", 0.5)
    supervisor = FakeSupervisor(synthetic.ns, [{"ok": True}, {"ok": False, "reason": "critical processes not running: planner"},
                                               None])
    dash = Dashboard(synthetic.ns.name, Console(file=io.StringIO()))
    try:
        for expected in ("reset accepted at", "reset refused: critical processes not running: planner at",
                         "reset: no answer within"):
            dash.handle_key("r")
            wait_for(lambda: dash.notice.startswith(expected), 10, expected)
    finally:
        dash.inst.close()
        supervisor.close()
