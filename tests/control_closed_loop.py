"""Closed-loop harness for the control tests: a controller drives a LagPlant behind a scripted PV.

The PV is a pure function of time (position, speed, acceleration); with ``connected=True`` the
PV's exact future trajectory is handed to the controller as its V2V plan (a perfect MPC-C
partner). The controller runs at 10 Hz like the planner.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vilrt.control.interface import Command, Controller, EgoState, PvInfo, PvPlan, SpeedLimitAhead
from vilrt.control.lag_model import LagPlant

PvProfile = Callable[[float], tuple[float, float, float]]   # t -> (s_rear, v, a)
Limits = Callable[[float], SpeedLimitAhead]                   # ego front position -> limits

DT_S = 0.1


def constant_speed_pv(s0_m: float, v_mps: float) -> PvProfile:
    return lambda t: (s0_m + v_mps * t, v_mps, 0.0)


def braking_pv(s0_m: float, v0_mps: float, decel_mps2: float, t_brake_s: float) -> PvProfile:
    """Constant speed v0 until t_brake, then braking at decel (< 0) to a stop."""
    t_stop = t_brake_s + v0_mps / -decel_mps2

    def profile(t: float) -> tuple[float, float, float]:
        if t <= t_brake_s:
            return s0_m + v0_mps * t, v0_mps, 0.0
        tb = min(t, t_stop) - t_brake_s
        s = s0_m + v0_mps * t_brake_s + v0_mps * tb + 0.5 * decel_mps2 * tb * tb
        return s, v0_mps + decel_mps2 * tb, decel_mps2 if t < t_stop else 0.0
    return profile


def plan_of(profile: PvProfile, t_s: float, n: int = 18) -> PvPlan:
    samples = [profile(t_s + k) for k in range(n)]
    return PvPlan(t_s=t_s, dt_s=1.0, s_m=np.array([p[0] for p in samples]),
                  v_mps=np.array([p[1] for p in samples]))


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    s: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    a: list[float] = field(default_factory=list)
    gap: list[float] = field(default_factory=list)
    cmds: list[Command] = field(default_factory=list)

    def arr(self, name: str) -> np.ndarray:
        return np.asarray(getattr(self, name))


def run(controller: Controller, t_end_s: float, *, v0_mps: float = 0.0, pv: PvProfile | None = None,
        limits: Limits = lambda s: SpeedLimitAhead(22.3), connected: bool = False,
        stop_at_s_m: float = math.inf, tau_s: float = 0.275) -> Trace:
    plant = LagPlant(tau_s, 0.0, v0_mps, 0.0)
    tr = Trace()
    t = 0.0
    while t < t_end_s and plant.s_m < stop_at_s_m:
        info = None
        if pv is not None:
            s_r, v_r, a_r = pv(t)
            info = PvInfo(gap_m=s_r - plant.s_m, v_mps=v_r, a_mps2=a_r,
                          plan=plan_of(pv, t) if connected else None)
        cmd = controller.step(EgoState(t, plant.v_mps, plant.a_mps2), info, limits(plant.s_m))
        tr.t.append(t)
        tr.s.append(plant.s_m)
        tr.v.append(plant.v_mps)
        tr.a.append(plant.a_mps2)
        tr.gap.append(info.gap_m if info is not None else math.inf)
        tr.cmds.append(cmd)
        plant.step(cmd.a_d_mps2, DT_S)
        t = round(t + DT_S, 9)
    return tr


def zone_approach(zone_start_m: float, v_high: float = 22.3, v_low: float = 7.0) -> Limits:
    """Straight at v_high, U-turn zone at v_low from zone_start_m on (paper Fig. TestTrack)."""
    def limits(s_m: float) -> SpeedLimitAhead:
        if s_m < zone_start_m:
            return SpeedLimitAhead(v_high, v_low, zone_start_m - s_m)
        return SpeedLimitAhead(v_low)
    return limits


def speed_at(trace: Trace, s_m: float) -> float:
    """Ego speed when its front crosses s_m (linear interpolation between samples)."""
    s, v = trace.arr("s"), trace.arr("v")
    k = int(np.searchsorted(s, s_m))
    if k == 0 or k >= len(s):
        raise AssertionError(f"trace does not cross {s_m} m")
    w = (s_m - s[k - 1]) / (s[k] - s[k - 1])
    return float(v[k - 1] + w * (v[k] - v[k - 1]))
