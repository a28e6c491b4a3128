"""Benchmark of the simulation server and link (prints two tables).

1. Server step cost with the SUMO ring (74 W99 vehicles + 1 ego): the bare ``libsumo``
   simulation step (baseline, same world, same run) against vilrt's full ``SimServer.step``
   (ego placement, SUMO step, leader search, recording, Sim2V + V2V encode and send), with the
   real-time factor dt / step cost.
2. V2Sim -> Sim2V round trip over loopback between two OS processes, for 1 and 16 clients:
   the client sends V2Sim; the server process receives it, steps once all clients reported and
   answers each with Sim2V.  Baseline: a bare UDP ping-pong of the same datagram size between
   the same two processes (no protobuf, no validation, no world).

    PYTHONPATH=. python tools/bench_sim.py [--steps 2000] [--rounds 400]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import select
import socket
import time

import numpy as np

from vilrt.formatting import doc_summary
from vilrt.sim.client import EgoState, SimLinkClient
from vilrt.sim.drive_cycle import DriveCycleWorld
from vilrt.sim.params import DriveCycleParams, SimLinkParams, SimServerParams, SumoWorldParams
from vilrt.sim.server import SimServer
from vilrt.track import Track, TrackParams

TRACK = Track.from_params(TrackParams())


def bench_server_step(steps: int, num_cavs: int = 0) -> list[tuple[str, float, float, float]]:
    """Baseline (bare libsumo step, same world) and full server step; with ``num_cavs`` the
    simulated CAVs ahead of the ego run vilrt.control's MPC-C."""
    import libsumo

    from vilrt.sim.sumo_world import SumoWorld

    factory = None
    if num_cavs:
        from vilrt.sim.control_adapter import control_library_factory

        factory = control_library_factory("mpc_c", dt_s=SumoWorldParams().dt_s)  # the world's step
    world = SumoWorld(SumoWorldParams(num_cavs=num_cavs), TRACK, factory)
    server = SimServer(SimServerParams(port=0, kernel_timestamps=False), world, TRACK)
    client = SimLinkClient(SimLinkParams(server_port=server.address[1], kernel_timestamps=False))
    rows = []
    try:
        now = time.time_ns()
        x, y, h = TRACK.position(100.0)
        client.step(now, EgoState(x, y, 0.0, h))
        select.select([server.udp.sock], [], [], 1.0)
        server.poll(now)
        for _ in range(200):  # warm-up: traffic starts moving
            server.step(now)
        samples = np.empty(steps)
        for k in range(steps):
            t = time.perf_counter_ns()
            libsumo.simulationStep()
            samples[k] = time.perf_counter_ns() - t
        if not num_cavs:
            rows.append(("libsumo.simulationStep (baseline)", *_stats(samples)))
        world._refresh_state()
        for k in range(steps):
            t = time.perf_counter_ns()
            server.step(now + k)
            samples[k] = time.perf_counter_ns() - t
            client.poll(now)  # keep the client's socket drained (outside the timing)
        label = f"SimServer.step (74 incl. {num_cavs} MPC-C CAVs + ego)" if num_cavs else "SimServer.step (74 W99 + ego, 1 client)"
        rows.append((label, *_stats(samples)))
    finally:
        client.close()
        server.close()
        world.close()
    return rows


def _stats(ns: np.ndarray) -> tuple[float, float, float]:
    return float(np.median(ns)) / 1e6, float(np.percentile(ns, 99)) / 1e6, float(ns.mean()) / 1e6


# --- round trip ---------------------------------------------------------------------------------
def _server_process(port_q, stop, n_clients: int) -> None:
    params = SimServerParams(port=0, vehicle_ids=tuple(range(1, n_clients + 1)))  # hosts every client
    server = SimServer(params, DriveCycleWorld(DriveCycleParams(), TRACK), TRACK)
    port_q.put(server.address[1])
    seen = {}
    while not stop.is_set():
        if not select.select([server.udp.sock], [], [], 0.05)[0]:
            continue
        server.poll(time.time_ns())
        if len(server.clients) == n_clients and all(c.echo_t1_ns != seen.get(v) and c.echo_t1_ns
                                                    for v, c in server.clients.items()):
            seen = {v: c.echo_t1_ns for v, c in server.clients.items()}
            server.step(time.time_ns())
    server.close()


