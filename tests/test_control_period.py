"""The control period comes from the stack table (issue 11): the planner's controller runs at the
planner process's rate, the embedded simulation server (and its simulated CAVs) at the simserver
process's rate; controllers.toml no longer has a period of its own."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from process_helpers import process_context
from vilrt.config import ConfigError, load
from vilrt.control.controllers import BUILDERS, build_controller
from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import EgoState, SpeedLimitAhead
from vilrt.processes.planner import planner
from vilrt.processes.simserver import server_params
from vilrt.sim.params import SimServerParams
from vilrt.sim.server_main import cav_controller_factory
from vilrt.sim.vehicle_controller import CavObservation

ROOT = Path(__file__).resolve().parents[1]
NS_PER_S = 1_000_000_000


@pytest.mark.parametrize("overrides", [(), ("process.planner.rate_hz=20",), ("process.planner.rate_hz=5",)])
def test_planner_controller_runs_at_the_planner_rate(ns, tmp_path, overrides):
    ctx = process_context(ns, tmp_path, "planner", *overrides)
    dt_s = 1.0 / ctx.process.rate_hz
    step = planner(ctx)
    ego = ns.writer(ctx.topics["ego.state"])
    now_ns = 10 * NS_PER_S
    r = ego.record
    r["t_ns"], r["valid"], r["v_mps"], r["a_mps2"], r["s_m"] = now_ns, True, 5.0, 0.0, 50.0
    ego.publish()
    road = ns.writer(ctx.topics["sim.surroundings"])  # fresh surroundings, no leader: a free road
    road.record["t_ns"], road.record["fresh"], road.record["has_leader"] = now_ns, True, False
    road.publish()
    step(now_ns)
    plan = ns.reader(ctx.topics["planner.plan"]).latest()
    assert plan["inputs_ok"]
    a_d = float(plan["a_d_mps2"])
    assert abs(a_d) > 0.1  # accelerating from 5 m/s on a free road: v_d - v tells the period
    assert float(plan["v_d_mps"]) == pytest.approx(5.0 + a_d * dt_s, abs=1e-9)


@pytest.mark.parametrize("kind", sorted(BUILDERS))
@pytest.mark.parametrize("dt_s", [0.05, 0.1, 0.2])
def test_every_controller_uses_the_period_it_is_built_for(kind, dt_s):
    cmd = build_controller(ControllersConfig(), kind, dt_s=dt_s).step(EgoState(0.0, 5.0, 0.0), None,
                                                                     SpeedLimitAhead(22.3))
    assert abs(cmd.a_d_mps2) > 0.1
    assert cmd.v_d_mps == pytest.approx(5.0 + cmd.a_d_mps2 * dt_s, abs=1e-9)


@pytest.mark.parametrize("dt_s", [0.0, -0.1, float("nan"), float("inf")])
def test_a_controller_without_a_usable_period_is_refused(dt_s):
    with pytest.raises(ValueError, match="control period"):
        build_controller(ControllersConfig(), "mpc_u", dt_s=dt_s)


def test_controllers_toml_with_control_dt_s_is_a_config_error_naming_the_key(tmp_path):
    lines = (ROOT / "etc/controllers.toml").read_text(encoding="utf-8").splitlines(keepends=True)
    bad = tmp_path / "controllers.toml"
    bad.write_text("control_dt_s = 0.1\n" + "".join(x for x in lines if not x.startswith("control_dt_s")),
                   encoding="utf-8")
    with pytest.raises(ConfigError, match="control_dt_s"):
        load(ControllersConfig, bad)


@pytest.mark.parametrize("rate_hz", [10.0, 20.0])
def test_embedded_sim_server_steps_at_the_simserver_rate(tmp_path, rate_hz):
    for scenario, controller in (("us06", "mpc_u"), ("microsim", "mpc_c")):
        ctx = process_context(None, tmp_path, "simserver", f"process.simserver.rate_hz={rate_hz}",
                       f"experiment.scenario={scenario}", f"experiment.controller={controller}")
        params = server_params(ctx)
        assert params.rate_hz == rate_hz
        assert params.drive_cycle.dt_s == params.sumo.dt_s == pytest.approx(1.0 / rate_hz)


@pytest.mark.parametrize("rate_hz", [10.0, 20.0])
def test_simulated_cavs_run_at_the_server_step(rate_hz):
    params = SimServerParams().at_rate(rate_hz)
    cav = cav_controller_factory("mpc_c", params)(7)
    inf = float("inf")
    cav(CavObservation(time_s=0.0, s_m=0.0, v_mps=5.0, a_mps2=0.0, has_leader=False, gap_m=inf,
                       leader_v_mps=0.0, leader_a_mps2=0.0, leader_plan=None, speed_limit_mps=22.3,
                       next_speed_limit_mps=22.3, distance_to_next_limit_m=inf))
    cmd = cav.last_command
    assert abs(cmd.a_d_mps2) > 0.1
    assert cmd.v_d_mps == pytest.approx(5.0 + cmd.a_d_mps2 / rate_hz, abs=1e-9)


def test_no_control_period_is_restated_outside_the_stack_table():
    pattern = re.compile(r"control_dt")
    files = [*(ROOT / "vilrt").rglob("*.py"), *(ROOT / "etc").rglob("*.toml"), *(ROOT / "tools").rglob("*.py"),
             ROOT / "README.md"]
    restated = [str(f.relative_to(ROOT)) for f in files if pattern.search(f.read_text(encoding="utf-8"))]
    assert restated == []
