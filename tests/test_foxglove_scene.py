"""Pieces of the Foxglove bridge without the stack: decimation, ring catch-up, the scene with bad
positions, the geodetic map, the bind warning and the config switch."""

import math

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from foxglove.messages import SceneUpdate

from vilrt.config import ConfigError, FoxgloveConfig, load_runtime
from vilrt.ops.foxglove_scene import EGO_COLOUR, GeodeticOrigin, Vehicle, vehicles_update, world_vehicles
from vilrt.processes.foxglove_bridge import RateLimit, bind_warning, catch_up
from vilrt.shm.namespace import TopicSpec, record_dtype
from vilrt.track import experiment_track


def _decode(update) -> dict:
    schema = SceneUpdate.get_schema()
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return json_format.MessageToDict(cls.FromString(update.encode()))


def test_rate_limit_halves_a_100_hz_stream_and_passes_a_slower_one():
    limit = RateLimit(50.0)
    assert [t for t in range(0, 100_000_000, 10_000_000) if limit.accept(t)] == list(range(0, 100_000_000, 20_000_000))
    slow = RateLimit(50.0)
    assert all(slow.accept(t) for t in range(0, 1_000_000_000, 100_000_000))


def test_rate_limit_holds_the_average_on_jittered_times_and_never_bursts_after_a_gap():
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(7e6, 13e6, 1000)).astype(int)  # ~100 Hz with jitter, 10 s
    limit = RateLimit(50.0)
    kept = [t for t in times.tolist() if limit.accept(t)]
    assert len(kept) <= (times[-1] - times[0]) / 20e6 + 1
    assert len(kept) >= 0.9 * (times[-1] - times[0]) / 20e6
    after_gap = [t for t in (10**11, 10**11 + 1, 10**11 + 10_000_000, 10**11 + 20_000_000) if limit.accept(t)]
    assert after_gap == [10**11, 10**11 + 20_000_000]


def test_catch_up_skips_a_lapped_backlog_without_counting_it_lost(ns):
    spec = TopicSpec("fox.test", record_dtype(("v", "<f8")), 16, "test", 100.0)
    ns.create(spec)
    writer, reader = ns.writer(spec), ns.reader(spec)
    for k in range(100):
        writer.record["t_ns"] = k
        writer.publish()
    catch_up(reader)
    batch = reader.next_batch(reader.depth)
    assert batch["t_ns"].tolist() == list(range(92, 100))  # the newest half ring
    assert reader.lost == 0 and reader.lost_by_readers == 0


def test_vehicles_with_a_nan_position_are_deleted_not_drawn():
    good = Vehicle("ego", "ego", 10.0, 2.0, 0.5, EGO_COLOUR)
    bad = Vehicle("pv", "pv", math.nan, 0.0, 0.0, EGO_COLOUR)
    msg = _decode(vehicles_update([good, bad], 1_500_000_000, replace_all=False))
    assert [e["id"] for e in msg["entities"]] == ["ego"]
    assert [d["id"] for d in msg["deletions"]] == ["pv"]
    assert msg["entities"][0]["timestamp"] == "1970-01-01T00:00:01.500Z"


def test_world_vehicles_sit_on_the_centre_line_and_skip_unused_slots():
    t = experiment_track()
    vehicles = world_vehicles(t, np.array([7, -1, 9]), np.array([100.0, np.nan, np.nan]), pv_id=7)
    [pv] = vehicles
    assert (pv.entity_id, pv.label) == ("vehicle-7", "PV 7")
    assert (pv.x_m, pv.y_m, pv.heading_rad) == pytest.approx(t.position(100.0))


def test_geodetic_origin_maps_metres_to_degrees_on_wgs84():
    origin = GeodeticOrigin(48.0, 11.0, 500.0)
    lat, lon = origin.lat_lon(1000.0, 2000.0)  # 1 km east, 2 km north
    # independent check: spherical haversine distance with the local mean radius at 48 deg
    r = 6371000.0 * (1 + 0.0017)  # WGS-84 Gaussian radius at 48 deg is ~0.17 % above the mean radius
    p1, p2, dl = math.radians(48.0), math.radians(lat), math.radians(lon - 11.0)
    d = 2 * r * math.asin(math.sqrt(math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2))
    assert d == pytest.approx(math.hypot(1000.0, 2000.0), rel=2e-3)
    assert lat > 48.0 and lon > 11.0
    assert origin.fix(math.nan, 0.0, 0) is None


