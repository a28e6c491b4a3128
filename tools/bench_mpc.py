"""Per-step planner cost of MPC-U and MPC-C (vilrt.control.mpc) against other QP solvers.

    /work/main/.venv/bin/python tools/bench_mpc.py [--states 10000] [--seed 1]

For each variant, N random feasible states (ego speed/accel, PV gap/speed/accel, a speed-limit
change ahead in 30 % of them; MPC-C gets a fresh V2V plan) are fed to the controller. Measured:

* ``piqp dense``  -- CarFollowingQp.solve: update of c and h + PIQP DenseSolver.solve (the
  production path; the problem is set up once).
* ``piqp sparse`` -- the same with PIQP SparseSolver (the dense-vs-sparse decision).
* ``step dense``  -- the whole Controller.step (PV prediction, v_bar, QP, Command).
* ``osqp``        -- the identical QP (same P, c, G, h, bounds) on OSQP set up once, then
  update(q, u) + solve per state (warm-started from the previous solution, its default).
* ``daqp/qpsolvers`` -- the identical QP through qpsolvers.solve_qp (DAQP, a dual active-set
  solver; qpsolvers re-builds the problem per call, so this includes that overhead).

Times are wall-clock per state (perf_counter) on this machine; the paper's reference is its
Gurobi average of 2 ms per solve. The 2-core VM is shared, so wall-clock tails include
preemption by other processes; the ``cpu p99`` column (thread CPU time, which does not run while
the process is preempted) separates that from solver cost. For the piqp rows it is the CPU time
of the whole Controller.step (a superset of update + solve). Also printed: the largest |u(0)| difference to PIQP dense and
how many solves each solver did not finish. Requires the ``test`` extra (osqp, daqp, qpsolvers).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import sys
import time
from pathlib import Path

import numpy as np
import osqp
import qpsolvers
from scipy import sparse

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # bench this checkout's vilrt
from vilrt.control.following_params import ControllersConfig  # noqa: E402
from vilrt.control.interface import EgoState, PvInfo, PvPlan, SpeedLimitAhead  # noqa: E402
from vilrt.control.mpc import MpcController  # noqa: E402
from vilrt.core.stack import STACK  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402

PLANNER_DT_S = 1.0 / next(p.rate_hz for p in STACK.processes if p.name == "planner")  # the stack table's

PAPER_GUROBI_MEAN_MS = 2.0


def random_states(n: int, seed: int, headway_s: float):
    rng = np.random.default_rng(seed)
    for k in range(n):
        v = rng.uniform(0.0, 22.3)
        a = rng.uniform(-1.5, 1.5)
        v_pv = rng.uniform(0.0, 25.0)
        a_pv = rng.uniform(-3.0, 2.0)
        gap = rng.uniform(headway_s * v + 4.0, 120.0)
        if rng.random() < 0.3:
            limits = SpeedLimitAhead(22.3, 7.0, rng.uniform(max(v * v / 4.0, 30.0), 600.0))
        else:
            limits = SpeedLimitAhead(22.3)
        t = 1000.0 * k
        t_plan = t - rng.uniform(0.0, 0.2)
        tt = np.arange(18.0)
        v_plan = np.clip(v_pv + a_pv * tt, 0.0, 25.0)
        s_plan = np.concatenate([[0.0], np.cumsum((v_plan[1:] + v_plan[:-1]) / 2.0)])
        yield EgoState(t, v, a), PvInfo(gap, v_pv, a_pv, PvPlan(t_plan, 1.0, s_plan, v_plan)), limits


class OsqpOnce:
    """OSQP with the constant P, A = [G; I] set up once; per state only q and l/u change."""

    def __init__(self, prob: dict[str, np.ndarray]) -> None:
        nz = prob["P"].shape[0]
        self.A = sparse.vstack([sparse.csc_matrix(prob["G"]), sparse.identity(nz)], format="csc")
        self.l = np.concatenate([np.full(prob["G"].shape[0], -np.inf), prob["x_l"]])
        self.solver = osqp.OSQP()
        self.solver.setup(sparse.csc_matrix(np.triu(prob["P"])), prob["c"], self.A, self.l,
                          np.concatenate([prob["h"], prob["x_u"]]), verbose=False,
                          eps_abs=1e-6, eps_rel=1e-6, polishing=True)

    def solve(self, prob: dict[str, np.ndarray]) -> tuple[np.ndarray | None, float]:
        u = np.concatenate([prob["h"], prob["x_u"]])
        t0 = time.perf_counter()
        self.solver.update(q=prob["c"], u=u)
        res = self.solver.solve()
        dt = time.perf_counter() - t0
        return (res.x if res.info.status_val in (1, 2) else None), dt


def solve_qpsolvers(prob: dict[str, np.ndarray], solver: str) -> tuple[np.ndarray | None, float]:
    t0 = time.perf_counter()
    x = qpsolvers.solve_qp(prob["P"], prob["c"], prob["G"], prob["h"], lb=prob["x_l"],
                           ub=prob["x_u"], solver=solver)
    return x, time.perf_counter() - t0


def run_variant(cfg: ControllersConfig, variant: str, n: int, seed: int) -> dict[str, dict]:
    p = cfg.mpc_c if variant == "c" else cfg.mpc_u
    dense = MpcController(cfg, variant, dt_s=PLANNER_DT_S)
    cfg_sparse = dataclasses.replace(cfg, **{f"mpc_{variant}": dataclasses.replace(p, backend="sparse")})
    sparse_ctl = MpcController(cfg_sparse, variant, dt_s=PLANNER_DT_S)
    results = {name: {"t": [], "cpu": [], "du": 0.0, "fail": 0}
               for name in ("piqp dense", "piqp sparse", "step dense", "osqp", "daqp/qpsolvers")}
    osqp_once = None
    for ego, pv, limits in random_states(n, seed, p.headway_s):
        dense.reset()
        sparse_ctl.reset()
        c0, t0 = time.thread_time(), time.perf_counter()
        cmd = dense.step(ego, pv, limits)
        results["step dense"]["t"].append(time.perf_counter() - t0)
        results["step dense"]["cpu"].append(time.thread_time() - c0)
        results["piqp dense"]["cpu"].append(results["step dense"]["cpu"][-1])
        results["piqp dense"]["t"].append(cmd.solve_time_s)
        results["piqp dense"]["fail"] += cmd.solver_status != "PIQP_SOLVED"
        if cmd.mode != dense.mode:
            raise RuntimeError(f"MPC-{variant.upper()} fell back ({cmd.flags!r}): states are not fresh")
        prob = dense.qp.problem()
        u0 = cmd.a_d_mps2
        c0 = time.thread_time()
        cmd_s = sparse_ctl.step(ego, pv, limits)
        results["piqp sparse"]["cpu"].append(time.thread_time() - c0)
        results["piqp sparse"]["t"].append(cmd_s.solve_time_s)
        results["piqp sparse"]["fail"] += cmd_s.solver_status != "PIQP_SOLVED"
        results["piqp sparse"]["du"] = max(results["piqp sparse"]["du"], abs(cmd_s.a_d_mps2 - u0))
        if osqp_once is None:
            osqp_once = OsqpOnce(prob)
        for name, call in (("osqp", lambda: osqp_once.solve(prob)),
                           ("daqp/qpsolvers", lambda: solve_qpsolvers(prob, "daqp"))):
            c0 = time.thread_time()
            x, dt = call()
            results[name]["cpu"].append(time.thread_time() - c0)
            results[name]["t"].append(dt)
            if x is None:
                results[name]["fail"] += 1
            else:
                results[name]["du"] = max(results[name]["du"], abs(x[0] - u0))
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--states", type=int, default=10_000, help="random feasible states per variant (default %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random states (default %(default)s)")
    args = ap.parse_args()
    cfg = ControllersConfig()
    gc.disable()
    print(f"{args.states} random feasible states per variant; paper: Gurobi {PAPER_GUROBI_MEAN_MS} ms mean")
    print(f"{'variant':8} {'solver':16} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'mean ms':>8} "
          f"{'vs paper':>9} {'cpu p99':>8} {'max|du0|':>9} {'failed':>6}")
    for variant in ("u", "c"):
        res = run_variant(cfg, variant, args.states, args.seed)
        for name, r in res.items():
            t = np.asarray(r["t"]) * 1e3
            p50, p99 = np.percentile(t, [50, 99])
            cpu99 = np.percentile(np.asarray(r["cpu"]) * 1e3, 99)
            du = "-" if name in ("piqp dense", "step dense") else f"{r['du']:.1e}"
            print(f"MPC-{variant.upper():4} {name:16} {p50:8.3f} {p99:8.3f} {t.max():8.3f} {t.mean():8.3f} "
                  f"{PAPER_GUROBI_MEAN_MS / t.mean():8.1f}x {cpu99:8.3f} {du:>9} {r['fail']:6d}")


if __name__ == "__main__":
    main()
