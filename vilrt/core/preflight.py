"""Pre-flight: load and validate everything a run will use before any process starts.

`preflight(runtime)` loads every sub-config file the enabled processes read, with the same
loaders the processes use, then resolves the `entry` of every enabled process (module imported,
factory found); it also checks what the processes would otherwise meet only at their start: the
experiment's CAN bus opens (`_can`), the car's receivers are not the bench's emulated ones
(`_sensors`). Whatever is wrong raises a `ConfigError` naming the file and the dotted key, so a bad file
is refused with exit status 2 by `vilrt start` instead of surfacing in a child's log.

`CHECKS` is the table of what each process module reads; a module that is not in it (a demo or
test process) reads no sub-config.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from vilrt.config import ConfigError, RuntimeConfig, find_config, load, load_etc, use_runtime
from vilrt.core.runner import load_factory

SYS_CLASS_NET = Path("/sys/class/net")  # the network interfaces, socketcan's channels among them


def preflight(runtime: RuntimeConfig) -> None:
    """Raise ConfigError for the first bad entry or sub-config of the enabled processes."""
    use_runtime(runtime)  # the processes inherit it: they read the files checked here, with the same overrides
    modules = {p.entry.partition(":")[0] for p in runtime.enabled_processes()}
    needed = {check for module, checks in CHECKS.items() if module in modules for check in checks}
    for check in ORDER:  # each file once, the cheapest imports first: a bad file is reported fast
        if check in needed:
            check(runtime)
    if {"vilrt.processes.simlink", "vilrt.processes.simserver"} <= modules:
        _embedded_link(runtime)
    for process in runtime.enabled_processes():
        _resolve_entry(runtime, process.name, process.entry)


def _resolve_entry(runtime: RuntimeConfig, name: str, entry: str) -> None:
    key = f"process.{name}.entry"
    try:
        factory = load_factory(entry)
    except Exception as exc:  # noqa: BLE001 - any import failure is this entry's fault, reported as such
        raise ConfigError(runtime.stack, key, "an importable 'module:factory'", f"{entry!r} ({type(exc).__name__}: {exc})") from None
    if not callable(factory):
        raise ConfigError(runtime.stack, key, "a callable factory", f"{entry!r} (a {type(factory).__name__})")


# --- what each process module reads (the loaders it uses) -----------------------------------------
def _vehicle(runtime: RuntimeConfig) -> None:
    from vilrt.processes.bench_parts import vehicle_config

    vehicle_config(runtime.experiment)


def _track(runtime: RuntimeConfig) -> None:
    from vilrt.track import experiment_track

    name = runtime.experiment.track
    try:
        experiment_track(name)
    except ConfigError:  # sim_server.toml itself is bad: its own file and key
        raise
    except (OSError, ValueError) as exc:
        file, key = (runtime.source, "experiment.track") if name else (find_config("sim_server.toml"), "waypoints_csv")
        raise ConfigError(file, key, "a readable waypoint map", str(exc)) from None


def _lowlevel(runtime: RuntimeConfig) -> None:
    from vilrt.control.lowlevel_controller import LowLevelParams
    from vilrt.control.pedal_map import PedalMapParams
    from vilrt.drivers.actuators import ActuatorDriverParams

    load_etc(LowLevelParams, "lowlevel.toml")
    load(PedalMapParams, find_config(f"pedal_maps/{runtime.experiment.vehicle}.toml"))
    load_etc(ActuatorDriverParams, "actuators.toml")


def _controllers(runtime: RuntimeConfig) -> None:
    from vilrt.control.following_params import ControllersConfig

    load_etc(ControllersConfig, "controllers.toml")


def _simlink(runtime: RuntimeConfig) -> None:
    from vilrt.sim.params import SimLinkParams

    load_etc(SimLinkParams, "simlink.toml")


def _sensors(runtime: RuntimeConfig) -> None:
    """sensors.toml loads; on the car no receiver driver waits for a bench pty (only the simulated car creates it)."""
    from vilrt.drivers.gnss.sensors_config import BENCH_PTY, SensorDriversConfig

    cfg = load_etc(SensorDriversConfig, "sensors.toml")
    if runtime.profile != "car":
        return
    drivers = {p.entry.partition(":")[2] for p in runtime.enabled_processes() if p.entry.startswith("vilrt.processes.sensor_drivers:")}
    for kind in sorted(drivers):
        receiver = getattr(cfg, kind)
        if receiver.transport == "serial" and receiver.device == BENCH_PTY[kind]:
            raise ConfigError(find_config("sensors.toml"), f"{kind}.device",
                              f"the {kind} receiver's serial device (e.g. /dev/ttyACM0), or transport \"tcp\"/\"udp\" with its host and port",
                              f"{receiver.device!r}, the bench's emulated receiver (profile \"car\" has no simulated car to create it)")


def _can(runtime: RuntimeConfig) -> None:
    """The experiment's CAN bus opens: socketcan's channel is a network interface of this machine, and
    any interface but the bench's own `vilrt_shm` (made by the instance) is opened and closed with python-can."""
    exp = runtime.experiment
    if exp.can_interface == "vilrt_shm":
        return
    if exp.can_interface == "socketcan" and not (SYS_CLASS_NET / exp.can_channel).exists():
        raise ConfigError(runtime.source, "experiment.can_channel", "a CAN network interface of this machine (ip -details link show type can)",
                          f"{exp.can_channel!r}: no {SYS_CLASS_NET / exp.can_channel}")
    from vilrt.processes.bench_parts import bench_bus

    try:
        bench_bus(exp).shutdown()
    except Exception as exc:  # noqa: BLE001 - whatever python-can raises, the bus of this interface and channel does not open
        raise ConfigError(runtime.source, "experiment.can_interface", f"a python-can interface that opens channel {exp.can_channel!r}",
                          f"{exp.can_interface!r} ({type(exc).__name__}: {exc})") from None


