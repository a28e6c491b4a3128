"""Ring depths and nominal rates come from the table: a per-cycle topic follows its writer's rate,
and every ring outlasts the recorder's worst absence at its topic's rate."""

import dataclasses
import math

from vilrt.config import load_runtime
from vilrt.core.stack import runtime_topics
from vilrt.msgs.topics import RECORDER_GAP_S, replay_start


def table(**rates):
    runtime = load_runtime("etc/vilrt.toml", tuple(f"process.{name}.rate_hz={rate}" for name, rate in rates.items()))
    return runtime_topics(runtime), {p.name: p.rate_hz for p in runtime.enabled_processes()}


def test_per_cycle_topics_follow_their_writers_rate():
    topics, rates = table()
    assert topics["energy"].rate_hz == rates["obdlogger"] == 50.0  # was declared 8 Hz
    for name in ("plant.truth", "ego.state", "planner.plan", "sim.surroundings", "sim.server"):
        assert topics[name].rate_hz == rates[topics[name].writer], name
    slower, _ = table(obdlogger=25.0)
    assert slower["energy"].rate_hz == 25.0 and slower["energy"].depth < topics["energy"].depth


def test_heartbeats_come_at_most_at_20_hz():
    topics, rates = table()
    assert rates["lowlevel"] == 100.0 and topics["health.lowlevel"].rate_hz == 20.0  # every 5th cycle
    assert topics["health.obdlogger"].rate_hz == 50.0 / 3  # every 3rd
    assert topics["health.planner"].rate_hz == rates["planner"] == 10.0  # every cycle


def test_every_ring_outlasts_the_recorders_worst_restart():
    topics, _ = table()
    for spec in topics.values():
        assert spec.depth - 1 >= spec.rate_hz * RECORDER_GAP_S, dataclasses.asdict(spec) | {"dtype": None}
    assert topics["health.lowlevel"].depth > 20 * RECORDER_GAP_S  # 64 slots (3.2 s of 20 Hz heartbeats) before


def test_a_restarted_reader_at_the_replay_start_of_a_full_ring_loses_nothing(ns):
    spec = table()[0]["sensors.rtk"]
    ns.create(spec)
    writer, rate = ns.writer(spec), spec.rate_hz
    for i in range(3 * spec.depth):  # the ring has wrapped: its oldest slot is overwritten next
        writer.record["t_ns"] = i
        writer.publish()
    reader = ns.reader(spec)
    reader.cursor = replay_start(spec, reader.write_count)
    assert reader.write_count - reader.cursor == math.ceil(rate * RECORDER_GAP_S)  # the worst absence back
    for i in range(3 * spec.depth, 3 * spec.depth + 5):  # writers go on before the new reader's first drain
        writer.record["t_ns"] = i
        writer.publish()
    batch = reader.next_batch(spec.depth)
    assert reader.lost == 0 and int(batch["t_ns"][-1]) == 3 * spec.depth + 4
    oldest = ns.reader(spec)
    oldest.cursor = oldest.write_count - spec.depth + 1  # the oldest slot, as before: a spurious loss
    writer.publish()
    oldest.next_batch(spec.depth)
    assert oldest.lost == 1
