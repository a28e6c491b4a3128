"""A recording read into the columns the report needs (`load_run`), with its embedded config."""

from __future__ import annotations

import json
import logging
import math
import struct
import tomllib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError

from vilrt.analysis.recording import SummaryIndex, read_indexed_messages, read_messages, read_metadata, read_summary_index

log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"

# The fields the report reads, per topic (every other topic and field is skipped).
FIELDS: dict[str, tuple[str, ...]] = {
    "ego.state": ("s_m", "v_mps", "a_mps2", "valid"),
    "plant.truth": ("s_m", "v_mps", "fuel_l", "battery_kwh"),
    "planner.plan": ("gap_m", "pv_v_mps", "a_d_mps2", "v_d_mps", "controller", "mode", "flags"),
    "sim.surroundings": ("fresh", "has_leader", "gap_m", "pv_v_mps"),
    "energy": ("fuel_l", "fuel_rate_lph", "battery_kwh", "battery_out_kwh", "regen_kwh", "power_kw", "samples"),
    "estop": ("latched", "latch_count", "latched_t_ns", "reason", "source"),
    "obd.samples": ("pid", "value"),  # the ICEV's commanded lambda (vilrt.campaign.paper.richest_lambda)
    "sim.server": ("finished",),  # the scenario's end (how the run ended, `metrics.ended`)
}
STRING_FIELDS = frozenset({"controller", "mode", "reason", "source"})


class RecordingError(Exception):
    """The file is missing, unreadable, not an MCAP recording, or holds no messages."""


@dataclass(frozen=True)
class RunData:
    """The topics a report needs, as columns: ``topics[name][field]`` numpy arrays plus ``"t_s"``.

    Strings are object arrays, JSON nulls (NaN on the writer's side) are NaN, a field absent from
    a message is NaN. ``counts`` has the message count of every topic in the file.
    """

    path: Path
    t0_ns: int
    end_s: float  # last message time of any topic
    topics: dict[str, dict[str, np.ndarray]]
    counts: dict[str, int]
    config: dict  # the embedded runtime config, parsed ({} when absent or unparsable)
    metadata: dict[str, dict[str, str]]
    complete: bool  # the file was finished (closing magic) and read whole; False when cut short or damaged

    def has(self, topic: str) -> bool:
        return topic in self.topics and len(self.topics[topic]["t_s"]) > 0


