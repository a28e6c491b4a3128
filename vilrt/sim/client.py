"""Client endpoint of the simulation link: what the simlink process runs at 10 Hz (paper sections
"Simulation data exchange" and "Simulation and control timing").

Call ``step(now_ns, ego)`` once per period.  It drains the socket (Sim2V, V2V, subscription
acks), manages the subscription, sends the ego's V2Sim, releases V2V plans whose emulated delay
has elapsed, and returns a :class:`Surroundings` snapshot (plain values; the process copies them
to shared memory).  The pieces are also callable one by one: ``poll``, ``send_v2sim``,
``send_plan``, ``surroundings``.  No threads, no blocking.

Behaviour:
- Subscription: sent with the first finite ego state and, while no fresh Sim2V arrives (no ack
  yet, link stale, server restarted), every ``resubscribe_interval_s``: the client comes back by
  itself. A non-finite ego state (the estimator not valid yet) sends no subscription (the server
  would refuse its probe as INVALID_VALUE and the next try would wait a whole interval).
- Link health: ``Surroundings.fresh`` is False once the last Sim2V is older than
  ``stale_after_s``; the values then still hold the last data, for the planner's and e-stop
  logic's own decision.
- Clock sync: each Sim2V echoes the latest V2Sim's send time t0 and the server's receive time t1,
  its own send time is t2 and its kernel receive time t3 (``vilrt.sim.clocksync``).
- Delay compensation (paper s+ = s + v Delta t / 2): the server already moved the ego forward by
  its one-way delay; during the Sim2V's own trip both vehicles moved on, so the published gap is
  ``dx + (v_pv - v_ego) Delta t / 2`` (vilrt reading of the paper's sentence).
- V2V: ``send_plan`` queues the ego's MPC plan and sends it ``v2v_delay_s`` later (paper: 100 ms);
  the PV's plan arrives from the server already delayed by the server.
- Server session: datagrams are taken only from ``server_host:server_port`` and from one server
  session (each subscription has its own on the server).  Another session id is adopted only while
  the link is stale (a restarted server, or a new subscription after the server timed us out);
  while Sim2V are fresh it is SESSION_CONFLICT.  Only Sim2V make the link fresh.
"""

from __future__ import annotations

import math
import secrets
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from vilrt.sim import vil_pb2
from vilrt.sim.clocksync import ClockSync
from vilrt.sim.framing import DropKind, FrameDecoder, HeaderStamper, encode
from vilrt.sim.params import SimLinkParams
from vilrt.sim.udp import UdpEndpoint

NS = 1_000_000_000
_HEADER_MARGIN_BYTES = 64  # frame header + the Header message stamped at send time


@dataclass(slots=True)
class EgoState:
    """What the ego reports in V2Sim (RTK frame, SI units)."""

    x_m: float
    y_m: float
    v_mps: float
    heading_rad: float
    brake_on: bool = False
    timestamp_ns: int = 0  # measurement time, client clock (0 = the send time)


@dataclass(slots=True)
class Surroundings:
    """The client's view of the virtual traffic, refreshed by every ``step``."""

    fresh: bool = False  # a Sim2V arrived within stale_after_s
    age_s: float = math.inf  # since the last accepted Sim2V
    subscribed: bool = False  # the server acknowledged our subscription
    has_leader: bool = False
    pv_id: int = 0
    gap_m: float = math.nan  # bumper to bumper, delay-compensated
    pv_speed_mps: float = math.nan
    pv_accel_mps2: float = math.nan
    plan_valid: bool = False  # a PV plan younger than plan_stale_after_s, from the current PV
    plan_age_s: float = math.inf
    plan_t0_ns: int = 0  # plan time origin on the local clock
    plan_step_s: float = 0.0
    plan_displacement_m: np.ndarray = field(default_factory=lambda: np.zeros(0))  # s_i - s_0, i = 0..N
    plan_velocity_mps: np.ndarray = field(default_factory=lambda: np.zeros(0))  # v_i, i = 0..N
    sim_time_s: float = math.nan
    clock_synced: bool = False
    clock_offset_s: float = 0.0  # server clock minus client clock
    round_trip_delay_s: float = 0.0


