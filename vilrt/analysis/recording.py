"""Recording topics to MCAP with ROS 1 schemas derived from the topic table, and reading them back.

Every topic becomes an MCAP channel with `message_encoding="ros1"` and the ROS 1 message
definition of `vilrt.msgs.ros1` (generated from its numpy record dtype; a record is written as
its own bytes, text fields as strings), so Foxglove and the `mcap` CLI open a recording without
vilrt. `read_messages` decodes every channel from the definition stored with it, and also reads
the JSON channels (`jsonschema`) that recordings before the binary encoding hold.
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
from collections.abc import Callable, Container, Iterator
from pathlib import Path
from typing import IO

import foxglove
import numpy as np
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from vilrt.msgs import ros1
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
        self.channels: dict[str, tuple[foxglove.Channel, ros1.Ros1Encoder]] = {}
        for spec in topics:
            schema = foxglove.Schema(name=ros1.schema_name(spec), encoding=ros1.SCHEMA_ENCODING,
                                     data=ros1.message_definition(spec).encode())
            channel = foxglove.Channel(spec.name, schema=schema, message_encoding=ros1.MESSAGE_ENCODING,
                                       context=self._context,
                                       metadata={"writer": spec.writer, "nominal_rate_hz": f"{spec.rate_hz:g}"})
            self.channels[spec.name] = (channel, ros1.Ros1Encoder(spec.dtype))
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


def _records(path: Path | str, open_chunks: bool = True) -> Iterator[object]:
    """Every record of a recording in file order, stopping cleanly at the end of a file that was
    cut short by a crash; the chunks' records (schemas, channels, messages) in place of each chunk,
    or with `open_chunks=False` the chunks themselves, neither decompressed nor parsed."""
    with open(path, "rb") as fh:
        try:
            yield from StreamReader(fh, skip_magic=False, emit_chunks=not open_chunks, validate_crcs=True).records
        except (McapError, EOFError, ValueError, OSError, struct.error):  # struct.error: cut inside a record
            return


def _decoder(path: Path | str, channel: Channel, schemas: dict[int, Schema]) -> Callable[[bytes], dict]:
    """How a channel's messages become dicts: from its ROS 1 definition, or JSON."""
    if channel.message_encoding == "json":
        return json.loads
    schema = schemas.get(channel.schema_id)
    if channel.message_encoding != ros1.MESSAGE_ENCODING or schema is None or schema.encoding != ros1.SCHEMA_ENCODING:
        raise ValueError(f"{path}: channel {channel.topic!r} is {channel.message_encoding!r} messages with "
                         f"{'no schema' if schema is None else repr(schema.encoding)}: not an encoding vilrt writes")
    decode = ros1.Ros1Decoder(schema.data.decode()).decode

    def checked(data: bytes) -> dict:
        try:
            return decode(data)
        except ValueError as exc:
            raise ValueError(f"{path}: a message on {channel.topic!r}: {exc}") from None
    return checked


def read_messages(path: Path | str, decode: Container[str] | None = None) -> Iterator[tuple[str, int, dict | None]]:
    """(topic, log_time_ns, decoded record) of every message, in file order: the values of
    `vilrt.msgs.ros1.Ros1Decoder` (arrays as lists, a missing float as None, text as str).
    `decode`: only these topics' records are decoded, every other message comes with None."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, Callable[[bytes], dict] | None]] = {}
    for record in _records(path):
        if isinstance(record, Message):
            if (channel := channels.get(record.channel_id)) is not None:
                topic, decoder = channel
                yield topic, record.log_time, None if decoder is None else decoder(record.data)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            wanted = decode is None or record.topic in decode
            channels[record.id] = (record.topic, _decoder(path, record, schemas) if wanted else None)


def read_metadata(path: Path | str) -> dict[str, dict[str, str]]:
    """Metadata records of a (possibly truncated) recording, by name. A finished file's summary
    indexes them, so only they are read; a file without one (cut short) is scanned, its chunks
    skipped unread (MCAP keeps metadata out of the chunks)."""
    try:
        with open(path, "rb") as fh:
            reader = SeekingReader(fh)
            summary = reader.get_summary()
            if summary is not None and summary.metadata_indexes:
                return {r.name: dict(r.metadata) for r in reader.iter_metadata()}
    except (McapError, EOFError, ValueError, OSError, struct.error):  # no summary: cut short
        pass
    return {r.name: dict(r.metadata) for r in _records(path, open_chunks=False) if isinstance(r, Metadata)}
