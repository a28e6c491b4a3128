"""Real time holds the kernel's CPU latency QoS request for the run (`vilrt.core.cpu_latency`,
`supervisor.cpu_latency_us`): the value is in force while a real-time instance runs and gone
when it stops; lock-step and -1 make no request; a refused request is a warning, not a failure."""

import logging
import os

import pytest

from instance_helpers import DEMO_CONFIG, attach, child_env, start, stop, wait_running, write_config
from vilrt.config import load_runtime
from vilrt.core import cpu_latency
from vilrt.core.cpu_latency import CpuLatencyRequest, cpu_latency_in_force_us
from vilrt.core.supervisor import Supervisor

REQUEST_US = 7  # not 0: a request of this run, not one another program (cyclictest) may hold

writable = pytest.mark.skipif(not os.access(cpu_latency.DEVICE, os.W_OK), reason="no writable /dev/cpu_dma_latency")


@pytest.fixture
def before_us():
    value = cpu_latency_in_force_us()
    if value <= REQUEST_US:
        pytest.skip(f"another program holds the CPU latency at {value} us")
    return value


def in_force_while_running(tmp_path, ns, clock: str, *extra: str) -> tuple[int, str]:
    """(CPU latency in force while a demo instance runs, its supervisor's output)."""
    proc = start(write_config(tmp_path, clock=clock), ns.name, tmp_path, *extra)
    inst = attach(ns.name, proc)
    try:
        wait_running(inst)
        value = cpu_latency_in_force_us()
    finally:
        _, out = stop(proc)
        inst.close()
    return value, out


@writable
def test_a_real_time_instance_holds_the_cpu_latency_until_it_stops(tmp_path, ns, before_us):
    value, out = in_force_while_running(tmp_path, ns, "realtime", "--set", f"supervisor.cpu_latency_us={REQUEST_US}")
    assert value == REQUEST_US
    assert f"CPU latency held at {REQUEST_US} us" in out
    assert cpu_latency_in_force_us() == before_us  # the request ended with the run


@writable
@pytest.mark.parametrize("clock, extra", [("lockstep", ()), ("realtime", ("--set", "supervisor.cpu_latency_us=-1"))],
                         ids=["lockstep", "off"])
def test_lockstep_and_minus_one_leave_the_idle_states_alone(tmp_path, ns, before_us, clock, extra):
    value, out = in_force_while_running(tmp_path, ns, clock, *extra)
    assert value == before_us and "CPU latency held" not in out


def test_a_refused_request_is_a_warning_and_the_run_goes_on(tmp_path, ns, monkeypatch, caplog):
    missing = tmp_path / "no_cpu_dma_latency"
    with pytest.raises(FileNotFoundError):
        CpuLatencyRequest(0, missing)
    monkeypatch.setattr(cpu_latency, "DEVICE", missing)
    monkeypatch.setenv("PYTHONPATH", child_env()["PYTHONPATH"])  # the processes import the demo stack
    config = write_config(tmp_path, DEMO_CONFIG, clock="realtime")
    sup = Supervisor(load_runtime(config), namespace=ns.name, duration_s=1.0, run_dir=tmp_path / "runs")
    with caplog.at_level(logging.WARNING, logger="vilrt.core.supervisor"):
        sup.start()
        clean = sup.run()
    assert clean and sup.cpu_latency is None
    assert any("cannot hold the CPU latency at 0 us" in r.getMessage() and "No such file" in r.getMessage()
               for r in caplog.records)
