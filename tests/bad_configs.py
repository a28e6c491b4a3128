"""The table of bad configurations (one `Case` each) and how `vilrt start`'s answer to one is
judged: shared by `tests/test_config_errors.py` and the config campaign of `tools/fault_campaign.py`.

A case edits one file of a copy of etc/ (or passes extra `vilrt start` arguments); the answer must
be exit 2 with the edited file and the dotted key (or line) on stderr, the expected word, and no
traceback."""

import re
import shutil
import subprocess
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from vilrt.config import ETC_DIR
from vilrt.core.stack import STACK


@dataclass(frozen=True)
class Case:
    id: str
    file: str  # relative to the temp etc/ copy
    edit: Callable[[bytes], bytes | None] | None = None  # None result: the file is deleted
    key: str = ""  # the dotted key (or "line N") the message must name; "" for whole-file errors
    args: tuple[str, ...] = ()
    found: str = ""  # a word the message must contain


def append(text: str) -> Callable[[bytes], bytes]:
    return lambda raw: raw + text.encode()


def sub(old: str, new: str) -> Callable[[bytes], bytes]:
    def edit(raw: bytes) -> bytes:
        assert old.encode() in raw, f"{old!r} not in the file"
        return raw.replace(old.encode(), new.encode(), 1)
    return edit


def delete(_raw: bytes) -> None:
    return None


def binary(raw: bytes) -> bytes:
    return raw[:40] + b"\xff\xfe\x00\x9c" + raw[40:]


V = "vilrt.toml"
SUPERVISOR_LINE = 1 + (ETC_DIR / V).read_text().splitlines().index("[supervisor]")  # where a broken header is reported


def process_table(name: str, text: str) -> Callable[[bytes], bytes]:
    """Append `[process.NAME]` settings (over the stack table entry) to the file."""
    return append(f"\n[process.{name}]\n{text}\n")


def can(interface: str, channel: str) -> Callable[[bytes], bytes]:
    """The experiment's CAN bus set to `interface` and `channel`."""
    set_interface = sub('can_interface = "vilrt_shm"', f'can_interface = "{interface}"')
    set_channel = sub('can_channel = "vehicle"', f'can_channel = "{channel}"')
    return lambda raw: set_channel(set_interface(raw))


CAR = ("--set", "profile=car")  # the vehicle computer's processes


def disable_all(raw: bytes) -> bytes:
    """Every process of the bench profile disabled."""
    names = [p.name for p in STACK.profile("bench") if p.name != "foxglove"]  # the file already disables foxglove
    return raw + "".join(f"\n[process.{n}]\nenabled = false\n" for n in names).encode()


