"""The recorder: every topic into MCAP with JSON schemas, config embedded, readable after a crash."""

import json
import os
import signal

from mcap.reader import make_reader

from demo_stack import enable
from instance_helpers import DEMO_CONFIG, attach, start, stop, vilrt, wait_for, wait_running, write_config
from vilrt.analysis.recording import read_messages, read_metadata, recordings_in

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
        schema = json.loads(next(s for s in summary.schemas.values() if s.name == "demo.tracked").data)
        assert schema["properties"]["value"]["type"] == ["number", "null"]  # NaN is recorded as null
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
    assert counts["health.lowlevel"] > 300 and counts["energy"] > 100 and counts["estop"] > 50  # traffic to lose
    missing = {topic: n - len(run.topics.get(topic, [])) for topic, n in counts.items()
               if n != len(run.topics.get(topic, []))}
    assert missing == {}, f"records missing from the recordings: {missing}"


def test_recordings_of_a_run_come_in_the_order_they_were_written(tmp_path):
    for name in ("recording-10.mcap", "recording.mcap", "recording-2.mcap", "recording-1.mcap", "recordingx.mcap",
                 "other.mcap"):
        (tmp_path / name).touch()
    assert [p.name for p in recordings_in(tmp_path)] == ["recording.mcap", "recording-1.mcap", "recording-2.mcap",
                                                         "recording-10.mcap"]
