"""Issue 16: forged datagrams must not take the simulation link over (real UDP on 127.0.0.1,
lock-step clock).  A forger "from the peer's address" sends through the peer's own socket, as a
process that spoofs its source address would."""

from __future__ import annotations

import pytest

from sim_helpers import DT, EGO_START_S, NS, T0, ego_at, lockstep_pair, run_steps, settle
from vilrt.sim import vil_pb2
from vilrt.sim.client import SimLinkClient
from vilrt.sim.drive_cycle import DriveCycleWorld
from vilrt.sim.framing import PROTOCOL_VERSION, DropKind, encode
from vilrt.sim.params import DriveCycleParams, SimLinkParams

PV_ID = DriveCycleParams().pv_vehicle_id
JUMP = 10**6


def world_factory(track):
    return DriveCycleWorld(DriveCycleParams(cycle="us06"), track)


def drive(track, server, client, k0, n, v_mps, wait_client=True):
    """n lock-step periods with the ego driving at v_mps from EGO_START_S at k = 0."""
    for k in range(k0, k0 + n):
        now = T0 + k * DT
        client.step(now, ego_at(track, EGO_START_S + v_mps * k * DT / NS, v_mps))
        settle(server)
        server.poll(now)
        server.step(now)
        settle(client, timeout_s=0.5 if wait_client else 0.02)
        client.poll(now)
    return T0 + (k0 + n - 1) * DT


def last_header(journal, sent: bool, kind):
    """Header of the newest message of type ``kind`` sent (or received) in a client's journal."""
    return [m for s, m in journal if s == sent and isinstance(m, kind)][-1].header


def forge(message, session_id: int, sequence: int):
    message.header.protocol_version = PROTOCOL_VERSION
    message.header.session_id = session_id
    message.header.sequence = sequence
    message.header.send_time_ns = T0
    return encode(message)


@pytest.fixture
def link():
    track, server, (client,) = lockstep_pair(world_factory)
    client.journal = []
    yield track, server, client
    client.close()
    server.close()


@pytest.fixture
def another_client():
    """Makes further clients of a server (another local port and session), closed at the end."""
    made = []

    def make(server, vehicle_id: int = 1) -> SimLinkClient:
        made.append(SimLinkClient(SimLinkParams(server_port=server.address[1], vehicle_id=vehicle_id,
                                                kernel_timestamps=False)))
        return made[-1]

    yield make
    for c in made:
        c.close()


def test_a_forged_v2sim_jump_from_the_clients_address_is_ignored(link):
    """Attack 1: a V2Sim 10^6 sequence numbers ahead must not freeze the ego in the simulation."""
    track, server, client = link
    drive(track, server, client, 0, 3, 10.0)
    real = last_header(client.journal, True, vil_pb2.V2Sim)
    forged = vil_pb2.V2Sim(vehicle_id=1, ok=True)
    x, y, _ = track.position(EGO_START_S + 300.0)
    forged.probe.x_m, forged.probe.y_m = x, y
    client.udp.sock.sendto(forge(forged, real.session_id, real.sequence + JUMP), server.address)
    now = drive(track, server, client, 3, 10, 10.0)
    # every real V2Sim after the forgery was taken: the server's ego is where the client drove it
    assert server.clients[1].s_unwrapped_m == pytest.approx(EGO_START_S + 10.0 * 1.2, abs=1e-6)
    assert client.surroundings(now).fresh and server.decoder.drops[DropKind.OUT_OF_ORDER] == 0
    assert server.decoder.drops[DropKind.SEQUENCE_JUMP] == 1


def test_v2v_plans_alone_do_not_keep_a_session_alive(link):
    """Attack 1, second half: liveness comes from V2Sim only."""
    track, server, client = link
    run_steps(track, server, [client], 0, 2)
    for k in range(2, 40):  # 3.8 s of plans without a single V2Sim
        now = T0 + k * DT
        client.send_plan(now, [0.0, 1.0, 2.0], [1.0, 1.0, 1.0], 1.0)
        client.flush_plans(now + DT)
        settle(server)
        server.poll(now)
        server.step(now)
    assert 1 not in server.clients and server.timed_out_clients == 1


def test_a_forged_sim2v_jump_from_the_servers_address_is_ignored(link):
    """Attack 2: a Sim2V 10^6 sequence numbers ahead must not kill the client's link."""
    track, server, client = link
    run_steps(track, server, [client], 0, 3)
    real = last_header(client.journal, False, vil_pb2.Sim2V)
    forged = vil_pb2.Sim2V(recipient_vehicle_id=1, has_leader=True, ok=True)
    forged.vehicles.add(vehicle_id=PV_ID, dx_m=500.0)
    server.udp.sock.sendto(forge(forged, real.session_id, real.sequence + JUMP), client.udp.address)
    received = client.received_sim2v
    now = run_steps(track, server, [client], 3, 10)
    st = client.surroundings(now)
    assert client.received_sim2v == received + 10 and st.fresh and st.gap_m == pytest.approx(2.0)
    assert client.decoder.drops[DropKind.SEQUENCE_JUMP] == 1


def test_a_subscription_for_a_live_vehicle_from_another_port_is_refused(link, another_client):
    """Attack 3: a new session for vehicle 1 from any local port must not replace the real one."""
    track, server, client = link
    rogue = another_client(server)
    run_steps(track, server, [client], 0, 3)
    rogue.send_subscription(T0 + 3 * DT, ego_at(track, EGO_START_S + 800.0, 0.0), subscribe=True)
    rogue.send_subscription(T0 + 3 * DT, ego_at(track, EGO_START_S + 800.0, 0.0), subscribe=False)
    now = run_steps(track, server, [client], 3, 5)
    assert server.clients[1].addr == client.udp.address
    assert server.clients[1].s_unwrapped_m == EGO_START_S
    assert client.surroundings(now).fresh and client.decoder.total_dropped == 0
    rogue.poll(now)
    assert rogue.received_sim2v == 0
    assert server.decoder.drops[DropKind.SESSION_CONFLICT] == 2


