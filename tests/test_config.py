"""Config loading: the default file, and bad files that must name file, key, expected, found."""

import os
from pathlib import Path

import pytest

from vilrt.config import (ETC_DIR, ETC_DIR_ENV, ConfigError, RuntimeConfig, etc_dir, find_config, load, load_etc,
                          load_runtime, use_etc_dir)
from vilrt.control.following_params import ControllersConfig

GOOD_PROCESS = """stack = "demo_stack:DEMO"
[process.demo_signal]
rate_hz = 10.0
"""
P = "process.demo_signal"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def test_default_config_loads_into_frozen_typed_objects():
    cfg = load_runtime()
    assert isinstance(cfg, RuntimeConfig)
    names = [p.name for p in cfg.enabled_processes()]
    assert names == ["plant", "gnss", "ins", "lowlevel", "planner", "simlink", "simserver", "obdlogger", "recorder"]
    assert cfg.processes[-1].name == "foxglove" and not cfg.processes[-1].enabled  # the bridge is off by default
    lowlevel = cfg.processes[3]
    assert lowlevel.rate_hz == 100.0 and lowlevel.critical and lowlevel.realtime.gc == "disabled"
    assert lowlevel.heartbeat_cycles == 5  # 100 Hz: a heartbeat every 5th cycle, 20 Hz
    assert lowlevel.heartbeat_timeout_ns(cfg.supervisor) == 5 * 50_000_000 + 300_000_000  # 5 heartbeats + margin
    assert cfg.experiment.controller == "mpc_u" and cfg.experiment.estop_decel_mps2 == -3.0
    with pytest.raises(AttributeError):
        lowlevel.rate_hz = 5.0  # frozen


def test_overrides_apply_on_top_of_the_file_and_are_validated(tmp_path):
    cfg = load_runtime(overrides=("experiment.controller=idm", "clock.mode=lockstep", "experiment.plan_max_age_s=0.3"))
    assert cfg.experiment.controller == "idm" and cfg.clock.mode == "lockstep" and cfg.experiment.plan_max_age_s == 0.3
    assert cfg.overrides == ("experiment.controller=idm", "clock.mode=lockstep", "experiment.plan_max_age_s=0.3")
    with pytest.raises(ConfigError, match="experiment.controller"):
        load_runtime(overrides=("experiment.controller=pid",))
    with pytest.raises(ConfigError, match="section.key=value"):
        load_runtime(overrides=("nonsense",))


def test_integer_is_accepted_where_a_number_is_expected(tmp_path):
    cfg = load_runtime(write(tmp_path, GOOD_PROCESS.replace("10.0", "10")))
    assert cfg.processes[0].rate_hz == 10.0 and isinstance(cfg.processes[0].rate_hz, float)


