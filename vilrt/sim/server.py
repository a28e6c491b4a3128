"""Simulation server core: subscriptions, V2Sim in, Sim2V and V2V out, one traffic world, any
number of clients (paper sections "Simulation data exchange" and "Simulation and control timing";
the paper names multi-client co-simulation as future work -- each client is one ego in the world).

Two ways to drive it:
- real time: ``run(stop)`` keeps absolute deadlines at ``rate_hz`` on the monotonic clock, handles
  datagrams as they arrive in between (so the server's receive time t1 is accurate) and calls
  ``step`` at each deadline;
- lock-step: the caller (the supervisor's simulated clock) calls ``poll(now_ns)`` and
  ``step(now_ns)`` itself.

Per step: clients that sent no V2Sim for ``client_timeout_s`` are unsubscribed; each ego's last reported
(x, y) is projected onto the track and moved forward over its one-way delay (paper
s+ = s + v Delta t / 2, with the Delta t the client reports); the world advances one ``dt_s``;
every virtual vehicle is recorded; each client gets a Sim2V (its leader first) and, when the world
has one, the leader's V2V plan after the emulated V2V delay.

Sessions (issue 16: one datagram must not take the experiment over):
- the server hosts only the vehicle ids of ``vehicle_ids``: a Subscription for any other id is
  UNKNOWN_CLIENT (no local process can put a vehicle of its own into the world);
- a subscription is bound to the peer's address *and* port and to its session id; while it is
  live, a Subscription for the same id from another address or session is SESSION_CONFLICT, so a
  new session (a restarted client) needs the old one's Unsubscription or its timeout;
- only the state-carrying V2Sim keeps a session alive (a V2V plan does not);
- each subscription gets a server session of its own (a random id and per-type sequences
  counted from 1), so the client sees consecutive sequence numbers and a fresh session after
  it resubscribes.
Origin checks: a datagram from a host other than ``allowed_peer_host``, or a V2Sim/V2V for a
vehicle id subscribed from another address, is WRONG_PEER; from the right address with another
session id, SESSION_CONFLICT; a V2Sim/V2V for a vehicle id with no subscription, UNKNOWN_CLIENT.
Every one is counted and dropped; the sequence window (``vilrt.sim.sequence``) is applied last.
"""

from __future__ import annotations

import math
import secrets
import selectors
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from vilrt.sim import vil_pb2
from vilrt.sim.clocksync import extrapolate_position
from vilrt.sim.framing import DropKind, FrameDecoder, HeaderStamper, encode
from vilrt.sim.params import SimServerParams
from vilrt.sim.traffic_record import TrafficRecorder
from vilrt.sim.udp import UdpEndpoint
from vilrt.sim.world import Plan, World
from vilrt.track import Track

NS = 1_000_000_000


@dataclass(slots=True)
class ClientSession:
    vehicle_id: int
    addr: tuple[str, int]
    session_id: int
    stamper: HeaderStamper  # the server side of this subscription's session
    last_rx_ns: int  # the subscription, then the latest accepted V2Sim
    s_unwrapped_m: float  # odometer-like along-track position of the ego's front bumper
    v_mps: float = 0.0
    round_trip_delay_s: float = 0.0
    echo_t0_ns: int = 0  # latest V2Sim send time (client clock)
    echo_t1_ns: int = 0  # its receive time (server clock)
    pending_plans: deque = field(default_factory=deque)  # (release_ns, V2V message)
    last_plan_t0_s: float = -math.inf


