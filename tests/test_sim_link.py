"""Client <-> server over real UDP on 127.0.0.1, on a simulated (lock-step) clock."""

from __future__ import annotations

import math
import random

import numpy as np

from sim_helpers import DT, EGO_START_S, NS, T0, ego_at, lockstep_pair, run_steps, settle
from vilrt.sim import vil_pb2
from vilrt.sim.client import EgoState, SimLinkClient
from vilrt.sim.drive_cycle import DriveCycleWorld
from vilrt.sim.framing import DropKind, HeaderStamper, encode
from vilrt.sim.params import DriveCycleParams, SimLinkParams, SimServerParams
from vilrt.sim.server import SimServer


def world_factory(track):
    return DriveCycleWorld(DriveCycleParams(cycle="us06"), track)


def test_subscribe_v2sim_sim2v_v2v_round_trip():
    track, server, (client,) = lockstep_pair(world_factory)
    try:
        now = run_steps(track, server, [client], 0, 3)
        st = client.surroundings(now)
        assert st.subscribed and st.fresh and st.has_leader
        assert st.pv_id == DriveCycleParams().pv_vehicle_id
        # paper: the PV starts d_min = 2.0 m ahead of the ego and stands still for the cycle's first seconds
        assert abs(st.gap_m - 2.0) < 1e-6 and st.pv_speed_mps == 0.0
        assert server.clients[1].s_unwrapped_m == EGO_START_S
        # the PV plan (V2V) arrives: N = 17 future displacements, 1 s apart
        assert st.plan_valid and st.plan_step_s == 1.0 and st.plan_displacement_m.shape == (18,)
        assert st.plan_displacement_m[0] == 0.0 and np.all(np.diff(st.plan_displacement_m) >= 0)
        assert st.plan_velocity_mps.shape == (18,)
        # sequences advance: three Sim2V accepted, nothing dropped anywhere
        assert client.received_sim2v == 3 and client.decoder.total_dropped == 0
        assert server.decoder.total_dropped == 0
    finally:
        client.close(); server.close()


