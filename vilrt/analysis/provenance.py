"""What a run was made of, embedded in its recording, and a run's configuration restored from it.

`snapshot(runtime)` is the recorder's metadata "vilrt.inputs": the runtime config's text, every
file the run can read (`vilrt.config.config_names`: its sub-config directory over the packaged
defaults; sub-configs, pedal maps, DBCs, the track and its waypoint map, the Foxglove layout), the
overrides, the run's duration cap (`vilrt start --duration`, the one option of its command line
that is not an override; the supervisor hands it to its processes in `DURATION_ENV`), the package
version and the git revision of the code that ran, and the environment (CPU model, Python, every
installed package's version). `restore(recording, into)` writes those files back as a config
directory and returns the config file, overrides and duration cap that re-run the recording
(`vilrt start --from RUN.mcap`): in lock-step the new recording's topic contents equal the old one's.
"""

from __future__ import annotations

import importlib.metadata
import json
import logging
import os
import platform
import subprocess
from pathlib import Path

from vilrt.analysis.recording import read_metadata
from vilrt.config import RuntimeConfig, config_names, find_config

log = logging.getLogger(__name__)

METADATA = "vilrt.inputs"  # not a module name: the relayout script rewrites those
CONFIG_NAME = "vilrt.toml"
ETC_NAME = "etc"
DURATION_ENV = "VILRT_DURATION_S"  # the run's duration cap in seconds, unset without one
PACKAGE_DIR = Path(__file__).resolve().parent


def git_revision() -> str:
    """The checkout's commit ("+dirty" with local changes), or "unknown" outside a git checkout."""
    try:
        head = subprocess.run(["git", "-C", str(PACKAGE_DIR), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(PACKAGE_DIR), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError) as exc:
        log.warning("git revision unknown (%s)", exc)
        return "unknown"
    return head + ("+dirty" if dirty else "")


def environment() -> dict:
    """Where the run ran: CPU model, machine, Python and every installed distribution's version.
    Lock-step runs are bit-identical on one machine; across CPU models or package versions the
    chaotic cells (the microsimulated MPC-C ring) can diverge, and this is what to compare then."""
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), cpu)
    except OSError:
        pass
    packages = {d.metadata["Name"]: d.version for d in importlib.metadata.distributions() if d.metadata["Name"]}
    return {"cpu": cpu, "machine": platform.machine(), "python": platform.python_version(),
            "packages": dict(sorted(packages.items(), key=lambda kv: kv[0].lower()))}


def use_duration(duration_s: float | None) -> None:
    """Hand the run's duration cap to this process and the processes it starts (for `snapshot`)."""
    if duration_s is None:
        os.environ.pop(DURATION_ENV, None)
    else:
        os.environ[DURATION_ENV] = repr(duration_s)


def snapshot(runtime: RuntimeConfig) -> dict[str, str]:
    """The provenance of a run of `runtime`, as MCAP metadata (string values; ``duration_s`` "" when
    the run had no cap)."""
    etc = runtime.etc_dir
    files = {rel: find_config(rel, etc).read_text(errors="replace") for rel in config_names(etc)}
    return {"config": Path(runtime.source).read_text(errors="replace"), "etc": json.dumps(files),
            "overrides": json.dumps(list(runtime.overrides)), "duration_s": os.environ.get(DURATION_ENV, ""),
            "version": importlib.metadata.version("vilrt"),
            "git_revision": git_revision(), "environment": json.dumps(environment())}


def restore(recording: Path, into: Path) -> tuple[Path, tuple[str, ...], float | None]:
    """Write the configuration a recording embeds under `into` (`vilrt.toml` and `etc/`); returns
    that config file, the overrides of the recorded run (its sub-config directory pointed at the
    restored `etc/`) and its duration cap (None: none, or recorded before vilrt kept it). ValueError
    or KeyError when the recording cannot be read or holds no (or broken) provenance, and then
    nothing is created; OSError only when `into` cannot be written."""
    try:
        meta = read_metadata(recording).get(METADATA)
    except OSError as exc:
        raise ValueError(f"cannot read {recording}: {exc.strerror or exc}") from None
    if meta is None:
        raise ValueError(f"{recording}: no {METADATA} metadata (recorded by an older vilrt?)")
    files, overrides, config_text = json.loads(meta["etc"]), json.loads(meta["overrides"]), meta["config"]
    duration_s = float(meta["duration_s"]) if meta.get("duration_s") else None
    into.mkdir(parents=True, exist_ok=True)
    for rel, text in files.items():
        path = into / ETC_NAME / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    config = into / CONFIG_NAME
    config.write_text(config_text)
    return config, (*overrides, f'instance.etc_dir="{ETC_NAME}"'), duration_s
