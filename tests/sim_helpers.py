"""Shared helpers of the tests/test_sim_*.py files."""

from __future__ import annotations

from pathlib import Path

from vilrt.sim.client import EgoState, SimLinkClient
from vilrt.sim.params import SimLinkParams, SimServerParams
from vilrt.sim.server import SimServer
from vilrt.track import Track, TrackParams

NS = 1_000_000_000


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