class SimServer:
    """UDP simulation server around one :class:`World`."""

    def __init__(self, params: SimServerParams, world: World, track: Track) -> None:
        self.params = params
        self.world = world
        self.track = track
        self.udp = UdpEndpoint(params.host, params.port, params.max_datagram_bytes, params.kernel_timestamps)
        self.key = params.auth_key.encode()
        self.decoder = FrameDecoder(params.max_datagram_bytes, self.key)
        self.clients: dict[int, ClientSession] = {}
        self.recorder = TrafficRecorder()
        self.steps = 0
        self.timed_out_clients = 0
        self.malformed_plans = 0  # V2V plans with inconsistent array lengths (accepted, not used)
        self.overruns = 0  # real-time periods missed entirely (run())

    @property
    def address(self) -> tuple[str, int]:
        return self.udp.address

    # --- receive ----------------------------------------------------------------------------
    def poll(self, now_ns: int) -> int:
        accepted = 0
        for data, addr, rx_ns in self.udp.receive(now_ns):
            if addr[0] != self.params.allowed_peer_host:
                self.decoder.count(DropKind.WRONG_PEER)
                continue
            msg = self.decoder.decode(data)
            if msg is None:
                continue
            if isinstance(msg, vil_pb2.Subscription):
                ok = self._on_subscription(msg, addr, rx_ns)
            elif isinstance(msg, vil_pb2.V2Sim):
                ok = self._on_v2sim(msg, addr, rx_ns)
            elif isinstance(msg, vil_pb2.V2V):
                ok = self._on_v2v(msg, addr, rx_ns)
            else:
                self.decoder.count(DropKind.UNEXPECTED_TYPE)
                ok = False
            accepted += ok
        return accepted

    def _session_for(self, msg: vil_pb2.V2Sim | vil_pb2.V2V, addr: tuple[str, int]) -> ClientSession | None:
        """The live subscription ``msg`` belongs to, or None after counting why it belongs to none."""
        session = self.clients.get(msg.vehicle_id)
        if session is None:
            self.decoder.count(DropKind.UNKNOWN_CLIENT)
            return None
        if session.addr != addr:
            self.decoder.count(DropKind.WRONG_PEER)
            return None
        if session.session_id != msg.header.session_id:
            self.decoder.count(DropKind.SESSION_CONFLICT)
            return None
        return session

    def _on_subscription(self, msg: vil_pb2.Subscription, addr, rx_ns: int) -> bool:
        vid = msg.identification.vehicle_id
        session = self.clients.get(vid)
        if vid not in self.params.vehicle_ids or (session is None and not msg.subscribe):
            self.decoder.count(DropKind.UNKNOWN_CLIENT)
            return False
        if session is not None and (session.addr != addr or session.session_id != msg.header.session_id):
            self.decoder.count(DropKind.SESSION_CONFLICT)  # bound until it unsubscribes or times out
            return False
        if not self.decoder.accept_sequence(msg):
            return False
        if not msg.subscribe:
            self._unsubscribe(vid)
            return True
        if session is None:
            s_m, _, _ = self.track.project(msg.probe.x_m, msg.probe.y_m)
            self.world.add_ego(vid, s_m, msg.probe.velocity_mps)
            session = self.clients[vid] = ClientSession(vid, addr, msg.header.session_id,
                                                        HeaderStamper(secrets.randbits(63)), rx_ns, s_m,
                                                        msg.probe.velocity_mps)
        ack = vil_pb2.Subscription(subscribe=True, ok=True)
        ack.identification.simulated = True
        ack.identification.vehicle_id = vid
        self._send(session, ack, rx_ns)
        return True

    def _on_v2sim(self, msg: vil_pb2.V2Sim, addr, rx_ns: int) -> bool:
        session = self._session_for(msg, addr)
        if session is None or not self.decoder.accept_sequence(msg):
            return False
        s_wrapped, _, _ = self.track.project(msg.probe.x_m, msg.probe.y_m)
        lap = self.track.lap_length_m
        step_m = (s_wrapped - session.s_unwrapped_m + lap / 2) % lap - lap / 2
        session.s_unwrapped_m += step_m
        session.v_mps = msg.probe.velocity_mps
        session.round_trip_delay_s = max(msg.round_trip_delay_s, 0.0)
        session.echo_t0_ns = msg.header.send_time_ns
        session.echo_t1_ns = rx_ns
        session.last_rx_ns = rx_ns
        return True

    def _on_v2v(self, msg: vil_pb2.V2V, addr, rx_ns: int) -> bool:
        session = self._session_for(msg, addr)
        if session is None or not self.decoder.accept_sequence(msg):
            return False
        if len(msg.longitudinal_m) < 2 or len(msg.velocity_mps) != len(msg.longitudinal_m):
            self.malformed_plans += 1
            return True
        age_s = (rx_ns - msg.timestamp_ns) / NS
        self.world.set_ego_plan(msg.vehicle_id, Plan(msg.vehicle_id, self.world.time_s - age_s, msg.step_s,
                                                     np.asarray(msg.longitudinal_m, dtype=float),
                                                     np.asarray(msg.velocity_mps, dtype=float)))
        return True

    def _unsubscribe(self, vid: int) -> None:
        session = self.clients.pop(vid)
        self.decoder.forget_session(session.session_id)
        self.world.remove_ego(vid)

    # --- step -------------------------------------------------------------------------------
    def step(self, now_ns: int) -> None:
        """Advance the world one step and broadcast to every client."""
        timeout_ns = self.params.client_timeout_s * NS
        for vid in [v for v, c in self.clients.items() if now_ns - c.last_rx_ns > timeout_ns]:
            self._unsubscribe(vid)
            self.timed_out_clients += 1
        for c in self.clients.values():
            s_plus = extrapolate_position(c.s_unwrapped_m, c.v_mps, c.round_trip_delay_s)  # s+ = s + v dt/2
            self.world.set_ego_state(c.vehicle_id, s_plus, c.v_mps)
        self.world.step()
        self.steps += 1
        self.recorder.append(self.world.time_s, *self.world.snapshot())
        for c in self.clients.values():
            self._send_sim2v(c, now_ns)
            self._queue_plan(c, now_ns)
            self._flush_plans(c, now_ns)

    def _send_sim2v(self, c: ClientSession, now_ns: int) -> None:
        has_leader, vehicles = self.world.neighbours(c.vehicle_id, self.params.sim2v_max_vehicles)
        msg = vil_pb2.Sim2V(recipient_vehicle_id=c.vehicle_id, has_leader=has_leader, ok=True,
                            echo_client_send_ns=c.echo_t0_ns, echo_server_receive_ns=c.echo_t1_ns,
                            sim_time_s=self.world.time_s)
        for n in vehicles:
            msg.vehicles.add(vehicle_id=n.vehicle_id, vehicle_type=n.vehicle_type, velocity_mps=n.speed_mps,
                             dx_m=n.gap_m, dy_m=n.lateral_m, heading_rad=n.heading_rad, brake_on=n.brake_on,
                             timestamp_ns=now_ns, acceleration_mps2=n.accel_mps2)
        self._send(c, msg, self._send_time_ns(now_ns))

    def _send(self, c: ClientSession, msg, send_ns: int) -> None:
        """Stamp ``msg`` in ``c``'s session, frame (and tag) it and send it to ``c``."""
        self.udp.send(encode(c.stamper.stamp(msg, send_ns), self.key), c.addr)

    def _send_time_ns(self, now_ns: int) -> int:
        """t2 of the NTP exchange: the wall clock at transmission in real time (the step's own
        ``now_ns`` was taken before the world step and the other clients' messages), else the
        lock-step clock."""
        return time.time_ns() if self.params.kernel_timestamps else now_ns

    def _queue_plan(self, c: ClientSession, now_ns: int) -> None:
        plan = self.world.leader_plan(c.vehicle_id)
        if plan is None or plan.t0_s <= c.last_plan_t0_s:
            return
        c.last_plan_t0_s = plan.t0_s
        t0_ns = now_ns - int(round((self.world.time_s - plan.t0_s) * NS))
        msg = vil_pb2.V2V(vehicle_id=plan.vehicle_id, simulated=True, timestamp_ns=t0_ns, step_s=plan.step_s,
                          terminal_velocity_mps=plan.terminal_velocity_mps, ok=True,
                          recipient_vehicle_id=c.vehicle_id)
        msg.longitudinal_m.extend(plan.displacement_m)
        msg.velocity_mps.extend(plan.velocity_mps)
        msg.lateral_m.extend([0.0] * len(plan.displacement_m))
        c.pending_plans.append((now_ns + int(self.params.v2v_delay_s * NS), msg))

    def _flush_plans(self, c: ClientSession, now_ns: int) -> None:
        while c.pending_plans and c.pending_plans[0][0] <= now_ns:
            _, msg = c.pending_plans.popleft()
            self._send(c, msg, now_ns)

    # --- real time --------------------------------------------------------------------------
    def run(self, stop: Callable[[], bool] = lambda: False, wall_ns: Callable[[], int] = time.time_ns,
            stop_when_finished: bool = False) -> None:
        """Serve in real time at ``rate_hz`` until ``stop()`` (or the world finishes)."""
        period_ns = int(NS / self.params.rate_hz)
        sel = selectors.DefaultSelector()
        sel.register(self.udp.sock, selectors.EVENT_READ)
        deadline = time.monotonic_ns() + period_ns
        try:
            while not stop() and not (stop_when_finished and self.world.finished):
                remaining = deadline - time.monotonic_ns()
                if remaining > 0:
                    if sel.select(remaining / NS):
                        self.poll(wall_ns())
                    continue
                self.poll(wall_ns())
                self.step(wall_ns())
                deadline += period_ns
                if time.monotonic_ns() - deadline > period_ns:  # overran a whole period: re-anchor
                    deadline = time.monotonic_ns() + period_ns
                    self.overruns += 1
        finally:
            sel.close()

    def drop_counts(self) -> dict[str, int]:
        return self.decoder.drop_counts()

    def close(self) -> None:
        self.udp.close()
