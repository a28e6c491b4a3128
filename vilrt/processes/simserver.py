"""simserver (bench): the simulation server embedded in `vilrt start` (`vilrt.sim.server`), stepping
at the process's rate in the stack table (not `sim_server.toml`'s `rate_hz` / `dt_s`: those are the
stand-alone `vilrt sim-server`'s); the simulated CAVs' controllers run at that period too.

The world comes from the experiment's scenario: `us06` / `udds` -> the modified drive-cycle PV,
`microsim` -> the SUMO ring of 74 W99 vehicles (with the MPC-C string of simulated CAVs when the
ego runs MPC-C: `sumo.num_cavs` of them, the paper's 5 when it is 0). `finished` on `sim.server`
says the scenario is over (the ego drove its pass of a drive cycle, or its `laps`); the supervisor
then stops the instance. Each cycle it receives the clients' datagrams, steps the world and broadcasts.
In lock-step runs it is stepped by the simulated clock; the virtual-vehicle record of the run
is saved to `<run_dir>/traffic.npz` when it stops; every step's vehicles are also published on
`sim.world` (for the Foxglove scene). It binds a free UDP port and publishes it on
`sim.server`; the simlink of the same instance connects there.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from vilrt.config import load_etc
from vilrt.control.following_params import ControllersConfig
from vilrt.core.runner import ProcessContext
from vilrt.msgs.topics import WORLD_MAX_VEHICLES
from vilrt.sim.params import SimServerParams
from vilrt.sim.server import SimServer
from vilrt.sim.server_main import build_world, cav_controller_factory
from vilrt.track import experiment_track

PAPER_MPC_C_CAVS = 5  # paper: a string of 5 simulated CAVs ahead of the ego in the MPC-C microsimulation


def server_params(ctx: ProcessContext) -> SimServerParams:
    params = load_etc(SimServerParams, "sim_server.toml").at_rate(ctx.process.rate_hz)
    exp = ctx.runtime.experiment
    if exp.scenario == "microsim":
        cavs = (params.sumo.num_cavs or PAPER_MPC_C_CAVS) if exp.controller == "mpc_c" else 0
        params = dataclasses.replace(params, world="sumo", sumo=dataclasses.replace(params.sumo, num_cavs=cavs))
    else:
        params = dataclasses.replace(params, world="drive_cycle",
                                     drive_cycle=dataclasses.replace(params.drive_cycle, cycle=exp.scenario))
    if ctx.runtime.clock.mode == "lockstep":
        params = dataclasses.replace(params, kernel_timestamps=False)
    # embedded: a free port of its own, published on sim.server for the simlink, so that parallel
    # instances never share a server
    return dataclasses.replace(params, port=0)


class SimServerProcess:
    def __init__(self, ctx: ProcessContext):
        self.log = ctx.log
        self.params = params = server_params(ctx)
        track = experiment_track(ctx.runtime.experiment.track)
        controllers = load_etc(ControllersConfig, "controllers.toml") if params.world == "sumo" else None
        factory = (cav_controller_factory("mpc_c", params, controllers)
                   if controllers is not None and params.sumo.num_cavs else None)
        self.world = build_world(params, track, factory, drivers=controllers)
        self.server = SimServer(params, self.world, track)
        self.out = ctx.writer("sim.server")
        self.world_out = ctx.writer("sim.world")
        self.record_path = ctx.run_dir / "traffic.npz"

    def __call__(self, now_ns: int) -> None:
        server = self.server
        t = time.time_ns() if self.params.kernel_timestamps else now_ns
        server.poll(t)
        server.step(t)
        r = self.out.record
        r["t_ns"] = now_ns
        r["port"] = server.address[1]
        r["sim_time_s"], r["steps"], r["clients"] = self.world.time_s, server.steps, len(server.clients)
        r["finished"], r["drops"], r["overruns"] = self.world.finished, sum(server.drop_counts().values()), server.overruns
        self.out.publish()
        self._publish_world(now_ns)

    def _publish_world(self, now_ns: int) -> None:
        ids, s_m, v_mps, _ = self.world.snapshot()
        n = min(len(ids), WORLD_MAX_VEHICLES)
        w = self.world_out.record
        w["t_ns"], w["sim_time_s"], w["count"] = now_ns, self.world.time_s, len(ids)
        w["vehicle_id"][:n], w["s_m"][:n], w["v_mps"][:n] = ids[:n], s_m[:n], v_mps[:n]
        w["vehicle_id"][n:], w["s_m"][n:], w["v_mps"][n:] = -1, np.nan, np.nan
        self.world_out.publish()

    def close(self) -> None:
        drops = {k: v for k, v in self.server.drop_counts().items() if v}
        self.log.info("%d steps, %d clients timed out, datagrams dropped: %s", self.server.steps,
                      self.server.timed_out_clients, drops or "none")
        if hasattr(self.world, "teleports"):  # the SUMO world
            self.log.info("SUMO world: %d collisions, %d teleports", self.world.collisions, self.world.teleports)
        self.server.recorder.save(self.record_path)
        self.server.close()
        close_world = getattr(self.world, "close", None)
        if close_world is not None:
            close_world()


def simserver(ctx: ProcessContext) -> SimServerProcess:
    return SimServerProcess(ctx)
