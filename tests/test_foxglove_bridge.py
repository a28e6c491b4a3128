"""The Foxglove bridge on the running bench stack: real WebSocket clients, every message decoded
against the schema advertised with it, the recording decoded from its own schemas, and a
client that stops reading costs the stack nothing (counts, not clocks)."""

import asyncio
import json
import math
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory

from foxglove_client import (Decoder, Session, free_port, open_client, read_until_closed, stalled_socket, strict_json,
                             subscribe_all)
from instance_helpers import child_env
from stack_helpers import kill, run_stack
from vilrt.analysis.recording import read_messages, read_metadata

DURATION_S = 20.0
PERIOD_50HZ_NS = 20_000_000
ORIGIN = (48.0, 11.0)  # a geodetic origin for the track frame: gps.ego is published


async def _watch(port: int, proc: subprocess.Popen) -> tuple[Session, Session]:
    alive = lambda: proc.poll() is None  # noqa: E731
    reader = await open_client(port, alive)
    live = Session()
    await subscribe_all(reader, live)
    stalled = Session()  # subscribes to everything, then never reads again
    stalled_ws = await open_client(port, alive, sock=stalled_socket(port), max_queue=1)
    await subscribe_all(stalled_ws, stalled)
    await read_until_closed(reader, live)
    stalled_ws.transport.abort()
    return live, stalled


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """One lock-step bench run with the bridge, a reading client and a stalled client."""
    from vilrt.shm.namespace import Namespace

    tmp = tmp_path_factory.mktemp("foxglove")
    ns, port = Namespace(f"tfox{os.getpid()}"), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "vilrt.ops.cli", "start", "--fast", "--no-dashboard",
                             "--namespace", ns.name, "--duration", str(DURATION_S), "--run-dir", str(tmp / "runs"),
                             "--foxglove", str(port), "--set", f"foxglove.origin_latitude_deg={ORIGIN[0]}",
                             "--set", f"foxglove.origin_longitude_deg={ORIGIN[1]}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_env())
    try:
        live, _ = asyncio.run(asyncio.wait_for(_watch(port, proc), 240))
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        ns.remove_all()
    assert proc.returncode == 0, out
    [recording] = sorted((tmp / "runs").glob("*/recording*.mcap"))
    return live, recording


def test_live_client_decodes_every_message_against_the_advertised_schema(bench):
    live, _ = bench
    decoders = {c["topic"]: Decoder(c) for c in live.channels.values()}
    for topic, messages in live.messages.items():
        for _, payload in messages:
            decoders[topic].decode(payload)  # JSON: jsonschema-validated; protobuf: parsed
    got = {t for t, m in live.messages.items() if m}
    assert {"ego.state", "planner.plan", "sim.surroundings", "sim.world", "energy", "estop",
            "health.lowlevel", "scene.ego", "scene.traffic", "scene.track", "gps.ego"} <= got
    assert decoders["ego.state"].channel["schemaEncoding"] == "jsonschema"
    assert decoders["scene.traffic"].channel["schemaName"] == "foxglove.SceneUpdate"


def test_live_topics_are_decimated_to_50_hz_on_record_time(bench):
    live, _ = bench
    ego = live.messages["ego.state"]  # written at 100 Hz
    stamps = np.array([t for t, _ in ego])
    assert all(strict_json(p)["t_ns"] == t for t, p in ego)
    steps = np.diff(stamps)
    assert steps.min() >= PERIOD_50HZ_NS and not np.any(steps % PERIOD_50HZ_NS)
    assert len(ego) > 0.5 * (DURATION_S - 10) * 50  # most of the run, even though the client joined late


def test_scene_draws_the_pv_every_world_vehicle_and_the_track(bench):
    live, _ = bench
    dec = {c["topic"]: Decoder(c) for c in live.channels.values()}
    world = strict_json(live.messages["sim.world"][-1][1])
    pv_id = strict_json(live.messages["sim.surroundings"][-1][1])["pv_id"]
    assert world["count"] >= 1 and pv_id in world["vehicle_id"]
    traffic = dec["scene.traffic"].decode(live.messages["scene.traffic"][-1][1])
    ids = {e["id"] for e in traffic["entities"]}
    assert ids == {f"vehicle-{v}" for v in world["vehicle_id"] if v >= 0}
    assert all(e["frameId"] == "track" for e in traffic["entities"])
    [track] = dec["scene.track"].decode(live.messages["scene.track"][-1][1])["entities"]
    assert len(track["lines"][0]["points"]) > 500  # a 3230 m loop, a point every 5 m
    ego = dec["scene.ego"].decode(live.messages["scene.ego"][-1][1])
    assert [e["id"] for e in ego["entities"]] == ["ego"]


