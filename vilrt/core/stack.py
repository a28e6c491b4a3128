"""The stack table: every process of vilrt, declared once (after openpilot's `process_config.py`).

Each entry says what the process runs (`entry`), how fast, whether it is critical, its restart
policy and real-time settings, the topics it writes and reads, what it shares with other processes
outside the topics (`links`: which lock-step turns may overlap, `vilrt.core.turns`), and the
profiles it belongs to:
`bench` (the hardware-free bench: a simulated car and an embedded simulation server) and `car`
(the vehicle computer: no `plant`, no `simserver`). Everything else is derived from it: topic
writers and the rates of per-cycle topics (`vilrt.msgs.topics.topic_table`), what the supervisor
spawns and watches (in this order, which is also the lock-step order within one instant), which
topics a process may open (`ProcessContext`), and each process's period (`ctx.process`).

`etc/vilrt.toml` picks the profile and overrides settings per process (`[process.NAME]`: enabled,
rate, critical, restart, timeouts, real-time settings); it does not restate the table. A config
may name another table (`stack = "module:ATTR"`, e.g. the tests' demo stack).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from vilrt.config import ConfigError, ProcessConfig, RealtimeConfig, RuntimeConfig
from vilrt.msgs.topics import TOPICS, topic_table
from vilrt.shm.namespace import TopicSpec

BENCH = ("bench",)  # runs only on the bench (a simulated car, an embedded simulation server)
VEHICLE_COMPUTER = "car"  # the profile of what runs on the car's computer (the bench runs it too)


@dataclass(frozen=True)
class Stack:
    """A stack table: its processes (in lock-step order) and the topics they exchange."""

    processes: tuple[ProcessConfig, ...]
    topics: tuple[TopicSpec, ...]

    def __post_init__(self) -> None:
        names = [p.name for p in self.processes]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"stack table: process names must be unique, repeated: {', '.join(repeated)}")
        known = {t.name for t in self.topics}
        for p in self.processes:
            unknown = [t for t in (*p.writes, *p.fallback_writes, *p.reads) if t != "*" and t not in known]
            if unknown:
                raise ValueError(f"stack table: process '{p.name}' names unknown topics {', '.join(unknown)}")

    def profile(self, name: str) -> tuple[ProcessConfig, ...]:
        """The entries of profile `name`, in table order."""
        return tuple(p for p in self.processes if name in p.profiles)


def load_stack(ref: str, file: Path | str = "<config>") -> Stack:
    """The stack table named by `ref` ("module:ATTR"); a ConfigError (key `stack`) otherwise."""
    module, _, attr = ref.partition(":")
    try:
        stack = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ConfigError(file, "stack", "an importable 'module:ATTR' stack table", f"{ref!r} ({type(exc).__name__}: {exc})") from None
    if not isinstance(stack, Stack):
        raise ConfigError(file, "stack", "a vilrt.core.stack.Stack", f"{ref!r} (a {type(stack).__name__})")
    return stack


GC_OFF = RealtimeConfig(gc="disabled")  # gc.freeze() after set-up; collection only in slack time

# links outside the topics (`ProcessConfig.links`): processes sharing one never take lock-step
# turns side by side (`vilrt.core.turns`). With several lock-step workers, lane 0 (the supervisor's
# CPU) holds the 100 Hz chain plant -> ins -> lowlevel (-> obdlogger) -> plant, which hands over
# every 10 ms; lane 1 the processes that can run beside it (`ProcessConfig.lane`)
CAN = "can"  # the vehicle CAN bus: actuators, motor driver, OBD-II / EV-CAN
GNSS_SERIAL = "gnss.serial"  # the RTK receiver's serial line (on the bench: the plant's pty)
INS_SERIAL = "ins.serial"  # the INS's serial line
SIM_LINK = "sim.udp"  # the UDP link between the simulation client and its server

STACK = Stack(processes=(
    ProcessConfig(  # the simulated car and its sensors; publishes sensors.* itself without the drivers
        name="plant", entry="vilrt.processes.plant:plant", rate_hz=100.0, critical=True, profiles=BENCH,
        writes=("plant.truth", "bench.receivers"), fallback_writes=("sensors.ins", "sensors.rtk"),
        reads=("plant.truth",), links=(CAN, GNSS_SERIAL, INS_SERIAL)),  # reads: its previous instance's truth, to resume the car
    ProcessConfig(  # RTK-GNSS driver (etc/sensors.toml); on the bench fed by the plant's pty
        name="gnss", entry="vilrt.processes.sensor_drivers:gnss", rate_hz=20.0, critical=True,
        writes=("sensors.rtk",), reads=("bench.receivers",), links=(GNSS_SERIAL,), lane=1),
    ProcessConfig(  # INS driver
        name="ins", entry="vilrt.processes.sensor_drivers:ins", rate_hz=100.0, critical=True,
        writes=("sensors.ins",), reads=("bench.receivers",), links=(INS_SERIAL,)),
    ProcessConfig(
        name="lowlevel", entry="vilrt.processes.lowlevel:lowlevel", rate_hz=100.0, critical=True, realtime=GC_OFF,
        writes=("ego.state", "lowlevel.status"), reads=("sensors.ins", "sensors.rtk", "planner.plan", "estop"), links=(CAN,)),
    ProcessConfig(
        name="planner", entry="vilrt.processes.planner:planner", rate_hz=10.0, critical=True, realtime=GC_OFF,
        writes=("planner.plan",), reads=("ego.state", "sim.surroundings"), lane=1),
    ProcessConfig(
        name="simlink", entry="vilrt.processes.simlink:simlink", rate_hz=10.0, critical=True,
        writes=("sim.surroundings", "sim.messages"), reads=("sim.server", "ego.state", "lowlevel.status", "planner.plan"),
        links=(SIM_LINK,)),
    ProcessConfig(  # the embedded simulation server (SUMO needs the long start-up)
        name="simserver", entry="vilrt.processes.simserver:simserver", rate_hz=10.0, startup_timeout_s=30.0,
        resumes=False,  # a restarted server starts its scenario over (the PV from its start, the ring anew)
        profiles=BENCH, writes=("sim.server", "sim.world"), links=(SIM_LINK,), lane=1),
    ProcessConfig(
        name="obdlogger", entry="vilrt.processes.obdlogger:obdlogger", rate_hz=50.0,
        writes=("obd.samples", "energy"), links=(CAN,)),
    ProcessConfig(  # drains every topic each cycle; fsync at least once a second
        name="recorder", entry="vilrt.processes.recorder:recorder", rate_hz=10.0, reads=("*",), reads_in_order=True,
        lane=1),
    ProcessConfig(  # the live Foxglove bridge ([foxglove]; `vilrt start --foxglove [PORT]`)
        name="foxglove", entry="vilrt.processes.foxglove_bridge:foxglove_bridge", rate_hz=50.0, enabled=False,
        reads=("*",)),
), topics=TOPICS)


def instance_topics(ref: str, processes: Iterable[tuple[str, float]]) -> dict[str, TopicSpec]:
    """The topic table of an instance of stack `ref` running `processes` ((name, rate_hz) pairs,
    as in its manifest): what the supervisor creates, its processes open and tools attach to."""
    stack = load_stack(ref)
    entries = {p.name: p for p in stack.processes}
    return topic_table(stack.topics, [dataclasses.replace(entries[name], rate_hz=rate_hz) for name, rate_hz in processes])


def runtime_topics(runtime: RuntimeConfig) -> dict[str, TopicSpec]:
    """The topic table of a run of `runtime` (its stack, its enabled processes at their rates)."""
    return instance_topics(runtime.stack, ((p.name, p.rate_hz) for p in runtime.enabled_processes()))
