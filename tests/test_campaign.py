"""`vilrt campaign` for real: lock-step `vilrt start` runs in a local pool and as Ray tasks, resume,
the retry of a killed run, Ctrl-C, bad campaign files, tables from the recorded metrics, and a
ring (penetration) run of the simulation server alone."""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import posix_ipc
import pytest

from instance_helpers import child_env, wait_for
from vilrt.analysis.report import load_run, metrics
from vilrt.campaign.execute import _attempt, _SimulatedTime, command, namespace_of
from vilrt.campaign.keys import run_key
from vilrt.campaign.plan import check_run, load_plan
from vilrt.campaign.results import load_results
from vilrt.config import ETC_DIR
from vilrt.core.estop import queue_name
from vilrt.shm.instance import NoInstance, read_manifest
from vilrt.shm.namespace import Namespace

SMOKE = ETC_DIR / "campaigns" / "smoke.toml"
ONE_RUN = """
[campaign]
duration_s = 12.0

[base]
scenario = "us06"
controller = "wie"
vehicle = "icev"
"""



@pytest.mark.parametrize("name", sorted(f.name for f in (ETC_DIR / "campaigns").glob("*.toml")))
def test_every_shipped_campaign_file_loads_and_every_run_validates(name):
    """The campaign files in etc/campaigns stay valid as the config changes: each run's config
    passes the checks its processes would run at start-up."""
    path = ETC_DIR / "campaigns" / name
    plan = load_plan(path)
    assert plan.runs
    for run in plan.runs:
        check_run(path, run)


def test_stack_runs_are_fused_unless_the_campaign_sets_how_processes_run(tmp_path):
    """Fused runs give the topics of separate processes (tests/test_fused.py, test_stack.py), faster."""
    (fused,) = load_plan(write(tmp_path, ONE_RUN)).runs
    assert "--fused" in command(fused, "n", tmp_path)
    (separate,) = load_plan(write(tmp_path, ONE_RUN + 'clock.lockstep_processes = "separate"\n')).runs
    cmd = command(separate, "n", tmp_path)
    assert "--fused" not in cmd and 'clock.lockstep_processes="separate"' in cmd


def campaign(*args: str, timeout: float = 400) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vilrt.ops.cli", "campaign", *args], capture_output=True, text=True,
                          env=child_env(), timeout=timeout)


def start_campaign(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "vilrt.ops.cli", "campaign", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=child_env())


def runs_of(out: Path) -> dict:
    """The runs of campaign.json, their paths resolved (stored relative to `out`)."""
    return load_results(out)


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def supervisor_pid(ns: str, proc: subprocess.Popen) -> int:
    """The pid of the run's `vilrt start` once its instance is up."""
    def up():
        assert proc.poll() is None, proc.stdout.read()
        try:
            return read_manifest(Namespace(ns)).supervisor_pid
        except NoInstance:
            return None

    return wait_for(up, 120, f"instance {ns}")


