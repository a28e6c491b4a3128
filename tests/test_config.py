"""Config loading: the default file, and bad files that must name file, key, expected, found."""

from pathlib import Path

import pytest

from vilrt.config import ConfigError, RuntimeConfig, load_runtime

GOOD_PROCESS = """
[[process]]
name = "p"
entry = "m:f"
rate_hz = 10.0
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def test_default_config_loads_into_frozen_typed_objects():
    cfg = load_runtime()
    assert isinstance(cfg, RuntimeConfig)
    names = [p.name for p in cfg.process]
    assert names == ["plant", "gnss", "ins", "lowlevel", "planner", "simlink", "simserver", "obdlogger", "recorder"]
    lowlevel = cfg.process[3]
    assert lowlevel.rate_hz == 100.0 and lowlevel.critical and lowlevel.realtime.gc == "disabled"
    assert lowlevel.heartbeat_timeout_ns == 5 * 10_000_000 + 300_000_000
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
    assert cfg.process[0].rate_hz == 10.0 and isinstance(cfg.process[0].rate_hz, float)


@pytest.mark.parametrize(
    "text, key, expected, found",
    [
        (GOOD_PROCESS.replace("rate_hz = 10.0", 'rate_hz = "fast"'), "process[0].rate_hz", "a number", "str 'fast'"),
        (GOOD_PROCESS + "\n[supervisor]\nshutdown_grace = 3\n", "supervisor.shutdown_grace", "one of the keys", "an unknown key"),
        ("[supervisor]\ncheck_period_s = 0.02\n", "process", "an array of a table [ProcessConfig]", "it missing"),
        (GOOD_PROCESS.replace('entry = "m:f"\n', ""), "process[0].entry", "a str", "it missing"),
        (GOOD_PROCESS + "\n[clock]\nmode = 'warp'\n", "clock.mode", "one of 'realtime', 'lockstep'", "str 'warp'"),
        (GOOD_PROCESS + "critical = 1\n", "process[0].critical", "true or false", "int 1"),
        (GOOD_PROCESS + "[process.realtime]\nsched_fifo_priority = 150\n", "process[0].realtime", "consistent values", "0..99"),
        (GOOD_PROCESS + "[process.realtime]\ncpu_affinity = 'all'\n", "process[0].realtime.cpu_affinity", "an array of a int", "str 'all'"),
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


def test_syntax_error_is_reported_with_the_file(tmp_path):
    path = write(tmp_path, "[supervisor\n")
    with pytest.raises(ConfigError, match="valid TOML") as err:
        load_runtime(path)
    assert str(path) in str(err.value)


def test_unreadable_file(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="a readable TOML file") as err:
        load_runtime(missing)
    assert "FileNotFoundError" in err.value.found
    with pytest.raises(ConfigError, match="IsADirectoryError"):
        load_runtime(tmp_path)


def test_duplicate_process_names_are_rejected(tmp_path):
    with pytest.raises(ConfigError, match="repeated: p"):
        load_runtime(write(tmp_path, GOOD_PROCESS + GOOD_PROCESS))
