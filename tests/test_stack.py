"""The whole bench stack (plant, lowlevel, planner, simlink, simserver, obdlogger, recorder) as real
processes in lock-step: each controller completes a run, and each fault ends in its reaction."""

import re

import numpy as np
import pytest

from stack_helpers import DEFAULT_DRIVE_S, kill, run_stack, stall, switch
from vilrt.analysis.report import load_run, metrics
from vilrt.core.faults import Fault

TRUTH_MIN_GAP_M = 0.0


def gaps(run, until_s=np.inf):
    g = run.series("sim.surroundings", "gap_m")
    has = run.series("sim.surroundings", "has_leader") > 0
    return g[has & np.isfinite(g) & (run.times("sim.surroundings") < until_s)]


@pytest.mark.parametrize("controller", ["mpc_u", "mpc_c", "idm", "w99"])
def test_each_controller_drives_the_us06_cycle_without_estop(tmp_path, ns, controller, request):
    if controller == "mpc_u":  # the default controller: the session's default drive (conftest)
        run, seconds = request.getfixturevalue("default_drive"), DEFAULT_DRIVE_S
    else:
        seconds = 60.0
        run = run_stack(tmp_path, ns.name, seconds, f'experiment.controller="{controller}"')
    assert run.returncode == 0, run.output
    assert run.estops() == []
    v = run.series("plant.truth", "v_mps")
    s = run.series("ego.state", "s_m")
    assert v.max() > 8.0, "the car must really drive the cycle"
    assert gaps(run).min() > TRUTH_MIN_GAP_M, "no collision"
    assert run.series("planner.plan", "inputs_ok").mean() > 0.95
    controllers = {r["controller"] for r in run.topics["planner.plan"]}
    assert controllers == {controller}
    fuel_true = run.series("plant.truth", "fuel_l")[-1]
    fuel_obd = run.series("energy", "fuel_l")[-1]
    # the OBD estimate (8 Hz samples, paper eq. fuelest) tracks the truth; 60 s of stop-and-go with
    # fuel cut-off toggling between samples is its hardest case (the 2 % claim is the dyno test)
    assert fuel_true > 0 and abs(fuel_obd - fuel_true) / fuel_true < 0.10
    assert np.isfinite(s).all() and np.abs(run.series("plant.truth", "y_m")).max() < 5.0
    exchanged = {(r["sent"], r["type"]) for r in run.topics["sim.messages"]}  # every sim message recorded
    assert {(1, "Subscription"), (1, "V2Sim"), (0, "Sim2V"), (1, "V2V"), (0, "V2V")} <= exchanged
    report = metrics(load_run(run.recordings[0]))  # what `vilrt report` prints
    assert report.controller == controller and report.scenario == "us06" and report.estop_latches == 0
    whole = report.run
    assert 40.0 < whole.travel_time_s <= seconds and whole.distance_m > 200.0
    assert 0.5 < whole.avg_headway_s < 10.0 and 2.0 < whole.mean_gap_m < whole.max_gap_m < 150.0
    # net fuel is counted over the driving window (first to last move), as the OBD estimate there
    t_energy, fuel = run.times("energy"), run.series("energy", "fuel_l")
    fuel_window = np.interp(whole.end_s, t_energy, fuel) - np.interp(whole.start_s, t_energy, fuel)
    assert whole.net_fuel_l == pytest.approx(fuel_window, rel=0.05)


def assert_controlled_stop_after(run, t_fault_s, world_restarted=False):
    """The car comes to rest after the fault with no collision, decelerating no harder than a
    controlled stop (failsafe or e-stop braking, never a crash). A restarted simulation server
    starts a new world (its PV placed afresh next to the stopping ego): gaps count until then."""
    t = run.times("plant.truth")
    v = run.series("plant.truth", "v_mps")
    a = run.series("plant.truth", "a_mps2")
    after = t > t_fault_s
    assert v[-1] < 0.2, f"still moving at {v[-1]:.2f} m/s at the end"
    assert a[after].min() > -8.0
    assert gaps(run, t_fault_s if world_restarted else np.inf).min() > TRUTH_MIN_GAP_M


# The fault hits at 12 s, the PV of the modified US06 at 5.5 m/s and accelerating (10.7 m/s at 20 s):
# 8 s after it are enough for a controlled stop from there, or to see the drive go on.
FAULT_AT_S, FAULT_RUN_S = 12.0, 20.0