def _check_file(path: Path) -> bool:
    """RecordingError unless ``path`` starts like an MCAP file; True if it also ends like one
    (a finished file), False if it was cut short (crash, power cut, still being written)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
            fh.seek(max(0, path.stat().st_size - len(MCAP_MAGIC)))
            tail = fh.read()
    except FileNotFoundError:
        raise RecordingError(f"no such recording: {path}") from None
    except IsADirectoryError:
        raise RecordingError(f"{path} is a directory, not a recording") from None
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror}") from None
    if not head:
        raise RecordingError(f"{path} is empty (0 bytes)")
    if head != MCAP_MAGIC:
        raise RecordingError(f"{path} is not an MCAP recording (bad magic bytes)")
    return tail == MCAP_MAGIC and path.stat().st_size > len(MCAP_MAGIC)


def _column(values: list, name: str) -> np.ndarray:
    if name in STRING_FIELDS:
        return np.array(["" if v is None else str(v) for v in values], dtype=object)
    return np.array([math.nan if v is None else v for v in values], dtype=float)


def load_run(path: Path | str) -> RunData:
    """Read a recording (possibly cut short by a crash) into columns; RecordingError if unusable."""
    path = Path(path)
    complete = _check_file(path)
    index = read_summary_index(path) if complete else None
    read = _read_indexed(path, index) if index is not None else None
    rows, counts, t_first, t_last = read if read is not None else _scan(path)
    complete = complete and read is not None  # a damaged chunk: only what comes before it was read
    if t_first is None:
        raise RecordingError(f"{path} holds no messages (empty or cut short before the first flush)")
    topics = {}
    for topic, fields in FIELDS.items():
        cols = list(zip(*rows[topic])) if rows[topic] else [[] for _ in range(len(fields) + 1)]
        data = {"t_s": (np.array(cols[0], dtype=np.int64) - t_first) * 1e-9}
        data.update({f: _column(list(c), f) for f, c in zip(fields, cols[1:])})
        order = np.argsort(data["t_s"], kind="stable")
        topics[topic] = {k: v[order] for k, v in data.items()}
    metadata = read_metadata(path)
    return RunData(path, t_first, (t_last - t_first) * 1e-9, topics, dict(counts),
                   _effective_config(metadata.get("vilrt", {})), metadata, complete)


_Read = tuple[dict[str, list[tuple]], dict[str, int], int | None, int | None]  # FIELDS rows, counts, first and last log time


def _read_indexed(path: Path, index: SummaryIndex) -> _Read | None:
    """A finished file through its summary index: only the FIELDS messages are read (counts and
    time range from its statistics); None when a chunk is damaged (then `_scan` reads up to it)."""
    rows: dict[str, list[tuple]] = {topic: [] for topic in FIELDS}
    try:
        for topic, log_time, msg in read_indexed_messages(path, index, FIELDS):
            rows[topic].append((log_time, *(msg.get(f) for f in FIELDS[topic])))
    except (McapError, ValueError, struct.error) as exc:
        log.warning("%s: %s; reading it record by record up to the damage", path, exc)
        return None
    t_first, t_last = index.log_time_range
    return rows, index.counts, t_first if index.counts else None, t_last


def _scan(path: Path) -> _Read:
    """Every message of a file without a summary (cut short): the FIELDS rows, the message count of
    every topic and the first and last log time (None, None if it has none)."""
    rows: dict[str, list[tuple]] = {topic: [] for topic in FIELDS}
    counts: Counter[str] = Counter()
    t_first, t_last = None, None
    for topic, log_time, msg in read_messages(path, decode=FIELDS):  # the others only counted
        counts[topic] += 1
        t_first = log_time if t_first is None else min(t_first, log_time)
        t_last = log_time if t_last is None else max(t_last, log_time)
        fields = FIELDS.get(topic)
        if fields is not None:
            rows[topic].append((log_time, *(msg.get(f) for f in fields)))
    return rows, dict(counts), t_first, t_last


def _effective_config(meta: dict[str, str]) -> dict:
    """The embedded config file, with what the recorder says was in effect on top of it: the
    experiment after command-line overrides, and the track's lap length."""
    try:
        config = tomllib.loads(meta["config"]) if meta.get("config") else {}
    except tomllib.TOMLDecodeError as exc:
        log.warning("the recording's embedded config is not valid TOML (%s): metrics without it", exc)
        config = {}
    try:
        if "experiment" in meta:
            config["experiment"] = json.loads(meta["experiment"])
        if "lap_length_m" in meta:
            config["track"] = {"lap_length_m": float(meta["lap_length_m"])}
    except ValueError as exc:
        log.warning("the recording's experiment or lap length metadata is unreadable (%s): ignored", exc)
    return config


def lap_length_from_config(config: dict) -> float | None:
    """Lap length [m] from a ``[track]`` table (top level or one level down, e.g. [simserver.track])."""
    tables = [config.get("track")] + [v.get("track") for v in config.values() if isinstance(v, dict)]
    for track in tables:
        if not isinstance(track, dict):
            continue
        if isinstance(track.get("lap_length_m"), (int, float)):
            return float(track["lap_length_m"])
        straight, uturn = track.get("straight_length_m"), track.get("uturn_length_m")
        if isinstance(straight, (int, float)) and isinstance(uturn, (int, float)):
            return 2.0 * (straight + uturn)  # two straights and two U-turns (vilrt.sim.track)
    return None
