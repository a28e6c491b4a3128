"""Typed, frozen configuration loaded from TOML.

Every section of a config file maps onto a frozen dataclass; `build(cls, table, ...)` turns a
TOML table into that dataclass generically (fields of type bool, int, float, str, Path,
tuple[X, ...], a Literal, an optional `X | None`, or a nested dataclass; an array of tables
maps onto `tuple[SomeDataclass, ...]`). Any mismatch raises `ConfigError` naming the file, the
dotted key, what was expected and what was found, so an operator can fix a file without reading
code. Defaults live on the dataclasses; a file only states what differs.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

T = TypeVar("T")

ETC_DIR = Path(__file__).resolve().parent.parent / "etc"  # the checkout's etc/ (installs are editable)


class ConfigError(ValueError):
    """A config file is unreadable or does not match its schema."""

    def __init__(self, file: Path | str, key: str, expected: str, found: str):
        self.file, self.key, self.expected, self.found = str(file), key, expected, found
        where = f"{file}: key '{key}'" if key else f"{file}"
        super().__init__(f"{where}: expected {expected}, found {found}")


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
    for name, f in fields.items():
        if name not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            dotted = f"{prefix}.{name}" if prefix else name
            raise ConfigError(file, dotted, _type_name(hints[name]), "it missing")
    try:
        return cls(**kwargs)
    except ValueError as exc:  # __post_init__ range checks
        raise ConfigError(file, prefix or cls.__name__, "consistent values", str(exc)) from None


def read_toml(path: Path | str) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into a ConfigError."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(path, "", "a readable TOML file", f"{type(exc).__name__}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "", "valid TOML", f"a syntax error ({exc})") from None


def load(cls: type[T], path: Path | str) -> T:
    """Load a whole file into the dataclass `cls`."""
    return build(cls, read_toml(path), file=path)


# ----------------------------------------------------------------------------------------------
# The runtime's own schema (etc/vilrt.toml)


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """OS real-time settings for one process; refused settings are logged once and ignored."""

    sched_fifo_priority: int = 0  # 0 = keep SCHED_OTHER; 1..99 = SCHED_FIFO priority
    cpu_affinity: tuple[int, ...] = ()  # empty = any CPU
    gc: Literal["default", "disabled"] = "default"  # disabled: gc.freeze() after set-up, no automatic gc

    def __post_init__(self) -> None:
        if not 0 <= self.sched_fifo_priority <= 99:
            raise ValueError(f"sched_fifo_priority must be 0..99, got {self.sched_fifo_priority}")


@dataclass(frozen=True, slots=True)
class ProcessConfig:
    """One supervised process: what to run, how fast, and what happens when it fails."""

    name: str
    entry: str  # "package.module:factory"; factory(ctx) returns the loop body step(now_ns)
    rate_hz: float
    critical: bool = False  # death or silence latches the e-stop
    restart: Literal["always", "never"] = "always"
    heartbeat_timeout_s: float | None = None  # None: 5 periods + 0.3 s margin for a noisy VM
    startup_timeout_s: float = 15.0  # time allowed from spawn to the first heartbeat
    enabled: bool = True
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"process '{self.name}': rate_hz must be > 0, got {self.rate_hz}")
        if ":" not in self.entry:
            raise ValueError(f"process '{self.name}': entry must look like 'module:factory', got {self.entry!r}")

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    @property
    def heartbeat_timeout_ns(self) -> int:
        if self.heartbeat_timeout_s is not None:
            return round(self.heartbeat_timeout_s * 1e9)
        return 5 * self.period_ns + 300_000_000


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Supervisor timing: housekeeping period, shutdown grace, restart backoff."""

    check_period_s: float = 0.02
    shutdown_grace_s: float = 3.0
    restart_backoff_initial_s: float = 0.5
    restart_backoff_max_s: float = 10.0
    restart_backoff_reset_s: float = 30.0  # a process that ran this long gets its backoff reset


@dataclass(frozen=True, slots=True)
class InstanceConfig:
    """Identity of a running instance: its shared-memory namespace."""

    namespace: str = "vilrt"

    def __post_init__(self) -> None:
        if not self.namespace or not all(c.isalnum() or c in "_-" for c in self.namespace):
            raise ValueError(f"namespace must be letters, digits, '_' or '-', got {self.namespace!r}")


@dataclass(frozen=True, slots=True)
class ClockConfig:
    """Time source: the real monotonic clock, or a lock-step simulated clock."""

    mode: Literal["realtime", "lockstep"] = "realtime"


@dataclass(frozen=True, slots=True)
class ExperimentConfig:
    """What the bench runs: scenario (traffic), controller (planner), vehicle (plant and maps).

    The sub-configs of each process live in their own files under etc/ (controllers.toml,
    lowlevel.toml, sim_server.toml, simlink.toml, vehicles/<vehicle>.toml, obd/<vehicle>.toml,
    pedal_maps/<vehicle>.toml, energy.toml, track.toml).
    """

    scenario: Literal["us06", "udds", "microsim"] = "us06"
    controller: Literal["mpc_u", "mpc_c", "idm", "w99"] = "mpc_u"
    vehicle: Literal["icev", "ev"] = "icev"
    can_interface: str = "vilrt_shm"  # "socketcan" on the car
    can_channel: str = "vehicle"
    estop_decel_mps2: float = -3.0  # controlled stop of the low level when the e-stop is latched
    plan_max_age_s: float = 0.5  # the low level rejects an older plan (brakes)
    ego_max_age_s: float = 0.5  # the planner rejects an older ego state (plans braking)
    actuator_feedback_max_age_s: float = 0.5  # e-stop when the motor driver has been silent this long
    collision_slack_estop_m: float = 2.0  # e-stop when the MPC needs more collision slack than this
    stale_grace_s: float = 5.0  # after start, topic-staleness e-stop rules wait this long
    start_s_m: float = 20.0  # where the car starts on the track (clear of the lap seam at s = 0)

    def __post_init__(self) -> None:
        if not self.estop_decel_mps2 < 0:
            raise ValueError(f"estop_decel_mps2 must be negative, got {self.estop_decel_mps2}")


