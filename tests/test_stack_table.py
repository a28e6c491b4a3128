"""The stack table (vilrt/core/stack.py): profiles, topic writers and rates derived from it, the topics
a process may open, and what the split of ego.state from lowlevel.status means for the planner."""

import dataclasses

import pytest

from demo_stack import DEMO
from vilrt.config import load_runtime
from vilrt.core.runner import ProcessContext
from vilrt.core.stack import Stack, runtime_topics


def test_a_stack_table_refuses_repeated_names_and_unknown_topics():
    signal = DEMO.processes[0]
    with pytest.raises(ValueError, match="repeated: demo_signal"):
        Stack(processes=(signal, signal), topics=DEMO.topics)
    with pytest.raises(ValueError, match="unknown topics demo.nothing"):
        Stack(processes=(dataclasses.replace(signal, reads=("demo.nothing",)),), topics=DEMO.topics)


def test_the_car_profile_drops_the_plant_and_the_simulation_server_and_their_topics():
    bench, car = load_runtime(), load_runtime(overrides=("profile=car",))
    assert {p.name for p in bench.processes} - {p.name for p in car.processes} == {"plant", "simserver"}
    bench_topics, car_topics = runtime_topics(bench), runtime_topics(car)
    gone = {"plant.truth", "bench.receivers", "sim.server", "sim.world", "health.plant", "sup.plant",
            "health.simserver", "sup.simserver"}
    assert set(bench_topics) - set(car_topics) == gone
    assert car_topics["sensors.ins"].writer == "ins" and car_topics["sensors.rtk"].writer == "gnss"


def test_writers_and_cycle_rates_are_derived_from_the_stack_table():
    topics = runtime_topics(load_runtime(overrides=("process.planner.rate_hz=20", "process.ins.enabled=false")))
    assert topics["planner.plan"].writer == "planner" and topics["planner.plan"].rate_hz == 20.0
    assert topics["sensors.ins"].writer == "plant"  # its driver is off: the plant's fallback
    assert topics["sensors.ins"].rate_hz == 100.0  # a sensor topic keeps its declared rate
    assert topics["sensors.rtk"].writer == "gnss"


def test_a_process_opens_only_the_topics_its_table_entry_names(ns, tmp_path):
    runtime = load_runtime()
    topics = runtime_topics(runtime)
    planner = next(p for p in runtime.processes if p.name == "planner")
    ns.create(topics["ego.state"])
    ns.create(topics["sensors.ins"])
    ctx = ProcessContext(runtime, planner, ns, None, topics, tmp_path)
    ctx.reader("ego.state").close()
    with pytest.raises(PermissionError, match="may not read topic 'sensors.ins'"):
        ctx.reader("sensors.ins")
    with pytest.raises(PermissionError, match="may not write topic 'ego.state'"):
        ctx.writer("ego.state")


def test_the_planner_stamps_its_ego_state_with_the_estimates_time(ns, tmp_path):
    from vilrt.processes.planner import PlannerProcess

    runtime = load_runtime()
    topics = runtime_topics(runtime)
    for name in ("ego.state", "sim.surroundings", "planner.plan"):
        ns.create(topics[name])
    planner = next(p for p in runtime.processes if p.name == "planner")
    lowlevel = next(p for p in runtime.processes if p.name == "lowlevel")
    process = PlannerProcess(ProcessContext(runtime, planner, ns, None, topics, tmp_path))
    seen, controller = [], process.controller

    class Seen:
        def step(self, ego, pv, limits):
            seen.append(ego)
            return controller.step(ego, pv, limits)

    process.controller = Seen()
    ego = ProcessContext(runtime, lowlevel, ns, None, topics, tmp_path).writer("ego.state")
    ego.record["t_ns"], ego.record["v_mps"], ego.record["a_mps2"], ego.record["valid"] = 1_970_000_000, 5.0, 0.0, 1
    ego.publish()
    process(2_000_000_000)  # 30 ms after the estimate
    assert [e.t_s for e in seen] == [pytest.approx(1.97)]
