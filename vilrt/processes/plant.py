"""plant (bench only, 100 Hz): the simulated car behind its CAN interfaces.

It plays the part of the real car and its sensors: the motor driver, OBD-II ECU and (EV) Leaf
EV-CAN frames on the bench CAN bus (`vilrt_shm`), INS and RTK samples on `sensors.ins` /
`sensors.rtk` (the topics the real sensor drivers publish on the car), and its truth on
`plant.truth` for scoring. When the gnss / ins driver processes are in the table, those samples
go out instead as NMEA / UBX byte streams of emulated receivers (`vilrt.plant.receivers`) and
the drivers publish the topics; its link state goes on `bench.receivers`. The NAN_INS / NAN_RTK
fault switches (`vilrt.core.faults`) make the sensors report NaN (the receivers: no valid solution).

The car starts at rest at `experiment.start_s_m` on the first straight. A restarted plant (after
a crash) resumes from its last published truth instead: position on the track and in (x, y),
heading, speed, pedal and steering motor positions, fuel used (ICEV) or net battery energy (EV),
so the car does not teleport. A truth record with a non-finite value is not resumed from (logged;
start at rest as on the first start).
"""

from __future__ import annotations

import math

from vilrt.core.faults import Fault, FaultSwitches
from vilrt.core.runner import ProcessContext
from vilrt.plant.bench import BenchPlant
from vilrt.plant.receivers import bench_receivers, direct_defaults
from vilrt.processes.bench_parts import bench_bus, vehicle_config
from vilrt.track import experiment_track


RESUMED_FIELDS = ("s_m", "x_m", "y_m", "heading_rad", "v_mps", "pedal_pos", "steer_pos_rad", "fuel_l", "battery_kwh")


def resumable(truth) -> bool:
    """True if a `plant.truth` record can be resumed from (every resumed field finite)."""
    return truth is not None and all(math.isfinite(truth[name]) for name in RESUMED_FIELDS)


class PlantProcess:
    def __init__(self, ctx: ProcessContext):
        exp = ctx.runtime.experiment
        self.track = experiment_track(exp.track)
        self.bus = bench_bus(exp)
        last = ctx.reader("plant.truth").latest()  # written by this process's previous instance, if any
        resume = resumable(last)
        if resume:
            self.start_s_m = float(last["s_m"])  # plant.truth.s_m = start_s_m + distance travelled
            initial = dict(x0_m=float(last["x_m"]), y0_m=float(last["y_m"]), heading0_rad=float(last["heading_rad"]),
                           v0_mps=float(last["v_mps"]), pedal0=float(last["pedal_pos"]),
                           steer0_rad=float(last["steer_pos_rad"]))
            ctx.log.warning("resuming the car from its last truth: s %.1f m, v %.2f m/s", last["s_m"], last["v_mps"])
        else:
            if last is not None:
                ctx.log.error("last plant.truth is not finite, starting at rest at %.1f m", exp.start_s_m)
            self.start_s_m = exp.start_s_m
            x0, y0, heading0 = self.track.position(exp.start_s_m)
            initial = dict(x0_m=x0, y0_m=y0, heading0_rad=heading0)
        self.bench = BenchPlant(vehicle_config(exp), self.bus, self.bus, seed=exp.plant_seed, **initial)
        self._ev = self.bench.leaf is not None
        if resume:
            self._resume_totals(float(last["fuel_l"]), float(last["battery_kwh"]))
        self.dt_s = 1.0 / ctx.process.rate_hz
        self.ins, self.rtk = (ctx.writer(t) if ctx.topics[t].writer == "plant" else None for t in ("sensors.ins", "sensors.rtk"))
        self.truth = ctx.writer("plant.truth")
        direct_defaults(self.ins and self.ins.record, self.rtk and self.rtk.record)
        self.receivers = bench_receivers(ctx)
        self.receivers_status = ctx.writer("bench.receivers") if self.receivers is not None else None
        self.faults = FaultSwitches(ctx.ns)

    def _resume_totals(self, fuel_l: float, battery_kwh: float) -> None:
        """Fuel used (ICEV) or net battery energy drawn (EV) so far, as the last truth published them."""
        pt = self.bench.plant.powertrain
        if self._ev:
            pt.energy_discharge_j, pt.energy_regen_j = battery_kwh * 3.6e6, 0.0
        else:
            pt.fuel_mass_g = fuel_l * 1000.0 * pt.p.fuel_density_kgpl

    def __call__(self, now_ns: int) -> None:
        ins, rtk = self.bench.tick(now_ns, self.dt_s)
        faults = self.faults.active()
        if self.receivers is not None:
            self.receivers.step(now_ns, ins, rtk, not faults & Fault.NAN_INS, not faults & Fault.NAN_RTK)
            status = self.receivers_status.fields
            self.receivers.fill_status(status)
            status.t_ns = now_ns
            self.receivers_status.publish()
        if ins is not None and self.ins is not None:
            r = self.ins.fields
            r.t_ns, r.speed_mps, r.accel_mps2, r.heading_rad = ins.t_ns, ins.speed_mps, ins.accel_mps2, ins.heading_rad
            if faults & Fault.NAN_INS:
                r.speed_mps = r.accel_mps2 = r.heading_rad = math.nan
            self.ins.publish()
        if rtk is not None and self.rtk is not None:
            r = self.rtk.fields
            r.t_ns, r.x_m, r.y_m = rtk.t_ns, rtk.x_m, rtk.y_m
            if faults & Fault.NAN_RTK:
                r.x_m = r.y_m = math.nan
            self.rtk.publish()
        st, pt = self.bench.plant.state, self.bench.plant.powertrain
        r = self.truth.fields
        r.t_ns = now_ns
        r.s_m = self.track.wrap(self.start_s_m + st.s_m)
        r.x_m, r.y_m, r.v_mps, r.a_mps2, r.heading_rad = st.x_m, st.y_m, st.v_mps, st.a_mps2, st.heading_rad
        r.pedal_pos, r.steer_pos_rad = st.pedal_pos, st.steer_pos_rad
        r.fuel_l = 0.0 if self._ev else pt.fuel_volume_l
        r.battery_kwh = pt.energy_net_j / 3.6e6 if self._ev else 0.0
        r.failsafe = self.bench.motor_driver.safety.failsafe
        self.truth.publish()

    def close(self) -> None:
        self.bus.shutdown()
        if self.receivers is not None:
            self.receivers.close()


def plant(ctx: ProcessContext) -> PlantProcess:
    return PlantProcess(ctx)
