"""The topic table: the single source of truth for every shared-memory topic of vilrt.

Shared-memory layout, writer permissions, health checks (`vilrt topics`), `vilrt echo` and the
recorder all read this table. A topic declares its record and rate, not its writer: the writer
is the process of the stack table (`vilrt.core.stack`) that lists the topic in its `writes` (or
`fallback_writes`), and `topic_table` leaves out the topics no process of the run writes.
Per-process topics (`health.<process>`, `sup.<process>`) are generated from the running
processes, so adding a process adds its topics.

Record fields carry units in their names where ambiguous. Every record starts with `t_ns`, the
writer's clock time at publication (monotonic ns in real time, simulated ns in lock-step), so a
consumer can reject stale data by age.

Ring depths are derived, never chosen per topic: every ring holds `RECORDER_GAP_S` x
`RING_MARGIN` seconds of its nominal rate, so the recorder (which drains every ring in order)
loses nothing across its own restart. A topic published once per cycle of its writer
(`cycle_topic`) takes its rate, and so its depth, from the writer's `rate_hz` in the running
stack; the others declare the rate their writer produces (sensor rates, several records
per cycle).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

import numpy as np

from vilrt.config import ProcessConfig
from vilrt.msgs.enums import PLAN_LEN
from vilrt.shm.namespace import TopicSpec, record_dtype

SUPERVISOR = "supervisor"

# The longest the recorder can be away in real time: the supervisor's longest restart backoff
# (`supervisor.restart_backoff_max_s`, default 10 s, reached after repeated kills) plus its
# start-up (up to ~2 s measured on a loaded 2-core machine). In lock-step a restart takes no
# simulated time, so nothing is at risk there.
RECORDER_GAP_S = 12.0
RING_MARGIN = 1.5
MIN_DEPTH = 16
_CYCLE_TOPICS: set[str] = set()  # names declared with cycle_topic


def ring_depth(rate_hz: float) -> int:
    """Slots for `rate_hz` records per second to outlast the recorder's worst absence."""
    return max(MIN_DEPTH, math.ceil(rate_hz * RECORDER_GAP_S * RING_MARGIN))


def replay_start(spec: TopicSpec, write_count: int) -> int:
    """Where a (re)started recorder begins reading `spec`: `RECORDER_GAP_S` of records back (the
    worst absence), not the oldest slot of a full ring, which its writer overwrites next, so a
    new reader starting there would count the oldest records (already recorded) as lost."""
    back = spec.depth - 1 if spec.rate_hz <= 0 else min(spec.depth - 1, math.ceil(spec.rate_hz * RECORDER_GAP_S))
    return max(0, write_count - back)


def topic(name: str, dtype: np.dtype, rate_hz: float, doc: str, writer: str = "") -> TopicSpec:
    """A topic published at `rate_hz` whatever its writer's loop rate (writer: from the stack)."""
    return TopicSpec(name, dtype, ring_depth(rate_hz), writer, rate_hz, doc)


def cycle_topic(name: str, dtype: np.dtype, doc: str) -> TopicSpec:
    """A topic published once per cycle of its writer: `topic_table` sets its writer and rate
    from the running stack (rate 0 and the minimum depth here)."""
    _CYCLE_TOPICS.add(name)
    return TopicSpec(name, dtype, MIN_DEPTH, "", 0.0, doc)



# --- system topics ------------------------------------------------------------------------------

ESTOP_DTYPE = record_dtype(
    ("latched", "u1"),  # 1 while the e-stop is latched
    ("latch_count", "<u4"),  # how many times it latched since start
    ("latched_t_ns", "<i8"),  # clock time of the current latch
    ("reason", "S160"),
    ("source", "S32"),
)

HEALTH_DTYPE = record_dtype(
    ("mono_ns", "<i8"),  # real monotonic time of this heartbeat (also in lock-step)
    ("pid", "<i4"),
    ("state", "u1"),  # vilrt.msgs.enums.LoopState
    ("cycles", "<u8"),
    ("overruns", "<u8"),  # cycles that ended after the next deadline
    ("missed", "<u8"),  # deadlines skipped by re-anchoring after overruns
    ("rate_hz", "<f4"),  # measured over the last statistics window
    ("wake_p50_us", "<f4"),
    ("wake_p99_us", "<f4"),
    ("wake_max_us", "<f4"),
    ("compute_p50_us", "<f4"),
    ("compute_p99_us", "<f4"),
    ("compute_max_us", "<f4"),
    ("step_errors", "<u8"),  # exceptions raised by the loop body (caught and counted)
    ("lost", "<u8"),  # records lost by this process's readers (lapped)
)

SUPERVISION_DTYPE = record_dtype(
    ("pid", "<i4"),
    ("state", "u1"),  # vilrt.msgs.enums.ProcState
    ("restarts", "<u4"),
    ("last_exit", "<i4"),  # exit status of the last exit (negative: killed by signal)
    ("heartbeat_age_ms", "<f4"),
)

