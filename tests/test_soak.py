"""`vilrt soak`: the fault schedule, the verdict logic, the malformed inputs, and a short lock-step
soak of the real bench stack in which every fault must get its expected reaction."""

import argparse
import json
import os
import signal
import socket
import subprocess
import sys

import numpy as np
import pytest

from instance_helpers import child_env
from vilrt.argtypes import seconds
from vilrt.drivers.actuator_protocol import checksum_ok
from vilrt.sim import vil_pb2
from vilrt.sim.framing import DropKind, FrameDecoder
from vilrt.soak.inject import (ACTUATOR_IDS, FORGED_JUMP, bad_can_frames, bad_datagrams, forged_jumps, forged_sim2v,
                               forged_subscriptions, forged_v2sim, journal_entry, send_as, udp_ports_of,
                               udp_sockets_of)
from vilrt.sim.drive_cycle import modified_cycle
from vilrt.sim.params import DriveCycleParams
from vilrt.soak.run import laps_outlasting, missing
from vilrt.track import experiment_track
from vilrt.soak.schedule import (BURST_RANGE, FORGED_KINDS, FORGED_RANGE, HOLD_RANGE_S, PAUSE_S, Expectation, FaultKind,
                               Observation, PlannedFault, expectation, make_schedule, parse_kinds,
                               verdict)

PROCESSES = [("plant", 100.0), ("gnss", 20.0), ("ins", 100.0), ("lowlevel", 100.0), ("planner", 10.0),
             ("simlink", 10.0), ("simserver", 10.0), ("obdlogger", 50.0), ("recorder", 10.0)]
CRITICAL = frozenset({"plant", "gnss", "ins", "lowlevel", "planner", "simlink"})


# --- schedule -------------------------------------------------------------------------------------
def test_schedule_is_reproducible_from_its_seed():
    a = make_schedule(7, 3600, 20, PROCESSES)
    assert a == make_schedule(7, 3600, 20, PROCESSES)
    assert a != make_schedule(8, 3600, 20, PROCESSES)


@pytest.mark.parametrize("seed", range(5))
def test_schedule_respects_interval_window_and_targets(seed):
    interval, duration = 15.0, 1800.0
    plan = make_schedule(seed, duration, interval, PROCESSES, start_s=10.0)
    times = [f.at_s for f in plan]
    assert times[0] == 10.0 and times[-1] <= duration - interval
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert min(gaps) >= interval - 1e-3 and max(gaps) <= 1.5 * interval + 1e-3
    names = {n for n, _ in PROCESSES}
    for f in plan:
        if f.kind in (FaultKind.KILL, FaultKind.STALL, FaultKind.PAUSE, FaultKind.LINK_OUTAGE):
            assert f.target in names
        else:
            assert f.target == ""
    assert all(f.target != "simserver" for f in plan if f.kind is FaultKind.STALL)
    assert all(f.target in ("planner", "simlink", "simserver", "recorder") for f in plan if f.kind is FaultKind.PAUSE)
    assert all(f.target == "simserver" for f in plan if f.kind is FaultKind.LINK_OUTAGE)
    assert all(f.hold_s == PAUSE_S for f in plan if f.kind is FaultKind.PAUSE)
    assert all(HOLD_RANGE_S[0] <= f.hold_s <= HOLD_RANGE_S[1] for f in plan
               if f.kind in (FaultKind.BUS_OUTAGE, FaultKind.NAN_SENSORS))
    assert all(BURST_RANGE[0] <= f.size <= BURST_RANGE[1] for f in plan if f.kind in (FaultKind.BAD_CAN, FaultKind.BAD_UDP))
    assert all(FORGED_RANGE[0] <= f.size <= FORGED_RANGE[1] for f in plan if f.kind in FORGED_KINDS)


def test_schedule_draws_every_kind_before_repeating_one():
    plan = make_schedule(3, 1000, 10, PROCESSES)
    n = len(FaultKind)
    for start in range(0, len(plan) - n + 1, n):
        assert {f.kind for f in plan[start:start + n]} == set(FaultKind)


