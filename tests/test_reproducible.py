"""Reproducible runs: a recording embeds everything its run loaded, `vilrt start --from RUN.mcap`
re-runs it (in lock-step with identical topic contents), and the processes run the supervisor's
own code whatever the working directory holds."""

import json
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

from demo_stack import enable
from instance_helpers import DEMO_CONFIG, child_env, vilrt, write_config
from tool_modules import load_tool
from vilrt.analysis.provenance import METADATA
from vilrt.analysis.recording import read_metadata, recordings_in
from vilrt.config import ETC_DIR

compare_recordings = load_tool("compare_recordings")


def only_recording(runs: Path) -> Path:
    [path] = [r for d in sorted(runs.iterdir()) if d.is_dir() for r in recordings_in(d)]
    return path


def test_a_recording_replayed_with_from_gives_identical_topic_contents(tmp_path, ns):
    config = write_config(tmp_path, DEMO_CONFIG + enable("recorder"), clock="lockstep")
    first = vilrt("start", "--config", str(config), "--namespace", ns.name, "--no-dashboard", "--duration", "3",
                  "--set", "process.demo_signal.rate_hz=20", "--run-dir", str(tmp_path / "a"))
    assert first.returncode == 0, first.stderr
    a = only_recording(tmp_path / "a")
    assert f", logs in {a.parent}\n" in first.stderr, first.stderr  # unwrapped, however long, off a terminal
    meta = read_metadata(a)[METADATA]
    assert json.loads(meta["overrides"]) == ["process.demo_signal.rate_hz=20"]
    assert json.loads(meta["etc"])["controllers.toml"] == (ETC_DIR / "controllers.toml").read_text()
    assert meta["version"] and meta["git_revision"] and meta["duration_s"] == "3.0"
    env = json.loads(meta["environment"])
    assert env["packages"]["numpy"] == np.__version__ and env["python"] == platform.python_version()
    assert env["cpu"] and "piqp" in env["packages"]
    again = vilrt("start", "--from", str(a), "--namespace", ns.name, "--no-dashboard",  # its --duration 3 too
                  "--run-dir", str(tmp_path / "b"))
    assert again.returncode == 0, again.stderr
    b = only_recording(tmp_path / "b")
    rows = compare_recordings.compare(a, b, exact=True)
    assert {what for section, what, _ in rows if section == "exact"} >= {"demo.signal", "demo.tracked", "estop"}
    assert all(verdict == "identical" for _, _, verdict in rows), rows
    assert json.loads(read_metadata(b)[METADATA]["overrides"])[0] == "process.demo_signal.rate_hz=20"
    shorter = vilrt("start", "--from", str(a), "--namespace", ns.name, "--no-dashboard", "--duration", "1",
                    "--run-dir", str(tmp_path / "c"))  # a --duration given again is the cap
    assert shorter.returncode == 0, shorter.stderr
    assert read_metadata(only_recording(tmp_path / "c"))[METADATA]["duration_s"] == "1.0"


def test_from_refuses_a_config_too_and_a_file_that_is_not_a_recording(tmp_path, ns):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a recording")
    toml = tmp_path / "bad.toml"
    toml.write_text("[experiment]\n")
    for path in (junk, toml, tmp_path / "missing.mcap"):
        result = vilrt("start", "--from", str(path), "--namespace", ns.name, "--run-dir", str(tmp_path / "runs"))
        assert result.returncode == 2 and str(path) in result.stderr and "Traceback" not in result.stderr
        assert not (tmp_path / "runs").exists(), "nothing is created for a recording that cannot be restored"
    result = vilrt("start", "--from", str(junk), "--config", str(ETC_DIR / "vilrt.toml"), "--namespace", ns.name)
    assert result.returncode == 2 and "either --from or --config" in result.stderr


def test_children_run_the_supervisors_code_not_a_vilrt_folder_in_the_working_directory(tmp_path, ns):
    decoy = tmp_path / "checkout"
    (decoy / "vilrt").mkdir(parents=True)
    (decoy / "vilrt" / "__init__.py").write_text("raise ImportError('the decoy vilrt/ of another checkout')\n")
    config = write_config(tmp_path, clock="lockstep")
    result = subprocess.run([str(Path(sys.executable).parent / "vilrt"), "start", "--config", str(config), "--namespace",
                             ns.name, "--no-dashboard", "--duration", "1", "--run-dir", str(tmp_path / "runs")],
                            cwd=decoy, capture_output=True, text=True, env=child_env(), timeout=60)
    assert result.returncode == 0, result.stderr
    assert "decoy" not in "".join(p.read_text() for p in (tmp_path / "runs").glob("*/*.log"))
