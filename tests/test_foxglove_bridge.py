"""The Foxglove bridge on the running bench stack: real WebSocket clients, every message decoded
against the schema advertised with it, the recording validated against its own schemas, and a
client that stops reading costs the stack nothing (counts, not clocks)."""

import asyncio
import json
import os
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from foxglove_client import (Decoder, Session, free_port, open_client, read_until_closed, stalled_socket, strict_json,
                             subscribe_all)
from instance_helpers import child_env
from stack_helpers import kill, run_stack
from vilrt.analysis.recording import read_metadata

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


def test_live_channels_advertise_exactly_the_recorded_schemas(bench):
    live, recording = bench
    with open(recording, "rb") as fh:
        summary = make_reader(fh).get_summary()
    recorded = {c.topic: json.loads(summary.schemas[c.schema_id].data) for c in summary.channels.values()}
    advertised = {c["topic"]: json.loads(c["schema"]) for c in live.channels.values() if c["encoding"] == "json"}
    assert advertised == recorded


def test_recorded_run_validates_against_the_mcaps_own_schemas(bench):
    _, recording = bench
    nulls, checked = 0, {}
    with open(recording, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            validator = checked.setdefault(channel.topic, jsonschema.Draft202012Validator(json.loads(schema.data)))
            msg = strict_json(message.data)
            validator.validate(msg)
            nulls += json.dumps(msg).count("null")
        topics = {c.topic for c in reader.get_summary().channels.values()}
    assert set(checked) == topics - {"demo.signal", "demo.tracked", "demo.stats"}  # every topic the stack wrote
    assert nulls > 0  # missing values are there, and the schemas accept them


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
