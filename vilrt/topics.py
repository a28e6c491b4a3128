"""The topic table: the single source of truth for every shared-memory topic of vilrt.

Shared-memory layout, writer permissions, health checks (`vilrt topics`), `vilrt echo` and the
recorder all read this table. Per-process topics (`health.<process>`, `sup.<process>`) are
generated from the process table of the running config, so adding a process adds its topics.

Record fields carry units in their names where ambiguous. Every record starts with `t_ns`, the
writer's clock time at publication (monotonic ns in real time, simulated ns in lock-step), so a
consumer can reject stale data by age.
"""

from __future__ import annotations

from collections.abc import Iterable

from vilrt.shm.topics import TopicSpec, record_dtype

SUPERVISOR = "supervisor"

# --- system topics ------------------------------------------------------------------------------

ESTOP_DTYPE = record_dtype(
    ("latched", "u1"),  # 1 while the e-stop is latched
    ("latch_count", "<u4"),  # how many times it latched since start
    ("latched_t_ns", "<i8"),  # clock time of the current latch
    ("reason", "S64"),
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

STATIC_TOPICS: tuple[TopicSpec, ...] = (ESTOP, DEMO_SIGNAL, DEMO_TRACKED, DEMO_STATS)


def health_topic(process: str, rate_hz: float) -> TopicSpec:
    return TopicSpec(f"health.{process}", HEALTH_DTYPE, 64, process, rate_hz, f"heartbeat and loop statistics of {process}")


def supervision_topic(process: str) -> TopicSpec:
    return TopicSpec(f"sup.{process}", SUPERVISION_DTYPE, 16, SUPERVISOR, 10.0, f"supervisor's view of {process}")


def topic_table(processes: Iterable[tuple[str, float]]) -> dict[str, TopicSpec]:
    """All topics of an instance running `processes` ((name, rate_hz) pairs), by name."""
    table = {t.name: t for t in STATIC_TOPICS}
    for name, rate_hz in processes:
        for spec in (health_topic(name, rate_hz), supervision_topic(name)):
            table[spec.name] = spec
    return table
