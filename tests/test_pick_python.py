"""tools/pick_python.py: setup.sh's choice of interpreter, the fastest build of one Python version
on PATH. Two venvs of this interpreter stand in for two builds: in the slow one a `sitecustomize`
traces every line (a no-op trace function makes pure-Python code several times slower)."""

import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "pick_python.py"
VERSION = "%d.%d" % sys.version_info[:2]


def interpreter(root: Path, slow: bool) -> Path:
    venv.EnvBuilder(with_pip=False, symlinks=False).create(root)  # copies: two interpreters by their real paths
    (root / "bin" / "python3").unlink()  # one candidate per venv: python3.X
    if slow:
        [site] = root.glob("lib/python*/site-packages")
        (site / "sitecustomize.py").write_text("import sys\nsys.settrace(lambda *args: None)\n")
    return root / "bin"


def pick(path: list[Path], *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": os.pathsep.join(map(str, path))}
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize("slow_first", [True, False])
def test_the_faster_build_is_chosen_wherever_it_stands_on_path(tmp_path, slow_first):
    fast, slow = interpreter(tmp_path / "fast", slow=False), interpreter(tmp_path / "slow", slow=True)
    result = pick([slow, fast] if slow_first else [fast, slow], "--version", VERSION)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == str(fast / f"python{VERSION}")
    lines = [line for line in result.stderr.splitlines() if "x the fastest" in line]
    assert len(lines) == 2 and "<- chosen" in lines[0] and str(tmp_path / "fast") in lines[0]
    ratio = float(lines[1].rsplit(", ", 1)[1].split("x")[0])
    assert ratio > 1.5, result.stderr  # the traced one


def test_another_version_and_a_broken_interpreter_are_skipped_and_said(tmp_path):
    fast = interpreter(tmp_path / "fast", slow=False)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / f"python{VERSION}").write_text("#!/bin/sh\nexit 3\n")
    (broken / f"python{VERSION}").chmod(0o755)
    result = pick([broken, fast], "--version", VERSION)
    assert result.returncode == 0 and result.stdout.strip().startswith(str(tmp_path / "fast")), result.stderr
    assert f"{broken / f'python{VERSION}'}: does not run, skipped" in result.stderr
    alias = tmp_path / "alias"
    alias.mkdir()
    (alias / "python3").symlink_to(fast / f"python{VERSION}")
    default = pick([alias, fast])  # the version of the first python3 on PATH; one interpreter by two names
    assert default.returncode == 0 and default.stdout.strip() == str(fast / f"python{VERSION}"), default.stderr
    assert default.stderr.count("x the fastest") == 1
    other = pick([alias], "--version", "3.99")
    assert other.returncode == 1 and "not 3.99, skipped" in other.stderr and "no Python 3.99 on PATH" in other.stderr
    assert other.stdout == ""
