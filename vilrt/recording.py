"""Recording topics to MCAP with JSON schemas derived from the topic table, and reading them back.

Every topic becomes an MCAP channel with `message_encoding="json"` and a JSON Schema generated
from its numpy record dtype, so Foxglove and the `mcap` CLI open a recording without vilrt.
A message's log time is the record's `t_ns` (the writer's clock). The config of the run is
embedded as an attachment and as metadata.

`RecordingWriter.flush()` closes the current chunk and fsyncs, so after a crash or power cut a
recording is readable up to its last flush; `read_messages()` reads such a truncated file
(no summary, partial last record) and stops cleanly at the damage.
"""

from __future__ import annotations

import json
import os
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from vilrt.shm.topics import TopicSpec

PROFILE = "vilrt"


def _json_type(dt: np.dtype) -> dict:
    base = dt.base
    if base.kind in "SU":
        item: dict = {"type": "string"}
    elif base.kind in "iu":
        item = {"type": "integer"}
    elif base.kind == "b":
        item = {"type": "boolean"}
    else:
        item = {"type": "number"}
    for dim in reversed(dt.shape):
        item = {"type": "array", "items": item, "minItems": dim, "maxItems": dim}
    return item


def json_schema(spec: TopicSpec) -> dict:
    """A JSON Schema for the records of `spec` (field names, types, array shapes)."""
    props = {name: _json_type(spec.dtype.fields[name][0]) for name in spec.dtype.names}
    return {"title": spec.name, "description": spec.doc, "type": "object", "properties": props,
            "required": list(spec.dtype.names)}


class RecordEncoder:
    """Turns records of one dtype into JSON bytes with per-field converters built once."""

    def __init__(self, dtype: np.dtype):
        self.names = dtype.names
        self._convert = []
        for name in self.names:
            field = dtype.fields[name][0]
            if field.shape:
                self._convert.append(lambda v: v.tolist())
            elif field.kind == "S":
                self._convert.append(lambda v: v.decode(errors="replace"))
            elif field.kind == "f":
                self._convert.append(lambda v: v if np.isfinite(v) else None)  # JSON has no NaN
            else:
                self._convert.append(None)

    def encode(self, records: np.ndarray) -> list[bytes]:
        out = []
        dumps, names, convert = json.dumps, self.names, self._convert
        for values in records.tolist():
            out.append(dumps({n: (c(v) if c else v) for n, c, v in zip(names, convert, values)},
                             separators=(",", ":")).encode())
        return out


class RecordingWriter:
    """An MCAP file being written: one channel per topic."""

    def __init__(self, path: Path, topics: list[TopicSpec], config_path: str | None, metadata: dict[str, str]):
        self.path = path
        self._file: IO[bytes] = open(path, "xb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        self._writer.start(profile=PROFILE, library="vilrt")
        self.channels: dict[str, tuple[int, RecordEncoder]] = {}
        for spec in topics:
            schema_id = self._writer.register_schema(spec.name, "jsonschema", json.dumps(json_schema(spec)).encode())
            channel_id = self._writer.register_channel(spec.name, "json", schema_id,
                                                       {"writer": spec.writer, "nominal_rate_hz": f"{spec.rate_hz:g}"})
            self.channels[spec.name] = (channel_id, RecordEncoder(spec.dtype))
        now = time.time_ns()
        if config_path:
            text = Path(config_path).read_bytes()
            self._writer.add_attachment(now, now, os.path.basename(config_path), "application/toml", text)
            metadata = {**metadata, "config": text.decode(errors="replace")}
        self._writer.add_metadata("vilrt", metadata)
        self._sequence = 0
        self.messages = 0

    def write(self, topic: str, records: np.ndarray) -> None:
        """Append records of one topic (log time = each record's t_ns)."""
        channel_id, encoder = self.channels[topic]
        stamps = records["t_ns"].tolist()
        for t_ns, data in zip(stamps, encoder.encode(records)):
            self._sequence += 1
            t = max(0, t_ns)
            self._writer.add_message(channel_id, log_time=t, data=data, publish_time=t, sequence=self._sequence)
        self.messages += len(stamps)

    def flush(self) -> None:
        """Make everything written so far durable (chunk closed, file fsynced)."""
        self._writer.flush()
        os.fsync(self._file.fileno())

    def close(self, summary: dict[str, str] | None = None) -> None:
        """Finish the file (summary and index); `summary` is stored as metadata "vilrt.summary"."""
        if summary:
            self._writer.add_metadata("vilrt.summary", summary)
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()


def new_recording_path(run_dir: Path, stem: str = "recording") -> Path:
    """`run_dir/recording.mcap`, or `recording-N.mcap` if a restarted recorder finds it taken."""
    path = run_dir / f"{stem}.mcap"
    n = 1
    while path.exists():
        path = run_dir / f"{stem}-{n}.mcap"
        n += 1
    return path


def _records(path: Path | str) -> Iterator[object]:
    """Every record of a recording in file order (chunks decompressed), stopping cleanly at the
    end of a file that was cut short by a crash."""
    with open(path, "rb") as fh:
        try:
            yield from StreamReader(fh, skip_magic=False, emit_chunks=False, validate_crcs=True).records
        except (McapError, EOFError, ValueError, OSError, struct.error):  # struct.error: cut inside a record
            return


def read_messages(path: Path | str) -> Iterator[tuple[str, int, dict]]:
    """(topic, log_time_ns, decoded record) of every message, in file order."""
    topics: dict[int, str] = {}
    for record in _records(path):
        if isinstance(record, Channel):
            topics[record.id] = record.topic
        elif isinstance(record, Message) and record.channel_id in topics:
            yield topics[record.channel_id], record.log_time, json.loads(record.data)


def read_metadata(path: Path | str) -> dict[str, dict[str, str]]:
    """Metadata records of a (possibly truncated) recording, by name."""
    return {r.name: dict(r.metadata) for r in _records(path) if isinstance(r, Metadata)}
