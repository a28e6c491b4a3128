"""An installed (non-editable) vilrt runs from any directory: a `pip install --no-deps` of this
checkout into a fresh venv (offline: `--no-build-isolation`, the test venv's setuptools and
dependencies on its path, but not the test venv's editable vilrt), then the real `vilrt start`
of that venv from an unrelated directory. Its defaults are the packaged `vilrt/etc/`; a
`--config DIR/vilrt.toml` takes the files DIR holds and the packaged defaults for the rest."""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from vilrt.analysis.provenance import METADATA
from vilrt.analysis.recording import read_metadata, recordings_in

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The `bin/` of a fresh venv holding a regular (non-editable) install of this checkout."""
    base = tmp_path_factory.mktemp("installed")
    source = base / "src"  # a copy: the build's build/ and egg-info stay out of the checkout
    shutil.copytree(ROOT / "vilrt", source / "vilrt", ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, capture_output=True, timeout=300)
    py = venv / "bin" / "python"
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  check=True, capture_output=True, text=True).stdout.strip())
    # the dependencies (pip and setuptools too: the venv has none of its own) of the test venv, as
    # a plain path entry: its .pth files, the editable vilrt among them, are not processed
    (purelib / "zz_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    result = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--no-build-isolation", "--no-index",
                             str(source)], capture_output=True, text=True, timeout=600, env=clean_env())
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    shutil.rmtree(source)  # nothing of a source tree is left to find
    return venv / "bin"


def clean_env() -> dict:
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VILRT_ETC_DIR", "VILRT_OVERRIDES")}


def run(bin_dir: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(bin_dir / "vilrt"), *args], cwd=cwd, capture_output=True, text=True, timeout=120,
                          env=clean_env())


def packaged_etc(bin_dir: Path, cwd: Path) -> Path:
    out = subprocess.run([str(bin_dir / "python"), "-c", "import vilrt.config as c; print(c.ETC_DIR)"], cwd=cwd,
                         check=True, capture_output=True, text=True, env=clean_env()).stdout.strip()
    return Path(out)


def test_an_installed_vilrt_starts_from_an_unrelated_directory(installed, tmp_path, ns):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    etc = packaged_etc(installed, elsewhere)
    assert etc.is_relative_to(installed.parent) and (etc / "vilrt.toml").is_file()  # the installed copy
    assert (etc / "dbc" / "actuators.dbc").is_file() and (etc / "track_waypoints.csv").is_file()
    result = run(installed, elsewhere, "start", "--fast", "--no-dashboard", "--duration", "5",
                 "--namespace", ns.name, "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 0, result.stderr[-3000:]
    assert "shutdown clean" in result.stderr
    assert ns.leftovers() == []


def test_a_config_directory_with_one_changed_file_takes_it_and_the_packaged_rest(installed, tmp_path, ns):
    elsewhere = tmp_path / "elsewhere"
    mine = tmp_path / "mine"
    elsewhere.mkdir()
    mine.mkdir()
    etc = packaged_etc(installed, elsewhere)
    shutil.copy2(etc / "vilrt.toml", mine / "vilrt.toml")
    packaged = (etc / "controllers.toml").read_text()
    assert "q_a = 2050.0" in packaged
    # a broken copy is refused naming it: the stack reads this directory's controllers.toml
    (mine / "controllers.toml").write_text(packaged.replace("q_a = 2050.0", "q_a = 'high'", 1))
    refused = run(installed, elsewhere, "start", "--fast", "--no-dashboard", "--duration", "5", "--config",
                  str(mine / "vilrt.toml"), "--namespace", ns.name, "--run-dir", str(tmp_path / "refused"))
    assert refused.returncode == 2, refused.stderr[-3000:]
    assert str(mine / "controllers.toml") in refused.stderr and "mpc_u.q_a" in refused.stderr
    # a changed one is taken; every other file is the packaged default
    changed = packaged.replace("q_a = 2050.0", "q_a = 2100.0", 1)
    (mine / "controllers.toml").write_text(changed)
    result = run(installed, elsewhere, "start", "--fast", "--no-dashboard", "--duration", "5", "--config",
                 str(mine / "vilrt.toml"), "--namespace", ns.name, "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 0, result.stderr[-3000:]
    assert sorted(p.name for p in mine.iterdir()) == ["controllers.toml", "vilrt.toml"]
    [recording] = [r for d in sorted((tmp_path / "runs").iterdir()) if d.is_dir() for r in recordings_in(d)]
    files = json.loads(read_metadata(recording)[METADATA]["etc"])
    assert files["controllers.toml"] == changed
    assert files["lowlevel.toml"] == (etc / "lowlevel.toml").read_text()
    assert files["dbc/actuators.dbc"] == (etc / "dbc" / "actuators.dbc").read_text()
    assert ns.leftovers() == []
