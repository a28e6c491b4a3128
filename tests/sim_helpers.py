"""Shared helpers of the tests/test_sim_*.py files."""

from __future__ import annotations

import select
from pathlib import Path

from vilrt.sim.client import EgoState, SimLinkClient
from vilrt.sim.params import SimLinkParams, SimServerParams
from vilrt.sim.server import SimServer
from vilrt.track import Track, TrackParams

NS = 1_000_000_000
T0 = 1_700_000_000 * NS  # lock-step clock of the link tests
DT = NS // 10
EGO_START_S = 100.0


def shared_dir() -> Path:
    """The project's shared/ folder (reference data), found by walking up from this file."""
    for parent in Path(__file__).resolve().parents:
        if (parent / "shared" / "data").is_dir():
            return parent / "shared"
    raise FileNotFoundError("no shared/ folder above the tests")


def ego_at(track: Track, s_m: float, v_mps: float) -> EgoState:
    x, y, heading = track.position(s_m)
    return EgoState(x, y, v_mps, heading)


def lockstep_pair(world_factory, n_clients: int = 1, server_overrides: dict | None = None, **client_overrides):
    """A server on an ephemeral port hosting vehicles 1..n_clients and ``n_clients`` clients with
    those ids, all on a simulated clock."""
    track = Track.from_params(TrackParams())
    server_params = SimServerParams(port=0, kernel_timestamps=False, vehicle_ids=tuple(range(1, n_clients + 1)),
                                    **(server_overrides or {}))
    server = SimServer(server_params, world_factory(track), track)
    port = server.address[1]
    clients = [SimLinkClient(SimLinkParams(server_port=port, vehicle_id=i + 1, kernel_timestamps=False,
                                           **client_overrides)) for i in range(n_clients)]
    return track, server, clients


def settle(*endpoints, timeout_s=0.5):
    """Wait until an endpoint's socket is readable (loopback delivery), never longer than timeout_s."""
    select.select([e.udp.sock for e in endpoints], [], [], timeout_s)


def run_steps(track, server, clients, k0, n, speeds=None):
    """n lock-step periods: clients send, server receives and steps, clients receive."""
    for k in range(k0, k0 + n):
        now = T0 + k * DT
        for i, c in enumerate(clients):
            s = EGO_START_S - 30.0 * i
            c.step(now, ego_at(track, s, 0.0 if speeds is None else speeds[i]))
        settle(server)
        server.poll(now)
        server.step(now)
        settle(*clients)
        for c in clients:
            c.poll(now)
    return T0 + (k0 + n - 1) * DT