ESTOP = topic("estop", ESTOP_DTYPE, 10.0, "e-stop latch state, reason and source", writer=SUPERVISOR)  # + one per latch/reset

# --- the vehicle stack (vilrt.processes.*) ------------------------------------------------------

# receiver fields of both sensor records: fix type (vilrt.msgs.enums.FixType), satellites
# used, the receiver's time of the fix (its own time base) and local clock - that time
RECEIVER_FIELDS = (("fix_type", "u1"), ("sats", "u1"), ("fix_time_s", "<f8"), ("clock_offset_s", "<f8"))
INS = topic(
    "sensors.ins",
    record_dtype(("speed_mps", "<f8"), ("accel_mps2", "<f8"), ("heading_rad", "<f8"),
                 ("speed_std_mps", "<f8"), ("heading_std_rad", "<f8"), *RECEIVER_FIELDS),
    100.0, "INS navigation solution (gravity-compensated acceleration)")
RTK = topic(
    "sensors.rtk",
    record_dtype(("x_m", "<f8"), ("y_m", "<f8"), ("std_e_m", "<f8"), ("std_n_m", "<f8"), ("corr_age_s", "<f8"),
                 ("speed_mps", "<f8"), ("fix_lost", "u1"), *RECEIVER_FIELDS),  # fix_lost: no RTK fix too long while moving
    10.0, "RTK-GNSS position of the vehicle reference point in the track frame")
BENCH_RECEIVERS = cycle_topic(
    "bench.receivers",
    record_dtype(("gnss_link", "u4"), ("gnss_bytes", "<u8"), ("ins_link", "u4"), ("ins_bytes", "<u8"),
                 ("dropped_bytes", "<u8"), ("fix_type", "u1"), ("dropout", "u1")),  # fix_type: vilrt.msgs.enums.FixType
    "the bench receivers: link generation and bytes written per link, bytes dropped, RTK fix type, dropout")
PLANT_TRUTH = cycle_topic(
    "plant.truth",
    record_dtype(("s_m", "<f8"), ("x_m", "<f8"), ("y_m", "<f8"), ("v_mps", "<f8"), ("a_mps2", "<f8"),
                 ("heading_rad", "<f8"), ("pedal_pos", "<f8"), ("steer_pos_rad", "<f8"),
                 ("fuel_l", "<f8"), ("battery_kwh", "<f8"), ("failsafe", "u1")),
    "the simulated car's truth (bench only), to score estimates")
EGO = cycle_topic(
    "ego.state",
    record_dtype(("s_m", "<f8"), ("v_mps", "<f8"), ("a_mps2", "<f8"), ("v_var", "<f8"), ("a_var", "<f8"),
                 ("x_m", "<f8"), ("y_m", "<f8"), ("heading_rad", "<f8"), ("valid", "u1"),
                 ("stale_sensors", "u1")),  # vilrt.msgs.enums.StaleSensor bits
    "the estimated ego state (the low level's estimator)")
LOWLEVEL_STATUS = cycle_topic(
    "lowlevel.status",
    record_dtype(("a_d_mps2", "<f8"),  # the acceleration actually commanded this cycle
                 ("pedal", "<f8"), ("steer_rad", "<f8"), ("pedal_flags", "<u4"),  # vilrt.msgs.enums.PedalFlag bits
                 ("mode", "u1"),  # vilrt.msgs.enums.LowLevelMode
                 ("plan_age_s", "<f8"), ("actuator_ok", "u1"), ("actuator_feedback_age_s", "<f8"),
                 ("actuator_failsafe", "u1")),
    "the low level's commands, mode and actuator feedback (t_ns: the same cycle as ego.state)")
PLAN = cycle_topic(
    "planner.plan",
    record_dtype(("a_d_mps2", "<f8"), ("v_d_mps", "<f8"), ("plan_dt_s", "<f8"),
                 ("plan_s_m", "<f8", (PLAN_LEN,)), ("plan_v_mps", "<f8", (PLAN_LEN,)),
                 ("plan_a_mps2", "<f8", (PLAN_LEN,)),
                 ("flags", "<u4"),  # vilrt.msgs.enums.PlanFlag bits
                 ("mode", "S8"), ("controller", "S8"),
                 ("solver_status", "S24"), ("iterations", "<u4"), ("solve_us", "<f8"),
                 ("gap_m", "<f8"), ("pv_v_mps", "<f8"), ("speed_limit_mps", "<f8"),
                 ("collision_slack_m", "<f8"), ("inputs_ok", "u1")),  # 0: stale ego state or traffic unknown -> fallback
    "the high-level command a_d, v_d and the planned trajectory X*")
