"""Typed, frozen configuration loaded from TOML.

Every section of a config file maps onto a frozen dataclass; `build(cls, table, ...)` turns a
TOML table into that dataclass generically (fields of type bool, int, float, str, Path,
tuple[X, ...], a Literal, an optional `X | None`, or a nested dataclass; an array of tables
maps onto `tuple[SomeDataclass, ...]`). Any mismatch raises `ConfigError` naming the file, the
dotted key, what was expected and what was found, so an operator can fix a file without reading
code. Defaults live on the dataclasses; a file only states what differs.

Numbers must be finite, and a field declared with `between(lo, hi)` must lie in that range (the
bound sits next to the field). A `__post_init__` that checks values against each other raises
`FieldError(key, why)`, so the message still names the dotted key.

Where files are found (`find_config`, the one lookup every loader uses: runtime config, `load_etc`,
pedal maps, DBCs, tracks, the simulation server's waypoint map): a file given by path is that file;
a name (controllers.toml, vehicles/<vehicle>.toml, dbc/actuators.dbc, ...) is looked up in the run's
`RuntimeConfig.etc_dir` (the runtime config's own directory, or `instance.etc_dir` relative to it),
then in the packaged defaults (`vilrt/etc/`, package data: an installed vilrt runs from any
directory). So `--config DIR/vilrt.toml` takes the files DIR holds and the packaged defaults for
the rest. `load_etc` resolves names there once a process has called `use_etc_dir`.

Overrides (`--set`, campaign axes) live in one dotted namespace over every file: a key whose
first part is a section of vilrt.toml (`experiment.vehicle`, `process.foxglove.enabled`) changes
vilrt.toml; any other names a sub-config file by its path under etc/ and then a key inside it
(`controllers.mpc_u.q_a` -> controllers.toml `mpc_u.q_a`, `vehicles.icev.vehicle.body.mass_kg` ->
vehicles/icev.toml `vehicle.body.mass_kg`, `sim_server.sumo.num_cavs`). `load_runtime` checks
that each names a file; `use_runtime` hands the sub-file ones to `load_etc` (of this process and
of every process it starts), which applies them to the file they name: the one place every
process resolves them.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import math
import os
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

from vilrt.shm.names import check_name

T = TypeVar("T")

ETC_DIR = Path(__file__).resolve().parent / "etc"  # the packaged defaults (package data; the checkout's etc/ links here)
ETC_DIR_ENV = "VILRT_ETC_DIR"  # the sub-config directory of this process's run (set by use_etc_dir)
OVERRIDES_ENV = "VILRT_OVERRIDES"  # JSON list of this run's sub-config overrides (set by use_runtime)
# A loop faster than this sends its heartbeat (`health.<process>`) every few cycles, not every
# cycle: its statistics change once per second, the supervisor's silence timeout is hundreds of
# milliseconds, and 100 Hz heartbeats were a third of a bench recording's messages.
HEARTBEAT_MAX_HZ = 20.0


class ConfigError(ValueError):
    """A config file is unreadable or does not match its schema."""

    def __init__(self, file: Path | str, key: str, expected: str, found: str):
        self.file, self.key, self.expected, self.found = str(file), key, expected, found
        where = f"{file}: key '{key}'" if key else f"{file}"
        super().__init__(f"{where}: expected {expected}, found {found}")


class FieldError(ValueError):
    """Raised by a config dataclass's `__post_init__` for one field (`key`, relative to its table)."""

    def __init__(self, key: str, why: str):
        self.key = key
        super().__init__(why)


def between(lo: float, hi: float, default: Any = dataclasses.MISSING) -> Any:
    """A numeric config field whose values (each item of a tuple) must lie in [lo, hi]."""
    return field(default=default, metadata={"range": (lo, hi)})


# the range of every commanded braking acceleration (e-stop, fallbacks, braking limits): below zero,
# so a sign slip cannot make "braking" accelerate, and no harder than tyres brake
BRAKING_MPS2 = (-10.0, -0.1)


def check_ranges(obj: Any) -> None:
    """ConfigError when a field of the dataclass `obj` (one built in code, not read from a file)
    lies outside its `between` range."""
    for f in dataclasses.fields(obj):
        _check_range(f, getattr(obj, f.name), type(obj).__name__, f.name)