@dataclass(frozen=True, slots=True)
class FoxgloveConfig:
    """The Foxglove WebSocket bridge (process `foxglove`, off unless its table entry is enabled)."""

    host: str = "127.0.0.1"  # bind address; anything but loopback exposes the stack (a warning is logged)
    port: int = 8765  # 0: any free port (logged)
    max_rate_hz: float = 50.0  # per topic, at most this many messages a second (decimated by record time)
    origin_latitude_deg: float | None = None  # geodetic origin of the track frame (x east, y north):
    origin_longitude_deg: float | None = None  # set both to publish LocationFix for the map panel
    origin_altitude_m: float = 0.0
    backlog_messages: int = 1024  # per client; a slow client loses the oldest messages beyond this

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0..65535, got {self.port}")
        if not self.max_rate_hz > 0:
            raise ValueError(f"max_rate_hz must be > 0, got {self.max_rate_hz}")
        if (self.origin_latitude_deg is None) != (self.origin_longitude_deg is None):
            raise ValueError("origin_latitude_deg and origin_longitude_deg are set together or not at all")
        if self.origin_latitude_deg is not None and not -90 < self.origin_latitude_deg < 90:
            raise ValueError(f"origin_latitude_deg must be in (-90, 90), got {self.origin_latitude_deg}")
        if not self.backlog_messages > 0:
            raise ValueError(f"backlog_messages must be > 0, got {self.backlog_messages}")

    @property
    def loopback(self) -> bool:
        """True when `host` is "localhost" or a loopback address (127.0.0.0/8, ::1)."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:  # a host name: resolved by the server, not known to be loopback
            return False


@dataclass(frozen=True, slots=True, kw_only=True)
class RuntimeConfig:
    """The whole of etc/vilrt.toml; the process table ([[process]]) is required."""

    instance: InstanceConfig = field(default_factory=InstanceConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    foxglove: FoxgloveConfig = field(default_factory=FoxgloveConfig)
    process: tuple[ProcessConfig, ...]
    source: str = ""  # path of the file this was loaded from (set by load_runtime)
    overrides: tuple[str, ...] = ()  # "section.key=value" applied on top of the file (set by load_runtime)

    def __post_init__(self) -> None:
        names = [p.name for p in self.process]
        duplicated = sorted({n for n in names if names.count(n) > 1})
        if duplicated:
            raise ValueError(f"process names must be unique, repeated: {', '.join(duplicated)}")
        if not any(p.enabled for p in self.process):
            raise ValueError("the process table enables no process")

    def enabled_processes(self) -> tuple[ProcessConfig, ...]:
        return tuple(p for p in self.process if p.enabled)


DEFAULT_CONFIG = ETC_DIR / "vilrt.toml"


def _named_entry(entries: list, name: str, file: Path | str, key: str) -> dict:
    """The table of an array of tables whose `name` is `name` (e.g. `process.foxglove`)."""
    for entry in entries:
        if isinstance(entry, dict) and entry.get("name") == name:
            return entry
    names = ", ".join(str(e.get("name")) for e in entries if isinstance(e, dict))
    raise ConfigError(file, key, f"an entry named one of {names}", repr(name))


def apply_override(table: dict[str, Any], override: str, file: Path | str) -> None:
    """Apply one "section.key=value" override (value in TOML syntax, bare words as strings).

    An array of named tables is addressed by name: "process.foxglove.enabled=true".
    """
    key, sep, raw = override.partition("=")
    if not sep or not key.strip():
        raise ConfigError(file, override, "an override like section.key=value", repr(override))
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    *path, last = key.strip().split(".")
    node = table
    for part in path:
        if isinstance(node, list):
            node = _named_entry(node, part, file, key)
        elif isinstance(node, dict):
            node = node.setdefault(part, {})
        else:
            raise ConfigError(file, key, "a table on the way to the key", _describe(node))
    if not isinstance(node, dict):
        raise ConfigError(file, key, "a table on the way to the key", _describe(node))
    node[last] = value


def load_runtime(path: Path | str | None = None, overrides: tuple[str, ...] = ()) -> RuntimeConfig:
    """Load the runtime config (default: etc/vilrt.toml of this checkout), then apply overrides."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    table = read_toml(path)
    for key in ("source", "overrides"):
        if key in table:
            raise ConfigError(path, key, "no such key (it is set by the loader)", "a value")
    for override in overrides:
        apply_override(table, override, path)
    cfg = build(RuntimeConfig, table, file=path)
    return dataclasses.replace(cfg, source=str(path.resolve()), overrides=tuple(overrides))


def load_etc(cls: type[T], name: str) -> T:
    """Load a sub-config file from etc/ (e.g. "controllers.toml") into its dataclass."""
    return load(cls, ETC_DIR / name)