def test_schedule_honours_the_kinds_and_skips_kinds_without_target():
    plan = make_schedule(1, 600, 10, PROCESSES, kinds=(FaultKind.BAD_CAN, FaultKind.KILL))
    assert {f.kind for f in plan} == {FaultKind.BAD_CAN, FaultKind.KILL}
    no_server = [p for p in PROCESSES if p[0] != "simserver"]
    assert make_schedule(1, 600, 10, no_server, kinds=(FaultKind.LINK_OUTAGE,)) == []
    assert make_schedule(1, 15, 10, PROCESSES) == []  # too short for one fault after warm-up
    with pytest.raises(ValueError):
        make_schedule(1, 600, 0, PROCESSES)


@pytest.mark.parametrize("cycle", ["us06", "udds"])
def test_the_soaks_laps_outlast_its_duration(cycle):
    """The scenario end (the ego's last lap) must come after the soak's duration, or the simulation
    server ends the run first. The PV leads the ego, so its trajectory bounds the ego's laps."""
    track = experiment_track()
    for duration_s in (900.0, 2 * 3600.0):  # 2 h: a dozen passes of either cycle, so a rate error shows
        t, s, _, _ = modified_cycle(DriveCycleParams(cycle=cycle, laps=laps_outlasting(duration_s)), track, 0.0)
        assert t[-1] > duration_s and s[-1] >= laps_outlasting(duration_s) * track.lap_length_m


def test_durations_and_kinds():
    assert seconds("1h") == 3600 and seconds("30m") == 1800
    assert seconds("600s") == 600 and seconds("90") == 90
    for bad in ("", "h", "-5m", "ten", "nan", "inf", "infh"):
        with pytest.raises(argparse.ArgumentTypeError):
            seconds(bad)
    assert parse_kinds("kill, bad-can") == (FaultKind.KILL, FaultKind.BAD_CAN)
    with pytest.raises(ValueError, match="known"):
        parse_kinds("kill,explode")


# --- verdict --------------------------------------------------------------------------------------
def fault(kind, target=""):
    return PlannedFault(10.0, kind, target)


def test_kill_of_a_critical_process_expects_its_estop_and_restart():
    exp = expectation(fault(FaultKind.KILL, "planner"), CRITICAL)
    good = Observation("critical process planner killed by SIGKILL", {"planner": 1})
    assert verdict(exp, good) == []
    assert not missing(exp, good)
    assert verdict(exp, Observation(None, {"planner": 1})) == ["no e-stop (expected one mentioning planner)"]
    assert missing(exp, Observation(None, {"planner": 1}))
    wrong = verdict(exp, Observation("lost actuator feedback", {"planner": 1}))
    assert len(wrong) == 1 and "mentions none of planner" in wrong[0]
    assert verdict(exp, Observation("planner did not finish its lock-step turn", {})) == ["planner was not restarted"]
    extra = verdict(exp, Observation("critical process planner killed", {"planner": 1, "lowlevel": 1}))
    assert extra == ["unexpected restart of lowlevel"]


def test_loss_of_a_non_critical_process_expects_a_restart_and_no_estop():
    exp = expectation(fault(FaultKind.STALL, "recorder"), CRITICAL)
    assert exp.estop is None and exp.restarts == ("recorder",)
    assert verdict(exp, Observation(None, {"recorder": 1})) == []
    assert verdict(exp, Observation("stale plan", {"recorder": 1})) == ["unexpected e-stop 'stale plan'"]
    # the sim server is not critical, but the link it feeds is: its loss latches stale surroundings
    link = expectation(fault(FaultKind.LINK_OUTAGE, "simserver"), CRITICAL)
    assert verdict(link, Observation("stale surroundings (simulation link lost): ...", {"simserver": 1})) == []