def _describe(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is tuple:
        return f"an array of {_type_name(typing.get_args(tp)[0])}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if tp is type(None):
        return "nothing"
    if dataclasses.is_dataclass(tp):
        return f"a table [{tp.__name__}]"
    if tp is float:
        return "a number"
    if tp is Path:
        return "a path string"
    return f"a {getattr(tp, '__name__', str(tp))}"


def _convert(tp: Any, value: Any, file: Path | str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(file, key, _type_name(tp), _describe(value))
        return build(tp, value, file=file, prefix=key)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(file, key, _type_name(tp), _describe(value))
        return value
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            if option is type(None):
                continue
            try:
                return _convert(option, value, file, key)
            except ConfigError:
                pass
        raise ConfigError(file, key, _type_name(tp), _describe(value))
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(file, key, _type_name(tp), _describe(value))
        item_type = typing.get_args(tp)[0]
        return tuple(_convert(item_type, item, file, f"{key}[{i}]") for i, item in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(file, key, "a number", _describe(value))
        if not math.isfinite(value):
            raise ConfigError(file, key, "a finite number", _describe(value))
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(file, key, "an integer", _describe(value))
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(file, key, "true or false", _describe(value))
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(file, key, "a string", _describe(value))
        return value
    if tp is Path:
        if not isinstance(value, str):
            raise ConfigError(file, key, "a path string", _describe(value))
        return Path(value)
    raise TypeError(f"config schema uses unsupported type {tp!r} at {key}")


def build(cls: type[T], table: dict[str, Any], *, file: Path | str = "<config>", prefix: str = "") -> T:
    """Build the frozen dataclass `cls` from a TOML table, validating every key."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{prefix}.{key}" if prefix else key
        if key not in fields:
            raise ConfigError(file, dotted, "one of the keys " + ", ".join(sorted(fields)), "an unknown key")
        kwargs[key] = _convert(hints[key], value, file, dotted)
        _check_range(fields[key], kwargs[key], file, dotted)
    for name, f in fields.items():
        if name not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            dotted = f"{prefix}.{name}" if prefix else name
            raise ConfigError(file, dotted, _type_name(hints[name]), "it missing")
    try:
        return cls(**kwargs)
    except FieldError as exc:  # __post_init__ checks of one field against others
        raise ConfigError(file, f"{prefix}.{exc.key}" if prefix else exc.key, "consistent values", str(exc)) from None
    except ValueError as exc:  # other __post_init__ checks
        raise ConfigError(file, prefix or cls.__name__, "consistent values", str(exc)) from None


def _check_range(f: dataclasses.Field, value: Any, file: Path | str, key: str) -> None:
    """Refuse a value (or tuple item) outside the field's `between(lo, hi)` range."""
    bounds = f.metadata.get("range")
    if bounds is None or value is None:
        return
    lo, hi = bounds
    for item_key, item in ([(f"{key}[{i}]", v) for i, v in enumerate(value)] if isinstance(value, tuple)
                           else [(key, value)]):
        if not lo <= item <= hi:
            kind = "an integer" if isinstance(item, int) else "a number"
            raise ConfigError(file, item_key, f"{kind} in [{lo:g}, {hi:g}]", _describe(item))


def read_toml(path: Path | str) -> dict[str, Any]:
    """Read a TOML file, turning I/O, encoding and syntax errors into a ConfigError (with the
    dotted key of the offending line where it has one, else its line number)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(path, "", "a readable TOML file", f"{type(exc).__name__}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8").removeprefix("\ufeff")  # a UTF-8 BOM, as some Windows editors write, is no TOML
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(path, f"line {line}", "a UTF-8 text file",
                          f"byte 0x{raw[exc.start]:02x} at offset {exc.start}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        at = re.search(r"at line (\d+)", str(exc))
        key = _key_at_line(text.splitlines(), int(at[1])) if at else ""
        raise ConfigError(path, key, "valid TOML", f"a syntax error ({exc})") from None


_HEADER = re.compile(r"\s*(\[\[?)\s*([^\]\s]+)\s*\]")
_ASSIGNMENT = re.compile(r"\s*([\w.\-\"']+)\s*=")


def _key_at_line(lines: list[str], lineno: int) -> str:
    """The dotted key that line `lineno` (1-based) of a TOML text assigns or declares, for the
    messages of syntax errors; "line N" when the line holds neither."""
    table, arrays = "", {}
    for line in lines[:lineno - 1]:
        header = _HEADER.match(line)
        if header and header[1] == "[[":
            arrays[header[2]] = arrays.get(header[2], -1) + 1
            table = f"{header[2]}[{arrays[header[2]]}]"
        elif header:
            table = header[2]
    line = lines[lineno - 1] if 0 < lineno <= len(lines) else ""
    header, assignment = _HEADER.match(line), _ASSIGNMENT.match(line)
    if header:
        return header[2]
    if assignment:
        return f"{table}.{assignment[1]}" if table else assignment[1]
    return f"line {lineno}"


def load(cls: type[T], path: Path | str) -> T:
    """Load a whole file into the dataclass `cls`."""
    return build(cls, read_toml(path), file=path)


# ----------------------------------------------------------------------------------------------
# The runtime's own schema (etc/vilrt.toml)


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """OS real-time settings for one process; refused settings are logged once and ignored."""

    sched_fifo_priority: int = between(0, 99, 0)  # 0 = keep SCHED_OTHER; 1..99 = SCHED_FIFO priority
    cpu_affinity: tuple[int, ...] = between(0, 1023, ())  # empty = any CPU
    gc: Literal["default", "disabled"] = "default"  # disabled: gc.freeze() after set-up, no automatic gc


@dataclass(frozen=True, slots=True)
class ProcessConfig:
    """One supervised process of a stack table (`vilrt.core.stack`): what to run, how fast, which topics
    it writes and reads, the profiles it belongs to, and what happens when it fails."""

    name: str
    entry: str  # "package.module:factory"; factory(ctx) returns the loop body step(now_ns)
    rate_hz: float = between(0.1, 1000.0)
    critical: bool = False  # death or silence latches the e-stop
    restart: Literal["always", "never"] = "always"
    # a restart continues where the process left off (the plant from its last truth, the recorder
    # in a new file); False: a restart starts its state over (the simulation server's world), so
    # the process's death latches the e-stop for a fault: the run is void from there
    resumes: bool = True
    heartbeat_timeout_s: float | None = between(0.01, 600.0, None)  # None: from [supervisor] heartbeat_periods, _margin_s
    startup_timeout_s: float = between(0.1, 600.0, 15.0)  # time allowed from spawn to the first heartbeat
    enabled: bool = True
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    writes: tuple[str, ...] = ()  # topics only this process writes
    fallback_writes: tuple[str, ...] = ()  # topics it writes when no other process of the run does (the plant's sensors)
    reads: tuple[str, ...] = ()  # topics it may read; "*" = every topic (recorder, bridge)
    reads_in_order: bool = False  # takes every record of what it reads with next() and writes no topic from them (recorder)
    links: tuple[str, ...] = ()  # what it shares with other processes outside the topics (a CAN bus, a serial line, a socket)
    # lock-step with several workers: which of the instance's CPUs it runs on (0: the supervisor's), so
    # that the processes that hand over to each other most share a CPU and cross-CPU wake-ups stay few
    lane: int = between(0, 15, 0)
    profiles: tuple[str, ...] = ("bench", "car")  # the stack profiles that run it

    def __post_init__(self) -> None:
        module, sep, factory = self.entry.partition(":")
        if not (sep and module and factory):
            raise FieldError("entry", f"process '{self.name}': entry must look like 'module:factory', got {self.entry!r}")
        if self.heartbeat_timeout_s is not None and self.heartbeat_timeout_s * 1e9 < 2 * self.heartbeat_period_ns:
            raise FieldError("heartbeat_timeout_s", f"process '{self.name}': heartbeat_timeout_s must cover at least two "
                                                    f"heartbeat periods ({2 * self.heartbeat_period_ns * 1e-9:g} s), "
                                                    f"got {self.heartbeat_timeout_s:g}")

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def heartbeat_cycles(self) -> int:
        """Loop cycles per heartbeat: 1 up to `HEARTBEAT_MAX_HZ`, else the fewest that keep the
        heartbeat at or under it (100 Hz: every 5th cycle; 50 Hz: every 3rd)."""
        return max(1, math.ceil(self.rate_hz / HEARTBEAT_MAX_HZ - 1e-9))

    @property
    def heartbeat_period_ns(self) -> int:
        return self.heartbeat_cycles * self.period_ns

    def heartbeat_timeout_ns(self, supervisor: SupervisorConfig) -> int:
        """Its own `heartbeat_timeout_s`, else `supervisor.heartbeat_periods` of its heartbeat
        period plus the margin."""
        if self.heartbeat_timeout_s is not None:
            return round(self.heartbeat_timeout_s * 1e9)
        return supervisor.heartbeat_periods * self.heartbeat_period_ns + round(supervisor.heartbeat_margin_s * 1e9)

    def may_read(self, topic: str) -> bool:
        return "*" in self.reads or topic in self.reads


@dataclass(frozen=True, slots=True, kw_only=True)
class ProcessSettings:
    """What `etc/vilrt.toml` may override of a stack table entry (`[process.NAME]`, or
    `--set process.NAME.KEY=VALUE`): the rest of the entry (entry, topics, profiles) is the table's."""

    enabled: bool
    rate_hz: float = between(0.1, 1000.0)
    critical: bool
    restart: Literal["always", "never"]
    heartbeat_timeout_s: float | None = between(0.01, 600.0, None)
    startup_timeout_s: float = between(0.1, 600.0)
    realtime: RealtimeConfig

    @staticmethod
    def table_of(process: ProcessConfig) -> dict[str, Any]:
        """`process`'s settings as the TOML table they would be written as (the base an override edits)."""
        table: dict[str, Any] = {f.name: getattr(process, f.name) for f in dataclasses.fields(ProcessSettings)
                                 if getattr(process, f.name) is not None}
        rt = process.realtime
        table["realtime"] = {"sched_fifo_priority": rt.sched_fifo_priority, "cpu_affinity": list(rt.cpu_affinity), "gc": rt.gc}
        return table


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Supervisor timing: housekeeping period, shutdown grace, restart backoff."""

    check_period_s: float = between(0.001, 1.0, 0.02)
    shutdown_grace_s: float = between(0.0, 60.0, 3.0)
    restart_backoff_initial_s: float = between(0.01, 600.0, 0.5)
    restart_backoff_max_s: float = between(0.01, 3600.0, 10.0)
    restart_backoff_reset_s: float = between(0.0, 86400.0, 30.0)  # a process that ran this long gets its backoff reset
    # a process is silent after this many of its heartbeat periods (`ProcessConfig.heartbeat_cycles`)
    # without a heartbeat, plus the margin: a loaded VM pauses every process at once for up to
    # ~230 ms (cyclictest), which must not count
    heartbeat_periods: int = between(2, 10_000, 5)
    heartbeat_margin_s: float = between(0.0, 60.0, 0.3)
    # start processes by forking a server that has their modules imported (vilrt.core.forkserver);
    # false: a fresh interpreter per process (~0.4 s more CPU per process start)
    fork_server: bool = True
    # real time: idle CPUs wake within this many us for the run (the kernel's CPU latency QoS,
    # vilrt.core.cpu_latency, as cyclictest requests it); -1: the kernel's own idle states
    cpu_latency_us: int = between(-1, 1_000_000, 0)

    def __post_init__(self) -> None:
        if self.restart_backoff_max_s < self.restart_backoff_initial_s:
            raise FieldError("restart_backoff_max_s", f"restart_backoff_max_s must be >= restart_backoff_initial_s "
                                                      f"({self.restart_backoff_initial_s:g}), got {self.restart_backoff_max_s:g}")


@dataclass(frozen=True, slots=True)
class InstanceConfig:
    """Identity of a running instance (its shared-memory namespace) and where its sub-configs are."""

    namespace: str = "vilrt"
    etc_dir: str = ""  # where sub-config files are looked up first, relative to the runtime config file; "" = its directory (then: the packaged defaults); it must exist

    def __post_init__(self) -> None:
        try:
            check_name("namespace", self.namespace)
        except ValueError as exc:
            raise FieldError("namespace", str(exc)) from None


@dataclass(frozen=True, slots=True)
class ClockConfig:
    """Time source: the real monotonic clock, or a lock-step simulated clock."""

    mode: Literal["realtime", "lockstep"] = "realtime"
    # lock-step: "auto" pins the instance (supervisor and processes) to one free CPU, "off" lets them
    # run on any (`vilrt.core.cpu_claim`)
    lockstep_cpu: Literal["auto", "off"] = "auto"
    # lock-step: how many processes may take their turns side by side; 1 is one at a time. More
    # overlap the turns of processes that do not interact (`vilrt.core.turns`), with the same
    # topics byte for byte; "auto" pins the instance to this many free CPUs
    lockstep_workers: int = between(1, 16, 1)
    # lock-step: "separate" runs every process as an OS process of its own; "fused" runs their
    # loops inside the supervisor's process, turn after turn, with the same topics byte for byte
    # and no hand-overs (`vilrt.core.fused`: faster, but no isolation; one worker only)
    lockstep_processes: Literal["separate", "fused"] = "separate"

    def __post_init__(self) -> None:
        if self.lockstep_processes == "fused" and self.lockstep_workers > 1:
            raise FieldError("lockstep_processes", f"fused processes take their turns one at a time, so "
                             f"lockstep_workers must be 1 (it is {self.lockstep_workers})")


# the controller kinds (`experiment.controller`, the keys of `vilrt.control.controllers.BUILDERS`)
# and the paper's name of each; config files, command lines and campaign files accept either spelling
PAPER_CONTROLLER_NAMES = {"mpc_u": "mpc-u", "mpc_c": "mpc-c", "idm": "idm", "w99": "wie"}
CONTROLLER_SPELLINGS = tuple(dict.fromkeys([*PAPER_CONTROLLER_NAMES.values(), *PAPER_CONTROLLER_NAMES]))
ControllerName = Literal[CONTROLLER_SPELLINGS]  # type: ignore[valid-type]


def controller_kind(name: str) -> str:
    """The controller kind of a paper's name ("wie" -> "w99", "mpc-u" -> "mpc_u"); a kind, or any
    other name, as it is."""
    return {paper: kind for kind, paper in PAPER_CONTROLLER_NAMES.items()}.get(name, name)


@dataclass(frozen=True, slots=True)
class ExperimentConfig:
    """What the bench runs: scenario (traffic), controller (planner), vehicle (plant and maps).

    The sub-configs of each process live in their own files under etc/ (controllers.toml,
    lowlevel.toml, sim_server.toml, simlink.toml, vehicles/<vehicle>.toml, obd/<vehicle>.toml,
    pedal_maps/<vehicle>.toml, energy.toml, track.toml).
    """

    scenario: Literal["us06", "udds", "microsim"] = "us06"
    controller: ControllerName = "mpc_u"  # a paper's name ("wie") is stored as its kind ("w99")
    vehicle: Literal["icev", "ev"] = "icev"
    can_interface: str = "vilrt_shm"  # "socketcan" on the car
    can_channel: str = "vehicle"
    estop_decel_mps2: float = between(*BRAKING_MPS2, -3.0)  # controlled stop of the low level when the e-stop is latched
    plan_max_age_s: float = between(0.01, 10.0, 0.5)  # the low level rejects an older plan (brakes)
    ego_max_age_s: float = between(0.01, 10.0, 0.5)  # the planner rejects an older ego state (plans braking)
    actuator_feedback_max_age_s: float = between(0.01, 10.0, 0.5)  # e-stop when the motor driver has been silent this long
    collision_slack_estop_m: float = between(0.0, 100.0, 2.0)  # e-stop when the MPC needs more collision slack than this
    stale_grace_s: float = between(0.0, 600.0, 5.0)  # after start, topic-staleness e-stop rules wait this long
    # e-stop when the newest record of a topic is older than this: its period plus a VM pause
    # (cyclictest sees single pauses of up to ~230 ms that stop every process at once), so one
    # late cycle never latches; RTK allows for the receivers' dropouts on top of its 10 Hz
    plan_stale_estop_s: float = between(0.05, 60.0, 0.6)  # planner.plan, 10 Hz
    ins_stale_estop_s: float = between(0.01, 60.0, 0.5)  # sensors.ins, 100 Hz
    rtk_stale_estop_s: float = between(0.05, 60.0, 1.0)  # sensors.rtk, 10 Hz
    surroundings_stale_estop_s: float = between(0.05, 60.0, 0.6)  # sim.surroundings, 10 Hz
    moving_v_d_mps: float = between(0.0, 50.0, 1.0)  # the collision-slack rule applies above this v_d (at
    # standstill behind a close PV, the start of a drive cycle, the MPC-U buffer is violated by design)
    start_s_m: float = between(0.0, 100_000.0, 20.0)  # where the car starts on the track (clear of the lap seam at s = 0)
    # the simulated car's random draws (its sensors' noise, the MAF truth's scatter): a campaign's
    # seed key for repetitions of a drive cycle, whose traffic has no random part
    plant_seed: int = between(0, 2**31 - 1, 0)
    track: str = ""  # "" = the paper's stadium; a track directory: etc/tracks/<name> (vilrt track survey) or a path with "/"

    def __post_init__(self) -> None:
        object.__setattr__(self, "controller", controller_kind(self.controller))


@dataclass(frozen=True, slots=True)
class FoxgloveConfig:
    """The Foxglove WebSocket bridge (process `foxglove`, off unless its table entry is enabled)."""

    host: str = "127.0.0.1"  # bind address; anything but loopback exposes the stack (a warning is logged)
    port: int = between(0, 65535, 8765)  # 0: any free port (logged)
    max_rate_hz: float = between(0.1, 1000.0, 50.0)  # per topic, at most this many messages a second (decimated by record time)
    origin_latitude_deg: float | None = between(-89.999, 89.999, None)  # geodetic origin of the track frame (x east,
    origin_longitude_deg: float | None = between(-180.0, 180.0, None)  # y north): set both to publish LocationFix
    origin_altitude_m: float = between(-1000.0, 10_000.0, 0.0)
    backlog_messages: int = between(1, 1_000_000, 1024)  # per client; a slow client loses the oldest messages beyond this

    def __post_init__(self) -> None:
        if (self.origin_latitude_deg is None) != (self.origin_longitude_deg is None):
            raise FieldError("origin_longitude_deg", "origin_latitude_deg and origin_longitude_deg are set together or not at all")

    @property
    def loopback(self) -> bool:
        """True when `host` is "localhost" or a loopback address (127.0.0.0/8, ::1)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:  # a host name: resolved by the server, not known to be loopback
            return False


Profile = Literal["bench", "car"]


@dataclass(frozen=True, slots=True, kw_only=True)
class RuntimeConfig:
    """The whole of etc/vilrt.toml: the stack table and profile to run, per-process overrides
    (`[process.NAME]`, resolved into `processes` by `load_runtime`) and the sections above."""

    stack: str = "vilrt.core.stack:STACK"  # "module:ATTR" of the stack table (vilrt.core.stack.Stack)
    profile: Profile = "bench"  # bench: simulated car and simulation server; car: the vehicle computer
    instance: InstanceConfig = field(default_factory=InstanceConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    foxglove: FoxgloveConfig = field(default_factory=FoxgloveConfig)
    processes: tuple[ProcessConfig, ...] = ()  # the profile's table entries, overrides applied (set by load_runtime)
    source: str = ""  # path of the file this was loaded from (set by load_runtime)
    overrides: tuple[str, ...] = ()  # "section.key=value" applied on top of the file (set by load_runtime)

    def enabled_processes(self) -> tuple[ProcessConfig, ...]:
        return tuple(p for p in self.processes if p.enabled)

    @property
    def etc_dir(self) -> Path:
        """Where this run's sub-config files are looked up first (`find_config`): `instance.etc_dir`
        from the runtime config's directory, unset: that directory itself (its sibling files)."""
        base = Path(self.source).parent if self.source else ETC_DIR
        return (base / self.instance.etc_dir).resolve()


DEFAULT_CONFIG = ETC_DIR / "vilrt.toml"
LOADER_KEYS = ("processes", "source", "overrides")  # set by load_runtime, never by a file


def split_override(override: str, file: Path | str) -> tuple[str, str]:
    """("section.key", "value text") of a "section.key=value" override."""
    key, sep, raw = override.partition("=")
    if not sep or not key.strip():
        raise ConfigError(file, override, "an override like section.key=value", repr(override))
    return key.strip(), raw


def apply_override(table: dict[str, Any], override: str, file: Path | str) -> None:
    """Apply one "section.key=value" override (value in TOML syntax, bare words as strings); a
    process of the stack table is a table too: "process.foxglove.enabled=true"."""
    key, raw = split_override(override, file)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    *path, last = key.split(".")
    node = table
    for part in path:
        if not isinstance(node, dict):
            raise ConfigError(file, key, "a table on the way to the key", _describe(node))
        node = node.setdefault(part, {})
    if not isinstance(node, dict):
        raise ConfigError(file, key, "a table on the way to the key", _describe(node))
    node[last] = value


def resolve_processes(table: Any, entries: tuple[ProcessConfig, ...], file: Path | str) -> tuple[ProcessConfig, ...]:
    """The stack table `entries` with the `[process.NAME]` settings of `table` applied, validated
    like any other key (`process.NAME.KEY`)."""
    table = {} if table is None else table
    if not isinstance(table, dict):
        raise ConfigError(file, "process", "a table of [process.NAME] tables", _describe(table))
    by_name = {p.name: p for p in entries}
    for name, settings in table.items():
        if name not in by_name:
            first = next(iter(settings), "") if isinstance(settings, dict) else ""
            raise ConfigError(file, f"process.{name}.{first}".rstrip("."),
                              "a process of the profile: " + ", ".join(by_name), "an unknown process")
    resolved = []
    for p in entries:
        override = table.get(p.name, {})
        if not isinstance(override, dict):
            raise ConfigError(file, f"process.{p.name}", "a table [ProcessSettings]", _describe(override))
        merged = ProcessSettings.table_of(p)
        merged.update({k: v for k, v in override.items() if k != "realtime"})
        if "realtime" in override:
            merged["realtime"] = ({**merged["realtime"], **override["realtime"]}
                                  if isinstance(override["realtime"], dict) else override["realtime"])
        settings = build(ProcessSettings, merged, file=file, prefix=f"process.{p.name}")
        try:
            resolved.append(dataclasses.replace(p, **{f.name: getattr(settings, f.name)
                                                       for f in dataclasses.fields(ProcessSettings)}))
        except FieldError as exc:
            raise ConfigError(file, f"process.{p.name}.{exc.key}", "consistent values", str(exc)) from None
    if not any(p.enabled for p in resolved):
        raise ConfigError(file, "process", "at least one enabled process", "the profile enables no process")
    return tuple(resolved)


def load_runtime(path: Path | str | None = None, overrides: tuple[str, ...] = ()) -> RuntimeConfig:
    """Load the runtime config (default: the packaged etc/vilrt.toml), then apply overrides,
    and resolve its profile of the stack table (`vilrt.core.stack.load_stack`)."""
    from vilrt.core.stack import load_stack  # the stack table imports this module

    path = Path(path) if path is not None else DEFAULT_CONFIG
    table = read_toml(path)
    for key in LOADER_KEYS:
        if key in table:
            raise ConfigError(path, key, "no such key (it is set by the loader)", "a value")
    sub = sub_config_overrides(overrides)
    for override in overrides:
        if override not in sub:
            apply_override(table, override, path)
    process_table = table.pop("process", None)
    cfg = build(RuntimeConfig, table, file=path)
    stack = load_stack(cfg.stack, path)
    processes = resolve_processes(process_table, stack.profile(cfg.profile), path)
    cfg = dataclasses.replace(cfg, processes=processes, source=str(path.resolve()), overrides=tuple(overrides))
    if not cfg.etc_dir.is_dir():  # a typo would silently run every sub-config from the packaged defaults
        raise ConfigError(path, "instance.etc_dir", "a directory (relative to this file)", f"{cfg.etc_dir}, which is no directory")
    for override in sub:
        key = split_override(override, path)[0]
        if sub_config_key(cfg.etc_dir, key) is None:
            raise ConfigError(path, key, "a section of this file or a file under "
                              f"{cfg.etc_dir} and a key in it (e.g. controllers.mpc_u.q_a)", "no such file")
    return cfg


# vilrt.toml's own sections and keys ("process": the [process.NAME] settings over the stack table)
RUNTIME_SECTIONS = frozenset({f.name for f in dataclasses.fields(RuntimeConfig)} - set(LOADER_KEYS) | {"process"})


def sub_config_overrides(overrides: tuple[str, ...] | list[str]) -> list[str]:
    """The overrides that are not of vilrt.toml's own sections (they name a sub-config file)."""
    return [o for o in overrides if o.partition("=")[0].strip().split(".")[0] not in RUNTIME_SECTIONS]


def sub_config_key(etc: Path, key: str) -> tuple[str, str] | None:
    """(file name under `etc`, key inside it) that a dotted override key names, or None:
    "controllers.mpc_u.q_a" -> ("controllers.toml", "mpc_u.q_a"),
    "vehicles.icev.vehicle.body.mass_kg" -> ("vehicles/icev.toml", "vehicle.body.mass_kg")."""
    parts = key.split(".")
    for i in range(1, len(parts)):
        name = "/".join(parts[:i]) + ".toml"
        if find_config(name, etc).is_file():
            return name, ".".join(parts[i:])
    return None


def use_runtime(runtime: RuntimeConfig) -> None:
    """Make `load_etc` of this process (and of the processes it starts) read this run's
    sub-config directory and apply its sub-config overrides."""
    use_etc_dir(runtime.etc_dir)
    os.environ[OVERRIDES_ENV] = json.dumps(sub_config_overrides(runtime.overrides))


def use_etc_dir(path: Path) -> None:
    """Make `load_etc` of this process (and of the processes it starts) read from `path`."""
    os.environ[ETC_DIR_ENV] = str(path)


def etc_dir() -> Path:
    """The sub-config directory of this process: the one given to `use_etc_dir`, else the packaged defaults."""
    return Path(os.environ.get(ETC_DIR_ENV) or ETC_DIR)


def find_config(name: Path | str, etc: Path | str | None = None) -> Path:
    """The file a loader reads for `name`: an absolute path is that file; a relative name is
    `etc/name` when that exists (`etc`: the run's sub-config directory, default `etc_dir()`), else
    the packaged default `vilrt/etc/name` (returned even when missing: reading it names the path)."""
    path = Path(name)
    if path.is_absolute():
        return path
    first = Path(etc) if etc is not None else etc_dir()
    if (first / path).exists():
        return first / path
    return ETC_DIR / path


CONFIG_TOPS_EXTRA = ("tracks",)  # top-level names of a config directory beyond the packaged ones (`vilrt track survey`)


def config_names(etc: Path | str) -> list[str]:
    """The relative names (posix) of every file a run with sub-config directory `etc` can read
    (`find_config` says which copy): the packaged defaults, and the files of `etc` under the
    names the packaged directory has at its top level (or `tracks/`), so a config file kept in a
    directory of other things takes in none of them."""
    tops = {p.name for p in ETC_DIR.iterdir()} | set(CONFIG_TOPS_EXTRA)
    names = {p.relative_to(ETC_DIR).as_posix() for p in ETC_DIR.rglob("*") if p.is_file()}
    etc = Path(etc)
    for top in sorted(tops):
        entry = etc / top
        found = [entry] if entry.is_file() else sorted(entry.rglob("*")) if entry.is_dir() else []
        names |= {p.relative_to(etc).as_posix() for p in found if p.is_file()}
    return sorted(names)


def load_etc(cls: type[T], name: str) -> T:
    """Load a sub-config file of this run (e.g. "controllers.toml") into its dataclass, with the
    run's overrides of that file applied (see `use_runtime`)."""
    etc = etc_dir()
    path = find_config(name, etc)
    table = read_toml(path)
    for override in json.loads(os.environ.get(OVERRIDES_ENV) or "[]"):
        key, raw = split_override(override, path)
        named = sub_config_key(etc, key)
        if named is not None and named[0] == name:
            apply_override(table, f"{named[1]}={raw}", path)
    return build(cls, table, file=path)