EXPECTED_KILL = {  # process -> (e-stop expected, reason fragment)
    "plant": (True, "plant"),
    "gnss": (True, "gnss"),
    "ins": (True, "ins"),
    "lowlevel": (True, "lowlevel"),
    "planner": (True, "planner"),
    "simlink": (True, "simlink"),
    "simserver": (True, "simserver killed by SIGKILL: a restart starts its state over"),  # the world starts over
    "obdlogger": (False, ""),
    "recorder": (False, ""),
}


@pytest.mark.parametrize("process", list(EXPECTED_KILL))
def test_kill_9_each_process(tmp_path, ns, process):
    run = run_stack(tmp_path, ns.name, FAULT_RUN_S, fault=kill(process), fault_at_s=FAULT_AT_S)
    estop_expected, fragment = EXPECTED_KILL[process]
    assert run.returncode == (1 if estop_expected else 0), run.output  # a fault e-stop makes the run unclean
    latches = run.estops()
    if estop_expected:
        assert latches and fragment in latches[0]["reason"], [r["reason"] for r in latches]
        assert_controlled_stop_after(run, FAULT_AT_S, world_restarted=process == "simserver")
    else:
        assert latches == [], [r["reason"] for r in latches]
        assert run.series("plant.truth", "v_mps")[-1] > 1.0  # the drive went on
    restarts = [r["restarts"] for r in run.topics[f"sup.{process}"]]
    assert max(restarts) >= 1, "the supervisor restarted it"
    assert run.recordings and len(run.topics["ego.state"]) > 1000  # readable, up to and past the fault


@pytest.mark.parametrize("fault, fragment", [
    (stall("planner"), "planner"),
    (stall("simserver"), "a restart starts its state over"),  # killed as silent, then restarted anew
    (switch(Fault.CAN_CUT), "actuator feedback"),
    (switch(Fault.NAN_INS | Fault.NAN_RTK), "no valid state estimate"),
], ids=["stall-planner", "stop-simserver", "cut-can-bus", "nan-sensors"])
def test_fault_ends_in_estop_and_a_controlled_stop(tmp_path, ns, fault, fragment):
    run = run_stack(tmp_path, ns.name, FAULT_RUN_S, fault=fault, fault_at_s=FAULT_AT_S)
    latches = run.estops()
    assert latches and fragment in latches[0]["reason"], [r["reason"] for r in latches]
    assert_controlled_stop_after(run, FAULT_AT_S, world_restarted="starts its state over" in fragment)


@pytest.mark.parametrize("fault, fragment", [
    (switch(Fault.CAN_CUT), "actuator feedback"),
    (switch(Fault.NAN_INS | Fault.NAN_RTK), "no valid state estimate"),
], ids=["cut-can-bus", "nan-sensors"])
def test_a_fault_in_a_fused_run_ends_in_estop_and_a_controlled_stop(tmp_path, ns, fault, fragment):
    """Fused lock-step (`vilrt.core.fused`): the e-stop rules and the low level's controlled stop
    work as with separate processes."""
    run = run_stack(tmp_path, ns.name, FAULT_RUN_S, 'clock.lockstep_processes="fused"', fault=fault, fault_at_s=FAULT_AT_S)
    latches = run.estops()
    assert latches and fragment in latches[0]["reason"], [r["reason"] for r in latches]
    assert_controlled_stop_after(run, FAULT_AT_S)
    assert "turns of fused processes" in run.output


def test_default_config_runs_and_stops_cleanly_with_duration(tmp_path, ns):
    """The README's `vilrt start` on the default config, as from a fresh clone; in lock-step, so
    that "no e-stop before the end" cannot be broken by a loaded machine's scheduling."""
    from instance_helpers import vilrt

    result = vilrt("start", "--fast", "--duration", "20", "--no-dashboard", "--namespace", ns.name,
                   "--run-dir", str(tmp_path / "runs"), timeout=120)
    assert result.returncode == 0, result.stderr
    assert "shutdown clean" in result.stderr
    assert "e-stop latched to hold the car braked: shutdown: duration elapsed" in result.stderr
    assert "E-STOP latched" not in result.stderr and " ERROR " not in result.stderr, "no fault e-stop, no error"
    assert ns.leftovers() == []
    [recording] = sorted((tmp_path / "runs").glob("*/recording.mcap"))
    report = metrics(load_run(recording))
    assert report.run is not None and report.run.distance_m > 10.0  # the car drove off behind the PV