def _embedded_link(runtime: RuntimeConfig) -> None:
    """The simlink and the embedded server must agree: the link's vehicle id is one the server
    hosts, and both use the same shared key (else every datagram is refused at run time)."""
    from vilrt.sim.params import SimLinkParams, SimServerParams

    link, server = load_etc(SimLinkParams, "simlink.toml"), load_etc(SimServerParams, "sim_server.toml")
    if link.vehicle_id not in server.vehicle_ids:
        raise ConfigError(find_config("simlink.toml"), "vehicle_id", f"one of sim_server.toml's vehicle_ids {list(server.vehicle_ids)}",
                          str(link.vehicle_id))
    if link.auth_key != server.auth_key:
        raise ConfigError(find_config("simlink.toml"), "auth_key", "the same key as sim_server.toml's auth_key",
                          "a different key" if link.auth_key else "no key")


def _obd(runtime: RuntimeConfig) -> None:
    from vilrt.drivers.obd_logger import ObdLoggerParams
    from vilrt.energy.energy_config import EnergyConfig

    load_etc(EnergyConfig, "energy.toml")
    load_etc(ObdLoggerParams, f"obd/{runtime.experiment.vehicle}.toml")


ORDER = (_can, _simlink, _sensors, _controllers, _obd, _track, _vehicle, _lowlevel)
CHECKS: dict[str, tuple[Callable[[RuntimeConfig], None], ...]] = {
    "vilrt.processes.plant": (_vehicle, _track, _sensors, _can),
    "vilrt.processes.sensor_drivers": (_sensors,),
    "vilrt.processes.lowlevel": (_lowlevel, _track, _can),
    "vilrt.processes.planner": (_controllers, _track),
    "vilrt.processes.simlink": (_simlink,),
    "vilrt.processes.simserver": (_track, _controllers),  # the microsimulation's CAVs
    "vilrt.processes.obdlogger": (_obd, _can),
    "vilrt.processes.recorder": (_track,),
}
