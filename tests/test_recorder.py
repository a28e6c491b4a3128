"""The recorder: every topic into MCAP with ROS 1 schemas, config embedded, readable after a crash;
recordings of the earlier JSON encoding still read."""

import io
import json
import os
import signal

import numpy as np
import pytest
from mcap.reader import SeekingReader, make_reader
from mcap.writer import Writer

from demo_stack import enable
from instance_helpers import DEMO_CONFIG, attach, start, stop, vilrt, wait_for, wait_running, write_config
from record_samples import json_oracle, random_records
from vilrt.analysis.recording import RecordingWriter, read_messages, read_metadata, recordings_in
from vilrt.msgs.topics import EGO, OBD, PLAN

RECORDER = enable("recorder")


def recordings(tmp_path):
    return [r for d in sorted((tmp_path / "runs").iterdir()) if d.is_dir() for r in recordings_in(d)]


def test_lockstep_run_records_every_topic_with_schemas_and_config(tmp_path, ns):
    config = write_config(tmp_path, DEMO_CONFIG + RECORDER, clock="lockstep")
    result = vilrt("start", "--config", str(config), "--namespace", ns.name, "--no-dashboard",
                   "--duration", "3", "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 0, result.stderr
    [path] = recordings(tmp_path)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert {"estop", "demo.signal", "demo.tracked", "health.demo_tracker", "sup.recorder"} <= topics
        schema = next(s for s in summary.schemas.values() if s.name == "vilrt/demo_tracked")
        assert schema.encoding == "ros1msg" and "float64 value" in schema.data.decode().splitlines()
    by_topic = {}
    for topic, log_time, rec in read_messages(path):
        by_topic.setdefault(topic, []).append((log_time, rec))
    tracked = by_topic["demo.tracked"]
    assert len(tracked) == 301  # t = 0 .. 3 s at 100 Hz: every record, none lost
    assert [t for t, _ in tracked] == [k * 10_000_000 for k in range(301)]
    assert all(rec["t_ns"] == t for t, rec in tracked)
    meta = read_metadata(path)
    assert "demo_stack:DEMO" in meta["vilrt"]["config"] and meta["vilrt"]["clock"] == "lockstep"
    assert meta["vilrt.summary"]["lost.demo.tracked"] == "0"


def test_recording_survives_a_killed_recorder_up_to_the_last_second(tmp_path, ns):
    proc = start(write_config(tmp_path, DEMO_CONFIG + RECORDER), ns.name, tmp_path)
    inst = attach(ns.name, proc)
    try:
        wait_running(inst)
        first = wait_for(lambda: recordings(tmp_path), what="recording file")[0]
        # wait until at least one flush happened and holds demo.signal records
        wait_for(lambda: sum(1 for t, _, _ in read_messages(first) if t == "demo.signal") >= 10, what="flushed data")
        recorder = next(r for r in inst.processes() if r.name == "recorder")
        os.kill(recorder.pid, signal.SIGKILL)
        survived = [rec["index"] for t, _, rec in read_messages(first) if t == "demo.signal"]
        assert len(survived) >= 10 and survived == list(range(survived[0], survived[0] + len(survived)))
        # the restarted recorder starts a new file instead of overwriting the old one
        wait_for(lambda: len(recordings(tmp_path)) == 2, what="second recording after restart")
    finally:
        rc, out = stop(proc)
        inst.close()
    assert rc == 0, out


def test_a_killed_recorder_loses_no_record_of_any_topic(tmp_path, ns):
    """Real time (in lock-step a restart takes no simulated time): the whole bench stack, the
    recorder SIGKILLed once it has flushed; its restart takes seconds, during which every ring
    must keep what the new recorder has not yet read. The run's files together hold every record
    of every topic, as many as each topic's write count at the final drain."""
    from stack_helpers import kill, run_stack

    def flushed(_inst):
        return any(t == "health.lowlevel" for path in recordings(tmp_path) for t, _, _ in read_messages(path))

    run = run_stack(tmp_path, ns.name, 14.0, fault=kill("recorder"), when=flushed, fast=False)
    assert len(run.recordings) == 2, "the recorder was restarted into a new file"
    [summary] = [meta["vilrt.summary"] for path in run.recordings if "vilrt.summary" in (meta := read_metadata(path))]
    counts = {key.removeprefix("records."): int(v) for key, v in summary.items() if key.startswith("records.")}
    assert counts["health.lowlevel"] > 150 and counts["energy"] > 100 and counts["estop"] > 50  # traffic to lose
    missing = {topic: n - len(run.topics.get(topic, [])) for topic, n in counts.items()
               if n != len(run.topics.get(topic, []))}
    assert missing == {}, f"records missing from the recordings: {missing}"


def test_recordings_of_a_run_come_in_the_order_they_were_written(tmp_path):
    for name in ("recording-10.mcap", "recording.mcap", "recording-2.mcap", "recording-1.mcap", "recordingx.mcap",
                 "other.mcap"):
        (tmp_path / name).touch()
    assert [p.name for p in recordings_in(tmp_path)] == ["recording.mcap", "recording-1.mcap", "recording-2.mcap",
                                                         "recording-10.mcap"]


def test_written_records_read_back_as_the_json_encoding_would_give_them(tmp_path):
    rng = np.random.default_rng(3)
    batches = {spec.name: random_records(spec.dtype, 50, rng) for spec in (EGO, OBD, PLAN)}
    writer = RecordingWriter(tmp_path / "r.mcap", [EGO, OBD, PLAN], None, {"test": "1"})
    for name, recs in batches.items():
        recs["t_ns"] = np.arange(len(recs)) * 1000
        writer.write(name, recs[:20])
        writer.write(name, recs[20:])
    writer.close()
    read = {}
    for topic, log_time, rec in read_messages(tmp_path / "r.mcap"):
        assert log_time == rec["t_ns"]
        read.setdefault(topic, []).append(rec)
    assert read == {name: [json.loads(t) for t in json_oracle(recs)] for name, recs in batches.items()}
    only_obd = list(read_messages(tmp_path / "r.mcap", decode={"obd.samples"}))
    assert [t for t, _, _ in only_obd] == [t for t, _, _ in read_messages(tmp_path / "r.mcap")]  # all there, in order
    assert [r for t, _, r in only_obd if t == "obd.samples"] == read["obd.samples"]
    assert {r is None for t, _, r in only_obd if t != "obd.samples"} == {True}  # the others not decoded


def _mcap(channels: list[tuple[str, str, str, bytes, list[bytes]]]) -> bytes:
    """An MCAP file written by the `mcap` library: (topic, schema encoding, message encoding, schema, messages)."""
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start()
    for topic, schema_encoding, message_encoding, schema, messages in channels:
        channel = writer.register_channel(topic, message_encoding, writer.register_schema(topic, schema_encoding, schema))
        for k, data in enumerate(messages):
            writer.add_message(channel, log_time=k, data=data, publish_time=k)
    writer.finish()
    return buf.getvalue()


def test_a_recording_of_the_json_encoding_still_reads(tmp_path):
    (tmp_path / "old.mcap").write_bytes(_mcap([("ego.state", "jsonschema", "json", b"{}",
                                               [b'{"t_ns":0,"v_mps":null}', b'{"t_ns":1,"v_mps":2.5}'])]))
    assert list(read_messages(tmp_path / "old.mcap")) == [("ego.state", 0, {"t_ns": 0, "v_mps": None}),
                                                          ("ego.state", 1, {"t_ns": 1, "v_mps": 2.5})]


def test_a_channel_vilrt_cannot_decode_is_an_error_naming_file_and_topic(tmp_path):
    (tmp_path / "cdr.mcap").write_bytes(_mcap([("odom", "ros2msg", "cdr", b"float64 x", [b"\0" * 12])]))
    with pytest.raises(ValueError, match=r"cdr.mcap: channel 'odom' is 'cdr' messages"):
        list(read_messages(tmp_path / "cdr.mcap"))
    (tmp_path / "bad.mcap").write_bytes(_mcap([("odom", "ros1msg", "ros1", b"int64 t_ns\nfloat64 x", [b"\0" * 15])]))
    with pytest.raises(ValueError, match=r"bad.mcap: a message on 'odom': .*does not fit"):
        list(read_messages(tmp_path / "bad.mcap"))


def test_metadata_is_read_from_the_summary_and_from_a_file_cut_short(tmp_path):
    """A finished recording's metadata comes from its summary's index; a copy cut short (no summary)
    still gives what was written before the cut, by scanning."""
    writer = RecordingWriter(tmp_path / "r.mcap", [EGO], None, {"test": "1"})
    recs = random_records(EGO.dtype, 400, np.random.default_rng(5))
    recs["t_ns"] = np.arange(len(recs)) * 1000
    writer.write(EGO.name, recs)
    writer.flush()
    cut = (tmp_path / "r.mcap").stat().st_size  # everything before the summary and the closing metadata
    writer.close({"lost.ego.state": "0"})
    finished = read_metadata(tmp_path / "r.mcap")
    assert finished["vilrt"]["test"] == "1" and finished["vilrt.summary"] == {"lost.ego.state": "0"}
    with open(tmp_path / "r.mcap", "rb") as fh:
        assert [m.name for m in SeekingReader(fh).get_summary().metadata_indexes]  # the path taken above
    (tmp_path / "cut.mcap").write_bytes((tmp_path / "r.mcap").read_bytes()[:cut])
    short = read_metadata(tmp_path / "cut.mcap")
    assert short["vilrt"] == finished["vilrt"] and "vilrt.summary" not in short