class SimLinkClient:
    """Non-blocking UDP client of the simulation server."""

    def __init__(self, params: SimLinkParams) -> None:
        self.params = params
        self.vehicle_id = params.vehicle_id
        self.udp = UdpEndpoint(params.local_host, params.local_port, params.max_datagram_bytes, params.kernel_timestamps)
        self.server_addr = (params.server_host, params.server_port)
        self.key = params.auth_key.encode()
        self.decoder = FrameDecoder(params.max_datagram_bytes, self.key)
        self.stamper = HeaderStamper(secrets.randbits(63))
        self.clock = ClockSync(params.clock_filter_window)
        self.state = Surroundings()
        self.received_sim2v = 0
        self.received_v2v = 0
        self._last_sim2v_ns: int | None = None
        self._server_session: int | None = None
        self._last_plan_ns: int | None = None
        self._last_subscribe_sent_ns: int | None = None
        self._ego_v_mps = 0.0
        self._pending_plans: deque[tuple[int, vil_pb2.V2V]] = deque()
        self._plan_vehicle_id = -1
        self.invalid_ego_states = 0  # step()/send_v2sim() calls with non-finite ego values
        # (sent, message) of every message sent and every valid message received since the owner last
        # cleared it, for recording; None (the default) keeps no journal
        self.journal: list | None = None

    # --- one 10 Hz period -------------------------------------------------------------------
    def step(self, now_ns: int, ego: EgoState) -> Surroundings:
        self.poll(now_ns)
        self._maintain_subscription(now_ns, ego)
        self.send_v2sim(now_ns, ego)
        self.flush_plans(now_ns)
        return self.surroundings(now_ns)

    def poll(self, now_ns: int) -> int:
        """Drain the socket; returns how many datagrams were accepted."""
        accepted = 0
        for data, addr, rx_ns in self.udp.receive(now_ns):
            if addr != self.server_addr:
                self.decoder.count(DropKind.WRONG_PEER)
                continue
            msg = self.decoder.decode(data)
            if msg is None:
                continue
            if self.journal is not None:
                self.journal.append((False, msg))
            if isinstance(msg, vil_pb2.Sim2V):
                ok = self._on_sim2v(msg, rx_ns)
            elif isinstance(msg, vil_pb2.V2V):
                ok = self._on_v2v(msg, rx_ns)
            elif isinstance(msg, vil_pb2.Subscription):
                ok = self._on_subscription_ack(msg, rx_ns)
            else:
                self.decoder.count(DropKind.UNEXPECTED_TYPE)
                ok = False
            accepted += ok
        return accepted

    # --- receive handlers -------------------------------------------------------------------
    def _admit(self, msg, recipient: int, rx_ns: int) -> bool:
        """Recipient, server session and sequence window checks (each refusal counted)."""
        if recipient != self.vehicle_id:
            self.decoder.count(DropKind.UNKNOWN_CLIENT)
            return False
        session = msg.header.session_id
        if session != self._server_session:
            if self._server_session is not None and self._is_fresh(rx_ns):
                self.decoder.count(DropKind.SESSION_CONFLICT)
                return False
            if self._server_session is not None:
                self.decoder.forget_session(self._server_session)
            self._server_session = session
        return self.decoder.accept_sequence(msg)

    def _on_sim2v(self, msg: vil_pb2.Sim2V, rx_ns: int) -> bool:
        if not self._admit(msg, msg.recipient_vehicle_id, rx_ns):
            return False
        if msg.echo_client_send_ns:
            self.clock.add_sample(msg.echo_client_send_ns, msg.echo_server_receive_ns, msg.header.send_time_ns, rx_ns)
        st = self.state
        st.subscribed = True
        st.sim_time_s = msg.sim_time_s
        st.has_leader = bool(msg.has_leader and len(msg.vehicles) > 0)
        if st.has_leader:
            pv = msg.vehicles[0]
            if pv.vehicle_id != st.pv_id:
                st.plan_valid = False
                self._last_plan_ns = None
            st.pv_id = pv.vehicle_id
            half_delay_s = self.clock.delay_s / 2.0
            st.gap_m = pv.dx_m + (pv.velocity_mps - self._ego_v_mps) * half_delay_s  # s+ = s + v dt/2
            st.pv_speed_mps = pv.velocity_mps
            st.pv_accel_mps2 = pv.acceleration_mps2
        else:
            st.pv_id = 0
            st.gap_m = st.pv_speed_mps = st.pv_accel_mps2 = math.nan
        self._last_sim2v_ns = rx_ns
        self.received_sim2v += 1
        return True

    def _on_v2v(self, msg: vil_pb2.V2V, rx_ns: int) -> bool:
        if not self._admit(msg, msg.recipient_vehicle_id, rx_ns):
            return False
        st = self.state
        st.plan_t0_ns = self.clock.server_to_local_ns(msg.timestamp_ns)
        st.plan_step_s = msg.step_s
        if len(msg.longitudinal_m) < 2 or len(msg.velocity_mps) != len(msg.longitudinal_m):
            self.decoder.count(DropKind.INVALID_VALUE)
            return False
        st.plan_displacement_m = np.asarray(msg.longitudinal_m, dtype=float)
        st.plan_velocity_mps = np.asarray(msg.velocity_mps, dtype=float)
        self._plan_vehicle_id = msg.vehicle_id
        self._last_plan_ns = rx_ns
        self.received_v2v += 1
        return True

    def _on_subscription_ack(self, msg: vil_pb2.Subscription, rx_ns: int) -> bool:
        if not self._admit(msg, msg.identification.vehicle_id, rx_ns):
            return False
        self.state.subscribed = bool(msg.subscribe and msg.ok)
        return True

    # --- senders ----------------------------------------------------------------------------
    def _probe(self, probe: vil_pb2.ProbeData, now_ns: int, ego: EgoState) -> None:
        probe.velocity_mps = ego.v_mps
        probe.x_m = ego.x_m
        probe.y_m = ego.y_m
        probe.heading_rad = ego.heading_rad
        probe.brake_on = ego.brake_on
        probe.timestamp_ns = ego.timestamp_ns or now_ns

    def _maintain_subscription(self, now_ns: int, ego: EgoState) -> None:
        if self.state.subscribed and self._is_fresh(now_ns):
            return
        if not _finite_probe(ego):
            return  # counted once per cycle, by send_v2sim
        last = self._last_subscribe_sent_ns
        if last is not None and now_ns - last < self.params.resubscribe_interval_s * NS:
            return
        self.send_subscription(now_ns, ego, subscribe=True)

    def send_subscription(self, now_ns: int, ego: EgoState, subscribe: bool) -> bool:
        msg = vil_pb2.Subscription(subscribe=subscribe, ok=True)
        msg.identification.simulated = False
        msg.identification.vehicle_id = self.vehicle_id
        self._probe(msg.probe, now_ns, ego)
        self._last_subscribe_sent_ns = now_ns
        if not subscribe:
            self.state.subscribed = False
        return self._send(msg, now_ns)

    def send_v2sim(self, now_ns: int, ego: EgoState) -> bool:
        """Send the ego state; non-finite values are not sent (error flag semantics: counted)."""
        if not _finite_probe(ego):
            self.invalid_ego_states += 1
            return False
        self._ego_v_mps = ego.v_mps
        msg = vil_pb2.V2Sim(vehicle_id=self.vehicle_id, ok=True, round_trip_delay_s=self.clock.delay_s)
        self._probe(msg.probe, now_ns, ego)
        # t0 of the NTP exchange: the wall clock at transmission in real time, else the lock-step clock
        t0_ns = time.time_ns() if self.params.kernel_timestamps else now_ns
        return self._send(msg, t0_ns)

    def send_plan(self, now_ns: int, displacement_m, velocity_mps, step_s: float,
                  plan_t0_ns: int | None = None) -> bool:
        """Queue the ego's MPC plan (s_i - s_0 and v_i, i = 0..N) for V2V after the emulated delay.

        Returns False (nothing queued) for empty, mismatched or non-finite arrays."""
        disp = np.asarray(displacement_m, dtype=float)
        vel = np.asarray(velocity_mps, dtype=float)
        if disp.size < 2 or vel.shape != disp.shape or not (np.all(np.isfinite(disp)) and np.all(np.isfinite(vel))):
            return False
        msg = vil_pb2.V2V(vehicle_id=self.vehicle_id, simulated=False, ok=True, step_s=step_s,
                          timestamp_ns=self.clock.local_to_server_ns(plan_t0_ns or now_ns),
                          terminal_velocity_mps=float(vel[-1]), recipient_vehicle_id=0)
        msg.longitudinal_m.extend(disp.tolist())
        msg.velocity_mps.extend(vel.tolist())
        msg.lateral_m.extend([0.0] * disp.size)
        if msg.ByteSize() + _HEADER_MARGIN_BYTES > self.params.max_datagram_bytes:
            return False  # too long a plan for one datagram
        release_ns = now_ns + int(self.params.v2v_delay_s * NS)
        self._pending_plans.append((release_ns, msg))
        return True

    def _send(self, msg, send_ns: int) -> bool:
        """Stamp, frame and send one message to the server (and journal it)."""
        stamped = self.stamper.stamp(msg, send_ns)
        if self.journal is not None:
            self.journal.append((True, stamped))
        return self.udp.send(encode(stamped, self.key), self.server_addr)

    def flush_plans(self, now_ns: int) -> int:
        """Send the queued plans whose emulated V2V delay has elapsed."""
        sent = 0
        while self._pending_plans and self._pending_plans[0][0] <= now_ns:
            _, msg = self._pending_plans.popleft()
            sent += self._send(msg, now_ns)
        return sent

    # --- state --------------------------------------------------------------------------------
    def _is_fresh(self, now_ns: int) -> bool:
        return self._last_sim2v_ns is not None and now_ns - self._last_sim2v_ns <= self.params.stale_after_s * NS

    def surroundings(self, now_ns: int) -> Surroundings:
        st = self.state
        st.fresh = self._is_fresh(now_ns)
        st.age_s = math.inf if self._last_sim2v_ns is None else (now_ns - self._last_sim2v_ns) / NS
        if not st.fresh:
            st.subscribed = False
        st.plan_age_s = math.inf if self._last_plan_ns is None else (now_ns - self._last_plan_ns) / NS
        st.plan_valid = (st.plan_age_s <= self.params.plan_stale_after_s and st.has_leader
                         and self._plan_vehicle_id == st.pv_id)
        st.clock_synced = self.clock.synced
        st.clock_offset_s = self.clock.offset_ns / NS
        st.round_trip_delay_s = self.clock.delay_s
        return st

    def drop_counts(self) -> dict[str, int]:
        return self.decoder.drop_counts()

    def close(self, now_ns: int | None = None, ego: EgoState | None = None) -> None:
        """Unsubscribe (when given the time and last state) and close the socket."""
        if now_ns is not None and ego is not None:
            self.send_subscription(now_ns, ego, subscribe=False)
        self.udp.close()


def _finite_probe(ego: EgoState) -> bool:
    """True if the ego values a probe carries (position, speed, heading) are all finite."""
    return all(math.isfinite(v) for v in (ego.x_m, ego.y_m, ego.v_mps, ego.heading_rad))