SURROUNDINGS = cycle_topic(
    "sim.surroundings",
    record_dtype(("fresh", "u1"), ("subscribed", "u1"), ("has_leader", "u1"), ("pv_id", "<i8"),
                 ("gap_m", "<f8"), ("pv_v_mps", "<f8"), ("pv_a_mps2", "<f8"), ("age_s", "<f8"),
                 ("plan_valid", "u1"), ("plan_t0_ns", "<i8"), ("plan_step_s", "<f8"), ("plan_len", "u1"),
                 ("plan_s_m", "<f8", (PLAN_LEN,)), ("plan_v_mps", "<f8", (PLAN_LEN,)),
                 ("sim_time_s", "<f8"), ("clock_offset_s", "<f8"), ("delay_s", "<f8"), ("drops", "<u8")),
    "the virtual traffic around the ego (Sim2V and the PV's V2V plan)")
SIM_MESSAGES = topic(
    "sim.messages",
    record_dtype(("sent", "u1"), ("type", "S12"), ("truncated", "u1"), ("json", "S1400")),
    40.0, "every protobuf message the simlink sent or accepted, as protobuf JSON (for the recorder)")
SIM_SERVER = cycle_topic(
    "sim.server",
    record_dtype(("port", "<u4"), ("sim_time_s", "<f8"), ("steps", "<u8"), ("clients", "<u4"),
                 ("finished", "u1"), ("drops", "<u8"), ("overruns", "<u8")),
    "the embedded simulation server's state (its UDP port, for the simlink)")
WORLD_MAX_VEHICLES = 96  # the SUMO ring's 74 W99 vehicles and 5 CAVs fit; more are counted, not listed
WORLD = cycle_topic(
    "sim.world",
    record_dtype(("sim_time_s", "<f8"), ("count", "<u4"),  # count > WORLD_MAX_VEHICLES: the rest not listed
                 ("vehicle_id", "<i4", (WORLD_MAX_VEHICLES,)), ("s_m", "<f8", (WORLD_MAX_VEHICLES,)),
                 ("v_mps", "<f8", (WORLD_MAX_VEHICLES,))),  # unused slots: id -1, NaN
    "every virtual vehicle of the embedded simulation world (front bumper s, unwrapped)")
OBD = topic(
    "obd.samples",
    record_dtype(("pid", "<i4"), ("name", "S24"), ("value", "<f8")),
    50.0, "every decoded OBD-II / EV-CAN sample (pid -1: Leaf current, -2 voltage, -3 SOC)")
ENERGY = cycle_topic(
    "energy",
    record_dtype(("fuel_l", "<f8"), ("fuel_rate_lph", "<f8"), ("battery_kwh", "<f8"),
                 ("battery_out_kwh", "<f8"), ("regen_kwh", "<f8"), ("power_kw", "<f8"),
                 ("obd_timeouts", "<u8"), ("obd_malformed", "<u8"), ("samples", "<u8")),
    "live energy from OBD-II (paper eqs. fuelest, ebattery)")

TOPICS: tuple[TopicSpec, ...] = (ESTOP, INS, RTK, PLANT_TRUTH, EGO, LOWLEVEL_STATUS, PLAN, SURROUNDINGS, SIM_MESSAGES, SIM_SERVER, WORLD,
                                 OBD, ENERGY, BENCH_RECEIVERS)


def health_topic(process: str, heartbeat_hz: float) -> TopicSpec:
    return topic(f"health.{process}", HEALTH_DTYPE, heartbeat_hz, f"heartbeat and loop statistics of {process}", writer=process)


def supervision_topic(process: str) -> TopicSpec:
    return topic(f"sup.{process}", SUPERVISION_DTYPE, 10.0, f"supervisor's view of {process}", writer=SUPERVISOR)


def topic_table(topics: Iterable[TopicSpec], processes: Iterable[ProcessConfig]) -> dict[str, TopicSpec]:
    """The topics of an instance running `processes` (a stack's entries), by name: each of
    `topics` with its writer (the process that `writes` it, else one that has it in
    `fallback_writes`) and, for a per-cycle topic, its writer's rate; the supervisor's topics as
    declared; a topic that no process of the run writes is left out."""
    processes = tuple(processes)
    writers: dict[str, ProcessConfig] = {}
    for p in processes:
        for name in p.writes:
            if name in writers:
                raise ValueError(f"topic '{name}' has two writers: {writers[name].name} and {p.name}")
            writers[name] = p
    for p in processes:
        for name in p.fallback_writes:
            writers.setdefault(name, p)
    table = {}
    for t in topics:
        if t.writer == SUPERVISOR:
            table[t.name] = t
        elif t.name in writers:
            writer = writers[t.name]
            rate_hz = writer.rate_hz if t.name in _CYCLE_TOPICS else t.rate_hz
            table[t.name] = dataclasses.replace(t, writer=writer.name, rate_hz=rate_hz, depth=ring_depth(rate_hz))
    for p in processes:
        for spec in (health_topic(p.name, p.rate_hz / p.heartbeat_cycles), supervision_topic(p.name)):
            table[spec.name] = spec
    return table