def test_binding_anything_but_loopback_is_a_warning():
    assert bind_warning(FoxgloveConfig()) is None
    assert bind_warning(FoxgloveConfig(host="::1")) is None
    assert "not loopback" in bind_warning(FoxgloveConfig(host="0.0.0.0"))
    assert "not loopback" in bind_warning(FoxgloveConfig(host="vilrt-car.local"))


def test_the_bridge_is_off_by_default_and_one_override_switches_it_on():
    assert "foxglove" not in [p.name for p in load_runtime().enabled_processes()]
    on = load_runtime(overrides=("process.foxglove.enabled=true", "foxglove.port=9001"))
    [fox] = [p for p in on.enabled_processes() if p.name == "foxglove"]
    assert not fox.critical and on.foxglove.port == 9001 and on.foxglove.max_rate_hz == 50.0
    with pytest.raises(ConfigError, match="process.nosuch.enabled"):
        load_runtime(overrides=("process.nosuch.enabled=true",))
    with pytest.raises(ConfigError, match="origin_latitude_deg"):
        load_runtime(overrides=("foxglove.origin_latitude_deg=48.0",))


def _scene_relay(ns, tmp_path, *overrides):
    """A SceneRelay on real topics of `ns`, its channels written by foxglove-sdk's MCAP sink (the
    sink is returned with its context, which must outlive it)."""
    import foxglove

    from vilrt.processes.foxglove_bridge import SceneRelay
    from vilrt.core.runner import ProcessContext
    from vilrt.core.stack import runtime_topics

    runtime = load_runtime(overrides=("process.foxglove.enabled=true", *overrides))
    process = next(p for p in runtime.processes if p.name == "foxglove")
    topics = runtime_topics(runtime)
    for spec in topics.values():
        ns.create(spec)
    ctx = ProcessContext(runtime, process, ns, None, topics, tmp_path)
    context = foxglove.Context()
    sink = foxglove.open_mcap(tmp_path / "scene.mcap", context=context)
    writers = {t: ns.writer(topics[t]) for t in ("ego.state", "sim.surroundings")}
    return SceneRelay(ctx, context, runtime.foxglove), (context, sink), writers


def _scene_messages(path) -> dict[str, list[dict]]:
    from mcap.reader import make_reader

    out = {}
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            pool = descriptor_pool.DescriptorPool()
            for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(f)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            out.setdefault(channel.topic, []).append(json_format.MessageToDict(cls.FromString(message.data)))
    return out


def test_without_a_world_the_pv_comes_from_surroundings_and_a_nan_ego_draws_nothing(ns, tmp_path):
    relay, (_context, sink), writers = _scene_relay(ns, tmp_path, "foxglove.origin_latitude_deg=48.0",
                                        "foxglove.origin_longitude_deg=11.0")
    ego, sur = writers["ego.state"], writers["sim.surroundings"]
    ego.record["t_ns"], ego.record["s_m"], ego.record["v_mps"] = 10_000_000, 100.0, 5.0
    ego.record["x_m"], ego.record["y_m"], ego.record["heading_rad"] = relay.track.position(100.0)
    ego.publish()
    sur.record["t_ns"], sur.record["has_leader"], sur.record["pv_id"], sur.record["gap_m"] = 10_000_000, 1, 42, 20.0
    sur.publish()
    relay.pump(10_000_000)
    ego.record["t_ns"], ego.record["x_m"], ego.record["y_m"] = 40_000_000, np.nan, np.nan  # a NaN estimate
    ego.publish()
    relay.pump(40_000_000)
    sink.close()
    got = _scene_messages(tmp_path / "scene.mcap")
    [pv] = got["scene.traffic"][0]["entities"]
    assert pv["id"] == "vehicle-42"
    x, y, _ = relay.track.position(100.0 + 20.0 + 4.5)  # the PV's front bumper: gap + one car length ahead
    assert pv["texts"][0]["pose"]["position"]["x"] == pytest.approx(x - 4.5 / 2, abs=0.5)
    first, second = got["scene.ego"]
    assert [e["id"] for e in first["entities"]] == ["ego"] and "entities" not in second
    assert second["deletions"][0]["id"] == "ego"
    assert len(got["gps.ego"]) == 1  # no fix for the NaN position
    assert len(got["scene.track"][0]["entities"][0]["lines"][0]["points"]) > 500
