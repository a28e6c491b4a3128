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


def poll_until(condition, cap_s: float = 30.0) -> bool:
    """Call `condition` every 10 ms until it holds (True) or `cap_s` passed (False)."""
    deadline = time.monotonic() + cap_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return False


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
        samples, t0 = [], time.monotonic_ns()

        def drive() -> bool:
            now = time.monotonic_ns() - t0
            vc.send(0.2, 0.0)
            vc.poll(now)
            samples.extend(logger.step(now))
            return vc.feedback.state == MotorDriverState.ACTIVE and {s.pid for s in samples} == {0x0D, 0x0C}

        def coast() -> None:
            vc.poll(time.monotonic_ns() - t0)

        # conditions awaited, not fixed windows: a loaded machine delays them, it cannot break them
        assert poll_until(drive), (vc.feedback.state, {s.pid for s in samples})
        assert logger.replies > 0 and logger.malformed == 0
        # commands stop: the plant brakes on its own, the pedal motor travels to the brake
        assert poll_until(lambda: coast() or vc.feedback.state == MotorDriverState.TIMEOUT), vc.feedback.state
        assert poll_until(lambda: coast() or vc.feedback.pedal_pos < 0), vc.feedback.pedal_pos
    finally:
        for bus in buses:
            bus.shutdown()
        stop.set()
        proc.join(10)


def test_the_actuator_drivers_node_takes_only_the_motor_drivers_feedback(ns):
    """The low level's node on a shared vehicle bus (as `vilrt.processes.lowlevel` opens it):
    OBD-II replies, EV-CAN broadcasts and an extended id equal to a feedback id never reach it."""
    import can

    from vilrt.drivers.actuator_protocol import ACTUATOR_STATUS_ID, ENCODER_FEEDBACK_ID
    from vilrt.drivers.canbus import drain
    from vilrt.drivers.evcan import LEAF_BATTERY_ID

    lowlevel = can.Bus(interface="vilrt_shm", channel="vehicle", namespace=ns.name)
    lowlevel.set_filters(ActuatorDriver.receive_filters())
    other = can.Bus(interface="vilrt_shm", channel="vehicle", namespace=ns.name)
    try:
        sent = [(ACTUATOR_STATUS_ID, False), (0x7E8, False), (LEAF_BATTERY_ID, False), (ENCODER_FEEDBACK_ID, True),
                (ENCODER_FEEDBACK_ID, False), (0x7DF, False)]
        for ident, extended in sent:
            other.send(can.Message(arbitration_id=ident, is_extended_id=extended, data=bytes(8)))
        got = [(m.arbitration_id, m.is_extended_id) for m in drain(lowlevel)]
        assert got == [(ACTUATOR_STATUS_ID, False), (ENCODER_FEEDBACK_ID, False)]
    finally:
        lowlevel.shutdown()
        other.shutdown()
