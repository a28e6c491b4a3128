"""The topic table: the single source of truth for every shared-memory topic of vilrt.

Shared-memory layout, writer permissions, health checks (`vilrt topics`), `vilrt echo` and the
recorder all read this table. Per-process topics (`health.<process>`, `sup.<process>`) are
generated from the process table of the running config, so adding a process adds its topics.

Record fields carry units in their names where ambiguous. Every record starts with `t_ns`, the
writer's clock time at publication (monotonic ns in real time, simulated ns in lock-step), so a
consumer can reject stale data by age.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

from vilrt.shm.topics import TopicSpec, record_dtype

SUPERVISOR = "supervisor"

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
    ("state", "u1"),  # see loop.LoopState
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
    ("state", "u1"),  # see supervisor.ProcState
    ("restarts", "<u4"),
    ("last_exit", "<i4"),  # exit status of the last exit (negative: killed by signal)
    ("heartbeat_age_ms", "<f4"),
)

ESTOP = TopicSpec("estop", ESTOP_DTYPE, 16, SUPERVISOR, 10.0, "e-stop latch state, reason and source")

# --- demonstration processes (vilrt.processes.demo) --------------------------------------------

DEMO_SIGNAL = TopicSpec(
    "demo.signal",
    record_dtype(("value", "<f8"), ("rate", "<f8"), ("index", "<u8")),
    64,
    "demo_signal",
    10.0,
    "a deterministic chirp, the input of the demo tracker",
)
DEMO_TRACKED = TopicSpec(
    "demo.tracked",
    record_dtype(("value", "<f8"), ("error", "<f8"), ("input_age_s", "<f8"), ("stale", "u1")),
    256,
    "demo_tracker",
    100.0,
    "first-order tracking of demo.signal",
)
DEMO_STATS = TopicSpec(
    "demo.stats",
    record_dtype(("received", "<u8"), ("lost", "<u8"), ("mean_error", "<f8")),
    16,
    "demo_monitor",
    1.0,
    "every demo.tracked record counted in order",
)

# --- the vehicle stack (vilrt.processes.*) ------------------------------------------------------

PLAN_LEN = 18  # samples of a planned trajectory (vilrt.control.interface.PLAN_LEN: N + 1 for N = 17)

# receiver fields of both sensor records: fix type (vilrt.drivers.gnss.epoch.FixType), satellites
# used, the receiver's time of the fix (its own time base) and local clock - that time
RECEIVER_FIELDS = (("fix_type", "u1"), ("sats", "u1"), ("fix_time_s", "<f8"), ("clock_offset_s", "<f8"))
INS = TopicSpec(
    "sensors.ins",
    record_dtype(("speed_mps", "<f8"), ("accel_mps2", "<f8"), ("heading_rad", "<f8"),
                 ("speed_std_mps", "<f8"), ("heading_std_rad", "<f8"), *RECEIVER_FIELDS),
    512, "plant", 100.0, "INS navigation solution (gravity-compensated acceleration)")
RTK = TopicSpec(
    "sensors.rtk",
    record_dtype(("x_m", "<f8"), ("y_m", "<f8"), ("std_e_m", "<f8"), ("std_n_m", "<f8"), ("corr_age_s", "<f8"),
                 ("speed_mps", "<f8"), ("fix_lost", "u1"), *RECEIVER_FIELDS),  # fix_lost: no RTK fix too long while moving
    128, "plant", 10.0, "RTK-GNSS position of the vehicle reference point in the track frame")
# the drivers that write the sensor topics when they are in the process table (else the plant does)
SENSOR_DRIVERS = {"sensors.ins": "ins", "sensors.rtk": "gnss"}
BENCH_RECEIVERS = TopicSpec(
    "bench.receivers",
    record_dtype(("gnss_link", "u4"), ("gnss_bytes", "<u8"), ("ins_link", "u4"), ("ins_bytes", "<u8"),
                 ("dropped_bytes", "<u8"), ("fix_type", "u1"), ("dropout", "u1")),
    512, "plant", 100.0, "the bench receivers: link generation and bytes written per link, bytes dropped, RTK fix type, dropout")
PLANT_TRUTH = TopicSpec(
    "plant.truth",
    record_dtype(("s_m", "<f8"), ("x_m", "<f8"), ("y_m", "<f8"), ("v_mps", "<f8"), ("a_mps2", "<f8"),
                 ("heading_rad", "<f8"), ("pedal_pos", "<f8"), ("steer_pos_rad", "<f8"),
                 ("fuel_l", "<f8"), ("battery_kwh", "<f8"), ("failsafe", "u1")),
    512, "plant", 100.0, "the simulated car's truth (bench only), to score estimates")
EGO = TopicSpec(
    "ego.state",
    record_dtype(("s_m", "<f8"), ("v_mps", "<f8"), ("a_mps2", "<f8"), ("v_var", "<f8"), ("a_var", "<f8"),
                 ("x_m", "<f8"), ("y_m", "<f8"), ("heading_rad", "<f8"), ("valid", "u1"),
                 ("stale_sensors", "u1"),  # bit 0 INS acceleration, 1 INS speed, 2 RTK
                 ("a_d_mps2", "<f8"),  # the acceleration actually commanded this cycle
                 ("pedal", "<f8"), ("steer_rad", "<f8"), ("pedal_flags", "<u4"),
                 ("mode", "u1"),  # see processes.lowlevel.Mode
                 ("plan_age_s", "<f8"), ("actuator_ok", "u1"), ("actuator_feedback_age_s", "<f8"),
                 ("actuator_failsafe", "u1")),
    512, "lowlevel", 100.0, "estimated ego state and the low-level commands")
PLAN = TopicSpec(
    "planner.plan",
    record_dtype(("a_d_mps2", "<f8"), ("v_d_mps", "<f8"), ("plan_dt_s", "<f8"),
                 ("plan_s_m", "<f8", (PLAN_LEN,)), ("plan_v_mps", "<f8", (PLAN_LEN,)),
                 ("plan_a_mps2", "<f8", (PLAN_LEN,)), ("flags", "<u4"), ("mode", "S8"), ("controller", "S8"),
                 ("solver_status", "S24"), ("iterations", "<u4"), ("solve_us", "<f8"),
                 ("gap_m", "<f8"), ("pv_v_mps", "<f8"), ("speed_limit_mps", "<f8"),
                 ("collision_slack_m", "<f8"), ("inputs_ok", "u1")),  # 0: stale ego state -> bounded braking was planned
    64, "planner", 10.0, "the high-level command a_d, v_d and the planned trajectory X*")
SURROUNDINGS = TopicSpec(
    "sim.surroundings",
    record_dtype(("fresh", "u1"), ("subscribed", "u1"), ("has_leader", "u1"), ("pv_id", "<i8"),
                 ("gap_m", "<f8"), ("pv_v_mps", "<f8"), ("pv_a_mps2", "<f8"), ("age_s", "<f8"),
                 ("plan_valid", "u1"), ("plan_t0_ns", "<i8"), ("plan_step_s", "<f8"), ("plan_len", "u1"),
                 ("plan_s_m", "<f8", (PLAN_LEN,)), ("plan_v_mps", "<f8", (PLAN_LEN,)),
                 ("sim_time_s", "<f8"), ("clock_offset_s", "<f8"), ("delay_s", "<f8"), ("drops", "<u8")),
    64, "simlink", 10.0, "the virtual traffic around the ego (Sim2V and the PV's V2V plan)")
SIM_MESSAGES = TopicSpec(
    "sim.messages",
    record_dtype(("sent", "u1"), ("type", "S12"), ("truncated", "u1"), ("json", "S1400")),
    512, "simlink", 40.0, "every protobuf message the simlink sent or accepted, as protobuf JSON (for the recorder)")
SIM_SERVER = TopicSpec(
    "sim.server",
    record_dtype(("port", "<u4"), ("sim_time_s", "<f8"), ("steps", "<u8"), ("clients", "<u4"),
                 ("finished", "u1"), ("drops", "<u8"), ("overruns", "<u8")),
    64, "simserver", 10.0, "the embedded simulation server's state (its UDP port, for the simlink)")
WORLD_MAX_VEHICLES = 96  # the SUMO ring's 74 W99 vehicles and 5 CAVs fit; more are counted, not listed
WORLD = TopicSpec(
    "sim.world",
    record_dtype(("sim_time_s", "<f8"), ("count", "<u4"),  # count > WORLD_MAX_VEHICLES: the rest not listed
                 ("vehicle_id", "<i4", (WORLD_MAX_VEHICLES,)), ("s_m", "<f8", (WORLD_MAX_VEHICLES,)),
                 ("v_mps", "<f8", (WORLD_MAX_VEHICLES,))),  # unused slots: id -1, NaN
    16, "simserver", 10.0, "every virtual vehicle of the embedded simulation world (front bumper s, unwrapped)")
OBD = TopicSpec(
    "obd.samples",
    record_dtype(("pid", "<i4"), ("name", "S24"), ("value", "<f8")),
    1024, "obdlogger", 50.0, "every decoded OBD-II / EV-CAN sample (pid -1: Leaf current, -2 voltage, -3 SOC)")
ENERGY = TopicSpec(
    "energy",
    record_dtype(("fuel_l", "<f8"), ("fuel_rate_lph", "<f8"), ("battery_kwh", "<f8"),
                 ("battery_out_kwh", "<f8"), ("regen_kwh", "<f8"), ("power_kw", "<f8"),
                 ("obd_timeouts", "<u8"), ("obd_malformed", "<u8"), ("samples", "<u8")),
    64, "obdlogger", 8.0, "live energy from OBD-II (paper eqs. fuelest, ebattery)")

STATIC_TOPICS: tuple[TopicSpec, ...] = (ESTOP, DEMO_SIGNAL, DEMO_TRACKED, DEMO_STATS, INS, RTK, PLANT_TRUTH, EGO, PLAN,
                                        SURROUNDINGS, SIM_MESSAGES, SIM_SERVER, WORLD, OBD, ENERGY, BENCH_RECEIVERS)


def health_topic(process: str, rate_hz: float) -> TopicSpec:
    return TopicSpec(f"health.{process}", HEALTH_DTYPE, 64, process, rate_hz, f"heartbeat and loop statistics of {process}")


def supervision_topic(process: str) -> TopicSpec:
    return TopicSpec(f"sup.{process}", SUPERVISION_DTYPE, 16, SUPERVISOR, 10.0, f"supervisor's view of {process}")


def topic_table(processes: Iterable[tuple[str, float]]) -> dict[str, TopicSpec]:
    """All topics of an instance running `processes` ((name, rate_hz) pairs), by name."""
    table = {t.name: t for t in STATIC_TOPICS}
    names = set()
    for name, rate_hz in processes:
        names.add(name)
        for spec in (health_topic(name, rate_hz), supervision_topic(name)):
            table[spec.name] = spec
    for topic, driver in SENSOR_DRIVERS.items():
        if driver in names:
            table[topic] = dataclasses.replace(table[topic], writer=driver)
    return table
