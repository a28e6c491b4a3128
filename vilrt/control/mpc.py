"""MPC-U and MPC-C car-following controllers (paper sec. Chance-constrained MPC for car-following).

One class, two variants, both behind the shared Controller interface:

* ``MpcController(cfg, "u", dt_s=period)`` -- MPC-U (Table mpc, MPC-U column): PV predicted with constant
  acceleration and speed saturation (pv_prediction.py); collision bound from the chance
  constraint s_alpha(i) = max(s_r(i) - F^-1(alpha(i)), s_r(0)) (chance.py, buffer computed
  once). The bound s_r(0) is the paper's speed saturation v_r >= 0 applied to the random PV
  position as to its nominal one: the PV does not drive backwards, so it lies ahead of where it
  is now with probability 1. Without it the Gaussian buffer (up to 9.4 m) kept the ego 11.4 m
  behind a standing PV (WIE: CC0 = 3 m), the main cause of MPC-U's long headways in the
  U-turn stop-and-go (issue 10, item 3).
* ``MpcController(cfg, "c", dt_s=period)`` -- MPC-C (MPC-C column): s_r = s_alpha = the PV's communicated
  plan X_r* (no margin). When the plan is missing, older than ``cfg.v2v.max_plan_age_s``, from
  the future, or malformed (non-finite, |s| > 1e6 m, speeds outside [-1, 100] m/s -- a
  sender's soft v >= 0 may dip slightly below 0), that step is solved by an internal MPC-U and
  flagged PLAN_STALE.

Per step: sanitise inputs -> build s_r, s_alpha and v_bar(i) (speed_limits.py) into preallocated
arrays -> update + solve the QP built once (mpc_qp.py) -> command. Outputs a_d = u(0),
v_d = v + a_d * dt_s (``dt_s``: the control period given at construction; same definition for every
controller), the plan X* of the N+1 samples padded to PLAN_LEN with constant speed.

No preceding vehicle (choice): a virtual PV ``free_road_gap_m`` ahead that drives the speed-limit
profile v_bar(i); the gap term then pulls the ego up to the limit and the soft speed constraint
holds it there, with the same QP (no change of structure). Flag NO_PV.

Fallbacks never raise: a non-finite ego speed, PV gap/speed or speed limit, or a solve that PIQP
does not report as SOLVED, returns the previous successful plan shifted to the current time
(FALLBACK_SHIFTED) while it is younger than ``fallback_plan_max_age_s``, else bounded braking at
``cfg.fallback_decel_mps2`` (FALLBACK_BRAKE), always with the reason flag. Negative ego/PV speed
is clamped to 0 and a non-finite acceleration treated as 0 (flagged, not a fallback).
Slack flags (COLLISION_SLACK etc.) report which soft constraints were relaxed (eps > 1e-3).
"""

from __future__ import annotations

import math

import numpy as np

from vilrt.control.chance import buffer_profile_m
from vilrt.control.following_params import ControllersConfig
from vilrt.control.interface import (MAX_SPEED_MPS, PLAN_LEN, Command, EgoState, Flag, PvInfo, PvPlan,
                                     SpeedLimitAhead, control_period_s, limits_usable, rollout_plan, sanitize_ego,
                                     sanitize_pv)
from vilrt.control.mpc_qp import CarFollowingQp, QpSolution
from vilrt.control.pv_prediction import predict_unconnected, resample_plan
from vilrt.control.speed_limits import moving_speed_limit

_SLACK_TOL = 1e-3
_SLACK_FLAGS = (Flag.COLLISION_SLACK, Flag.SPEED_SLACK, Flag.SPEED_SLACK, Flag.ACCEL_SLACK)


