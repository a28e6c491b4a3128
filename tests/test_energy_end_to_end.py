"""Whole chain over a real python-can bus: plant -> ECU / EV-CAN -> OBD logger -> energy estimate."""

import pytest
from dyno import pedal_schedule

from vilrt.drivers.actuators import ActuatorDriver
from vilrt.drivers.obd_logger import LEAF_OBD_LOGGER, LeafSample, ObdLogger, ObdLoggerParams, ObdSample
from vilrt.energy.battery import BatteryEnergyIntegrator
from vilrt.energy.fuel import FuelIntegrator, FuelModel, FuelRowAssembler
from vilrt.plant.bench import BenchPlant
from vilrt.plant.vehicle import EvConfig, IcevConfig

pytest_plugins = ("can_fixtures",)  # bus_pair / bus_trio fixtures

TICK_NS = 10_000_000


def _drive(bus_trio, config, logger_params, seconds, on_sample):
    vc_bus, logger_bus, plant_bus = bus_trio
    bench = BenchPlant(config, plant_bus, plant_bus, seed=4)
    vc = ActuatorDriver(vc_bus)
    logger = ObdLogger(logger_bus, logger_params)
    schedule, seg = pedal_schedule(seed=21, duration_s=seconds), 0
    for k in range(round(seconds * 100)):
        now = k * TICK_NS
        while schedule[seg][0] < k * 0.01:
            seg += 1
        vc.send(schedule[seg][1], 0.0)
        bench.tick(now, 0.01)
        vc.poll(now)
        for s in logger.step(now + 2_000_000):
            on_sample(s)
    return bench, logger


def test_icev_fuel_over_obd(bus_trio):
    integ = FuelIntegrator(FuelModel())  # paper's E_A_bar curve, e_F = 0
    rows = FuelRowAssembler()

    def on_sample(s):
        assert isinstance(s, ObdSample)
        row = rows.add(s.t_ns * 1e-9, s.name, s.value)
        if row is not None:
            integ.add(row.t_s, row.maf_gps, row.lambda_cmd)

    bench, logger = _drive(bus_trio, IcevConfig(), ObdLoggerParams(), 60.0, on_sample)
    truth = bench.plant.powertrain.fuel_volume_l
    assert logger.timeouts == 0 and logger.malformed == 0 and logger.replies == 6 * 8 * 60
    # uncalibrated (the fleet curve, e_F = 0) against this unit's MAF scatter and its 2 % injector
    # error: measured -2.6 % (-1.1 % when the plant's truth was the estimator's own curve)
    assert integ.volume_l == pytest.approx(truth, rel=0.04)


def test_ev_battery_over_evcan(bus_trio):
    integ = BatteryEnergyIntegrator()

    def on_sample(s):
        if isinstance(s, LeafSample):
            integ.add(s.t_ns * 1e-9, s.voltage_v, s.current_a)

    bench, logger = _drive(bus_trio, EvConfig(), LEAF_OBD_LOGGER, 60.0, on_sample)
    truth_kwh = bench.plant.powertrain.energy_net_j / 3.6e6
    assert logger.malformed == 0 and logger.leaf_stale == 0
    assert integ.result.net_kwh == pytest.approx(truth_kwh, rel=0.02)