CASES = [
    # syntax, encoding, duplicates
    Case("syntax-header", V, sub("[supervisor]", "[supervisor"), f"line {SUPERVISOR_LINE}", found="syntax error"),
    Case("syntax-value", V, sub("check_period_s = 0.02", "check_period_s = "), "supervisor.check_period_s", found="syntax error"),
    Case("duplicate-key", V, sub("shutdown_grace_s = 3.0", "shutdown_grace_s = 3.0\nshutdown_grace_s = 4.0"),
         "supervisor.shutdown_grace_s", found="Cannot overwrite"),
    Case("duplicate-table", V, append("\n[clock]\nmode = 'lockstep'\n"), "clock", found="twice"),
    Case("unknown-process", V, process_table("plantt", "enabled = false"), "process.plantt.enabled", found="unknown process"),
    Case("binary-file", V, binary, "line 1", found="0xff"),
    Case("binary-controllers", "controllers.toml", binary, "line", found="UTF-8"),
    # unknown keys, wrong types, missing keys
    Case("unknown-section", V, append("\n[bogus]\nx = 1\n"), "bogus", found="unknown key"),
    Case("unknown-key", V, sub("check_period_s = 0.02", "check_period = 0.02"), "supervisor.check_period", found="unknown key"),
    Case("wrong-type-number", V, sub("stale_grace_s = 5.0", 'stale_grace_s = "5"'), "experiment.stale_grace_s", found="str '5'"),
    Case("wrong-type-bool", V, process_table("plant", 'critical = "yes"'), "process.plant.critical", found="str 'yes'"),
    Case("bad-literal", V, sub("sched_fifo_priority = 0", 'gc = "sometimes"'), "process.lowlevel.realtime.gc", found="sometimes"),
    Case("entry-in-file", V, process_table("recorder", 'entry = "x:y"'), "process.recorder.entry", found="unknown key"),
    Case("bad-profile", V, sub('profile = "bench"', 'profile = "lab"'), "profile", found="lab"),
    Case("bad-namespace", V, sub('namespace = "vilrt"', 'namespace = "a/b"'), "instance.namespace", found="letters"),
    Case("nothing-enabled", V, disable_all, "process", found="enables no process"),
    # NaN, inf and out-of-range numbers
    Case("nan", V, sub("stale_grace_s = 5.0", "stale_grace_s = nan"), "experiment.stale_grace_s", found="nan"),
    Case("inf", V, sub("plan_max_age_s = 0.5", "plan_max_age_s = inf"), "experiment.plan_max_age_s", found="inf"),
    Case("rate-huge", V, process_table("plant", "rate_hz = 1e12"), "process.plant.rate_hz", found="in [0.1, 1000]"),
    Case("rate-zero", V, process_table("planner", "rate_hz = 0"), "process.planner.rate_hz", found="in [0.1, 1000]"),
    Case("heartbeat-negative", V, process_table("recorder", "heartbeat_timeout_s = -1.0"),
         "process.recorder.heartbeat_timeout_s", found="-1.0"),
    Case("heartbeat-short", V, process_table("planner", "heartbeat_timeout_s = 0.15"),
         "process.planner.heartbeat_timeout_s", found="two heartbeat periods"),
    Case("heartbeat-short-fast-loop", V, process_table("lowlevel", "heartbeat_timeout_s = 0.05"),  # 5 of its periods,
         "process.lowlevel.heartbeat_timeout_s", found="two heartbeat periods (0.1 s)"),  # but 1 of its heartbeats
    Case("check-period-negative", V, sub("check_period_s = 0.02", "check_period_s = -0.02"), "supervisor.check_period_s",
         found="-0.02"),
    Case("estop-decel-positive", V, sub("estop_decel_mps2 = -3.0", "estop_decel_mps2 = 3.0"), "experiment.estop_decel_mps2",
         found="3.0"),
    Case("fifo-priority", V, sub("sched_fifo_priority = 0", "sched_fifo_priority = 150"),
         "process.lowlevel.realtime.sched_fifo_priority", found="150"),
    Case("cpu-latency-negative", V, sub("cpu_latency_us = 0", "cpu_latency_us = -2"), "supervisor.cpu_latency_us",
         found="-2"),
    Case("cpu-latency-float", V, sub("cpu_latency_us = 0", "cpu_latency_us = 0.5"), "supervisor.cpu_latency_us",
         found="0.5"),
    Case("etc-dir-missing", V, sub('etc_dir = "."', 'etc_dir = "ect"'), "instance.etc_dir", found="no directory"),
    Case("backoff-inconsistent", V, sub("restart_backoff_max_s = 10.0", "restart_backoff_max_s = 0.1"),
         "supervisor.restart_backoff_max_s", found="restart_backoff_initial_s"),
    # the stack table, resolved before any process is forked
    Case("stack-no-module", V, sub('profile = "bench"', 'stack = "vilrt.nothing:STACK"'), "stack", found="ModuleNotFoundError"),
    Case("stack-no-table", V, sub('profile = "bench"', 'stack = "vilrt.core.stack:NOTHING"'), "stack", found="AttributeError"),
    Case("stack-not-a-table", V, sub('profile = "bench"', 'stack = "vilrt.core.stack:BENCH"'), "stack", found="a tuple"),
    # bad overrides
    Case("override-nan", V, args=("--set", "experiment.stale_grace_s=nan"), key="experiment.stale_grace_s", found="finite"),
    Case("override-unknown", V, args=("--set", "experiment.nope=1"), key="experiment.nope", found="unknown key"),
    Case("override-form", V, args=("--set", "nonsense"), key="nonsense", found="section.key=value"),
    Case("override-range", V, args=("--set", "supervisor.check_period_s=-1"), key="supervisor.check_period_s", found="-1"),
    Case("override-section", V, args=("--set", "clock=3"), key="clock", found="int 3"),
    Case("override-unknown-process", V, args=("--set", "process.rate_hz=1"), key="process.rate_hz", found="unknown process"),
    Case("override-braking-positive", "controllers.toml", args=("--set", "controllers.fallback_decel_mps2=2.0"),
         key="fallback_decel_mps2", found="2.0"),
    Case("override-horizon-short", "controllers.toml", args=("--set", "controllers.mpc_u.horizon_steps=1"),
         key="mpc_u.horizon_steps", found="int 1"),
    Case("override-motor-timeout", "vehicles/icev.toml", args=("--set", "vehicles.icev.motor_driver.command_timeout_s=100"),
         key="motor_driver.command_timeout_s", found="100"),
    Case("override-controllers-kind", "controllers.toml", args=("--set", "controllers.kind=idm"), key="kind",
         found="unknown key"),
    # unreadable runtime config
    Case("config-missing", V, delete, found="FileNotFoundError"),
    # every sub-config the stack reads, validated before start
    Case("controllers-unknown-key", "controllers.toml", append("\nbogus = 1\n"), "target_generator.bogus", found="unknown key"),
    Case("controllers-nan", "controllers.toml", sub("sigma_a_mps2 = 1.0", "sigma_a_mps2 = nan"), "chance.sigma_a_mps2",
         found="finite"),
    Case("lowlevel-wrong-type", "lowlevel.toml", sub("kp = 0.1", "kp = 'strong'"), "pedal.pid.kp",
         found="strong"),
    Case("vehicle-wrong-type", "vehicles/icev.toml", sub("mass_kg = 1750.0", "mass_kg = 'heavy'"),
         "vehicle.body.mass_kg", found="heavy"),
    Case("ev-vehicle-file", "vehicles/ev.toml", append("\n[bogus]\n"), "bogus", args=("--vehicle", "ev"), found="unknown key"),
    Case("sim-server-unknown-key", "sim_server.toml", append("\nbogus = 1\n"), "bogus", found="unknown key"),
    # (a sub-config missing from the config directory is no error: the packaged default is read)
    Case("simlink-not-toml", "simlink.toml", lambda raw: b"vehicle_id\n" + raw, "line 1", found="syntax error"),
    Case("simlink-vehicle-not-hosted", "simlink.toml", sub("vehicle_id = 1", "vehicle_id = 7"), "vehicle_id",
         found="7"),
    Case("simlink-key-differs", "simlink.toml", sub('auth_key = ""', 'auth_key = "0123456789abcdef"'), "auth_key",
         found="different key"),
    Case("obd-pid-without-decoder", "obd/icev.toml", sub("pids = [", "pids = [153, "), "pids", found="no decoder"),
    Case("energy-syntax", "energy.toml", append("\n[fuel\n"), "line", found="syntax error"),
    Case("pedal-map-wrong-type", "pedal_maps/icev.toml", sub("[coast]\norder_v = ", "[coast]\norder_v = 'four'  # was "), "coast.order_v",
         found="four"),
    Case("sensors-unknown-key", "sensors.toml", append("\nbogus = 1\n"), "bogus", found="unknown key"),
    Case("actuators-unknown-key", "actuators.toml", append("\nbogus = 1\n"), "bogus", found="unknown key"),
    # what the car's processes would meet at their start: its CAN bus, its receivers
    Case("can-unknown-interface", V, can("nosuchcan", "can0"), "experiment.can_interface", found="nosuchcan"),
    Case("car-socketcan-no-such-channel", V, can("socketcan", "vilrt_nocan"), "experiment.can_channel", args=CAR,
         found="/sys/class/net/vilrt_nocan"),
    Case("car-socketcan-not-a-can-interface", V, can("socketcan", "lo"), "experiment.can_interface", args=CAR,
         found="'socketcan'"),
    Case("car-gnss-bench-pty", "sensors.toml", None, "gnss.device", args=CAR, found="bench's emulated receiver"),
    Case("car-ins-bench-pty", "sensors.toml", sub('device = "gnss.pty"', 'device = "/dev/ttyACM0"'), "ins.device", args=CAR,
         found="bench's emulated receiver"),
]


def prepare(case: Case, workdir: Path) -> tuple[Path, Path]:
    """Copy etc/ into `workdir`, apply the case's edit; returns (the runtime config, the edited file)."""
    etc = workdir / "etc"
    shutil.copytree(ETC_DIR, etc)
    target = etc / case.file
    if case.edit is not None:
        edited = case.edit(target.read_bytes())
        if edited is None:
            target.unlink()
        else:
            target.write_bytes(edited)
    return etc / V, target


def problems(case: Case, result: subprocess.CompletedProcess, target: Path) -> list[str]:
    """Every way `vilrt start`'s answer departs from the expected refusal (empty: as expected)."""
    err = result.stderr
    found = []
    if result.returncode != 2:
        found.append(f"exit {result.returncode}, expected 2")
    if "Traceback" in err:
        found.append("a traceback on stderr")
    if str(target) not in err:
        found.append(f"stderr does not name {target.name}")
    if case.key and not re.search(rf"key '[^']*{re.escape(case.key)}[^']*'", err):
        found.append(f"stderr does not name the key {case.key}")
    if case.found not in err:
        found.append(f"stderr does not say {case.found!r}")
    return found