# every topic of a bench run whose records depend only on the simulation (not on the wall clock,
# the simlink's random session id or the embedded server's free port)
SIMULATED_TOPICS = ("plant.truth", "bench.receivers", "sensors.ins", "sensors.rtk", "ego.state", "lowlevel.status",
                    "planner.plan", "sim.surroundings", "sim.world", "obd.samples", "energy")


def test_turns_side_by_side_drive_exactly_as_one_at_a_time(tmp_path, ns, default_drive):
    """`clock.lockstep_workers = 2` (`vilrt.core.turns`, lanes on two CPUs): the first 20 s hold
    every record of the session's one-at-a-time drive, the planner's wall-clock solve time aside."""
    seconds = 20.0
    run = run_stack(tmp_path, ns.name, seconds, "clock.lockstep_workers=2")
    assert run.returncode == 0, run.output
    log = next((tmp_path / "runs").glob("*/supervisor.log")).read_text()
    given, beside = map(int, re.search(r"lock-step: (\d+) turns, (\d+) of them begun beside", log).groups())
    assert beside > 0.1 * given

    def simulated(records):
        return [{k: v for k, v in r.items() if k != "solve_us"} for r in records if r["t_ns"] < seconds * 1e9]

    for topic in SIMULATED_TOPICS:
        ours = simulated(run.topics[topic])
        assert len(ours) > 10 and ours == simulated(default_drive.topics[topic]), topic


def test_fused_processes_drive_exactly_as_separate_ones(tmp_path, ns, default_drive):
    """`clock.lockstep_processes = "fused"` (`vilrt.core.fused`): every loop in the supervisor's
    process; the first 20 s hold every record of the session's drive with separate processes."""
    seconds = 20.0
    run = run_stack(tmp_path, ns.name, seconds, 'clock.lockstep_processes="fused"')
    assert run.returncode == 0, run.output
    assert "turns of fused processes" in run.output and " ERROR " not in run.output

    def simulated(records):
        return [{k: v for k, v in r.items() if k != "solve_us"} for r in records if r["t_ns"] < seconds * 1e9]

    for topic in SIMULATED_TOPICS:
        ours = simulated(run.topics[topic])
        assert len(ours) > 10 and ours == simulated(default_drive.topics[topic]), topic
    pids = {r["pid"] for topic, records in run.topics.items() if topic.startswith("health.") for r in records}
    assert len(pids) == 1, "one process"
    [simserver_log] = (tmp_path / "runs").glob("*/simserver.log")  # each process's own log, fused too
    assert "steps, 0 clients timed out" in simserver_log.read_text()


def test_a_process_killed_while_turns_run_side_by_side_is_handled_as_one_at_a_time(tmp_path, ns):
    """Two workers: the planner (lane 1, beside the 100 Hz chain) killed mid-run latches the e-stop,
    the car stops under control, the planner is restarted and the run ends by itself."""
    run = run_stack(tmp_path, ns.name, FAULT_RUN_S, "clock.lockstep_workers=2", fault=kill("planner"),
                    fault_at_s=FAULT_AT_S)
    assert run.returncode == 1, run.output
    latches = run.estops()
    assert latches and "critical process planner" in latches[0]["reason"], [r["reason"] for r in latches]
    assert_controlled_stop_after(run, FAULT_AT_S)
    assert max(r["restarts"] for r in run.topics["sup.planner"]) >= 1
    assert "stopped (duration elapsed)" in run.output


def test_a_sub_config_override_reaches_the_process_that_reads_the_file(tmp_path, ns):
    """`--set obd.icev.rate_hz=2` (a key of etc/obd/icev.toml, not of vilrt.toml): the obdlogger,
    forked from the fork server, polls its six PIDs at 2 Hz instead of the file's 8 Hz."""
    run = run_stack(tmp_path, ns.name, 4.0, "obd.icev.rate_hz=2.0")
    assert run.returncode == 0, run.output
    samples = run.topics["obd.samples"]
    assert 2 * 6 * 4 - 6 <= len(samples) <= 2 * 6 * 4 + 6  # 8 Hz would be 192
