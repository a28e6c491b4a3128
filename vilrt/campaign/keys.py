"""A run's key: the SHA-256 of its full effective config, so that a campaign re-run skips what is
unchanged and reruns what changed.

The effective config is the run's kind, length and seed, its runtime config (vilrt.toml with the
overrides applied, as loaded) and every file of its sub-config directory as the run reads it: TOML
files with the run's overrides of that file applied, other files (waypoints, DBC) by content,
and the files of its track directory (``experiment.track``, by name or by path) by content.
Files of the other vehicle (`vehicles/`, `obd/`, `pedal_maps/`) and the campaign files are left
out: they do not change the run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from vilrt.campaign.plan import RunSpec
from vilrt.config import apply_override, config_names, find_config, load_runtime, read_toml, split_override, sub_config_key, sub_config_overrides
from vilrt.survey.track_dir import track_directory

PER_VEHICLE_DIRS = ("vehicles", "obd", "pedal_maps")


def _effective_file(etc: Path, rel: str, overrides: list[str]) -> str:
    path = find_config(rel, etc)
    if path.suffix != ".toml":
        return hashlib.sha256(path.read_bytes()).hexdigest()
    table = read_toml(path)
    for override in overrides:
        key, raw = split_override(override, path)
        named = sub_config_key(etc, key)
        if named is not None and named[0] == rel:
            apply_override(table, f"{named[1]}={raw}", path)
    return json.dumps(table, sort_keys=True, default=str)


def run_key(run: RunSpec) -> str:
    """Hex SHA-256 of the run's effective config."""
    runtime = load_runtime(run.config, run.overrides)
    etc = runtime.etc_dir
    vehicle = runtime.experiment.vehicle
    digest = hashlib.sha256()
    head = {"kind": run.kind, "duration_s": run.duration_s, "laps": run.laps, "seed": run.seed,
            "runtime": dataclasses.asdict(dataclasses.replace(runtime, source="", overrides=()))}
    digest.update(json.dumps(head, sort_keys=True, default=str).encode())
    sub = sub_config_overrides(run.overrides)
    for rel in config_names(etc):
        top = rel.split("/")[0]
        if top == "campaigns" or (top in PER_VEHICLE_DIRS and Path(rel).stem != vehicle):
            continue
        digest.update(rel.encode() + b"\0" + _effective_file(etc, rel, sub).encode() + b"\0")
    if runtime.experiment.track:
        track = track_directory(runtime.experiment.track, etc)
        for path in sorted(p for p in track.rglob("*") if p.is_file()):
            digest.update(f"track:{path.relative_to(track).as_posix()}".encode() + b"\0"
                          + hashlib.sha256(path.read_bytes()).hexdigest().encode() + b"\0")
    return digest.hexdigest()
