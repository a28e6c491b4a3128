"""Intelligent driver model (paper eq. idm, Table idm) and the IDM-based target generator.

* :func:`idm_accel` -- the IDM law. Sign convention (Treiber 2000): ``dv = v - v_pv`` is the
  approach rate, positive when closing in; the paper writes Delta v without fixing a sign.
  Free road (no PV) drops the interaction term.
* :class:`IdmController` -- the baseline controller (interface.Controller), v_0 = road speed
  limit, with the speed-limit switching law (see rule_based.py / speed_limits.py).
* :class:`IdmTargetGenerator` -- the "dynamic target generator" of the paper's low-level speed
  profile tests: a_d = a_0 (1 - (v/v_0)^delta), v_d = v + a_d dt, with a_0 = +-2 m/s^2. The paper
  gives one formula with "a_0 = +-2"; with a_0 = -2 the formula would accelerate above v_0 and is
  unbounded when v_0 -> 0, so we choose the mirrored form for deceleration:
  a_d = -a_0 (1 - (v_0/v)^delta) when v > v_0. Both branches are bounded by a_0 and vanish at v_0
  with the same slope -a_0 delta / v_0.

  Which v: ``step(v0, dt)`` integrates its own target speed (v = the previous v_d), so the target
  is smooth regardless of measurement noise -- right for a planner-like reference. The paper's
  v_d = v + a_d dt reads v as the *measured* speed, and that is what its low-level test needs:
  the pedal controller feeds back only the acceleration error, so with the self-integrating form
  nothing closes the loop on speed and the steady-state speed error grows (~0.76 m/s in our
  square-wave test), whereas with the measured speed a_d itself vanishes only at v = v_0.
  ``step(v0, dt, v_measured_mps=v)`` is that mode; a non-finite measurement falls back to the
  generator's own speed for that step (bad input never crashes the loop).
"""

from __future__ import annotations

import math

from vilrt.control.following_params import ControllersConfig, IdmParams, TargetGeneratorParams
from vilrt.control.interface import PvInfo
from vilrt.control.rule_based import RuleBasedController


def idm_desired_gap_m(p: IdmParams, v_mps: float, dv_mps: float) -> float:
    """s*(v, dv) = s0 + max(0, T v + v dv / (2 sqrt(a0 b0)))  (paper eq. idm)."""
    return p.s0_m + max(0.0, p.headway_s * v_mps + v_mps * dv_mps / (2.0 * math.sqrt(p.a0_mps2 * p.b0_mps2)))


def idm_accel(p: IdmParams, v_mps: float, v0_mps: float, gap_m: float = math.inf,
              dv_mps: float = 0.0) -> float:
    """dv/dt = a0 (1 - (v/v0)^delta - (s*/gap)^2)  (paper eq. idm, Treiber's squared term).

    The paper prints s*/Delta s without the square; the IDM of its reference (treiber2000congested)
    and SUMO square it, so we keep the published IDM (a deliberate choice). Its steady state behind
    a PV at speed v is gap = s*(v, 0) / sqrt(1 - (v/v0)^delta), i.e. s0 + T v for v << v0.
    """
    free = 1.0 - (v_mps / v0_mps) ** p.delta
    if not math.isfinite(gap_m):
        return p.a0_mps2 * free
    ratio = idm_desired_gap_m(p, v_mps, dv_mps) / gap_m
    return p.a0_mps2 * (free - ratio * ratio)


class IdmController(RuleBasedController):
    """IDM baseline behind the shared controller interface."""

    def __init__(self, cfg: ControllersConfig, *, dt_s: float) -> None:
        super().__init__(cfg, dt_s=dt_s)
        self._p = cfg.idm

    def _accel(self, v_mps: float, a_mps2: float, pv: PvInfo | None,
               v0_mps: float) -> tuple[float, str]:
        if pv is None:
            return idm_accel(self._p, v_mps, v0_mps), "idm"
        return idm_accel(self._p, v_mps, v0_mps, pv.gap_m, v_mps - pv.v_mps), "idm"


class IdmTargetGenerator:
    """Speed-profile target generator (paper sec. Low-level speed profile tracking)."""

    def __init__(self, params: TargetGeneratorParams, v_init_mps: float = 0.0) -> None:
        self._p = params
        self.v_mps = max(v_init_mps, 0.0)

    def reset(self, v_init_mps: float = 0.0) -> None:
        self.v_mps = max(v_init_mps, 0.0)

    def step(self, v0_mps: float, dt_s: float, v_measured_mps: float | None = None) -> tuple[float, float]:
        """Advance by dt toward the profile speed v_0; returns (a_d, v_d). NaN v_0 holds speed.

        Without ``v_measured_mps`` v is the generator's own previous v_d; with it, v is the
        measured speed (paper v_d = v + a_d dt; see the module docstring), unless it is NaN/inf.
        """
        p = self._p
        if v_measured_mps is not None and math.isfinite(v_measured_mps):
            v = max(v_measured_mps, 0.0)
        else:
            v = self.v_mps
        if not math.isfinite(v0_mps) or v0_mps < 0.0:
            a_d = 0.0
        elif v <= v0_mps:
            a_d = p.a0_mps2 * (1.0 - (v / v0_mps) ** p.delta) if v0_mps > 0.0 else 0.0
        else:
            a_d = -p.a0_mps2 * (1.0 - (v0_mps / v) ** p.delta)
        self.v_mps = max(0.0, v + a_d * dt_s)
        return a_d, self.v_mps