def test_the_map_fix_is_the_ego_position_around_the_configured_origin(bench):
    live, _ = bench
    from vilrt.ops.foxglove_scene import GeodeticOrigin

    fixes = {t: p for t, p in live.messages["gps.ego"]}
    egos = {t: strict_json(p) for t, p in live.messages["ego.state"]}
    decoder = Decoder(next(c for c in live.channels.values() if c["topic"] == "gps.ego"))
    both = sorted(set(fixes) & set(egos))
    assert len(both) > 100
    for t in both[:: max(1, len(both) // 20)]:
        fix, ego = decoder.decode(fixes[t]), egos[t]
        assert (fix["latitude"], fix["longitude"]) == pytest.approx(GeodeticOrigin(*ORIGIN).lat_lon(ego["x_m"], ego["y_m"]))


def _ros1_fields(definition: str) -> list[tuple]:
    """(name, JSON type, array length) of each field of a ROS 1 definition."""
    kinds = {"string": "string", "bool": "boolean", "float32": "number", "float64": "number"}
    out = []
    for line in definition.splitlines():
        if line and not line.startswith("#"):
            ros_type, name = line.split()
            base, _, count = ros_type.partition("[")
            out.append((name, kinds.get(base, "integer"), int(count[:-1]) if count else None))
    return out


def _json_fields(schema: dict) -> list[tuple]:
    """(name, JSON type, array length) of each property of a JSON schema (a nullable number: number)."""
    def kind(prop):
        return prop["type"][0] if isinstance(prop["type"], list) else prop["type"]
    return [(name, kind(p["items"]), p["maxItems"]) if p["type"] == "array" else (name, kind(p), None)
            for name, p in schema["properties"].items()]


def test_live_channels_advertise_the_fields_of_the_recorded_definitions(bench):
    """Live JSON and recorded ROS 1 describe the same records: names in order, kinds, array lengths."""
    live, recording = bench
    with open(recording, "rb") as fh:
        summary = make_reader(fh).get_summary()
    recorded = {c.topic: _ros1_fields(summary.schemas[c.schema_id].data.decode()) for c in summary.channels.values()}
    advertised = {c["topic"]: _json_fields(json.loads(c["schema"])) for c in live.channels.values()
                  if c["encoding"] == "json"}
    assert advertised == recorded


def _same(ours, theirs) -> bool:
    """vilrt's decoded value against mcap-ros1-support's: None is a non-finite float, lists are tuples."""
    if isinstance(ours, list):
        return len(ours) == len(theirs) and all(_same(a, b) for a, b in zip(ours, theirs))
    if ours is None:
        return isinstance(theirs, float) and not math.isfinite(theirs)
    return ours == theirs


def test_the_recorded_run_decodes_the_same_with_an_independent_ros1_reader(bench):
    _, recording = bench
    ours, theirs = {}, {}
    for topic, _, rec in read_messages(recording):
        ours.setdefault(topic, []).append(rec)
    with open(recording, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            theirs.setdefault(channel.topic, []).append(msg)
        topics = {c.topic for c in reader.get_summary().channels.values()}
    assert set(ours) == set(theirs) == topics - {"demo.signal", "demo.tracked", "demo.stats"}  # all the stack wrote
    missing = 0
    for topic, recs in ours.items():
        assert len(recs) == len(theirs[topic]), topic
        for rec, msg in zip(recs, theirs[topic]):
            assert all(_same(value, getattr(msg, name)) for name, value in rec.items()), (topic, rec)
            missing += sum(v is None or (isinstance(v, list) and None in v) for v in rec.values())
    assert missing > 0  # missing values are there (NaN), and both readers agree on them


def test_a_client_that_stops_reading_blocks_nothing_and_loses_no_record(bench):
    live, recording = bench
    by_topic = {}
    with open(recording, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages(topics=["ego.state", "health.foxglove"]):
            by_topic.setdefault(channel.topic, []).append(message.log_time)
    ego = np.array(by_topic["ego.state"])
    assert np.all(np.diff(ego) == 10_000_000) and len(ego) >= DURATION_S * 100  # every 100 Hz record, in order
    summary = read_metadata(recording)["vilrt.summary"]
    assert {k: v for k, v in summary.items() if k.startswith("lost.") and v != "0"} == {}
    [run_dir] = recording.parent.parent.glob("*/")
    assert "outbox for client" in (run_dir / "foxglove.log").read_text()  # the stalled client did overflow (SDK log)
    assert max(by_topic["health.foxglove"]) >= (DURATION_S - 0.5) * 1e9  # the bridge ran to the end
    assert live.messages["ego.state"][-1][0] >= (DURATION_S - 0.5) * 1e9  # and kept serving the reading client


def test_a_killed_bridge_is_restarted_and_the_run_goes_on_without_estop(tmp_path, ns):
    run = run_stack(tmp_path, ns.name, 20.0, "process.foxglove.enabled=true", f"foxglove.port={free_port()}",
                    fault=kill("foxglove"), fault_at_s=8.0)
    assert run.returncode == 0, run.output
    assert run.estops() == []  # non-critical: no e-stop
    assert max(r["restarts"] for r in run.topics["sup.foxglove"]) >= 1
    pids = {r["pid"] for r in run.topics["health.foxglove"]}
    assert len(pids) >= 2 and run.times("health.foxglove")[-1] >= 19.0  # a new bridge served to the end


def test_a_taken_foxglove_port_is_one_line_before_anything_starts(tmp_path, ns):
    """Another program on the bridge's port: exit 1 naming it, nothing started (the bridge was
    restarted three times with a traceback each, the run NOT clean)."""
    from instance_helpers import vilrt

    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        result = vilrt("start", "--fast", "--no-dashboard", "--foxglove", str(port), "--duration", "5",
                       "--namespace", ns.name, "--run-dir", str(tmp_path / "runs"))
    assert result.returncode == 1, result.stderr
    assert f"the Foxglove bridge cannot listen on 127.0.0.1:{port}" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "runs").exists()
    assert ns.leftovers() == []