def test_v2v_plans_are_held_for_the_emulated_delay():
    track, server, (client,) = lockstep_pair(world_factory, v2v_delay_s=0.1)
    try:
        run_steps(track, server, [client], 0, 2)
        accepted = server.decoder.accepted
        assert not client.send_plan(T0 + 2 * DT, [0.0, 1.0, float("nan")], [1.0, 1.0, 1.0], 1.0)
        assert not client.send_plan(T0 + 2 * DT, [0.0, 1.0], [1.0, 1.0, 1.0], 1.0)
        assert not client.send_plan(T0 + 2 * DT, np.arange(200.0), np.ones(200), 1.0)  # > one datagram
        assert client.send_plan(T0 + 2 * DT, [0.0, 1.0, 2.0, 3.0], [1.0, 1.0, 1.0, 1.0], 1.0)
        assert client.flush_plans(T0 + 2 * DT + DT // 2) == 0  # 50 ms: still held
        assert client.flush_plans(T0 + 3 * DT) == 1  # 100 ms: sent
        settle(server)
        server.poll(T0 + 3 * DT)
        assert server.decoder.accepted == accepted + 1
        # server side: a plan computed at step k reaches the client one step (100 ms) later
        track, server2, (client2,) = lockstep_pair(world_factory)
        client2.step(T0, ego_at(track, EGO_START_S, 0.0)); settle(server2); server2.poll(T0); server2.step(T0)
        settle(client2); client2.poll(T0)
        assert client2.received_v2v == 0 and client2.received_sim2v == 1
        run_steps(track, server2, [client2], 1, 1)
        assert client2.received_v2v == 1
        client2.close(); server2.close()
    finally:
        client.close(); server.close()


def test_server_extrapolates_the_ego_over_half_the_reported_delay():
    track, server, (client,) = lockstep_pair(world_factory)
    try:
        run_steps(track, server, [client], 0, 2, speeds=[10.0])
        server.clients[1].round_trip_delay_s = 0.04
        server.step(T0 + 2 * DT)
        # paper s+ = s + v dt / 2 with v = 10 m/s, dt = 40 ms -> +0.2 m
        assert abs(server.world._egos[1][0] - (EGO_START_S + 0.2)) < 1e-9
    finally:
        client.close(); server.close()


def test_several_clients_each_get_their_own_sim2v():
    track, server, clients = lockstep_pair(world_factory, n_clients=3)
    try:
        now = run_steps(track, server, clients, 0, 3)
        gaps = [c.surroundings(now).gap_m for c in clients]
        assert all(c.surroundings(now).fresh for c in clients)
        assert abs(gaps[0] - 2.0) < 1e-6
        # clients 2 and 3 stand 30 m and 60 m behind client 1: their leader is the ego ahead
        assert abs(gaps[1] - (30.0 - 4.5)) < 1e-6 and clients[1].state.pv_id == 1
        assert abs(gaps[2] - (30.0 - 4.5)) < 1e-6 and clients[2].state.pv_id == 2
    finally:
        for c in clients:
            c.close()
        server.close()


def test_link_goes_stale_and_resubscribes_when_the_server_returns():
    track, server, (client,) = lockstep_pair(world_factory, stale_after_s=0.5, resubscribe_interval_s=1.0)
    port = server.address[1]
    try:
        run_steps(track, server, [client], 0, 3)
        server.close()
        for k in range(3, 10):  # 0.7 s without Sim2V
            client.step(T0 + k * DT, ego_at(track, EGO_START_S, 0.0))
        st = client.surroundings(T0 + 9 * DT)
        assert not st.fresh and st.age_s > 0.5 and not st.subscribed
        assert abs(st.gap_m - 2.0) < 1e-6  # last data kept for the consumer to judge
        server = SimServer(SimServerParams(port=port, kernel_timestamps=False), world_factory(track), track)
        now = run_steps(track, server, [client], 10, 15)
        assert client.surroundings(now).fresh and client.state.subscribed
        assert 1 in server.clients
    finally:
        client.close(); server.close()


def test_no_subscription_goes_out_before_the_ego_state_is_finite():
    """The estimator is not valid in the first cycles of a real-time start: a subscription then
    would carry a NaN probe, which the server refuses, and the next try would come a whole
    resubscribe interval later (the car would wait ~1 s blind). The first finite state subscribes."""
    track, server, (client,) = lockstep_pair(world_factory, resubscribe_interval_s=1.0)
    nan_ego = EgoState(math.nan, math.nan, math.nan, math.nan)
    try:
        for k in range(3):
            client.step(T0 + k * DT, nan_ego)
            settle(server, timeout_s=0.05)
            server.poll(T0 + k * DT)
            server.step(T0 + k * DT)
        assert server.decoder.total_dropped == 0 and 1 not in server.clients  # nothing was sent
        assert client.invalid_ego_states == 3
        now = run_steps(track, server, [client], 3, 2)  # 0.2 s of a valid state, well within the interval
        st = client.surroundings(now)
        assert st.subscribed and st.fresh and st.has_leader
        assert server.decoder.total_dropped == 0
    finally:
        client.close(); server.close()


def test_server_times_out_a_silent_client():
    track, server, (client,) = lockstep_pair(world_factory)
    try:
        run_steps(track, server, [client], 0, 2)
        server.step(T0 + 10 * NS)
        assert 1 not in server.clients and server.timed_out_clients == 1
    finally:
        client.close(); server.close()


def test_wrong_peer_and_unknown_client_are_counted():
    track, server, (client,) = lockstep_pair(world_factory)
    rogue = SimLinkClient(SimLinkParams(server_port=server.address[1], vehicle_id=1, kernel_timestamps=False))
    stranger = SimLinkClient(SimLinkParams(server_port=server.address[1], vehicle_id=9, kernel_timestamps=False))
    try:
        run_steps(track, server, [client], 0, 2)
        rogue.send_v2sim(T0 + 2 * DT, ego_at(track, 500.0, 3.0))  # vehicle 1, other address
        stranger.send_v2sim(T0 + 2 * DT, ego_at(track, 500.0, 3.0))  # never subscribed
        settle(server)
        server.poll(T0 + 2 * DT)
        assert server.decoder.drops[DropKind.WRONG_PEER] == 1
        assert server.decoder.drops[DropKind.UNKNOWN_CLIENT] == 1
        assert server.clients[1].s_unwrapped_m == EGO_START_S
        # a Sim2V from someone other than the configured server
        msg = vil_pb2.Sim2V(recipient_vehicle_id=1)
        rogue.udp.send(encode(HeaderStamper(3).stamp(msg, T0)), client.udp.address)
        settle(client)
        client.poll(T0 + 2 * DT)
        assert client.decoder.drops[DropKind.WRONG_PEER] == 1
    finally:
        for c in (client, rogue, stranger):
            c.close()
        server.close()


def _fuzz_datagrams(rng: random.Random, templates: list[bytes], n: int) -> list[bytes]:
    out = []
    for _ in range(n):
        base = bytearray(rng.choice(templates))
        kind = rng.randrange(6)
        if kind == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 60)))
        elif kind == 1:
            data = bytes(base[: rng.randrange(len(base))])
        elif kind == 2:
            data = bytes(base) + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))
        elif kind == 3:
            base[0] = rng.choice([b for b in range(256) if b not in (0x16, 0x43, 0xEC, 0x6B)])
            data = bytes(base)
        elif kind == 4:
            for _ in range(rng.randrange(1, 4)):
                base[rng.randrange(3, len(base))] = rng.randrange(256)
            data = bytes(base)
        else:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(1401, 1500)))
        out.append(data)
    return out


