"""Recording topics to MCAP with ROS 1 schemas derived from the topic table, and reading them back.

Every topic becomes an MCAP channel with `message_encoding="ros1"` and the ROS 1 message
definition of `vilrt.msgs.ros1` (generated from its numpy record dtype; a record is written as
its own bytes, text fields as strings), so Foxglove and the `mcap` CLI open a recording without
vilrt. `read_messages` decodes every channel from the definition stored with it, and also reads
the JSON channels (`jsonschema`) that recordings before the binary encoding hold;
`read_indexed_messages` reads only chosen topics of a finished file, through its summary index.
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
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import foxglove
import numpy as np
import zstandard
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, ChunkIndex, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream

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


# what the reader raises on a damaged or cut-short file: struct.error when cut inside a record,
# ZstdError for a chunk whose compressed bytes are damaged
_DAMAGE = (McapError, EOFError, ValueError, struct.error, zstandard.ZstdError)


def _records(path: Path | str, open_chunks: bool = True,
             damaged: Callable[[Exception], None] | None = None) -> Iterator[object]:
    """Every record of a recording in file order, stopping cleanly at the end of a file that was
    cut short by a crash or at a damaged record (then `damaged` gets the reader's error); the
    chunks' records (schemas, channels, messages) in place of each chunk, or with
    `open_chunks=False` the chunks themselves, neither decompressed nor parsed."""
    with open(path, "rb") as fh:
        try:
            yield from StreamReader(fh, skip_magic=False, emit_chunks=not open_chunks, validate_crcs=True).records
        except (*_DAMAGE, OSError) as exc:
            if damaged is not None:
                damaged(exc)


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


def read_messages(path: Path | str, decode: Container[str] | None = None,
                  damaged: Callable[[Exception], None] | None = None) -> Iterator[tuple[str, int, dict | None]]:
    """(topic, log_time_ns, decoded record) of every message, in file order: the values of
    `vilrt.msgs.ros1.Ros1Decoder` (arrays as lists, a missing float as None, text as str).
    `decode`: only these topics' records are decoded, every other message comes with None.
    `damaged`: called with the reader's error when the file ends before its footer (cut short) or
    a record is damaged, where reading stopped."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, Callable[[bytes], dict] | None]] = {}
    for record in _records(path, damaged=damaged):
        if isinstance(record, Message):
            if (channel := channels.get(record.channel_id)) is not None:
                topic, decoder = channel
                yield topic, record.log_time, None if decoder is None else decoder(record.data)
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            wanted = decode is None or record.topic in decode
            channels[record.id] = (record.topic, _decoder(path, record, schemas) if wanted else None)


@dataclass(frozen=True)
class SummaryIndex:
    """What a finished recording's summary says: enough to read chosen topics and skip the rest."""

    counts: dict[str, int]  # messages per topic (its statistics)
    log_time_range: tuple[int, int]  # first and last log time of any message [ns]
    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    chunks: tuple[ChunkIndex, ...]  # in file order


def read_summary_index(path: Path | str) -> SummaryIndex | None:
    """The summary index of a finished recording; None without one (cut short, or written without
    statistics or chunk indexes): `read_messages` then scans it."""
    try:
        with open(path, "rb") as fh:
            summary = SeekingReader(fh).get_summary()
    except (McapError, EOFError, ValueError, OSError, struct.error):
        return None
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        return None
    stats = summary.statistics
    counts: dict[str, int] = {}
    for channel_id, n in stats.channel_message_counts.items():
        if n:  # a channel without messages is not a topic of the file's messages
            topic = summary.channels[channel_id].topic
            counts[topic] = counts.get(topic, 0) + n
    return SummaryIndex(counts, (stats.message_start_time, stats.message_end_time), dict(summary.channels),
                        dict(summary.schemas), tuple(sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)))


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time; the data follows
_OPCODE_MESSAGE = 0x05


def read_indexed_messages(path: Path | str, index: SummaryIndex,
                          topics: Container[str]) -> Iterator[tuple[str, int, dict]]:
    """(topic, log_time_ns, decoded record) of the messages of `topics` only, in file order (those
    of `read_messages`): only the chunks that hold one are decompressed, and in them only a
    message's channel id is read unless it is wanted. A damaged chunk raises (McapError, ValueError
    for a CRC mismatch or undecompressible bytes, struct.error): `read_messages` reads such a file up to the damage."""
    wanted = {cid: (c.topic, _decoder(path, c, index.schemas)) for cid, c in index.channels.items() if c.topic in topics}
    with open(path, "rb") as fh:
        for chunk_index in index.chunks:
            if not any(cid in wanted for cid in chunk_index.message_index_offsets):
                continue
            fh.seek(chunk_index.chunk_start_offset + _RECORD_HEAD.size)
            chunk = Chunk.read(ReadDataStream(fh))
            try:
                data = get_chunk_data_stream(chunk, validate_crc=True)[0].read(chunk.uncompressed_size)
            except zstandard.ZstdError as exc:
                raise ValueError(f"a damaged chunk at byte {chunk_index.chunk_start_offset}: {exc}") from None
            pos, end = 0, len(data)
            while pos < end:
                opcode, length = _RECORD_HEAD.unpack_from(data, pos)
                body = pos + _RECORD_HEAD.size
                if opcode == _OPCODE_MESSAGE:
                    channel_id, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, body)
                    if (channel := wanted.get(channel_id)) is not None:
                        yield channel[0], log_time, channel[1](data[body + _MESSAGE_HEAD.size:body + length])
                pos = body + length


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