class MpcController:
    """MPC-U (variant "u") or MPC-C (variant "c"); see module docstring."""

    def __init__(self, cfg: ControllersConfig, variant: str = "u", *, dt_s: float) -> None:
        if variant not in ("u", "c"):
            raise ValueError(f"variant must be 'u' or 'c', got {variant!r}")
        self._cfg = cfg
        self._dt_s = control_period_s(dt_s)
        self._connected = variant == "c"
        self.mode = "mpc_c" if self._connected else "mpc_u"
        p = cfg.mpc_c if self._connected else cfg.mpc_u
        self._p = p
        self.qp = CarFollowingQp(p)
        n = p.horizon_steps
        self._buffer = np.zeros(n + 1) if self._connected else buffer_profile_m(cfg.chance, p.dt_h_s, n)
        self._unconnected = MpcController(cfg, "u", dt_s=dt_s) if self._connected else None
        self._s_r = np.zeros(n + 1)
        self._s_alpha = np.zeros(n + 1)
        self._v_bar = np.zeros(n + 1)
        self._steps = np.arange(n + 1, dtype=float)
        # last successful plan, for the shifted fallback
        self._plan_t_s = -math.inf
        self._plan_u = np.zeros(n)
        self._plan_x = np.zeros((n + 1, 3))

    def reset(self) -> None:
        self._plan_t_s = -math.inf
        if self._unconnected is not None:
            self._unconnected.reset()

    # ------------------------------------------------------------------ step
    def step(self, ego: EgoState, pv: PvInfo | None, limits: SpeedLimitAhead) -> Command:
        ok, v, a, flags = sanitize_ego(ego)
        if not ok:
            return self._fallback(ego.t_s, flags)
        if not limits_usable(limits):
            return self._fallback(ego.t_s, flags | Flag.BAD_LIMITS, v)
        if pv is not None:
            pv, pv_flags = sanitize_pv(pv)
            flags |= pv_flags
            if pv is None:
                return self._fallback(ego.t_s, flags, v)
        if self._connected and pv is not None and not self._plan_usable(pv.plan, ego.t_s):
            cmd = self._unconnected.step(EgoState(ego.t_s, v, a), pv, limits)
            cmd.flags |= flags | Flag.PLAN_STALE
            return cmd

        dt = self._p.dt_h_s
        moving_speed_limit(v, limits, self._cfg.speed_limit, dt, self._v_bar)
        if pv is None:
            flags |= Flag.NO_PV
            self._virtual_pv()
        elif self._connected:
            resample_plan(pv.plan, ego.t_s, pv.gap_m, dt, self._s_r)
            self._s_alpha[:] = self._s_r
        else:
            predict_unconnected(pv.gap_m, pv.v_mps, pv.a_mps2, limits.v_now_mps, dt, self._s_r)
            np.subtract(self._s_r, self._buffer, out=self._s_alpha)
            np.maximum(self._s_alpha, self._s_r[0], out=self._s_alpha)

        sol = self.qp.solve(v, a, self._s_r, self._s_alpha, self._v_bar)
        if not sol.solved:
            cmd = self._fallback(ego.t_s, flags | Flag.SOLVER_FAILED, v)
            cmd.solver_status, cmd.iterations, cmd.solve_time_s = sol.status, sol.iterations, sol.solve_time_s
            return cmd
        for eps, flag in zip(sol.slack, _SLACK_FLAGS):
            if eps > _SLACK_TOL:
                flags |= flag
        self._plan_t_s = ego.t_s
        self._plan_u[:] = sol.u
        self._plan_x[:] = sol.states
        return self._command(sol, v, flags)

    # ------------------------------------------------------------- helpers
    def _plan_usable(self, plan: PvPlan | None, now_s: float) -> bool:
        if plan is None or plan.s_m.shape[0] < 2 or plan.s_m.shape != plan.v_mps.shape:
            return False
        age = now_s - plan.t_s
        if not (-1e-6 <= age <= self._cfg.v2v.max_plan_age_s) or not plan.dt_s > 0.0:
            return False
        s, v = plan.s_m, plan.v_mps
        return bool(np.isfinite(s).all() and np.isfinite(v).all() and np.abs(s).max() <= 1e6
                    and v.min() >= -1.0 and v.max() <= MAX_SPEED_MPS)

    def _virtual_pv(self) -> None:
        """Free road: a PV free_road_gap_m ahead driving the speed-limit profile v_bar(i)."""
        s = self._s_r
        s[0] = self._p.free_road_gap_m
        np.cumsum(self._v_bar[:-1] * self._p.dt_h_s, out=s[1:])
        s[1:] += s[0]
        self._s_alpha[:] = s

    def _command(self, sol: QpSolution, v_mps: float, flags: Flag) -> Command:
        a_d = float(sol.u[0])
        cmd = Command(a_d_mps2=a_d, v_d_mps=max(0.0, v_mps + a_d * self._dt_s),
                      plan_dt_s=self._p.dt_h_s, flags=flags, solver_status=sol.status,
                      iterations=sol.iterations, solve_time_s=sol.solve_time_s, mode=self.mode,
                      collision_slack_m=float(sol.slack[0]))
        self._fill_plan(cmd, sol.states)
        return cmd

    def _fill_plan(self, cmd: Command, states: np.ndarray) -> None:
        """Copy the N+1 planned states and pad to PLAN_LEN at the last planned speed."""
        k = states.shape[0]
        cmd.plan_s_m[:k] = states[:, 0]
        cmd.plan_v_mps[:k] = states[:, 1]
        cmd.plan_a_mps2[:k] = states[:, 2]
        v_end = max(states[-1, 1], 0.0)
        cmd.plan_s_m[k:] = states[-1, 0] + v_end * cmd.plan_dt_s * np.arange(1, PLAN_LEN - k + 1)
        cmd.plan_v_mps[k:] = v_end
        cmd.plan_a_mps2[k:] = 0.0

    def _fallback(self, now_s: float, flags: Flag, v_mps: float | None = None) -> Command:
        """Previous plan shifted to now if young enough, else bounded braking (never raises).

        ``v_mps`` is the current speed when it is known (else the last plan's is used).
        """
        dt = self._p.dt_h_s
        n = self._p.horizon_steps
        age = now_s - self._plan_t_s if math.isfinite(now_s) else math.inf
        if 0.0 <= age <= min(self._p.fallback_plan_max_age_s, (n - 1) * dt):
            k = int(age // dt)
            a_d = float(self._plan_u[k])
            t_q = age + dt * self._steps
            shifted = np.empty((n + 1, 3))
            t_plan = dt * self._steps
            for j in range(3):
                shifted[:, j] = np.interp(t_q, t_plan, self._plan_x[:, j])
            beyond = np.maximum(t_q - t_plan[-1], 0.0)
            shifted[:, 0] += beyond * max(self._plan_x[-1, 1], 0.0) - shifted[0, 0]
            v_now = shifted[0, 1]
            cmd = Command(a_d_mps2=a_d, v_d_mps=max(0.0, v_now + a_d * self._dt_s),
                          plan_dt_s=dt, flags=flags | Flag.FALLBACK_SHIFTED, mode=self.mode)
            self._fill_plan(cmd, shifted)
            return cmd
        if v_mps is None:
            v_mps = max(float(self._plan_x[0, 1]), 0.0) if math.isfinite(self._plan_t_s) else 0.0
        v_last = v_mps
        a_d = max(self._cfg.fallback_decel_mps2, self._p.u_min_mps2)
        cmd = Command(a_d_mps2=a_d, v_d_mps=max(0.0, v_last + a_d * self._dt_s),
                      flags=flags | Flag.FALLBACK_BRAKE, mode=self.mode)
        return rollout_plan(v_last, a_d, v_last, cmd)
