"""Scripted PVs and limits for the control tests; the closed loop itself is
``vilrt.control.closed_loop`` (a controller on the lag model behind a PV, 10 Hz)."""

from __future__ import annotations

import numpy as np

from vilrt.control.closed_loop import DT_S, Limits, PvProfile, Trace, plan_of, run  # noqa: F401 (the tests' imports)
from vilrt.control.interface import SpeedLimitAhead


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
