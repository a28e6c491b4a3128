"""obdlogger (50 Hz loop, polling at the OBD config's rate): OBD-II / EV-CAN sampling, live energy.

Every decoded sample goes to `obd.samples` (so the recorder keeps them all); the running energy
goes to `energy`: fuel volume for the ICEV (paper eqs. fuelest, mafcorrdef with the calibrated
E_A bins and e_F of etc/energy.toml), battery energy for the EV (paper eq. ebattery, regen
separated). Missing replies and malformed frames are counted by the logger, never raised.
"""

from __future__ import annotations

import math

from vilrt.config import load_etc
from vilrt.core.runner import ProcessContext
from vilrt.drivers.obd_logger import LeafSample, ObdLogger, ObdLoggerParams
from vilrt.energy.battery import BatteryEnergyIntegrator
from vilrt.energy.energy_config import EnergyConfig
from vilrt.energy.fuel import FuelIntegrator, FuelModel, FuelRowAssembler
from vilrt.processes.bench_parts import bench_bus

LEAF_PIDS = {"current_a": -1, "voltage_v": -2, "soc_pct": -3}  # pseudo-PIDs of EV-CAN values on obd.samples


class ObdLoggerProcess:
    def __init__(self, ctx: ProcessContext):
        exp = ctx.runtime.experiment
        energy = load_etc(EnergyConfig, "energy.toml")
        self.bus = bench_bus(exp)
        self.logger = ObdLogger(self.bus, load_etc(ObdLoggerParams, f"obd/{exp.vehicle}.toml"))
        self.bus.set_filters(self.logger.receive_filters())  # its node reads only what the logger uses
        self.rows = FuelRowAssembler()
        self.fuel = FuelIntegrator(FuelModel(energy.fuel))
        self.battery = BatteryEnergyIntegrator(energy.battery)
        self.samples_out, self.energy_out = ctx.writer("obd.samples"), ctx.writer("energy")
        self.count = 0
        self._rate_lph = 0.0
        self._power_kw = 0.0

    def __call__(self, now_ns: int) -> None:
        for sample in self.logger.step(now_ns):
            self.count += 1
            if isinstance(sample, LeafSample):
                self._on_leaf(sample)
            else:
                self._publish_sample(sample.t_ns, sample.pid, sample.name, sample.value)
                row = self.rows.add(sample.t_ns * 1e-9, sample.name, sample.value)
                if row is not None:
                    self.fuel.add(row.t_s, row.maf_gps, row.lambda_cmd)
                    rate = self.fuel.model.rate_gps(row.maf_gps, row.lambda_cmd) if row.lambda_cmd > 0 else math.nan
                    self._rate_lph = rate * 3.6 / self.fuel.model.params.fuel_density_kgpl
        battery = self.battery.result
        r = self.energy_out.fields
        r.t_ns = now_ns
        r.fuel_l, r.fuel_rate_lph = self.fuel.volume_l, self._rate_lph
        r.battery_kwh, r.battery_out_kwh, r.regen_kwh = battery.net_kwh, battery.discharge_kwh, battery.regen_kwh
        r.power_kw = self._power_kw
        r.obd_timeouts, r.obd_malformed, r.samples = self.logger.timeouts, self.logger.malformed, self.count
        self.energy_out.publish()

    def _on_leaf(self, s: LeafSample) -> None:
        self.battery.add(s.t_ns * 1e-9, s.voltage_v, s.current_a)
        self._power_kw = s.voltage_v * s.current_a * 1e-3
        for name, pid in LEAF_PIDS.items():
            self._publish_sample(s.t_ns, pid, name, getattr(s, name))

    def _publish_sample(self, t_ns: int, pid: int, name: str, value: float) -> None:
        r, f = self.samples_out.record, self.samples_out.fields
        f.t_ns, f.pid, f.value = t_ns, pid, value
        r["name"] = name.encode()[:24]  # a string: not in the fields view
        self.samples_out.publish()

    def close(self) -> None:
        self.bus.shutdown()


def obdlogger(ctx: ProcessContext) -> ObdLoggerProcess:
    return ObdLoggerProcess(ctx)
