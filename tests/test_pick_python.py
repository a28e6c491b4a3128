"""tools/pick_python.py: setup.sh's choice of interpreter, a static build of one Python version on
PATH. The probe runs in this interpreter for real; the choice among builds is fed by stand-in
interpreters (scripts that answer the probe as a given build would)."""

import json
import os
import subprocess
import sys
from pathlib import Path

TOOL = Path(__file__).resolve().parents[1] / "tools" / "pick_python.py"
VERSION = "%d.%d" % sys.version_info[:2]
THIS = os.path.realpath(sys.executable)


def pick(path: list[Path], *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": os.pathsep.join(map(str, path))}
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True, env=env, timeout=120)


def build(directory: Path, name: str, version: str = VERSION, static: bool = True, ok: bool = True) -> Path:
    """A stand-in interpreter `directory/name` answering the probe as such a build would."""
    directory.mkdir(exist_ok=True)
    exe = directory / name
    answer = json.dumps({"version": version, "executable": str(exe), "ok": ok, "static": static})
    exe.write_text(f"#!/bin/sh\necho '{answer}'\n")
    exe.chmod(0o755)
    return exe


def test_the_probe_reads_this_interpreter(tmp_path):
    (tmp_path / f"python{VERSION}").symlink_to(THIS)
    result = pick([tmp_path], "--version", VERSION)
    assert result.returncode == 0 and result.stdout.strip() == THIS, result.stderr
    with open("/proc/self/maps") as maps:
        shared = any("libpython" in line for line in maps)
    assert f"{THIS}: {'shared libpython' if shared else 'static'} <- chosen" in result.stderr


def test_the_first_static_build_wins_wherever_it_stands_on_path(tmp_path):
    shared = build(tmp_path / "a", f"python{VERSION}", static=False)
    static = build(tmp_path / "b", f"python{VERSION}")
    later = build(tmp_path / "c", f"python{VERSION}")
    result = pick([shared.parent, static.parent, later.parent], "--version", VERSION)
    assert result.returncode == 0 and result.stdout.strip() == str(static), result.stderr
    assert f"{shared}: shared libpython\n" in result.stderr and f"{static}: static <- chosen" in result.stderr
    only_shared = pick([shared.parent], "--version", VERSION)
    assert only_shared.stdout.strip() == str(shared), "no static build: the first one"


def test_the_version_is_python3s_and_the_unfit_are_skipped_and_said(tmp_path):
    default = build(tmp_path / "a", "python3", static=False)
    build(tmp_path / "a", "python3.99", version="3.99")  # another version's name: not a candidate
    other = build(tmp_path / "b", f"python{VERSION}", version="3.99")  # says another version
    broken = tmp_path / "c" / f"python{VERSION}"
    broken.parent.mkdir()
    broken.write_text("#!/bin/sh\nexit 3\n")
    broken.chmod(0o755)
    unfit = build(tmp_path / "d", f"python{VERSION}", ok=False)
    result = pick([default.parent, other.parent, broken.parent, unfit.parent])
    assert result.returncode == 0 and result.stdout.strip() == str(default), result.stderr
    assert f"{other}: Python 3.99, not {VERSION}, skipped" in result.stderr
    assert f"{broken}: does not run, skipped" in result.stderr
    assert f"{unfit}: cannot make a venv or build extensions" in result.stderr
    none = pick([unfit.parent, broken.parent], "--version", VERSION)
    assert none.returncode == 1 and none.stdout == "" and f"no Python {VERSION} on PATH can make the venv" in none.stderr
