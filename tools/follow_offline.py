#!/usr/bin/env python3
"""A car-following controller behind the paper's modified drive-cycle PV, offline: the planner's
closed loop on the paper's lag model (``vilrt.control.closed_loop``) with the track's speed zones
as the planner sees them (``Track.limits_ahead``), no stack, ~1-3 s of CPU per pass. For testing
hypotheses about the bench's headways and gaps (docs/fidelity.md) before a lock-step run.

    .venv/bin/python tools/follow_offline.py [--controller mpc_c] [--cycle us06] [--vehicle icev]
                                             [--trace FROM_M TO_M] [--set controllers.KEY=VALUE ...]

Scored over the paper's pass of the modified cycle (``vilrt.campaign.paper.PAPER_CYCLE_END_S``,
the distance the PV drives by then), as ``tools/fidelity.py`` scores the bench: average headway
(gap / v over samples with v >= the report's moving threshold), mean / max / min gap, travel
time, then headway and gap per track segment. MPC-C gets the PV's exact plan (the paper's
drive-cycle PV communicates its future positions). ``--trace`` prints the ego and the PV every
second while the ego is between two distances from its start. The controllers read
etc/controllers.toml (the bench's parameters); `--set` overrides its keys as `vilrt start --set`
does (e.g. `--set controllers.speed_limit.mpc_anticipation_s=1.375`, the MPC's speed bound before
stop 26), so a variant is one command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vilrt.analysis.report.metrics import MOVING_MPS  # noqa: E402
from vilrt.campaign.paper import PAPER_CYCLE_END_S  # noqa: E402
from vilrt.config import ConfigError, RuntimeConfig, load_etc, load_runtime, use_runtime  # noqa: E402
from vilrt.control.closed_loop import DT_S, run  # noqa: E402
from vilrt.control.controllers import build_controller  # noqa: E402
from vilrt.control.following_params import ControllersConfig  # noqa: E402
from vilrt.control.interface import SpeedLimitAhead  # noqa: E402
from vilrt.formatting import doc_summary  # noqa: E402
from vilrt.sim.drive_cycle import modified_cycle  # noqa: E402
from vilrt.sim.params import DriveCycleParams  # noqa: E402
from vilrt.track import experiment_track  # noqa: E402

SEGMENTS_M = ((700, 900), (1400, 1600), (1700, 1900), (2400, 2800), (3000, 3230))  # track positions


def follow(controller: str, cycle: str, vehicle: str, cfg: ControllersConfig | None = None):
    """(trace, pass distance [m], start position [m], PV trajectory t, s_rear, v) of one pass."""
    track = experiment_track()
    start = RuntimeConfig().experiment.start_s_m
    p = DriveCycleParams(cycle=cycle)
    t, s, v, a = modified_cycle(p, track, start + p.vehicle_length_m + p.start_gap_m)
    rear = s - p.vehicle_length_m - start  # in the loop's frame: the ego starts at 0
    end_s = PAPER_CYCLE_END_S[(cycle, vehicle)]
    pass_m = float(np.interp(end_s, t, s) - s[0])

    def pv(tt: float) -> tuple[float, float, float]:
        return float(np.interp(tt, t, rear)), float(np.interp(tt, t, v)), float(np.interp(tt, t, a))

    def limits(s_ego: float) -> SpeedLimitAhead:
        return SpeedLimitAhead(*track.limits_ahead(start + s_ego))

    ctl = build_controller(cfg or ControllersConfig(), controller, dt_s=DT_S)
    trace = run(ctl, t[-1], pv=pv, limits=limits, connected=controller == "mpc_c", stop_at_s_m=pass_m)
    return trace, pass_m, start, (t, rear, v), track.lap_length_m


def controllers_config(overrides: list[str]) -> ControllersConfig:
    """etc/controllers.toml with `--set` overrides applied (ConfigError on a bad one)."""
    use_runtime(load_runtime(None, tuple(overrides)))
    return load_etc(ControllersConfig, "controllers.toml")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--controller", default="mpc_c", choices=("mpc_u", "mpc_c", "idm", "w99"),
                    help="the car-following controller (default %(default)s)")
    ap.add_argument("--cycle", default="us06", choices=("us06", "udds"), help="the PV's modified drive cycle (default %(default)s)")
    ap.add_argument("--vehicle", default="icev", choices=("icev", "ev"),
                    help="the vehicle whose paper pass is scored: the cycle's end for it (US06: ICEV 572 s, EV 527 s) "
                         "sets the pass; the lag model is the same (default %(default)s)")
    ap.add_argument("--trace", nargs=2, type=float, metavar=("FROM_M", "TO_M"),
                    help="also print the ego and the PV once a second while the ego is between these distances [m]")
    ap.add_argument("--set", action="append", default=[], metavar="controllers.KEY=VALUE",
                    help="override a controllers.toml key, as vilrt start --set does (repeatable)")
    args = ap.parse_args(argv)
    if others := [o for o in args.set if not o.startswith("controllers.")]:
        ap.error(f"--set {others[0]!r}: only controllers.KEY=VALUE applies offline (no stack, no simulation server)")
    if args.trace and not args.trace[0] < args.trace[1]:
        ap.error(f"--trace FROM_M TO_M: FROM_M must be below TO_M, got {args.trace[0]:g} {args.trace[1]:g}")
    try:
        cfg = controllers_config(args.set)
    except ConfigError as exc:
        print(f"follow_offline: {exc}", file=sys.stderr)
        return 2
    trace, pass_m, start, (t_pv, s_pv, v_pv), lap = follow(args.controller, args.cycle, args.vehicle, cfg)
    s, v, g = trace.arr("s"), trace.arr("v"), trace.arr("gap")
    moving = v >= MOVING_MPS
    print(f"{args.controller} behind the modified {args.cycle} ({args.vehicle} pass, {pass_m:.0f} m): "
          f"travel {trace.t[-1]:.0f} s, headway {np.mean(g[moving] / v[moving]):.2f} s, "
          f"gap mean {g.mean():.1f} / max {g.max():.1f} / min {g.min():.1f} m")
    pos = (start + s) % lap
    print("track position [m]   headway [s]   gap [m]   v [m/s]")
    for lo, hi in SEGMENTS_M:
        k = (pos >= lo) & (pos < hi) & moving
        if k.any():
            print(f"{lo:6.0f}-{hi:<6.0f}        {np.mean(g[k] / v[k]):6.2f}    {g[k].mean():6.1f}    {v[k].mean():6.1f}")
    if args.trace:
        print("t [s]   ego s [m]   ego v   |   PV v   gap [m]")
        for k in np.nonzero((s >= args.trace[0]) & (s <= args.trace[1]))[0][::round(1.0 / DT_S)]:
            print(f"{trace.t[k]:6.1f}   {s[k]:8.1f}   {v[k]:5.2f}   |   {np.interp(trace.t[k], t_pv, v_pv):5.2f}   {g[k]:6.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
