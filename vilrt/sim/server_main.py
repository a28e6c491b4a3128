"""``vilrt sim-server``: the simulation server as a program (real time, at ``rate_hz``).

    vilrt sim-server [--world drive_cycle|sumo] [--cycle us06|udds] [--track NAME] [--host H] [--port P]
                     [--duration-s T] [--until-finished] [--record runs/traffic.npz]
                     [--num-cavs 5 --cav-controller mpc_c]

``--track NAME`` serves a surveyed track (``etc/tracks/NAME`` or a track directory's path, as
``vilrt start --track``); without it the waypoint map of ``sim_server.toml`` (the paper's stadium).
A track that cannot be loaded exits 2 with the reason.

``main(argv, params)`` takes the already-loaded :class:`SimServerParams` (the lead's config
loader builds it from ``etc/sim_server.toml``); the flags override single keys.  SIGINT/SIGTERM
stop the server cleanly; on exit the virtual-vehicle record is saved (``record_path``) and the
drop counters are printed.  ``build_world`` is the embeddable part for ``vilrt start``.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import sys
import time

from vilrt.control.following_params import ControllersConfig
from vilrt.sim.drive_cycle import DriveCycleWorld
from vilrt.sim.params import SimServerParams
from vilrt.sim.server import SimServer
from vilrt.sim.vehicle_controller import ControllerFactory
from vilrt.track import Track, experiment_track


def build_world(params: SimServerParams, track: Track, controller_factory: ControllerFactory | None = None,
                drivers: ControllersConfig | None = None):
    """The configured world: ``drive_cycle`` or ``sumo`` (libsumo, one per process). ``drivers``:
    the ``ControllersConfig`` of the SUMO ring's vilrt W99 drivers (None: the defaults)."""
    if params.world == "drive_cycle":
        return DriveCycleWorld(params.drive_cycle, track)
    if params.world == "sumo":
        from vilrt.sim.sumo_world import SumoWorld

        return SumoWorld(params.sumo, track, controller_factory, drivers=drivers)
    raise ValueError(f"world must be 'drive_cycle' or 'sumo', not {params.world!r}")


def cav_controller_factory(kind: str, params: SimServerParams, cfg=None) -> ControllerFactory:
    """Controllers for the simulated CAVs from vilrt's own control library (``vilrt.control``),
    with ``cfg`` (a ``ControllersConfig``: the run's controllers.toml; None: the defaults). Their
    control period is the SUMO world's step ``params.sumo.dt_s`` (one call per step)."""
    from vilrt.sim.control_adapter import control_library_factory

    return control_library_factory(kind, cfg, dt_s=params.sumo.dt_s)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="vilrt sim-server", description=__doc__.split("\n")[0])
    ap.add_argument("--world", choices=["drive_cycle", "sumo"])
    ap.add_argument("--cycle", choices=["us06", "udds"])
    ap.add_argument("--track", default="", help="surveyed track: etc/tracks/NAME or a track directory "
                    "(default: the waypoint map of sim_server.toml, the paper's stadium)")
    ap.add_argument("--host")
    ap.add_argument("--port", type=int)
    ap.add_argument("--duration-s", type=float, default=None, help="stop after this long (default: run until stopped)")
    ap.add_argument("--until-finished", action="store_true", help="stop when the world's scenario is complete")
    ap.add_argument("--record", help="save the virtual-vehicle record (.npz) here on exit")
    ap.add_argument("--num-cavs", type=int, help="SUMO world: simulated CAVs ahead of the ego (paper MPC-C: 5)")
    ap.add_argument("--cav-controller", default="mpc_c", help="vilrt.control kind for the CAVs (default mpc_c)")
    return ap


def apply_overrides(params: SimServerParams, args: argparse.Namespace) -> SimServerParams:
    top = {k: v for k, v in (("world", args.world), ("host", args.host), ("port", args.port),
                             ("record_path", args.record)) if v is not None}
    params = dataclasses.replace(params, **top)
    if args.cycle is not None:
        params = dataclasses.replace(params, drive_cycle=dataclasses.replace(params.drive_cycle, cycle=args.cycle))
    if args.num_cavs is not None:
        params = dataclasses.replace(params, sumo=dataclasses.replace(params.sumo, num_cavs=args.num_cavs))
    return params


def main(argv: list[str] | None = None, params: SimServerParams | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    params = apply_overrides(params or SimServerParams(), args)
    try:
        track = experiment_track(args.track, waypoints_csv=params.waypoints_csv)
    except (OSError, ValueError) as exc:
        print(f"vilrt sim-server: cannot load the track {args.track or params.waypoints_csv!r}: {exc}", file=sys.stderr)
        return 2
    factory = cav_controller_factory(args.cav_controller, params) if params.world == "sumo" and params.sumo.num_cavs else None
    world = build_world(params, track, factory)
    server = SimServer(params, world, track)
    stopping = False

    def _stop(_signum, _frame):
        nonlocal stopping
        stopping = True

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    t_end = None if args.duration_s is None else time.monotonic() + args.duration_s
    print(f"vilrt sim-server: {params.world} world on {server.address[0]}:{server.address[1]}", flush=True)
    try:
        server.run(stop=lambda: stopping or (t_end is not None and time.monotonic() >= t_end),
                   stop_when_finished=args.until_finished)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if params.record_path:
            server.recorder.save(params.record_path)
        drops = {k: v for k, v in server.drop_counts().items() if v}
        print(f"vilrt sim-server: {server.steps} steps, {len(server.recorder)} records, "
              f"overruns {server.overruns}, drops {drops or 'none'}", flush=True)
        server.close()
        if hasattr(world, "close"):
            world.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