def test_smoke_campaign_locally_then_resumed_tables_from_the_recorded_metrics(tmp_path):
    out = tmp_path / "out"
    result = campaign(str(SMOKE), "--jobs", "2", "--out", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    runs = runs_of(out)
    assert sorted(runs) == ["mpc_u-ev", "mpc_u-icev", "w99-ev", "w99-icev"]
    assert all(e["status"] == "done" and len(e["attempts"]) == 1 for e in runs.values())
    # one cell by hand: the run's net fuel, recomputed from its recording, is the table's
    run = runs["w99-icev"]
    fuel = metrics(load_run(run["result"])).run.net_fuel_l
    assert fuel > 0 and run["metrics"]["run"]["net_fuel_l"] == pytest.approx(fuel)
    row = next(line for line in (out / "tables.md").read_text().splitlines() if line.startswith("| w99-icev |"))
    assert row.split("|")[7].strip() == f"{fuel:.3f}"
    assert "### us06 icev" in (out / "tables.md").read_text()  # the paper's table, paper / vilrt cells
    assert {p.name for p in (out / "figures").glob("*.png")} == {"us06-icev-controllers.png", "us06-ev-controllers.png"}
    assert not any(Namespace(namespace_of(e["key"], out)).leftovers() for e in runs.values())

    again = campaign(str(SMOKE), "--jobs", "2", "--out", str(out))  # resumed: nothing to run
    assert again.returncode == 0 and "4 already finished, 0 to run" in again.stdout, again.stdout
    assert runs_of(out) == runs
    failed = dict(runs, **{"mpc_u-ev": dict(runs["mpc_u-ev"], status="failed")})
    (out / "campaign.json").write_text(json.dumps({"campaign": str(SMOKE), "runs": failed}))
    again = campaign(str(SMOKE), "--jobs", "2", "--out", str(out))  # only the failed run is run again
    assert again.returncode == 0 and "3 already finished, 1 to run" in again.stdout, again.stdout
    assert runs_of(out)["mpc_u-ev"]["status"] == "done"
    (out / "tables.md").unlink()
    assert campaign("--report", str(out), "--jobs", "1").returncode == 0
    assert (out / "tables.md").read_text().count("| done |") == 4
    serial = {p.name: p.read_bytes() for p in (out / "figures").glob("*.png")}
    shutil.rmtree(out / "figures")
    assert campaign("--report", str(out), "--jobs", "2").returncode == 0  # recordings read in 2 spawned processes
    assert {p.name: p.read_bytes() for p in (out / "figures").glob("*.png")} == serial


def test_a_killed_run_is_retried_once_and_its_shared_memory_removed(tmp_path):
    path, out = write(tmp_path, ONE_RUN), tmp_path / "out"
    (run,) = load_plan(path).runs
    ns = namespace_of(run_key(run), out)
    proc = start_campaign(str(path), "--out", str(out))
    os.kill(supervisor_pid(ns, proc), signal.SIGKILL)  # the worker's run dies: no clean shutdown
    output, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, output
    (entry,) = runs_of(out).values()
    assert entry["status"] == "done" and [a["exit"] for a in entry["attempts"]] == [-9, 0]
    assert Namespace(ns).leftovers() == []


def test_a_run_whose_simulated_time_stands_still_is_killed_and_retried(tmp_path):
    """A fused run whose process hangs holding the GIL (no watchdog inside it can act): after
    `stall_s` wall seconds without simulated progress the campaign kills it, retries it once, then
    records it failed, its shared memory removed."""
    from demo_stack import enable
    from instance_helpers import DEMO_CONFIG, write_config

    write_config(tmp_path, DEMO_CONFIG + enable("gil_holder"), clock="lockstep")
    path, out = write(tmp_path, '[campaign]\nduration_s = 60.0\nstall_s = 2.0\nconfig = "vilrt.toml"\n'), tmp_path / "out"
    (run,) = load_plan(path).runs
    result = subprocess.run([sys.executable, "-m", "vilrt.ops.cli", "campaign", str(path), "--out", str(out)],
                            capture_output=True, text=True, env=child_env(VILRT_TEST_HOLD_AT_S="1.0"), timeout=120)
    assert result.returncode == 1, result.stdout + result.stderr
    (entry,) = runs_of(out).values()
    assert entry["status"] == "failed" and [a["exit"] for a in entry["attempts"]] == [-9, -9]
    log = Path(entry["attempts"][-1]["log"]).read_text()
    assert "no simulated progress for 2 s (simulated time 1.0 s): killing the run" in log
    assert Namespace(namespace_of(run_key(run), out)).leftovers() == []


def test_the_stall_guard_reads_the_instances_time_once_it_is_up(tmp_path, ns):
    """`_SimulatedTime`: None while no instance runs, then the supervisor's record time, advancing
    (a real-time demo instance: its records' time is the monotonic clock's)."""
    from instance_helpers import DEMO_CONFIG, start, stop, write_config

    clock = _SimulatedTime(ns.name)
    assert clock.now_ns() is None
    proc = start(write_config(tmp_path, DEMO_CONFIG), ns.name, tmp_path)
    try:
        first = wait_for(clock.now_ns, 30.0, "the instance's first record")
        wait_for(lambda: clock.now_ns() > first, 10.0, "its time to advance")
    finally:
        clock.close()
        assert stop(proc)[0] == 0


KILLED_START = """
import os, signal, sys
from vilrt.core.estop import CommandQueue
from vilrt.shm.instance import InstanceLock
from vilrt.shm.namespace import Namespace, TopicSpec, record_dtype
ns = Namespace(sys.argv[1])
InstanceLock(ns).acquire()
CommandQueue(ns)
ns.create(TopicSpec("demo.topic", record_dtype(("x", "<f8")), 64, "test", 0.0))
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_an_attempt_killed_outright_leaves_neither_shared_memory_nor_its_command_queue(tmp_path, ns):
    """What a supervisor killed with its namespace claimed leaves: every object, the message queue too
    (leaked queues exhaust RLIMIT_MSGQUEUE), removed by the campaign when the attempt ends."""
    rc = _attempt([sys.executable, "-c", KILLED_START, ns.name], tmp_path / "attempt.log", ns.name)
    assert rc == -signal.SIGKILL
    assert ns.leftovers() == []
    with pytest.raises(posix_ipc.ExistentialError):
        posix_ipc.MessageQueue(queue_name(ns))


def parent_pid(pid: int) -> int:
    with open(f"/proc/{pid}/stat") as fh:
        return int(fh.read().rsplit(")", 1)[1].split()[1])


def test_a_ray_campaign_finishes_every_run_and_submits_a_lost_worker_s_run_again(tmp_path):
    """The smoke campaign's ICEV half on a local Ray, 2 runs at a time. SIGKILL the Ray worker
    executing one run: its run stops with it (no orphan holds the namespace), Ray reports the
    worker lost, and the run is submitted once more; both runs finish with their recordings."""
    path = write(tmp_path, SMOKE.read_text().replace('vehicle = ["icev", "ev"]', 'vehicle = ["icev"]'))
    out = tmp_path / "out"
    victim, other = (run_key(r) for r in load_plan(path).runs)
    ns = namespace_of(victim, out)
    proc = start_campaign(str(path), "--backend", "ray", "--jobs", "2", "--out", str(out))
    first = supervisor_pid(ns, proc)
    os.kill(parent_pid(first), signal.SIGKILL)  # the Ray worker process that started `vilrt start`
    output, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, output
    runs = {e["key"]: e for e in runs_of(out).values()}
    assert set(runs) == {victim, other} and all(e["status"] == "done" for e in runs.values()), runs
    assert all(Path(e["result"]).is_file() for e in runs.values())
    lost, *rest = runs[victim]["attempts"]
    assert lost["exit"] is None and "lost" in lost and [a["exit"] for a in rest] == [0], runs[victim]["attempts"]
    assert [a["exit"] for a in runs[other]["attempts"]] == [0]
    with pytest.raises(ProcessLookupError):
        os.kill(first, 0)  # the lost worker's run is gone
    assert not any(Namespace(namespace_of(key, out)).leftovers() for key in runs)


def test_ctrl_c_stops_the_running_runs_cleanly(tmp_path):
    path, out = write(tmp_path, ONE_RUN.replace("12.0", "600.0")), tmp_path / "out"
    (run,) = load_plan(path).runs
    ns = namespace_of(run_key(run), out)
    proc = start_campaign(str(path), "--out", str(out))
    pid = supervisor_pid(ns, proc)
    proc.send_signal(signal.SIGINT)
    try:
        output, _ = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:  # never leave a 600 s campaign running after the test
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=60)
        raise
    assert proc.returncode == 1 and "interrupted" in output, output
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # the run's supervisor is gone (and with it its processes)
    assert Namespace(ns).leftovers() == []
    assert runs_of(out) == {}  # an interrupted run is not recorded as failed (the file holds the plan only)


@pytest.mark.parametrize("text, key", [
    ("[campaign]\nkind = 'stack'\n[bogus]\n", "bogus"),
    ("[campaign]\nduration_s = -1.0\n", "campaign.duration_s"),
    ("[axes]\ncontroller = 'wie'\n", "axes.controller"),
    ("[axes]\ncontroller = ['wie', 'pid']\n", "axes.controller"),
    ("[axes]\ncontroller = ['idm', 'idm']\n", "axes.controller"),
    ("[axes]\ncontroller = ['mpc-u', 'mpc_u']\n", "axes.controller"),
    ("[campaign]\nseeds = []\n", "campaign.seeds"),
    ("[campaign]\nseeds = [1, 1]\nseed_keys = ['sim_server.sumo.seed']\n", "campaign.seeds"),
    ("[campaign]\nseeds = [1, 2]\n", "campaign.seed_keys"),
    ("[axes]\ncontrollers.mpc_u.nope = [1, 2]\n", "axes.controllers.mpc_u.nope"),
    ("[base]\ncontrolers.mpc_u.q_a = 1\n", "base.controlers.mpc_u.q_a"),
    ("[base]\nsim_server.sumo.seed = 'x'\n", "base.sim_server.sumo.seed"),
])
def test_a_bad_campaign_file_exits_2_naming_the_file_and_the_key(tmp_path, text, key):
    path = write(tmp_path, text, "bad.toml")
    result = campaign(str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2, result.stdout + result.stderr
    assert f"{path}: key '{key}'" in result.stderr and "Traceback" not in result.stderr


def test_run_keys_follow_the_effective_config(tmp_path):
    base = load_plan(SMOKE).runs
    changed = load_plan(write(tmp_path, SMOKE.read_text().replace('[base]', '[base]\ncontrollers.mpc_u.q_a = 3000'))).runs
    assert [run_key(r) for r in base] == [run_key(r) for r in load_plan(SMOKE).runs]  # stable
    assert all(run_key(a) != run_key(b) for a, b in zip(base, changed))  # controllers.toml changed for all
    assert len({run_key(r) for r in base}) == 4


def test_run_keys_follow_the_files_of_a_track_given_by_path(tmp_path):
    """Re-surveying a track directory changes its files: the runs on it are run again."""
    track = tmp_path / "tracks" / "minisurv"
    track.mkdir(parents=True)
    (track / "waypoints.csv").write_bytes((ETC_DIR / "track_waypoints.csv").read_bytes())
    (run,) = load_plan(write(tmp_path, ONE_RUN + f'experiment.track = "{track}"\n')).runs
    key = run_key(run)
    assert run_key(run) == key
    (track / "waypoints.csv").write_text((track / "waypoints.csv").read_text().replace("22.3", "20.0"))
    assert run_key(run) != key


RING = """
[campaign]
kind = "ring"
duration_s = 30.0
seeds = [7]
seed_keys = ["sim_server.sumo.seed"]

[base]
controller = "mpc-u"

[axes]
sim_server.sumo.num_cavs = [0, 4]
"""


def test_a_ring_campaign_sweeps_the_cav_share_with_the_simulation_server_alone(tmp_path):
    out = tmp_path / "out"
    result = campaign(str(write(tmp_path, RING)), "--jobs", "2", "--out", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    runs = {e["metrics"]["num_cavs"]: e["metrics"] for e in runs_of(out).values()}
    assert sorted(runs) == [0, 4]
    for m in runs.values():
        assert m["vehicles"] == 74 and m["collisions"] == 0 and m["seed"] == 7
        assert m["throughput_veh_per_h"] > 0 and m["mean_speed_mps"] > 0 and m["energy_per_vehicle"] > 0
    assert set(runs[4]["speed_std_by_string_position"]) >= {"0", "1"}  # k = 0 are the 4 CAVs
    text = (out / "tables.md").read_text()
    assert "CAV penetration in the ring" in text and "| mpc_u | spread | 4 | 5.4 | 7 |" in text
    assert (out / "figures" / "penetration.png").is_file()


def test_string_positions_and_oscillation_growth_along_the_string():
    from vilrt.campaign.penetration import oscillation_growth, string_positions

    lap = 100.0
    start = {i: 100.0 - 10.0 * i for i in range(10)}  # vehicle 0 furthest downstream, 9 at the back
    positions = string_positions(start, anchors={0, 5}, lap_m=lap)
    assert [positions[i] for i in range(10)] == [0, 1, 2, 3, 4, 0, 1, 2, 3, 4]
    growing = {i: 0.5 * 1.1 ** positions[i] for i in range(10)}  # each follower 10 % more
    assert oscillation_growth(growing, positions) == pytest.approx(10.0)
    assert oscillation_growth({i: 0.5 for i in range(10)}, positions) == pytest.approx(0.0, abs=1e-9)
    assert oscillation_growth({0: 0.5, 5: 0.5}, positions) is None  # nothing behind a CAV


def test_an_unreadable_campaign_json_is_a_clear_error_not_a_traceback(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "campaign.json").write_text('{"runs": ')  # cut short
    for args in ((str(SMOKE), "--out", str(out)), ("--report", str(out))):
        result = campaign(*args)
        assert result.returncode == 2 and f"{out / 'campaign.json'}: key 'runs'" in result.stderr, result.stderr
        assert "Traceback" not in result.stderr
