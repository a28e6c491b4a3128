"""Shared step logic of the rule-based baselines (IDM, Wiedemann 99).

A subclass supplies only the car-following law ``_accel``; this class does the rest of the
:class:`~vilrt.control.interface.Controller` contract, identically for both baselines:

* input checks (interface.sanitize_*): unusable ego speed -> bounded braking from the last good
  speed (BAD_EGO); negative ego speed -> clamped to 0 (BAD_EGO); unusable PV gap/speed -> bounded
  braking (BAD_PV); negative PV speed -> clamped (BAD_PV); gap <= 0 -> hardware braking limit
  (BAD_PV); no usable speed limit -> bounded braking (BAD_LIMITS);
* desired speed v_0 = the speed limit in force (paper: v_0 "desired velocity");
* the speed-limit switching law u+ (paper sec. Speed limit control logic, see speed_limits.py);
* clipping to [u_min, +inf), v_d = max(0, v + a_d * dt_s) (``dt_s``: the control period given at
  construction; the paper's target-generator form v_d = v + a_d dt), and a constant-acceleration plan rollout for followers.
"""

from __future__ import annotations

import math

from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import (Command, EgoState, Flag, PvInfo, SpeedLimitAhead,
                                     control_period_s, limits_usable, rollout_plan, sanitize_ego, sanitize_pv)
from vilrt.control.speed_limits import limit_switch, zone_speed_limit


class RuleBasedController:
    """Base class: see module docstring. Subclasses implement ``_accel`` (and may extend reset)."""

    def __init__(self, cfg: ControllersConfig, *, dt_s: float) -> None:
        self._cfg = cfg
        self._dt_s = control_period_s(dt_s)
        self._last_v_mps = 0.0

    def reset(self) -> None:
        self._last_v_mps = 0.0

    def _accel(self, v_mps: float, a_mps2: float, pv: PvInfo | None,
               v0_mps: float) -> tuple[float, str]:
        """Car-following law: (acceleration, mode) for sanitised inputs; pv None = free road."""
        raise NotImplementedError

    def step(self, ego: EgoState, pv: PvInfo | None, limits: SpeedLimitAhead) -> Command:
        cfg = self._cfg
        ok, v, a, flags = sanitize_ego(ego)
        if not ok:
            return self._braking(self._last_v_mps, limits, flags)
        self._last_v_mps = v
        if not limits_usable(limits):
            return self._braking(v, limits, flags | Flag.BAD_LIMITS)
        if pv is None:
            flags |= Flag.NO_PV
        else:
            pv, pv_flags = sanitize_pv(pv)
            flags |= pv_flags
            if pv is None:
                return self._braking(v, limits, flags)
            if pv.gap_m <= 0.0:
                return self._finish(v, cfg.u_min_mps2, limits, flags | Flag.BAD_PV, "collision")
        u, mode, switched = self.law(v, a, pv, limits)
        if switched:
            flags |= Flag.SPEED_LIMIT_BRAKE
        return self._finish(v, u, limits, flags, mode)

    def law(self, v_mps: float, a_mps2: float, pv: PvInfo | None,
            limits: SpeedLimitAhead) -> tuple[float, str, bool]:
        """The driver's decision for inputs already known to be valid: the car-following law
        with v_0 = the limit in force, the speed-limit switching law u+, clipped to u_min.
        Returns (acceleration, mode, switching active). ``step`` is this plus the input checks
        and the Command; a simulated driver (vilrt.sim's ring traffic) calls it directly."""
        u, mode = self._accel(v_mps, a_mps2, pv, zone_speed_limit(limits))
        u, switched = limit_switch(u, v_mps, limits, self._cfg.speed_limit)
        return max(u, self._cfg.u_min_mps2), mode, switched

    def _braking(self, v_mps: float, limits: SpeedLimitAhead, flags: Flag) -> Command:
        return self._finish(v_mps, self._cfg.fallback_decel_mps2, limits,
                            flags | Flag.FALLBACK_BRAKE, "fallback")

    def _finish(self, v_mps: float, u_mps2: float, limits: SpeedLimitAhead, flags: Flag,
                mode: str) -> Command:
        u = max(u_mps2, self._cfg.u_min_mps2)
        cmd = Command(a_d_mps2=u, v_d_mps=max(0.0, v_mps + u * self._dt_s),
                      flags=flags, mode=mode)
        v_cap = limits.v_now_mps if math.isfinite(limits.v_now_mps) else v_mps
        return rollout_plan(v_mps, u, v_cap, cmd)