@pytest.mark.parametrize(
    "text, key, expected, found",
    [
        (GOOD_PROCESS.replace("rate_hz = 10.0", 'rate_hz = "fast"'), f"{P}.rate_hz", "a number", "str 'fast'"),
        (GOOD_PROCESS + "\n[supervisor]\nshutdown_grace = 3\n", "supervisor.shutdown_grace", "one of the keys", "an unknown key"),
        (GOOD_PROCESS + "\n[process.nosuch]\nenabled = true\n", "process.nosuch.enabled", "a process of the profile", "an unknown process"),
        (GOOD_PROCESS + 'entry = "m:f"\n', f"{P}.entry", "one of the keys", "an unknown key"),  # the table's, not the file's
        (GOOD_PROCESS + "\n[clock]\nmode = 'warp'\n", "clock.mode", "one of 'realtime', 'lockstep'", "str 'warp'"),
        (GOOD_PROCESS + "critical = 1\n", f"{P}.critical", "true or false", "int 1"),
        (GOOD_PROCESS + f"[{P}.realtime]\nsched_fifo_priority = 150\n", f"{P}.realtime.sched_fifo_priority",
         "an integer in [0, 99]", "int 150"),
        (GOOD_PROCESS + f"[{P}.realtime]\ncpu_affinity = [0, -1]\n", f"{P}.realtime.cpu_affinity[1]",
         "an integer in [0, 1023]", "int -1"),
        (GOOD_PROCESS.replace("10.0", "1e12"), f"{P}.rate_hz", "a number in [0.1, 1000]", "float 1000000000000.0"),
        (GOOD_PROCESS.replace("10.0", "nan"), f"{P}.rate_hz", "a finite number", "float nan"),
        (GOOD_PROCESS + "heartbeat_timeout_s = -1.0\n", f"{P}.heartbeat_timeout_s", "a number in [0.01, 600]", "-1.0"),
        (GOOD_PROCESS + "heartbeat_timeout_s = 0.1\n", f"{P}.heartbeat_timeout_s", "consistent values", "two heartbeat periods"),
        ('profile = "lab"\n' + GOOD_PROCESS, "profile", "one of 'bench', 'car'", "str 'lab'"),
        (GOOD_PROCESS.replace("demo_stack:DEMO", "no_such_module:DEMO"), "stack", "an importable", "ModuleNotFoundError"),
        (GOOD_PROCESS + "\n[supervisor]\ncheck_period_s = -0.02\n", "supervisor.check_period_s", "a number in", "-0.02"),
        (GOOD_PROCESS + "\n[supervisor]\nrestart_backoff_max_s = 0.1\n", "supervisor.restart_backoff_max_s",
         "consistent values", ">= restart_backoff_initial_s"),
        (GOOD_PROCESS + "\n[experiment]\nstale_grace_s = inf\n", "experiment.stale_grace_s", "a finite number", "inf"),
        (GOOD_PROCESS + "\n[experiment]\nestop_decel_mps2 = 3.0\n", "experiment.estop_decel_mps2", "a number in [-10, -0.1]", "3.0"),
        (GOOD_PROCESS + "\n[instance]\nnamespace = 'a/b'\n", "instance.namespace", "consistent values", "letters"),
        (GOOD_PROCESS + f"[{P}.realtime]\ncpu_affinity = 'all'\n", f"{P}.realtime.cpu_affinity", "an array of a int", "str 'all'"),
    ],
)
def test_bad_file_names_file_key_expected_and_found(tmp_path, text, key, expected, found):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_runtime(path)
    message = str(err.value)
    assert str(path) in message
    assert f"'{key}'" in message
    assert expected in err.value.expected
    assert found in err.value.found


def test_override_with_nan_is_refused_with_its_key():
    with pytest.raises(ConfigError) as err:
        load_runtime(overrides=("experiment.stale_grace_s=nan",))
    assert err.value.key == "experiment.stale_grace_s" and err.value.expected == "a finite number"