def test_bursts_expect_every_bad_input_counted_and_nothing_else():
    exp = expectation(fault(FaultKind.BAD_UDP), CRITICAL, server_datagrams=40, link_datagrams=40)
    assert verdict(exp, Observation(rises={"server_drops": 45, "link_drops": 40})) == []
    short = verdict(exp, Observation(rises={"server_drops": 45, "link_drops": 39}))
    assert short == ["link_drops rose by 39 (expected >= 40)"]
    assert missing(exp, Observation(rises={"server_drops": 45, "link_drops": 39}))
    can = expectation(fault(FaultKind.BAD_CAN), CRITICAL)
    assert verdict(can, Observation(rises={"motor_failsafe": 3})) == []
    assert verdict(can, Observation(rises={"motor_failsafe": 0})) == ["motor_failsafe rose by 0 (expected >= 1)"]
    assert verdict(can, Observation("stale INS", rises={"motor_failsafe": 2})) == ["unexpected e-stop 'stale INS'"]


def test_forged_datagrams_expect_exactly_one_drop_each_and_nothing_else():
    exp = expectation(fault(FaultKind.FORGED_V2SIM_JUMP), CRITICAL, server_datagrams=4)
    assert verdict(exp, Observation(rises={"server_drops": 4, "link_drops": 0})) == []
    # a takeover: the forgery was accepted (nothing counted) and the real traffic is dropped
    taken = verdict(exp, Observation(rises={"server_drops": 30}))
    assert taken == ["server_drops rose by 30 (expected <= 4: real traffic dropped)"]
    assert verdict(exp, Observation(rises={"server_drops": 0})) == ["server_drops rose by 0 (expected >= 4)"]
    link = expectation(fault(FaultKind.FORGED_SIM2V_JUMP), CRITICAL, link_datagrams=2)
    assert link.rising == link.at_most == (("link_drops", 2),)
    assert verdict(link, Observation("stale surroundings", rises={"link_drops": 2})) == [
        "unexpected e-stop 'stale surroundings'"]
    # nothing could be sent: nothing may happen
    assert expectation(fault(FaultKind.FORGED_VEHICLE), CRITICAL) == Expectation(None, at_most=(("server_drops", 0),))


def test_switch_faults_and_pause_and_recovery():
    bus = expectation(fault(FaultKind.BUS_OUTAGE), CRITICAL)
    assert verdict(bus, Observation("lost actuator feedback: lowlevel.status.actuator_ok = 0")) == []
    nan = expectation(fault(FaultKind.NAN_SENSORS), CRITICAL)
    assert verdict(nan, Observation("no valid state estimate (sensors stale)")) == []
    pause = expectation(fault(FaultKind.PAUSE, "planner"), CRITICAL)
    assert pause == Expectation(None) and verdict(pause, Observation()) == []
    assert verdict(pause, Observation(recovered=False, recovery_note="e-stop would not stay reset")) == [
        "no recovery: e-stop would not stay reset"]


# --- malformed inputs are really malformed --------------------------------------------------------
def test_bad_can_frames_fail_the_actuator_checks_and_are_reproducible():
    frames = bad_can_frames(5, 80)
    assert [(f.arbitration_id, bytes(f.data)) for f in frames] == [(f.arbitration_id, bytes(f.data)) for f in bad_can_frames(5, 80)]
    actuator = [f for f in frames if f.arbitration_id in ACTUATOR_IDS]
    assert len(actuator) >= 40
    assert not any(checksum_ok(f.arbitration_id, f.data) for f in actuator)


def test_bad_datagrams_are_all_rejected_by_the_real_decoder():
    decoder = FrameDecoder()
    datagrams = bad_datagrams(9, 60)
    assert all(decoder.decode(d) is None for d in datagrams)
    assert sum(decoder.drop_counts().values()) == len(datagrams)


