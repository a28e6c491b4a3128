"""lowlevel (100 Hz, critical): estimator, pedal and steering control, actuator frames on CAN.

Inputs: every INS and RTK sample (in order), the newest plan, the e-stop latch. Outputs:
`ego.state` (the estimate), `lowlevel.status` (commands, mode, actuator feedback; same `t_ns`)
and PEDAL_CMD / STEER_CMD frames to the motor driver.

The braking fallback is owned here, independent of the planner (issue "Emergency stop"):
- e-stop latched -> `LowLevelMode.ESTOP_STOP`: a controlled stop at `experiment.estop_decel_mps2`, then
  held at standstill by the pedal controller;
- plan missing or older than `experiment.plan_max_age_s` -> `LowLevelMode.NO_PLAN`: a_d = NaN, which the
  pedal controller turns into its bounded fallback braking;
- entering either fallback releases the accelerator at once (the pedal controller is reset), so
  the brake is commanded in the same cycle instead of after the accelerator's rate-limited
  release (up to ~0.3 s of unwanted drive);
- if this process dies, the motor driver's command timeout brakes on the actuator side.
"""

from __future__ import annotations

import math

import numpy as np

from vilrt.config import find_config, load_etc
from vilrt.control.calibration import load_pedal_map
from vilrt.control.lowlevel_controller import LowLevelController, LowLevelParams
from vilrt.core.runner import ProcessContext
from vilrt.drivers.actuators import ActuatorDriver, ActuatorDriverParams
from vilrt.msgs.enums import LowLevelMode, StaleSensor
from vilrt.processes.bench_parts import bench_bus
from vilrt.track import experiment_track


STALE_BITS = tuple(int(bit) for bit in StaleSensor)  # in est.stale's order; plain ints: no enum walk per cycle
INS_FIELDS = ["t_ns", "speed_mps", "accel_mps2", "heading_rad", "speed_std_mps"]  # LowLevelController.on_ins
RTK_FIELDS = ["t_ns", "x_m", "y_m", "std_e_m", "std_n_m", "fix_type"]  # _on_rtk
SAMPLE_BATCH = 64  # records read from a sensor topic at a time


class LowLevelProcess:
    def __init__(self, ctx: ProcessContext):
        self.exp = exp = ctx.runtime.experiment
        params = load_etc(LowLevelParams, "lowlevel.toml")
        pedal_map = load_pedal_map(find_config(f"pedal_maps/{exp.vehicle}.toml"))
        self.llc = LowLevelController(params, pedal_map, experiment_track(exp.track))
        self.bus = bench_bus(exp)
        self.actuator = ActuatorDriver(self.bus, load_etc(ActuatorDriverParams, "actuators.toml"))
        self.bus.set_filters(self.actuator.receive_filters())  # its node reads only the motor driver's feedback
        self.ins, self.rtk = ctx.reader("sensors.ins"), ctx.reader("sensors.rtk")
        self.plan, self.estop = ctx.reader("planner.plan"), ctx.reader("estop")
        self.out, self.status = ctx.writer("ego.state"), ctx.writer("lowlevel.status")
        self.plan_max_age_ns = round(exp.plan_max_age_s * 1e9)
        self.mode = LowLevelMode.NORMAL

    def _fuse_sensors(self, llc) -> None:
        """Every new INS and RTK sample, merged in time order: the drivers publish from separate
        processes, so an RTK fix can be older than INS samples read in the same cycle, and the
        estimator rejects a sample older than its state as late."""
        rtk = self._new_samples(self.rtk, RTK_FIELDS)
        j = 0
        for t_ns, speed, accel, heading, speed_std in self._new_samples(self.ins, INS_FIELDS):
            while j < len(rtk) and rtk[j][0] <= t_ns:
                self._on_rtk(llc, *rtk[j])
                j += 1
            llc.on_ins(t_ns * 1e-9, speed, accel, heading, speed_std)
        for sample in rtk[j:]:
            self._on_rtk(llc, *sample)

    @staticmethod
    def _on_rtk(llc, t_ns: int, x_m: float, y_m: float, std_e_m: float, std_n_m: float, fix_type: int) -> None:
        llc.on_rtk(t_ns * 1e-9, x_m, y_m, float(np.fmax(std_e_m, std_n_m)), fix_type)

    @staticmethod
    def _new_samples(reader, fields: list[str]) -> list[tuple]:
        """The `fields` of every record not yet read, as tuples of Python numbers (one `tolist`
        per batch: iterating numpy records costs ~5 us per record)."""
        out = []
        while True:
            batch = reader.next_batch(SAMPLE_BATCH)
            out += batch[fields].tolist()
            if len(batch) < SAMPLE_BATCH:  # caught up
                return out

    def __call__(self, now_ns: int) -> None:
        llc = self.llc
        self._fuse_sensors(llc)
        a_d, mode, plan_age_s = self._command(now_ns)
        if mode is not LowLevelMode.NORMAL and self.mode is LowLevelMode.NORMAL:
            llc.pedal.reset()  # a braking fallback does not wait for the accelerator's rate limit
        self.mode = mode
        out = llc.step(now_ns * 1e-9, a_d)
        feedback = self.actuator.poll(now_ns)
        self.actuator.send(out.pedal.pedal, out.steering.steering_wheel_rad, enable=True)
        est = out.estimate
        r = self.out.fields
        r.t_ns = now_ns
        r.s_m, r.v_mps, r.a_mps2, r.v_var, r.a_var = est.s_m, est.v_mps, est.a_mps2, est.var_v, est.var_a
        r.x_m, r.y_m, r.heading_rad = llc.pose()
        r.valid = est.valid
        r.stale_sensors = sum(bit for bit, stale in zip(STALE_BITS, est.stale) if stale)
        self.out.publish()
        s = self.status.fields
        s.t_ns = now_ns
        s.a_d_mps2, s.pedal, s.steer_rad = a_d, out.pedal.pedal, out.steering.steering_wheel_rad
        s.pedal_flags = int(out.pedal.flags)
        s.mode, s.plan_age_s = mode, plan_age_s
        s.actuator_ok, s.actuator_failsafe = not feedback.stale, feedback.failsafe
        s.actuator_feedback_age_s = math.inf if feedback.last_rx_ns is None else (now_ns - feedback.last_rx_ns) * 1e-9
        self.status.publish()

    def _command(self, now_ns: int) -> tuple[float, LowLevelMode, float]:
        """(a_d, mode, plan age): the planner's a_d unless the e-stop or a stale plan overrides it."""
        plan = self.plan.fields if self.plan.latest() is not None else None
        age_ns = None if plan is None else now_ns - plan.t_ns
        age_s = math.inf if age_ns is None else age_ns * 1e-9
        if self.estop.latest() is not None and self.estop.fields.latched:
            return self.exp.estop_decel_mps2, LowLevelMode.ESTOP_STOP, age_s
        if age_ns is None or age_ns > self.plan_max_age_ns or not math.isfinite(plan.a_d_mps2):
            return math.nan, LowLevelMode.NO_PLAN, age_s
        return plan.a_d_mps2, LowLevelMode.NORMAL, age_s

    def close(self) -> None:
        self.bus.shutdown()


def lowlevel(ctx: ProcessContext) -> LowLevelProcess:
    return LowLevelProcess(ctx)
