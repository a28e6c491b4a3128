"""Recording topics to MCAP with JSON schemas derived from the topic table, and reading them back.

Every topic becomes an MCAP channel with `message_encoding="json"` and the JSON Schema of
`vilrt.msgs.schemas` (generated from its numpy record dtype; the Foxglove bridge sends the same), so
Foxglove and the `mcap` CLI open a recording without vilrt.
A message's log time is the record's `t_ns` (the writer's clock). The config of the run is
embedded as an attachment and as metadata (and, from the recorder, everything the run loaded:
metadata `vilrt.inputs`, `vilrt.analysis.provenance`).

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

import foxglove
import numpy as np
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from vilrt.msgs.schemas import RecordEncoder, json_schema
from vilrt.shm.namespace import TopicSpec

PROFILE = "vilrt"


class RecordingWriter:
    """An MCAP file being written: one channel per topic, through foxglove-sdk's MCAP writer (Rust:
    a third of the Python `mcap` writer's cost per message, `tools/bench_codecs.py`), in a
    `foxglove.Context` of its own so that no other sink of the process sees its channels."""

    def __init__(self, path: Path, topics: list[TopicSpec], config_path: str | None, metadata: dict[str, str],
                 more_metadata: dict[str, dict[str, str]] | None = None):
        self.path = path
        self._file: IO[bytes] = open(path, "xb")
        self._context = foxglove.Context()
        options = MCAPWriteOptions(compression=MCAPCompression.Zstd, chunk_size=256 * 1024, profile=PROFILE)
        self._writer = foxglove.open_mcap(self._file, context=self._context, writer_options=options)
        self.channels: dict[str, tuple[foxglove.Channel, RecordEncoder]] = {}
        for spec in topics:
            schema = foxglove.Schema(name=spec.name, encoding="jsonschema", data=json.dumps(json_schema(spec)).encode())
            channel = foxglove.Channel(spec.name, schema=schema, message_encoding="json", context=self._context,
                                       metadata={"writer": spec.writer, "nominal_rate_hz": f"{spec.rate_hz:g}"})
            self.channels[spec.name] = (channel, RecordEncoder(spec.dtype))
        now = time.time_ns()
        if config_path:
            text = Path(config_path).read_bytes()
            self._writer.attach(log_time=now, create_time=now, name=os.path.basename(config_path),
                                media_type="application/toml", data=text)
            metadata = {**metadata, "config": text.decode(errors="replace")}
        self._writer.write_metadata("vilrt", metadata)
        for name, values in (more_metadata or {}).items():
            self._writer.write_metadata(name, values)
        self.messages = 0

    def write(self, topic: str, records: np.ndarray) -> None:
        """Append records of one topic (log time = each record's t_ns)."""
        channel, encoder = self.channels[topic]
        log = channel.log
        stamps = records["t_ns"].tolist()
        for t_ns, data in zip(stamps, encoder.encode(records)):
            log(data, log_time=t_ns if t_ns > 0 else 0)
        self.messages += len(stamps)

    def flush(self) -> None:
        """Make everything written so far durable (chunk closed, file fsynced)."""
        self._writer.flush()
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self, summary: dict[str, str] | None = None) -> None:
        """Finish the file (summary and index); `summary` is stored as metadata "vilrt.summary"."""
        if summary:
            self._writer.write_metadata("vilrt.summary", summary)
        self._writer.close()
        for channel, _ in self.channels.values():
            channel.close()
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


def recordings_in(run_dir: Path, stem: str = "recording") -> list[Path]:
    """A run's recordings in the order they were written: `recording.mcap`, `recording-1.mcap`, ..."""
    numbered = {0 if p.stem == stem else int(p.stem[len(stem) + 1:]): p for p in run_dir.glob(f"{stem}*.mcap")
                if p.stem == stem or (p.stem[len(stem):len(stem) + 1] == "-" and p.stem[len(stem) + 1:].isdigit())}
    return [numbered[i] for i in sorted(numbered)]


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
