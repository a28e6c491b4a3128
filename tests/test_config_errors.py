"""Bad configurations given to the real `vilrt start` (a subprocess, `--fast --no-dashboard`, a copy
of etc/ in a temp directory as the config directory: its vilrt.toml says `etc_dir = "."`, a
namespace of its own): each one exits 2 before
any process starts, names the file and the dotted key on stderr, prints no traceback, and leaves
nothing in /dev/shm and no run directory behind. The table is `tests/bad_configs.py`."""

import pytest
from bad_configs import CASES, prepare, problems

from instance_helpers import vilrt


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_config_exits_2_naming_file_and_key(case, tmp_path, ns):
    config, target = prepare(case, tmp_path)
    result = vilrt("start", "--fast", "--no-dashboard", "--duration", "1", "--config", str(config),
                   "--namespace", ns.name, "--run-dir", str(tmp_path / "runs"), *case.args)
    assert problems(case, result, target) == [], result.stderr[-3000:]
    assert ns.leftovers() == []
    assert not (tmp_path / "runs").exists(), "nothing is created for a refused config"


def test_the_table_covers_at_least_36_bad_configurations():
    assert len({c.id for c in CASES}) == len(CASES) >= 36


@pytest.mark.parametrize("args, says", [
    (("--duration", "nan"), "expected seconds > 0"),
    (("--duration", "-5"), "expected seconds > 0"),
    (("--namespace", "a/b"), "namespace must be"),
    (("--run-dir", "{file}"), "cannot create the run directory"),
], ids=["duration-nan", "duration-negative", "namespace", "run-dir-is-a-file"])
def test_bad_start_arguments_exit_2_without_traceback(args, says, tmp_path, ns):
    (tmp_path / "file").touch()
    args = tuple(a.replace("{file}", str(tmp_path / "file")) for a in args)
    result = vilrt("start", "--fast", "--no-dashboard", "--duration", "1", "--namespace", ns.name, *args)
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr and says in result.stderr, result.stderr
    assert ns.leftovers() == []