def test_forged_datagrams_are_well_formed_and_their_jumps_never_re_anchor():
    decoder = FrameDecoder()
    real = vil_pb2.V2Sim(vehicle_id=1)
    real.header.protocol_version, real.header.session_id, real.header.sequence = 1, 42, 7
    assert decoder.accept_sequence(real)
    jumps = [decoder.decode(d) for d in forged_jumps(forged_v2sim(1, 5.0, 6.0), 42, 7, 10)]
    assert all(m.header.sequence >= 7 + FORGED_JUMP for m in jumps)
    assert not any(decoder.accept_sequence(m) for m in jumps) and decoder.drops[DropKind.SEQUENCE_JUMP] == 10
    sim2v = decoder.decode(forged_jumps(forged_sim2v(1), 43, 1, 1)[0])
    assert sim2v.recipient_vehicle_id == 1 and sim2v.has_leader
    subs = [decoder.decode(d) for d in forged_subscriptions([1, 1, 9], 5.0, 6.0, seed=3)]
    assert [m.identification.vehicle_id for m in subs] == [1, 1, 9]
    assert len({m.header.session_id for m in subs}) == 3


def test_journal_entry_reads_the_newest_message_of_a_type():
    records = np.zeros(3, dtype=[("sent", "u1"), ("type", "S12"), ("truncated", "u1"), ("json", "S1400")])
    for rec, (sent, kind, seq) in zip(records, [(1, "V2Sim", 4), (0, "Sim2V", 9), (1, "V2Sim", 5)]):
        rec["sent"], rec["type"] = sent, kind.encode()
        rec["json"] = json.dumps({"header": {"sessionId": "77", "sequence": str(seq)}}).encode()
    assert journal_entry(records, True, "V2Sim")["header"]["sequence"] == "5"
    assert journal_entry(records, False, "Sim2V")["header"]["sequence"] == "9"
    assert journal_entry(records, False, "V2V") is None


