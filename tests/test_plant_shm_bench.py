"""The bench plant as its own OS process on the shared-memory CAN bus (``vilrt_shm``): the vehicle
computer's drivers talk to it exactly as to the car."""

import multiprocessing as mp
import os
import time

from vilrt.drivers.actuator_protocol import MotorDriverState
from vilrt.drivers.actuators import ActuatorDriver
from vilrt.drivers.canbus import CanBusParams, open_bus
from vilrt.drivers.obd_logger import ObdLogger, ObdLoggerParams
from vilrt.plant.bench import BenchPlant
from vilrt.plant.vehicle import IcevConfig


def plant_process(channel: str, ready, stop) -> None:
    """The simulated car at 100 Hz on the monotonic clock until ``stop``."""
    bus = open_bus(CanBusParams(interface="vilrt_shm", channel=channel))
    bench = BenchPlant(IcevConfig(), bus, bus, v0_mps=10.0)
    ready.set()
    t0 = time.monotonic_ns()
    next_ns = t0
    while not stop.is_set():
        now = time.monotonic_ns()
        if now >= next_ns:
            bench.tick(now - t0, 0.01)
            next_ns += 10_000_000
        else:
            time.sleep(0.001)
    bus.shutdown()


def test_drivers_and_plant_in_separate_processes(monkeypatch):
    namespace, channel = f"plant{os.getpid()}", "bench"
    monkeypatch.setenv("VILRT_NAMESPACE", namespace)  # the plugin's namespace (set by the supervisor)
    ctx = mp.get_context("spawn")
    ready, stop = ctx.Event(), ctx.Event()
    proc = ctx.Process(target=plant_process, args=(channel, ready, stop))
    proc.start()
    buses = []
    try:
        assert ready.wait(30)
        buses.extend(open_bus(CanBusParams(interface="vilrt_shm", channel=channel)) for _ in range(2))
        vc = ActuatorDriver(buses[0])
        logger = ObdLogger(buses[1], ObdLoggerParams(pids=(0x0D, 0x0C), rate_hz=8.0, reply_timeout_s=0.2))
        samples = []
        t0 = time.monotonic_ns()
        deadline = t0 + 3_000_000_000
        while time.monotonic_ns() < deadline:
            now = time.monotonic_ns() - t0
            vc.send(0.2, 0.0)
            vc.poll(now)
            samples += logger.step(now)
            time.sleep(0.01)
        assert vc.feedback.state == MotorDriverState.ACTIVE and not vc.feedback.stale
        assert {s.pid for s in samples} == {0x0D, 0x0C}
        assert logger.replies >= logger.requests // 2 and logger.malformed == 0
        end = time.monotonic_ns() + 2_000_000_000  # commands stop: the plant brakes on its own
        while time.monotonic_ns() < end and vc.feedback.state != MotorDriverState.TIMEOUT:
            vc.poll(time.monotonic_ns() - t0)
            time.sleep(0.01)
        assert vc.feedback.state == MotorDriverState.TIMEOUT
        end = time.monotonic_ns() + 500_000_000  # the pedal motor travels to the brake
        while time.monotonic_ns() < end:
            vc.poll(time.monotonic_ns() - t0)
            time.sleep(0.01)
        assert vc.feedback.pedal_pos < 0
    finally:
        for bus in buses:
            bus.shutdown()
        stop.set()
        proc.join(10)