def test_fuzz_thousands_of_malformed_datagrams_at_client_and_server():
    track, server, (client,) = lockstep_pair(world_factory)
    rng = random.Random(1234)
    fuzz_stamper = HeaderStamper(session_id=777)  # mutated frames carry their own session
    sim2v = vil_pb2.Sim2V(recipient_vehicle_id=1, has_leader=True)
    sim2v.vehicles.add(vehicle_id=5, dx_m=3.0)
    v2sim = vil_pb2.V2Sim(vehicle_id=1)
    v2sim.probe.x_m = 3.0
    templates = [encode(fuzz_stamper.stamp(m, T0)) for m in (sim2v, v2sim, vil_pb2.V2V(vehicle_id=1),
                                                             vil_pb2.Subscription(subscribe=False))]
    try:
        run_steps(track, server, [client], 0, 2)
        received_before = (client.decoder.accepted + client.decoder.total_dropped,
                           server.decoder.accepted + server.decoder.total_dropped)
        legit_sent_before = (server.udp.sent, client.udp.sent)  # real traffic to client / to server
        sent = 0
        k = 2
        for _ in range(30):  # 30 batches of 100 to each side, real traffic between batches
            for data in _fuzz_datagrams(rng, templates, 100):
                server.udp.sock.sendto(data, client.udp.address)  # from the client's real peer address
                client.udp.sock.sendto(data, server.address)  # and the other way round
                sent += 1
            settle(server)
            server.poll(T0 + k * DT)
            settle(client)
            client.poll(T0 + k * DT)
            run_steps(track, server, [client], k, 1)
            k += 1
        assert sent == 3000
        legit_to_client = server.udp.sent - legit_sent_before[0]
        legit_to_server = client.udp.sent - legit_sent_before[1]
        fuzz_at_client = client.decoder.accepted + client.decoder.total_dropped - received_before[0] - legit_to_client
        fuzz_at_server = server.decoder.accepted + server.decoder.total_dropped - received_before[1] - legit_to_server
        assert fuzz_at_client == sent and fuzz_at_server == sent  # every datagram counted once
        for decoder in (client.decoder, server.decoder):
            for kind in (DropKind.WRONG_PREAMBLE, DropKind.TRUNCATED, DropKind.OVERSIZED, DropKind.UNDECODABLE):
                assert decoder.drops[kind] > 0, kind
        # real traffic still flows
        now = run_steps(track, server, [client], k, 3)
        st = client.surroundings(now)
        assert st.fresh and abs(st.gap_m - 2.0) < 1e-6 and 1 in server.clients
    finally:
        client.close(); server.close()


def test_before_the_server_is_up_the_surroundings_say_nothing_was_measured(ns, tmp_path):
    """The simlink's records before the embedded server published its port: not fresh, no leader,
    and NaN where nothing was measured (the recording's missing value), not gap 0 m and age 0 s."""
    from process_helpers import process_context
    from vilrt.processes.simlink import NOT_MEASURED, simlink

    ctx = process_context(ns, tmp_path, "simlink")
    link = simlink(ctx)
    reader = ns.reader(ctx.topics["sim.surroundings"])
    try:
        link(1_000_000)
        rec = reader.latest()
        assert rec["t_ns"] == 1_000_000 and not rec["fresh"] and not rec["has_leader"]
        assert all(np.isnan(rec[name]).all() for name in NOT_MEASURED), {n: rec[n] for n in NOT_MEASURED}
    finally:
        link.close()
        reader.close()