def test_send_as_sends_from_another_processes_socket():
    child = subprocess.Popen([sys.executable, "-c", "import socket, sys; s = socket.socket(socket.AF_INET, "
                              "socket.SOCK_DGRAM); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1], flush=True); "
                              "sys.stdin.read()"], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        port = int(child.stdout.readline())
        fd = udp_sockets_of(child.pid)[port]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
            rx.bind(("127.0.0.1", 0))
            rx.settimeout(5.0)
            assert send_as(child.pid, fd, [b"forged"], rx.getsockname()[1]) == 1
            data, addr = rx.recvfrom(100)
        assert data == b"forged" and addr == ("127.0.0.1", port)
    finally:
        child.stdin.close()
        child.wait(timeout=10)
    assert send_as(child.pid, fd, [b"x"], port) == 0  # the process is gone


def test_udp_ports_of_finds_a_bound_socket_of_a_process():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        assert sock.getsockname()[1] in udp_ports_of(os.getpid())
    assert udp_ports_of(2**22 + 12345) == []  # no such process


# --- a short lock-step soak of the real stack -----------------------------------------------------
def test_short_lockstep_soak_gets_the_expected_reaction_to_every_fault(tmp_path, ns):
    # seed 0: six faults of six kinds (bad CAN, forged vehicle, kill, bus outage, bad UDP, link outage)
    args = [sys.executable, "-m", "vilrt.ops.cli", "soak", "--fast", "--duration", "60s", "--seed", "0",
            "--fault-interval", "6", "--namespace", ns.name, "--run-dir", str(tmp_path / "runs")]
    proc = subprocess.run(args, capture_output=True, text=True, env=child_env(), timeout=300)
    summaries = list((tmp_path / "runs").glob(f"*-{ns.name}/soak_summary.json"))
    assert len(summaries) == 1, proc.stdout + proc.stderr
    summary = json.loads(summaries[0].read_text())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    faults = summary["faults"]
    assert len({f["fault"]["kind"] for f in faults}) >= 5
    assert all(f["ok"] and f["problems"] == [] for f in faults), [(f["fault"], f["observed"]) for f in faults if not f["ok"]]
    assert all(f["observed"]["recovered"] for f in faults)
    # one progress line and one table row per fault
    for f in faults:
        assert f"#{f['index']:<3} {f['fault']['kind']}" in proc.stdout
    for title in ("faults injected", "loop statistics", "memory (RSS MiB)", "records lost"):
        assert title in proc.stdout
    assert "SOAK PASSED" in proc.stdout
    procs = {p["name"]: p for p in summary["processes"]}
    assert set(procs) == {n for n, _ in PROCESSES} | {"supervisor"}
    for name, p in procs.items():
        assert len(p["rss_mib"]) >= 5 and p["rss_max_mib"] >= p["rss_start_mib"] > 10.0, name
        if name != "supervisor":
            assert p["cycles"] > 0 and p["overruns"] is not None, name
    killed = {f["fault"]["target"] for f in faults if f["fault"]["kind"] in ("kill", "stall", "link-outage")}
    assert all(procs[t]["restarts"] >= 1 for t in killed)
    assert summary["records_lost"] == 0 and summary["passed"]
    assert summary["recordings"] and summary["recordings"][-1]["closed"]


@pytest.mark.parametrize("flag, value", [("--duration", "ten"), ("--faults", "kill,explode")])
def test_soak_bad_usage_exits_2_before_starting_anything(tmp_path, ns, flag, value):
    proc = subprocess.run([sys.executable, "-m", "vilrt.ops.cli", "soak", flag, value, "--namespace", ns.name,
                           "--run-dir", str(tmp_path / "runs")], capture_output=True, text=True, env=child_env(), timeout=60)
    assert proc.returncode == 2 and value.split(",")[-1] in proc.stderr
    assert not (tmp_path / "runs").exists()


def test_sigterm_ends_a_soak_like_ctrl_c_stack_stopped_and_summary_written(tmp_path, ns):
    """A CI timeout or a dropped SSH session sends SIGTERM: the soak used to die at once and leave
    its bench stack running, orphaned, with its shared memory."""
    args = [sys.executable, "-m", "vilrt.ops.cli", "soak", "--fast", "--duration", "1h", "--seed", "0",
            "--namespace", ns.name, "--run-dir", str(tmp_path / "runs")]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_env())
    lines = []
    for line in proc.stdout:  # the plan is printed once every process of the stack runs
        lines.append(line)
        if "faults planned" in line:
            break
    assert proc.poll() is None, "".join(lines)
    proc.send_signal(signal.SIGTERM)
    out = "".join(lines) + proc.stdout.read()
    assert proc.wait(timeout=120) == 1, out
    summary = json.loads(next((tmp_path / "runs").glob(f"*-{ns.name}/soak_summary.json")).read_text())
    assert summary["error"] == "interrupted by SIGTERM"
    assert summary["recordings"] and summary["recordings"][-1]["closed"]
    assert not [p for p in os.listdir("/proc") if p.isdigit() and ns.name in _cmdline(p)]
    assert not [n for n in os.listdir("/dev/shm") if ns.name in n]


def _cmdline(pid: str) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().decode(errors="replace")
    except OSError:
        return ""


def test_a_recording_cut_short_by_a_killed_recorder_is_a_note_not_a_loss():
    from rich.console import Console

    from vilrt.soak.summary import SoakSummary, print_summary

    summary = SoakSummary(seed=1, duration_s=10.0, clock="lockstep", namespace="n", run_dir="/tmp/r", faults=[],
                          processes=[], lost_by_readers={}, recorder_lost={}, stack_exit=0,
                          recordings=[{"file": "recording.mcap", "closed": False}, {"file": "recording-1.mcap", "closed": True}])
    console = Console(record=True, width=200)
    print_summary(summary, console)
    text = console.export_text()
    assert "records lost (0)" in text and "SOAK PASSED" in text
    assert "note: recording.mcap was cut short by a killed recorder" in text and "recording-1.mcap was cut" not in text
