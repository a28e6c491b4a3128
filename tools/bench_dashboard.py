#!/usr/bin/env python3
"""Cost of one dashboard frame, next to `vilrt status`'s process table, in the same run.

Both read the same synthetic instance of the full bench stack (7 processes, every vehicle topic
written; see tests/dash_fixtures.py) on real shared memory and render into an off-screen rich
console of the given size. Reported: wall time per frame (mean, p99) and the CPU share of one
core that a dashboard refreshing at `REFRESH_HZ` takes.

    .venv/bin/python tools/bench_dashboard.py [--frames 400] [--width 120] [--height 40]
"""

from __future__ import annotations

import argparse
import io
import os
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from dash_fixtures import SyntheticInstance  # noqa: E402

from vilrt.formatting import doc_summary  # noqa: E402
from vilrt.msgs.topics import EGO, ENERGY, ESTOP, PLAN, SIM_SERVER, SURROUNDINGS  # noqa: E402
from vilrt.ops.attach import Instance  # noqa: E402
from vilrt.ops.dashboard import REFRESH_HZ, read_snapshot, render  # noqa: E402
from vilrt.ops.status_view import status_view  # noqa: E402
from vilrt.shm.namespace import Namespace  # noqa: E402

BENCH_PROCESSES = (("plant", 100.0), ("lowlevel", 100.0), ("planner", 10.0), ("simlink", 10.0),
                   ("simserver", 10.0), ("obdlogger", 50.0), ("recorder", 10.0))


def timed(frame, frames: int) -> np.ndarray:
    out = np.empty(frames)
    for i in range(frames):
        t0 = time.perf_counter()
        frame()
        out[i] = time.perf_counter() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--frames", type=int, default=400, help="frames rendered of each view (default %(default)s)")
    ap.add_argument("--width", type=int, default=120, help="columns of the off-screen console (default %(default)s)")
    ap.add_argument("--height", type=int, default=40, help="rows of the off-screen console (default %(default)s)")
    args = ap.parse_args()
    ns = Namespace(f"bench-dash-{os.getpid()}")
    synthetic = SyntheticInstance(ns, BENCH_PROCESSES)
    try:
        synthetic.publish(EGO.name, v_mps=12.5, a_mps2=-0.5, valid=1)
        synthetic.publish(SURROUNDINGS.name, fresh=1, has_leader=1, gap_m=25.0, pv_v_mps=11.0)
        synthetic.publish(PLAN.name, controller=b"mpc_u", mode=b"mpc_u", solver_status=b"PIQP_SOLVED", iterations=8)
        synthetic.publish(ENERGY.name, fuel_l=0.25, fuel_rate_lph=1.5)
        synthetic.publish(SIM_SERVER.name, sim_time_s=10.0)
        synthetic.publish(ESTOP.name, latched=0)
        inst = Instance(ns.name)
        console = Console(file=io.StringIO(), width=args.width, height=args.height, force_terminal=True,
                          color_system="truecolor")

        def status_frame():  # what `vilrt status` draws
            console.file.seek(0)
            console.print(status_view(inst, args.width))

        def dashboard_frame():
            console.file.seek(0)
            console.print(render(read_snapshot(inst), console, args.width, args.height))

        rows = []
        for name, frame in (("vilrt status table (baseline)", status_frame), ("dashboard frame", dashboard_frame)):
            timed(frame, 20)  # warm-up: imports, caches
            t = timed(frame, args.frames) * 1e3
            rows.append((name, t.mean(), np.percentile(t, 99), t.mean() * REFRESH_HZ / 10))
        print(f"{args.frames} frames at {args.width}x{args.height}, same run")
        print(f"{'':32s} {'mean ms':>8s} {'p99 ms':>8s} {'CPU % at ' + format(REFRESH_HZ, 'g') + ' Hz':>14s}")
        for name, mean, p99, cpu in rows:
            print(f"{name:32s} {mean:8.2f} {p99:8.2f} {cpu:14.2f}")
        print(f"dashboard / baseline: {rows[1][1] / rows[0][1]:.2f}x")
        inst.close()
    finally:
        synthetic.close()
        ns.remove_all()


if __name__ == "__main__":
    main()