def bench_round_trip(n_clients: int, rounds: int) -> tuple[np.ndarray, np.ndarray]:
    """(round trip t3 - t0 [ms], NTP delay Delta t [ms]) per client and round."""
    ctx = mp.get_context("fork")
    port_q, stop = ctx.Queue(), ctx.Event()
    proc = ctx.Process(target=_server_process, args=(port_q, stop, n_clients))
    proc.start()
    port = port_q.get(timeout=10)
    clients = [SimLinkClient(SimLinkParams(server_port=port, vehicle_id=i + 1)) for i in range(n_clients)]
    rtt, ntp = [], []
    try:
        for r in range(rounds + 20):
            sent_at = {}
            for i, c in enumerate(clients):
                x, y, h = TRACK.position(100.0 + 10 * i)
                before = c.received_sim2v
                sent_at[c.vehicle_id] = (time.time_ns(), before)
                c.step(sent_at[c.vehicle_id][0], EgoState(x, y, 0.0, h))
            pending = set(range(n_clients))
            deadline = time.monotonic() + 1.0
            while pending and time.monotonic() < deadline:
                ready = select.select([clients[i].udp.sock for i in pending], [], [], 0.2)[0]
                for i in list(pending):
                    c = clients[i]
                    if c.udp.sock in ready:
                        c.poll(time.time_ns())
                        if c.received_sim2v > sent_at[c.vehicle_id][1]:
                            pending.discard(i)
                            if r >= 20 and c.clock.synced:  # after warm-up (subscriptions done)
                                rtt.append((c._last_sim2v_ns - sent_at[c.vehicle_id][0]) / 1e6)
                                ntp.append(c.clock.delay_ns / 1e6)
    finally:
        for c in clients:
            c.close()
        stop.set()
        proc.join(5)
    return np.array(rtt), np.array(ntp)


def _echo_process(port_q, stop) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port_q.put(sock.getsockname()[1])
    while not stop.is_set():
        if select.select([sock], [], [], 0.05)[0]:
            data, addr = sock.recvfrom(2048)
            sock.sendto(data, addr)
    sock.close()


def bench_raw_echo(rounds: int, size: int) -> np.ndarray:
    ctx = mp.get_context("fork")
    port_q, stop = ctx.Queue(), ctx.Event()
    proc = ctx.Process(target=_echo_process, args=(port_q, stop))
    proc.start()
    addr = ("127.0.0.1", port_q.get(timeout=10))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    payload = b"\x43" * size
    out = []
    try:
        for r in range(rounds + 20):
            t = time.perf_counter_ns()
            sock.sendto(payload, addr)
            if select.select([sock], [], [], 1.0)[0]:
                sock.recvfrom(2048)
                if r >= 20:
                    out.append((time.perf_counter_ns() - t) / 1e6)
    finally:
        sock.close()
        stop.set()
        proc.join(5)
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=doc_summary(__doc__))
    ap.add_argument("--steps", type=int, default=2000, help="server steps timed on the SUMO ring (default %(default)s)")
    ap.add_argument("--rounds", type=int, default=400, help="round trips timed per client count (default %(default)s)")
    args = ap.parse_args()

    print("\nServer step cost, SUMO ring of 74 W99 vehicles + 1 ego, dt = 0.1 s")
    print(f"| {'what':46s} | p50 [ms] | p99 [ms] | mean [ms] | real-time factor |")
    print(f"|{'-' * 48}|----------|----------|-----------|------------------|")
    for name, p50, p99, mean in bench_server_step(args.steps) + bench_server_step(args.steps // 4, num_cavs=5):
        print(f"| {name:46s} | {p50:8.3f} | {p99:8.3f} | {mean:9.3f} | {100.0 / mean:14.0f}x |")

    print("\nV2Sim -> Sim2V round trip on loopback (two OS processes)")
    print(f"| {'what':46s} | clients | p50 [ms] | p99 [ms] | NTP delay p50 [ms] |")
    print(f"|{'-' * 48}|---------|----------|----------|--------------------|")
    echo = bench_raw_echo(args.rounds, 120)
    print(f"| {'bare UDP ping-pong, 120 B (baseline)':46s} | {1:7d} | {np.median(echo):8.3f} | "
          f"{np.percentile(echo, 99):8.3f} | {'-':>18s} |")
    for n in (1, 16):
        rtt, ntp = bench_round_trip(n, args.rounds)
        print(f"| {'vilrt V2Sim -> server step -> Sim2V':46s} | {n:7d} | {np.median(rtt):8.3f} | "
              f"{np.percentile(rtt, 99):8.3f} | {np.median(ntp):18.3f} |")


if __name__ == "__main__":
    main()
