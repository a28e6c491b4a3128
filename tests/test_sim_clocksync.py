"""NTP-style clock sync (paper eqs. for t' and Delta t) recovers injected offsets and delays."""

from __future__ import annotations

import select
import time

from sim_helpers import NS, ego_at, lockstep_pair
from vilrt.sim.client import SimLinkClient
from vilrt.sim.clocksync import ClockSync, extrapolate_position, ntp_offset_delay_ns
from vilrt.sim.drive_cycle import DriveCycleWorld
from vilrt.sim.params import DriveCycleParams, SimLinkParams, SimServerParams
from vilrt.sim.server import SimServer
from vilrt.track import Track, TrackParams

MS = 1_000_000


def test_paper_equations_on_a_hand_computed_exchange():
    # server clock 500 ms ahead, 10 ms each way, 3 ms hold at the server
    t0 = 1_000 * MS
    t1 = t0 + 500 * MS + 10 * MS
    t2 = t1 + 3 * MS
    t3 = t0 + 10 * MS + 3 * MS + 10 * MS
    offset, delay = ntp_offset_delay_ns(t0, t1, t2, t3)
    assert offset == 500 * MS and delay == 20 * MS
    assert extrapolate_position(100.0, 20.0, 0.020) == 100.2


def test_filter_takes_the_offset_of_the_least_delayed_sample_and_the_latest_delay():
    sync = ClockSync(window=8)
    true_offset = -2_000 * MS
    for i, (up, down) in enumerate([(30, 5), (2, 2), (40, 1), (8, 9)]):
        t0 = (10_000 + 100 * i) * MS
        t1 = t0 + true_offset + up * MS
        t2 = t1 + 1 * MS
        t3 = t0 + (up + 1 + down) * MS
        assert sync.add_sample(t0, t1, t2, t3)
    assert sync.offset_ns == true_offset  # from the symmetric 2/2 ms exchange
    assert sync.delay_ns == 17 * MS  # the most recent one
    assert not sync.add_sample(0, 1, 2, 3) and not sync.add_sample(10, 5, 4, 20)
    assert sync.rejected == 2


def test_offset_and_delay_recovered_over_udp_in_lock_step():
    offset_ns, one_way_ns, hold_ns = 3_700 * MS, 12 * MS, 4 * MS
    track, server, (client,) = lockstep_pair(lambda tr: DriveCycleWorld(DriveCycleParams(), tr))
    try:
        tc = 1_700_000_000 * NS
        for _ in range(5):
            client.step(tc, ego_at(track, 50.0, 0.0))
            select.select([server.udp.sock], [], [], 0.5)
            server.poll(tc + offset_ns + one_way_ns)  # server clock, after the uplink delay
            server.step(tc + offset_ns + one_way_ns + hold_ns)
            select.select([client.udp.sock], [], [], 0.5)
            client.poll(tc + one_way_ns + hold_ns + one_way_ns)
            tc += 100 * MS
        st = client.surroundings(tc)
        assert st.clock_synced
        assert abs(st.clock_offset_s - offset_ns / NS) < 1e-6
        assert abs(st.round_trip_delay_s - 2 * one_way_ns / NS) < 1e-6
        # the server's clock converted to ours
        assert abs(client.clock.server_to_local_ns(tc + offset_ns) - tc) < 1000
    finally:
        client.close(); server.close()


def test_real_time_exchange_with_kernel_timestamps_measures_a_small_positive_delay():
    track = Track.from_params(TrackParams())
    server = SimServer(SimServerParams(port=0), DriveCycleWorld(DriveCycleParams(), track), track)
    client = SimLinkClient(SimLinkParams(server_port=server.address[1]))
    try:
        for _ in range(5):
            client.step(time.time_ns(), ego_at(track, 50.0, 0.0))
            select.select([server.udp.sock], [], [], 0.5)
            server.poll(time.time_ns())
            server.step(time.time_ns())
            select.select([client.udp.sock], [], [], 0.5)
            client.poll(time.time_ns())
        st = client.surroundings(time.time_ns())
        # same host, same clock: the offset is within the (small) delay, and the delay is positive
        assert st.clock_synced and st.round_trip_delay_s > 0.0
        assert abs(st.clock_offset_s) <= st.round_trip_delay_s + 1e-3
    finally:
        client.close(); server.close()
