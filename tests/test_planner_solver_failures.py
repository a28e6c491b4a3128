"""QPs that PIQP does not solve are said in the planner's log: the first, then a count every
SOLVER_FAILURES_LOGGED_EVERY, and the total at exit. Found in review: with `mpc_u.q_a=-5` PIQP hit
its iteration limit in 559 of 601 cycles and the run exited 0 with nothing in any log."""

from __future__ import annotations

import logging

from process_helpers import process_context
from vilrt.config import ETC_DIR_ENV, OVERRIDES_ENV, use_runtime
from vilrt.msgs.enums import PlanFlag
from vilrt.processes.planner import SOLVER_FAILURES_LOGGED_EVERY, planner

NS_PER_S = 1_000_000_000


def test_failed_solves_are_counted_and_logged(ns, tmp_path, monkeypatch, caplog):
    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded: use_runtime below is undone at teardown
    monkeypatch.setenv(OVERRIDES_ENV, "")
    ctx = process_context(ns, tmp_path, "planner", "experiment.controller=mpc_u", "controllers.mpc_u.max_iter=1")
    use_runtime(ctx.runtime)  # the planner's load_etc sees the override, as in a run
    step = planner(ctx)
    ego, road = ns.writer(ctx.topics["ego.state"]), ns.writer(ctx.topics["sim.surroundings"])
    plans = ns.reader(ctx.topics["planner.plan"])
    cycles = 2 * SOLVER_FAILURES_LOGGED_EVERY + 1
    with caplog.at_level(logging.WARNING, logger="vilrt.planner"):
        for i in range(cycles):
            now_ns = (10 + i) * NS_PER_S // 10
            ego.record["t_ns"], ego.record["valid"], ego.record["v_mps"], ego.record["s_m"] = now_ns, True, 10.0, 50.0
            ego.publish()
            road.record["t_ns"], road.record["fresh"], road.record["has_leader"] = now_ns, True, True
            road.record["gap_m"], road.record["pv_v_mps"], road.record["pv_a_mps2"] = 20.0, 10.0, 0.0
            road.publish()
            step(now_ns)
            assert plans.latest()["flags"] & PlanFlag.SOLVER_FAILED
        step.close()
    messages = [r.getMessage() for r in caplog.records]
    assert len(messages) == 4, messages  # the 1st, 100th and 200th failure, then the total
    assert "1 of 1 cycles" in messages[0] and "MAX_ITER" in messages[0]
    assert f"{2 * SOLVER_FAILURES_LOGGED_EVERY} of {2 * SOLVER_FAILURES_LOGGED_EVERY} cycles" in messages[2]
    assert messages[3] == f"QP not solved in {cycles} of {cycles} cycles"
