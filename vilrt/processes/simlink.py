"""simlink (10 Hz, critical): the UDP client of the simulation server (`vilrt.sim.client`).

Sends the ego's V2Sim from `ego.state`, the ego's MPC plan from `planner.plan` over V2V (with the
emulated delay), and publishes the virtual traffic around the ego on `sim.surroundings` and every
message it sent or accepted on `sim.messages` (protobuf JSON), so recordings keep the exchange.

Clocks: in real time the client runs on the wall clock (its NTP exchange uses kernel receive
timestamps, CLOCK_REALTIME); plan times are converted between that and the runtime's monotonic
clock with the offset measured each cycle. In lock-step runs the client uses the simulated clock.
"""

from __future__ import annotations

import dataclasses
import math
import time

from google.protobuf.json_format import MessageToJson

from vilrt.config import load_etc
from vilrt.core.runner import ProcessContext
from vilrt.msgs.topics import PLAN_LEN
from vilrt.sim.client import EgoState, SimLinkClient
from vilrt.sim.params import SimLinkParams


# the sim.surroundings fields that are NaN before the link has a server (the recording's "missing")
NOT_MEASURED = ("gap_m", "pv_v_mps", "pv_a_mps2", "age_s", "plan_s_m", "plan_v_mps", "sim_time_s", "clock_offset_s",
                "delay_s")


class SimlinkProcess:
    def __init__(self, ctx: ProcessContext):
        params = load_etc(SimLinkParams, "simlink.toml")
        if ctx.runtime.clock.mode == "lockstep":
            params = dataclasses.replace(params, kernel_timestamps=False)
        self.log = ctx.log
        self.params = params
        self.wall_clock = params.kernel_timestamps
        # with an embedded server (bench) the client connects to the port it publishes on sim.server
        embedded = "sim.server" in ctx.topics and any(p.name == "simserver" for p in ctx.runtime.enabled_processes())
        self.server_state = ctx.reader("sim.server") if embedded else None
        self.client: SimLinkClient | None = None if embedded else SimLinkClient(params)
        if self.client is not None:
            self.client.journal = []
        self.messages = ctx.writer("sim.messages")
        self.ego, self.status, self.plan = ctx.reader("ego.state"), ctx.reader("lowlevel.status"), ctx.reader("planner.plan")
        self.out = ctx.writer("sim.surroundings")
        self._last_plan = -1

    def _connect(self) -> SimLinkClient | None:
        """The client; with an embedded server, (re)created whenever the server publishes a new
        port (first start, or a restart after a crash: the client then subscribes afresh)."""
        if self.server_state is None:
            return self.client
        server = self.server_state.latest()
        port = int(server["port"]) if server is not None else 0
        if port > 0 and (self.client is None or self.client.server_addr[1] != port):
            if self.client is not None:
                self.client.close()
            self.client = SimLinkClient(dataclasses.replace(self.params, server_port=port))
            self.client.journal = []
            self.log.info("connected to the embedded simulation server on port %d", port)
        return self.client

    def __call__(self, now_ns: int) -> None:
        if self._connect() is None:  # no server yet: surroundings stay "not fresh", nothing measured
            r = self.out.record
            r["t_ns"], r["fresh"], r["subscribed"], r["has_leader"] = now_ns, False, False, False
            for name in NOT_MEASURED:
                r[name] = math.nan
            self.out.publish()
            return
        wall_offset = time.time_ns() - now_ns if self.wall_clock else 0  # client clock - runtime clock
        ego, status = self.ego.latest(), self.status.latest()
        if ego is None:
            state = EgoState(math.nan, math.nan, math.nan, math.nan, timestamp_ns=now_ns + wall_offset)
        else:
            state = EgoState(float(ego["x_m"]), float(ego["y_m"]), float(ego["v_mps"]), float(ego["heading_rad"]),
                             brake_on=status is not None and bool(status["pedal"] < 0),
                             timestamp_ns=int(ego["t_ns"]) + wall_offset)
        plan = self.plan.latest()
        if plan is not None and self.plan.last_index != self._last_plan:
            self._last_plan = self.plan.last_index
            s = plan["plan_s_m"]
            self.client.send_plan(now_ns + wall_offset, s - s[0], plan["plan_v_mps"], float(plan["plan_dt_s"]),
                                  int(plan["t_ns"]) + wall_offset)
        sur = self.client.step(now_ns + wall_offset, state)
        r = self.out.record
        r["t_ns"] = now_ns
        r["fresh"], r["subscribed"], r["has_leader"], r["pv_id"] = sur.fresh, sur.subscribed, sur.has_leader, sur.pv_id
        r["gap_m"], r["pv_v_mps"], r["pv_a_mps2"], r["age_s"] = sur.gap_m, sur.pv_speed_mps, sur.pv_accel_mps2, sur.age_s
        n = min(PLAN_LEN, len(sur.plan_displacement_m))
        r["plan_valid"], r["plan_t0_ns"], r["plan_step_s"], r["plan_len"] = sur.plan_valid and n >= 2, sur.plan_t0_ns - wall_offset, sur.plan_step_s, n
        r["plan_s_m"][:n], r["plan_v_mps"][:n] = sur.plan_displacement_m[:n], sur.plan_velocity_mps[:n]
        r["plan_s_m"][n:], r["plan_v_mps"][n:] = math.nan, math.nan
        r["sim_time_s"], r["clock_offset_s"], r["delay_s"] = sur.sim_time_s, sur.clock_offset_s, sur.round_trip_delay_s
        r["drops"] = sum(self.client.drop_counts().values())
        self.out.publish()
        self._publish_journal(now_ns)

    def _publish_journal(self, now_ns: int) -> None:
        """Every message sent or accepted this cycle onto `sim.messages` (the recorder keeps them)."""
        journal = self.client.journal
        r = self.messages.record
        for sent, msg in journal:
            text = MessageToJson(msg, indent=None).encode()
            r["t_ns"] = now_ns  # the runtime clock; the message's own header carries its send time
            r["sent"], r["type"] = sent, type(msg).__name__.encode()[:12]
            r["truncated"], r["json"] = len(text) > 1400, text[:1400]
            self.messages.publish()
        journal.clear()

    def close(self) -> None:
        if self.client is None:
            return
        drops = {k: v for k, v in self.client.drop_counts().items() if v}
        self.log.info("invalid ego states %d, datagrams dropped: %s", self.client.invalid_ego_states, drops or "none")
        self.client.close()


def simlink(ctx: ProcessContext) -> SimlinkProcess:
    return SimlinkProcess(ctx)
