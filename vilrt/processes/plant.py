"""plant (bench only, 100 Hz): the simulated car behind its CAN interfaces.

It plays the part of the real car and its sensors: the motor driver, OBD-II ECU and (EV) Leaf
EV-CAN frames on the bench CAN bus (`vilrt_shm`), INS and RTK samples on `sensors.ins` /
`sensors.rtk` (the topics the real sensor drivers publish on the car), and its truth on
`plant.truth` for scoring. When the gnss / ins driver processes are in the table, those samples
go out instead as NMEA / UBX byte streams of emulated receivers (`vilrt.plant.receivers`) and
the drivers publish the topics; its link state goes on `bench.receivers`. The NAN_INS / NAN_RTK
fault switches (`vilrt.faults`) make the sensors report NaN (the receivers: no valid solution). The car starts at rest at `experiment.start_s_m` on the first straight.
"""

from __future__ import annotations

import math

from vilrt.faults import Fault, FaultSwitches
from vilrt.plant.bench import BenchPlant
from vilrt.plant.receivers import bench_receivers, direct_defaults
from vilrt.processes.bench import bench_bus, track, vehicle_config
from vilrt.runner import ProcessContext


class PlantProcess:
    def __init__(self, ctx: ProcessContext):
        exp = ctx.runtime.experiment
        self.track = track()
        x0, y0, heading0 = self.track.position(exp.start_s_m)
        self.bus = bench_bus(exp)
        self.bench = BenchPlant(vehicle_config(exp), self.bus, self.bus, seed=0, x0_m=x0, y0_m=y0, heading0_rad=heading0)
        self.dt_s = 1.0 / ctx.process.rate_hz
        self.start_s_m = exp.start_s_m
        self.ins, self.rtk = (ctx.writer(t) if ctx.topics[t].writer == "plant" else None for t in ("sensors.ins", "sensors.rtk"))
        self.truth = ctx.writer("plant.truth")
        direct_defaults(self.ins and self.ins.record, self.rtk and self.rtk.record)
        self.receivers = bench_receivers(ctx)
        self.receivers_status = ctx.writer("bench.receivers") if self.receivers is not None else None
        self._ev = self.bench.leaf is not None
        self.faults = FaultSwitches(ctx.ns)

    def __call__(self, now_ns: int) -> None:
        ins, rtk = self.bench.tick(now_ns, self.dt_s)
        faults = self.faults.active()
        if self.receivers is not None:
            self.receivers.step(now_ns, ins, rtk, not faults & Fault.NAN_INS, not faults & Fault.NAN_RTK)
            self.receivers.fill_status(self.receivers_status.record)
            self.receivers_status.record["t_ns"] = now_ns
            self.receivers_status.publish()
        if ins is not None and self.ins is not None:
            r = self.ins.record
            r["t_ns"], r["speed_mps"], r["accel_mps2"], r["heading_rad"] = ins.t_ns, ins.speed_mps, ins.accel_mps2, ins.heading_rad
            if faults & Fault.NAN_INS:
                r["speed_mps"] = r["accel_mps2"] = r["heading_rad"] = math.nan
            self.ins.publish()
        if rtk is not None and self.rtk is not None:
            r = self.rtk.record
            r["t_ns"], r["x_m"], r["y_m"] = rtk.t_ns, rtk.x_m, rtk.y_m
            if faults & Fault.NAN_RTK:
                r["x_m"] = r["y_m"] = math.nan
            self.rtk.publish()
        st, pt = self.bench.plant.state, self.bench.plant.powertrain
        r = self.truth.record
        r["t_ns"] = now_ns
        r["s_m"] = self.track.wrap(self.start_s_m + st.s_m)
        r["x_m"], r["y_m"], r["v_mps"], r["a_mps2"], r["heading_rad"] = st.x_m, st.y_m, st.v_mps, st.a_mps2, st.heading_rad
        r["pedal_pos"], r["steer_pos_rad"] = st.pedal_pos, st.steer_pos_rad
        r["fuel_l"] = 0.0 if self._ev else pt.fuel_volume_l
        r["battery_kwh"] = pt.energy_net_j / 3.6e6 if self._ev else 0.0
        r["failsafe"] = self.bench.motor_driver.safety.failsafe
        self.truth.publish()

    def close(self) -> None:
        self.bus.shutdown()
        if self.receivers is not None:
            self.receivers.close()


def plant(ctx: ProcessContext) -> PlantProcess:
    return PlantProcess(ctx)
