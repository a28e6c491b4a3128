"""The plant behind its CAN interfaces: actuator commands drive it, command loss brakes it."""

import pytest

from vilrt.drivers.actuator_protocol import MotorDriverState
from vilrt.drivers.actuators import ActuatorDriver
from vilrt.plant.bench import BenchPlant
from vilrt.plant.vehicle import EvConfig, IcevConfig

pytest_plugins = ("can_fixtures",)  # bus_pair / bus_trio fixtures

TICK_NS = 10_000_000


@pytest.mark.parametrize("config", [IcevConfig(), EvConfig()], ids=["icev", "ev"])
def test_command_loss_brakes_the_car_within_timeout(bus_pair, config):
    vc_bus, plant_bus = bus_pair
    assert config.motor_driver.command_timeout_s == 0.025  # 2.5 periods of the 100 Hz low level
    bench = BenchPlant(config, plant_bus, plant_bus, v0_mps=15.0)
    vc = ActuatorDriver(vc_bus)
    now = 0
    for _ in range(100):  # 1 s of accelerator commands
        vc.send(0.3, 0.0)
        bench.tick(now, 0.01)
        vc.poll(now)
        now += TICK_NS
    assert bench.plant.state.accel_pedal > 0.2 and bench.plant.state.brake_pedal == 0.0
    assert vc.feedback.pedal_pos == pytest.approx(bench.plant.state.pedal_pos, abs=1e-4)
    v_at_loss = bench.plant.state.v_mps
    brake_seen_ns = failsafe_tick = None
    for k in range(100):  # commands stop for 1 s
        bench.tick(now, 0.01)
        if failsafe_tick is None and bench.motor_driver.safety.failsafe:
            failsafe_tick = k
        if brake_seen_ns is None and bench.plant.state.brake_pedal > 0.0:
            brake_seen_ns = k * TICK_NS
        now += TICK_NS
    assert failsafe_tick == 2, "one late frame is tolerated, the third tick without a command brakes"
    # timeout + detection tick + pedal motor travel through the release band (< 100 ms)
    assert brake_seen_ns is not None and brake_seen_ns <= 130_000_000
    assert bench.plant.state.v_mps < v_at_loss - 0.8 and bench.plant.state.accel_pedal == 0.0
    assert vc.poll(now).state == MotorDriverState.TIMEOUT


def test_sensors_published_at_their_rates(bus_pair):
    vc_bus, plant_bus = bus_pair
    bench = BenchPlant(IcevConfig(), plant_bus, plant_bus, v0_mps=5.0)
    ins_n = rtk_n = 0
    for k in range(100):
        ins, rtk = bench.tick(k * TICK_NS, 0.01)
        ins_n += ins is not None
        rtk_n += rtk is not None
    assert (ins_n, rtk_n) == (100, 10)


@pytest.mark.parametrize("mode", ["11bit", "29bit"])
def test_obd_and_actuators_share_one_plant_bus(bus_trio, mode):
    """The bench plant reads its bus once per tick and serves both the motor driver and the ECU."""
    import dataclasses

    from vilrt.drivers.obd_logger import ObdLogger, ObdLoggerParams
    from vilrt.plant.ecu import EcuParams

    vc_bus, logger_bus, plant_bus = bus_trio
    config = dataclasses.replace(IcevConfig(), ecu=EcuParams(addressing=mode))
    bench = BenchPlant(config, plant_bus, plant_bus, v0_mps=10.0)
    vc = ActuatorDriver(vc_bus)
    logger = ObdLogger(logger_bus, ObdLoggerParams(addressing=mode, pids=(0x0D, 0x0C)))
    samples = []
    for k in range(50):
        now = k * TICK_NS
        vc.send(0.2, 0.0)
        samples += logger.step(now)
        bench.tick(now, 0.01)
        vc.poll(now)
    assert vc.feedback.state == MotorDriverState.ACTIVE
    assert {s.pid for s in samples} == {0x0D, 0x0C} and logger.timeouts == 0 and logger.replies == 2 * 4
