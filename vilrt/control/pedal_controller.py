"""Pedal controller of paper Fig. SpeedControl: data-driven feedforward fused with PID.

Per 100 Hz step, given the planner's desired acceleration ``a_d`` and the KF estimates:

    v_d = v_hat + a_d dt                      # paper eq. v_d (dt = this loop's run time)
    region, P_map = map(v_d, a_d)             # Fig. SSLongiCtrl, with hysteresis
    P_pid = PID(e = a_d - a_hat)              # paper eq. for P_PID
    P = w P_map + (1 - w) P_pid               # paper eq. ensemble

then ``P`` is limited to the region's pedal (accelerator region: ``0 <= P <= accel_max``; brake
and low-speed regions: ``-brake_max <= P <= 0``), and rate-limited to ``rate_limit_per_s``.

Choices where the paper is silent:
- The region decides which pedal may be pressed; the PID trims that pedal. Because the region
  has hysteresis, feedback noise near the coast line cannot make the actuator swap pedals. A
  change of pedal always stops at 0 for one step (released) before the other pedal is pressed,
  matching the actuator's release mechanism (paper Fig. MechStruct).
- Anti-windup: when the fused output is clamped in the direction the PID just integrated, that
  step's integration is taken back (:meth:`PID.hold_integral`), so the integral never winds up
  against a pedal limit, the region's pedal restriction or the standstill hold.
- Standstill hold: with ``v_hat < standstill_speed_mps`` and ``a_d <= 0`` at least
  ``standstill_brake`` brake is applied (the creeping car must stay put).
- Bad inputs never raise: a non-finite ``a_d`` becomes ``fallback_decel_mps2`` and one beyond
  ``+-max_abs_accel_mps2`` is clipped (flag ``BAD_COMMAND``); an invalid, non-finite or
  implausible (``|v_hat| > max_speed_mps``) speed estimate commands ``fallback_brake`` (flag
  ``BAD_ESTIMATE``, PID frozen); a non-finite or implausible ``a_hat`` freezes the PID (flag
  ``BAD_ACCEL``); a non-finite or non-positive ``dt`` uses ``nominal_dt_s`` (flag ``BAD_DT``).
- ``w`` = ``map_weight`` (paper: tuned manually on the track). Default 0.5, tuned here with the
  PID gains on the square-wave test of `tests/test_lowlevel_speed_tracking.py` (no notable
  overshoot, steady-state error within +-0.06 m/s on a 3 % grade).

API: ``PedalController(PedalControllerParams(), PedalMap(map_params)).step(a_d, v_hat, a_hat,
dt_s, estimate_valid)`` -> :class:`PedalCommand`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from vilrt.config import BRAKING_MPS2, between, check_ranges
from vilrt.control.pedal_map import ACCELERATOR, PedalMap
from vilrt.control.pid import PID, PIDParams
from vilrt.msgs.enums import PedalFlag

# PedalCommand.flags bits (recorded as ego.state.pedal_flags)
SATURATED, RATE_LIMITED, BAD_COMMAND, BAD_ESTIMATE, BAD_ACCEL, BAD_DT, STANDSTILL_HOLD = PedalFlag


@dataclass(frozen=True, slots=True)
class PedalControllerParams:
    """Ensemble weight, actuator limits and fallbacks (values chosen here; see docstring)."""

    map_weight: float = between(0.0, 1.0, 0.5)  # w of the ensemble
    accel_max: float = between(0.0, 1.0, 1.0)  # pedal fractions
    brake_max: float = between(0.0, 1.0, 1.0)
    rate_limit_per_s: float = between(0.01, 1e6, 3.0)
    nominal_dt_s: float = between(1e-4, 1.0, 0.01)
    fallback_decel_mps2: float = between(*BRAKING_MPS2, -2.0)  # a_d for a non-finite command: braking
    fallback_brake: float = between(0.05, 1.0, 0.35)  # with a bad estimate: must press the brake
    standstill_speed_mps: float = between(0.0, 5.0, 0.1)
    standstill_brake: float = between(0.0, 1.0, 0.3)
    max_abs_accel_mps2: float = between(1.0, 100.0, 15.0)  # plausibility bound for a_d and a_hat
    max_speed_mps: float = between(1.0, 200.0, 80.0)       # plausibility bound for v_hat
    pid: PIDParams = field(default_factory=PIDParams)


@dataclass(slots=True)
class PedalCommand:
    """One pedal step: signed ``pedal`` (> 0 accelerator, < 0 brake) and its parts; ``region`` is
    the map region used (0 in the invalid-estimate fallback), ``flags`` the bits above."""

    pedal: float
    accelerator: float
    brake: float
    region: int
    v_d_mps: float
    p_map: float
    p_pid: float
    flags: int


class PedalController:
    """Stateful fused pedal controller (see module docstring)."""

    __slots__ = ("params", "pedal_map", "pid", "_pedal")

    def __init__(self, params: PedalControllerParams, pedal_map: PedalMap) -> None:
        check_ranges(params)  # params built in code, not read by vilrt.config
        self.params = params
        self.pedal_map = pedal_map
        self.pid = PID(params.pid)
        self._pedal = 0.0

    def reset(self) -> None:
        """Forget PID, region and pedal state (e.g. when the automation is re-engaged)."""
        self.pid.reset()
        self.pedal_map.selector.reset()
        self._pedal = 0.0

    def step(self, a_d: float, v_hat: float, a_hat: float, dt_s: float,
             estimate_valid: bool = True) -> PedalCommand:
        p = self.params
        flags = 0
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            dt_s = p.nominal_dt_s
            flags |= BAD_DT
        if not math.isfinite(a_d):
            a_d = p.fallback_decel_mps2
            flags |= BAD_COMMAND
        elif abs(a_d) > p.max_abs_accel_mps2:
            a_d = math.copysign(p.max_abs_accel_mps2, a_d)
            flags |= BAD_COMMAND
        if not (estimate_valid and abs(v_hat) <= p.max_speed_mps):  # also catches NaN
            flags |= BAD_ESTIMATE
            return self._output(-min(p.fallback_brake, p.brake_max), -p.brake_max, 0.0,
                                0, math.nan, math.nan, self.pid.output, dt_s, flags)
        v_d = v_hat + a_d * dt_s  # paper eq. v_d
        p_map, region = self.pedal_map.command(v_d, a_d)
        if abs(a_hat) <= p.max_abs_accel_mps2:  # False for NaN
            p_pid = self.pid.step(a_d - a_hat, dt_s)  # paper eq. P_PID
        else:
            flags |= BAD_ACCEL
            p_pid = self.pid.step(math.nan, dt_s)  # PID holds its state and output
        if region == ACCELERATOR:
            low, high = 0.0, p.accel_max
        else:
            low, high = -p.brake_max, 0.0
        if v_hat < p.standstill_speed_mps and a_d <= 0.0:
            high = min(high, -min(p.standstill_brake, p.brake_max))
            low = min(low, high)
            flags |= STANDSTILL_HOLD
        w = p.map_weight
        target = w * p_map + (1.0 - w) * p_pid  # paper eq. ensemble
        increment = self.pid.last_increment
        if (target > high and increment > 0.0) or (target < low and increment < 0.0):
            p_pid = self.pid.hold_integral()  # anti-windup: no integration into the limit
            target = w * p_map + (1.0 - w) * p_pid
        return self._output(target, low, high, region, v_d, p_map, p_pid, dt_s, flags)

    def _output(self, target: float, low: float, high: float, region: int, v_d: float,
                p_map: float, p_pid: float, dt_s: float, flags: int) -> PedalCommand:
        if target > high:
            target, flags = high, flags | SATURATED
        elif target < low:
            target, flags = low, flags | SATURATED
        if target * self._pedal < 0.0:
            target = 0.0  # release the engaged pedal first; the other one engages next step
        step_max = self.params.rate_limit_per_s * dt_s
        delta = target - self._pedal
        if delta > step_max:
            target, flags = self._pedal + step_max, flags | RATE_LIMITED
        elif delta < -step_max:
            target, flags = self._pedal - step_max, flags | RATE_LIMITED
        self._pedal = target
        return PedalCommand(target, max(target, 0.0), max(-target, 0.0), region, v_d, p_map,
                            p_pid, flags)
