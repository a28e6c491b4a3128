"""A ring run: the simulation server alone, its SUMO ring of 74 vehicles with `sim_server.sumo.num_cavs`
of them driven by vilrt's controllers (`experiment.controller`, e.g. MPC-U or MPC-C, with
controllers.toml), spread evenly over the ring or as one string (`sumo.cav_placement`; "spread"
when it is the embedded default "ahead_of_ego"); no ego stack, stepped as fast as the CPU allows.

    python -m vilrt.campaign.ring_road --run-dir D --duration S [--config F] [--set KEY=VALUE ...]

Writes `traffic.npz` (every vehicle, every step) and `ring_metrics.json` (`vilrt.campaign.penetration`)
into the run directory. SIGTERM/SIGINT stop it early (exit 1, nothing written); a bad config
exits 2 with the file and key.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
from pathlib import Path

from vilrt.config import ConfigError, RuntimeConfig, find_config, load_etc, load_runtime, use_runtime
from vilrt.formatting import doc_summary
from vilrt.sim.params import SimServerParams

NS = 1_000_000_000


def ring_setup(runtime: RuntimeConfig):
    """(server params, CAV controller config, vehicle config) of a ring run of `runtime`, with
    its overrides; ConfigError when a file or key is bad."""
    from vilrt.control.following_params import ControllersConfig
    from vilrt.plant.vehicle import EvConfig, IcevConfig

    use_runtime(runtime)
    params = load_etc(SimServerParams, "sim_server.toml")
    placement = "spread" if params.sumo.cav_placement == "ahead_of_ego" else params.sumo.cav_placement  # no ego here
    params = dataclasses.replace(params, world="sumo", kernel_timestamps=False, port=0,
                                 sumo=dataclasses.replace(params.sumo, cav_placement=placement))
    from vilrt.sim.sumo_world import CAV_PLACEMENTS

    if placement not in CAV_PLACEMENTS:
        raise ConfigError(find_config("sim_server.toml"), "sumo.cav_placement", f"one of {', '.join(CAV_PLACEMENTS)}",
                          repr(placement))
    if not 0 <= params.sumo.num_cavs <= params.sumo.num_vehicles:
        raise ConfigError(find_config("sim_server.toml"), "sumo.num_cavs", f"an integer in [0, {params.sumo.num_vehicles}]",
                          str(params.sumo.num_cavs))
    vehicle = runtime.experiment.vehicle
    vehicle_cfg = load_etc(EvConfig if vehicle == "ev" else IcevConfig, f"vehicles/{vehicle}.toml")
    return params, load_etc(ControllersConfig, "controllers.toml"), vehicle_cfg


def run_ring(runtime: RuntimeConfig, run_dir: Path, duration_s: float, stop) -> bool:
    """Step the ring for `duration_s` simulated seconds (False when stopped early)."""
    from vilrt.campaign.penetration import ring_metrics
    from vilrt.sim.server import SimServer
    from vilrt.sim.server_main import build_world, cav_controller_factory
    from vilrt.track import experiment_track

    params, controllers, vehicle_cfg = ring_setup(runtime)
    track = experiment_track(waypoints_csv=params.waypoints_csv)
    factory = cav_controller_factory(runtime.experiment.controller, params, controllers) if params.sumo.num_cavs else None
    world = build_world(params, track, factory, drivers=controllers)
    server = SimServer(params, world, track)
    try:
        dt_ns = round(params.sumo.dt_s * NS)
        for k in range(round(duration_s / params.sumo.dt_s)):
            if stop():
                return False
            server.step(k * dt_ns)
        cavs = world.cav_wire_ids
        collisions = world.collisions
    finally:
        server.close()
        world.close()
    run_dir.mkdir(parents=True, exist_ok=True)
    server.recorder.save(run_dir / "traffic.npz")
    result = ring_metrics(server.recorder.rows, track.lap_length_m, cavs, vehicle_cfg)
    result |= {"num_cavs": params.sumo.num_cavs, "controller": runtime.experiment.controller,
               "placement": params.sumo.cav_placement,
               "vehicle": runtime.experiment.vehicle, "seed": params.sumo.seed, "collisions": collisions,
               "duration_s": duration_s, "traffic": str(run_dir / "traffic.npz")}
    (run_dir / "ring_metrics.json").write_text(json.dumps(result, indent=1, allow_nan=False))
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vilrt.campaign.ring_road", description=doc_summary(__doc__))
    ap.add_argument("--run-dir", type=Path, required=True, help="where traffic.npz and ring_metrics.json go")
    ap.add_argument("--duration", type=float, required=True, help="simulated seconds")
    ap.add_argument("--config", default=None, help="runtime config (default: etc/vilrt.toml)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override one key of any config file, as vilrt start --set (repeatable)")
    args = ap.parse_args(argv)
    stopping: list[int] = []
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, _frame: stopping.append(signum))
    try:
        runtime = load_runtime(args.config, tuple(args.set))
        return 0 if run_ring(runtime, args.run_dir, args.duration, lambda: bool(stopping)) else 1
    except ConfigError as exc:
        print(f"vilrt: config error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
