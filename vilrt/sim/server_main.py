"""``vilrt sim-server``: the simulation server as a program (real time, at ``rate_hz``).

    vilrt sim-server [--config etc/sim_server.toml] [--world drive_cycle|sumo] [--cycle us06|udds] [--track NAME]
                     [--host H] [--port P] [--duration S] [--until-finished] [--record runs/traffic.npz]
                     [--num-cavs 5 --cav-controller mpc-c]

``--config`` is the server's parameter file (default: the packaged ``sim_server.toml``); its
directory is the run's config directory (waypoint map, controllers), and the flags override
single keys. ``--track NAME`` serves a surveyed track (``etc/tracks/NAME`` or a track directory's
path, as ``vilrt start --track``); without it the waypoint map of ``sim_server.toml`` (the paper's
stadium). ``--cav-controller`` takes the spellings ``vilrt start --controller`` takes.

SIGINT/SIGTERM stop the server cleanly; on exit the virtual-vehicle record is saved
(``record_path``) and the drop counters are printed. Exit 2, one line on stderr, for a bad flag, a
bad config file, a track that cannot be loaded, a world the parameters cannot build, a host that
does not resolve or a record path that cannot be written (tried before the server starts); exit 1
when the address cannot be bound (the port taken). ``build_world`` is the embeddable part for
``vilrt start``.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import socket
import sys
import time
from pathlib import Path

from vilrt.argtypes import port, seconds, whole
from vilrt.config import ETC_DIR, ConfigError, load, use_etc_dir
from vilrt.control.following_params import CONTROLLER_SPELLINGS, ControllersConfig, controller_kind
from vilrt.formatting import doc_summary
from vilrt.output_paths import output_problem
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
    ap = argparse.ArgumentParser(prog="vilrt sim-server", description=doc_summary(__doc__))
    ap.add_argument("--config", type=Path, default=ETC_DIR / "sim_server.toml",
                    help="the server's parameter file (default: the packaged sim_server.toml); the flags override its keys")
    ap.add_argument("--world", choices=["drive_cycle", "sumo"], help="the modified drive cycle or the SUMO ring")
    ap.add_argument("--cycle", choices=["us06", "udds"], help="drive-cycle world: the PV's cycle")
    ap.add_argument("--track", default="", help="surveyed track: etc/tracks/NAME or a track directory "
                    "(default: the waypoint map of sim_server.toml, the paper's stadium)")
    ap.add_argument("--host", help="address to listen on (default: sim_server.toml's host)")
    ap.add_argument("--port", type=port, help="UDP port to listen on, 0..65535 (default: sim_server.toml's port)")
    ap.add_argument("--duration", dest="duration_s", type=seconds, default=None,
                    help="stop after S seconds, or 30m, 1h (default: run until stopped)")
    ap.add_argument("--duration-s", dest="duration_s", type=seconds, help=argparse.SUPPRESS)  # its old name
    ap.add_argument("--until-finished", action="store_true", help="stop when the world's scenario is complete")
    ap.add_argument("--record", help="save the virtual-vehicle record (.npz) here on exit")
    ap.add_argument("--num-cavs", type=whole(0, "CAVs"), help="SUMO world: simulated CAVs ahead of the ego (paper MPC-C: 5)")
    ap.add_argument("--cav-controller", choices=CONTROLLER_SPELLINGS, default="mpc_c",
                    help="controller of the simulated CAVs, as `vilrt start --controller` (default %(default)s)")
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


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    use_etc_dir(args.config.resolve().parent)  # its waypoint map and controllers: next to it, else packaged
    try:
        params = apply_overrides(load(SimServerParams, args.config), args)
    except ConfigError as exc:
        return _refuse(f"config error: {exc}")
    if params.record_path and (problem := output_problem(params.record_path)):
        return _refuse(problem)
    try:
        track = experiment_track(args.track, waypoints_csv=params.waypoints_csv)
    except (OSError, ValueError) as exc:
        return _refuse(f"cannot load the track {args.track or params.waypoints_csv!r}: {exc}")
    try:
        socket.getaddrinfo(params.host, params.port, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        return _refuse(f"cannot resolve the host {params.host!r}: {exc}")
    try:
        factory = (cav_controller_factory(controller_kind(args.cav_controller), params)
                   if params.world == "sumo" and params.sumo.num_cavs else None)
        world = build_world(params, track, factory)
    except ValueError as exc:
        return _refuse(str(exc))
    try:
        server = SimServer(params, world, track)
    except OSError as exc:
        if hasattr(world, "close"):
            world.close()
        print(f"vilrt sim-server: cannot listen on {params.host}:{params.port}: {exc.strerror or exc}", file=sys.stderr)
        return 1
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
            Path(params.record_path).parent.mkdir(parents=True, exist_ok=True)
            server.recorder.save(params.record_path)
        drops = {k: v for k, v in server.drop_counts().items() if v}
        print(f"vilrt sim-server: {server.steps} steps, {len(server.recorder)} records, "
              f"overruns {server.overruns}, drops {drops or 'none'}", flush=True)
        server.close()
        if hasattr(world, "close"):
            world.close()
    return 0


def _refuse(problem: str) -> int:
    """A bad flag, config or input: one line on stderr, exit 2."""
    print(f"vilrt sim-server: {problem}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