def test_binary_file_is_a_config_error_not_a_decode_error(tmp_path):
    path = tmp_path / "binary.toml"
    path.write_bytes(b"[supervisor]\ncheck_period_s = 0.02\n\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="a UTF-8 text file") as err:
        load_runtime(path)
    assert str(path) in str(err.value) and "0xff" in err.value.found


def test_sub_configs_are_read_from_the_configured_directory(tmp_path, monkeypatch):
    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded, so use_etc_dir below is undone at teardown
    assert etc_dir() == ETC_DIR and load_runtime().etc_dir == ETC_DIR
    assert load_runtime(write(tmp_path, GOOD_PROCESS)).etc_dir == tmp_path  # unset: the config's own directory
    (tmp_path / "mine").mkdir()
    runtime = load_runtime(write(tmp_path, GOOD_PROCESS + "\n[instance]\netc_dir = 'mine'\n"))
    assert runtime.etc_dir == tmp_path / "mine"
    use_etc_dir(runtime.etc_dir)
    assert etc_dir() == tmp_path / "mine"
    # a file the directory does not hold is the packaged default; one it holds is read from it
    assert load_etc(ControllersConfig, "controllers.toml") == load(ControllersConfig, ETC_DIR / "controllers.toml")
    (tmp_path / "mine" / "controllers.toml").write_text("[mpc_u]\nq_a = 1234.0\n")
    assert find_config("controllers.toml") == tmp_path / "mine" / "controllers.toml"
    assert load_etc(ControllersConfig, "controllers.toml").mpc_u.q_a == 1234.0
    assert find_config("dbc/actuators.dbc") == ETC_DIR / "dbc" / "actuators.dbc"
    assert find_config(tmp_path / "x.toml") == tmp_path / "x.toml"  # a path given is that file
    (tmp_path / "mine" / "controllers.toml").write_text("[mpc_u]\nq_a = 'x'\n")
    with pytest.raises(ConfigError, match="a number") as err:
        load_etc(ControllersConfig, "controllers.toml")
    assert err.value.file == str(tmp_path / "mine" / "controllers.toml")


def test_syntax_error_is_reported_with_the_file(tmp_path):
    path = write(tmp_path, "[supervisor\n")
    with pytest.raises(ConfigError, match="valid TOML") as err:
        load_runtime(path)
    assert str(path) in str(err.value)


def test_a_leading_utf8_bom_is_ignored(tmp_path):
    """Found in review: a BOM (as some Windows editors save) gave "syntax error (Invalid statement
    (at line 1, column 1))"."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD_PROCESS.encode())
    assert load_runtime(path).processes[0].rate_hz == 10.0
    (tmp_path / "controllers.toml").write_bytes(b"\xef\xbb\xbf[mpc_u]\nq_a = 1234.0\n")
    assert load(ControllersConfig, tmp_path / "controllers.toml").mpc_u.q_a == 1234.0


def test_a_missing_etc_dir_is_an_error_naming_the_key(tmp_path):
    """Found in review: a typo in `instance.etc_dir` silently ran the packaged defaults."""
    path = write(tmp_path, GOOD_PROCESS + "\n[instance]\netc_dir = 'mnie'\n")
    with pytest.raises(ConfigError, match="no directory") as err:
        load_runtime(path)
    assert err.value.key == "instance.etc_dir" and err.value.file == str(path)
    (tmp_path / "mnie").write_text("")  # a file is no directory either
    with pytest.raises(ConfigError, match="no directory"):
        load_runtime(path)


def test_the_controller_is_named_by_experiment_controller_in_either_spelling(monkeypatch):
    """Found in review: controllers.toml's `kind` was accepted and ignored, and
    `experiment.controller=wie` refused although the command line takes the paper's names."""
    from vilrt.config import OVERRIDES_ENV, PAPER_CONTROLLER_NAMES, use_runtime

    for kind, paper in PAPER_CONTROLLER_NAMES.items():
        assert load_runtime(None, (f"experiment.controller={paper}",)).experiment.controller == kind
        assert load_runtime(None, (f"experiment.controller={kind}",)).experiment.controller == kind
    with pytest.raises(ConfigError, match="one of 'mpc-u'") as err:
        load_runtime(None, ("experiment.controller=pid",))
    assert err.value.key == "experiment.controller"
    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded: use_runtime below is undone at teardown
    monkeypatch.setenv(OVERRIDES_ENV, "")
    use_runtime(load_runtime(None, ("controllers.kind=idm",)))
    with pytest.raises(ConfigError, match="an unknown key") as err:
        load_etc(ControllersConfig, "controllers.toml")
    assert err.value.key == "kind"


def test_bench_rtk_float_episodes_end_before_the_fix_loss_estop(monkeypatch):
    """Found in review: with `sensors.bench.fix_changes=true` the shipped mean float episode (4 s)
    outlasted `rtk.fix_loss_max_age_s` (2 s), so runs latched "RTK fix lost while moving"."""
    from vilrt.config import OVERRIDES_ENV, use_runtime
    from vilrt.drivers.gnss.sensors_config import SensorDriversConfig

    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded: use_runtime below is undone at teardown
    monkeypatch.setenv(OVERRIDES_ENV, "")
    use_runtime(load_runtime(None, ("sensors.bench.fix_changes=true",)))
    cfg = load_etc(SensorDriversConfig, "sensors.toml")
    assert cfg.bench.float_s < cfg.rtk.fix_loss_max_age_s
    use_runtime(load_runtime(None, ("sensors.bench.fix_changes=true", "sensors.bench.float_s=4.0")))
    with pytest.raises(ConfigError, match="rtk.fix_loss_max_age_s") as err:
        load_etc(SensorDriversConfig, "sensors.toml")
    assert err.value.key == "bench.float_s" and err.value.file.endswith("sensors.toml")


def test_unreadable_file(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="a readable TOML file") as err:
        load_runtime(missing)
    assert "FileNotFoundError" in err.value.found
    with pytest.raises(ConfigError, match="IsADirectoryError"):
        load_runtime(tmp_path)


def test_overrides_reach_every_config_file_in_one_dotted_namespace(tmp_path, monkeypatch):
    from vilrt.config import OVERRIDES_ENV, use_runtime
    from vilrt.control.following_params import ControllersConfig
    from vilrt.plant.vehicle import IcevConfig
    from vilrt.sim.params import SimServerParams

    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded: use_runtime below is undone at teardown
    monkeypatch.setenv(OVERRIDES_ENV, "")
    runtime = load_runtime(None, ("controllers.mpc_u.q_a=3000", "sim_server.sumo.num_cavs=5",
                                  "vehicles.icev.vehicle.body.mass_kg=1900", "experiment.vehicle=ev"))
    assert runtime.experiment.vehicle == "ev"  # vilrt.toml's own keys as before
    use_runtime(runtime)
    assert load_etc(ControllersConfig, "controllers.toml").mpc_u.q_a == 3000
    assert load_etc(SimServerParams, "sim_server.toml").sumo.num_cavs == 5
    assert load_etc(IcevConfig, "vehicles/icev.toml").vehicle.body.mass_kg == 1900
    assert load_etc(SimServerParams, "sim_server.toml").drive_cycle.laps == 3  # untouched keys keep the file's


def test_an_override_of_no_file_or_no_key_names_it(monkeypatch):
    from vilrt.config import OVERRIDES_ENV, use_runtime
    from vilrt.control.following_params import ControllersConfig

    monkeypatch.setenv(ETC_DIR_ENV, "")
    monkeypatch.setenv(OVERRIDES_ENV, "")
    with pytest.raises(ConfigError, match="no such file") as err:
        load_runtime(None, ("controlers.mpc_u.q_a=1",))
    assert err.value.key == "controlers.mpc_u.q_a"
    use_runtime(load_runtime(None, ("controllers.mpc_u.nope=1",)))
    with pytest.raises(ConfigError) as err:
        load_etc(ControllersConfig, "controllers.toml")
    assert err.value.key == "mpc_u.nope" and err.value.file.endswith("controllers.toml")


def test_vilrt_start_checks_sub_config_overrides_before_anything_starts(tmp_path):
    from instance_helpers import vilrt

    result = vilrt("start", "--no-dashboard", "--fast", "--laps", "2", "--set", "sim_server.sumo.nope=1",
                   "--namespace", f"cfgt{os.getpid()}", "--run-dir", str(tmp_path))
    assert result.returncode == 2
    assert "sim_server.toml: key 'sumo.nope'" in result.stderr and "Traceback" not in result.stderr
    assert vilrt("start", "--laps", "0").returncode == 2  # a whole number of laps >= 1


def test_vilrt_start_laps_loop_a_drive_cycle_until_then(monkeypatch):
    """`--laps N` ends a drive cycle after N laps, not after its default one pass (the soak relies on it)."""
    from vilrt.config import OVERRIDES_ENV, use_runtime
    from vilrt.ops.cli import build_parser, start_overrides
    from vilrt.sim.params import SimServerParams

    monkeypatch.setenv(ETC_DIR_ENV, "")  # recorded: use_runtime below is undone at teardown
    monkeypatch.setenv(OVERRIDES_ENV, "")
    use_runtime(load_runtime(None, tuple(start_overrides(build_parser().parse_args(["start"])))))
    assert load_etc(SimServerParams, "sim_server.toml").drive_cycle.passes == 1
    use_runtime(load_runtime(None, tuple(start_overrides(build_parser().parse_args(["start", "--laps", "40"])))))
    sim = load_etc(SimServerParams, "sim_server.toml")
    assert (sim.drive_cycle.laps, sim.drive_cycle.passes, sim.sumo.laps) == (40, 0, 40)