def test_a_subscription_for_a_vehicle_id_the_server_does_not_host_is_refused(link, another_client):
    """Attack 4: no local process can put a vehicle of its own in front of the ego."""
    track, server, client = link
    run_steps(track, server, [client], 0, 3)
    another_client(server, 9).send_subscription(T0 + 3 * DT, ego_at(track, EGO_START_S + 1.0, 0.0), subscribe=True)
    now = run_steps(track, server, [client], 3, 3)
    assert 9 not in server.clients and set(server.world._egos) == {1}
    assert server.decoder.drops[DropKind.UNKNOWN_CLIENT] == 1
    assert client.surroundings(now).pv_id == PV_ID


def test_a_restarted_client_gets_a_new_session_after_its_unsubscription(link, another_client):
    track, server, client = link
    run_steps(track, server, [client], 0, 3)
    client.close(T0 + 3 * DT, ego_at(track, EGO_START_S, 0.0))
    settle(server)
    server.poll(T0 + 3 * DT)
    assert 1 not in server.clients
    restarted = another_client(server)
    now = run_steps(track, server, [restarted], 4, 3)
    assert restarted.surroundings(now).fresh and server.clients[1].addr == restarted.udp.address
    assert server.decoder.drops[DropKind.SESSION_CONFLICT] == 0


def test_a_client_that_restarted_without_unsubscribing_gets_in_after_the_timeout(link, another_client):
    track, server, client = link
    run_steps(track, server, [client], 0, 3)
    client.udp.close()  # killed: no Unsubscription
    restarted = another_client(server)
    timeout_steps = round(server.params.client_timeout_s * NS / DT)
    drive(track, server, restarted, 3, timeout_steps - 2, 0.0, wait_client=False)
    assert server.clients[1].session_id == client.stamper.session_id  # still the old, live one
    assert server.decoder.drops[DropKind.SESSION_CONFLICT] >= 1 and not restarted.state.fresh
    now = drive(track, server, restarted, timeout_steps + 1, 15, 0.0, wait_client=False)
    assert server.timed_out_clients == 1 and server.clients[1].addr == restarted.udp.address
    assert restarted.surroundings(now).fresh and restarted.state.gap_m == pytest.approx(2.0)


def test_a_server_restart_is_adopted_by_the_client_only_once_its_link_is_stale(link):
    """The client side of session binding: another server session from the server's address is
    refused while Sim2V are fresh."""
    track, server, client = link
    run_steps(track, server, [client], 0, 3)
    impostor = vil_pb2.Sim2V(recipient_vehicle_id=1, has_leader=True, ok=True)
    impostor.vehicles.add(vehicle_id=77, dx_m=1.0)
    server.udp.sock.sendto(forge(impostor, session_id=12345, sequence=1), client.udp.address)
    now = run_steps(track, server, [client], 3, 3)
    assert client.surroundings(now).pv_id == PV_ID and client.decoder.drops[DropKind.SESSION_CONFLICT] == 1


# --- shared-key authentication ----------------------------------------------------------------------
KEY = "a shared key of at least 32 characters"


@pytest.mark.parametrize("server_key, client_key", [(KEY, KEY), ("", "")])
def test_a_link_with_matching_keys_or_none_works(server_key, client_key):
    track, server, (client,) = lockstep_pair(world_factory, server_overrides={"auth_key": server_key},
                                             auth_key=client_key)
    try:
        now = run_steps(track, server, [client], 0, 3)
        st = client.surroundings(now)
        assert st.fresh and st.plan_valid and st.gap_m == pytest.approx(2.0)
        assert server.decoder.total_dropped == 0 and client.decoder.total_dropped == 0
    finally:
        client.close(); server.close()


@pytest.mark.parametrize("server_key, client_key", [(KEY, KEY[::-1]), (KEY, ""), ("", KEY)])
def test_mismatched_keys_drop_every_datagram_as_a_bad_tag(server_key, client_key):
    track, server, (client,) = lockstep_pair(world_factory, server_overrides={"auth_key": server_key},
                                             auth_key=client_key)
    try:
        for k in range(3):
            client.step(T0 + k * DT, ego_at(track, EGO_START_S, 0.0))
            settle(server)
            server.poll(T0 + k * DT)
            server.step(T0 + k * DT)
        sent = client.udp.sent
        assert sent >= 4 and server.decoder.drops[DropKind.BAD_TAG] == sent == server.decoder.total_dropped
        assert not server.clients and not client.surroundings(T0 + 2 * DT).fresh
    finally:
        client.close(); server.close()


def test_with_a_key_a_forged_jump_never_reaches_the_sequence_window():
    track, server, (client,) = lockstep_pair(world_factory, server_overrides={"auth_key": KEY}, auth_key=KEY)
    client.journal = []
    try:
        run_steps(track, server, [client], 0, 3)
        real = last_header(client.journal, True, vil_pb2.V2Sim)
        client.udp.sock.sendto(forge(vil_pb2.V2Sim(vehicle_id=1), real.session_id, real.sequence + 1), server.address)
        run_steps(track, server, [client], 3, 2)
        assert server.decoder.drops[DropKind.BAD_TAG] == 1 and server.decoder.total_dropped == 1
    finally:
        client.close(); server.close()
