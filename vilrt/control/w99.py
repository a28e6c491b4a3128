"""Wiedemann 99 car-following model (paper sec. Wiedemann human driver model, Table wie, App. A).

The paper's algorithm figure is not in its source, so this follows the public formulations
(glgh/w99-demo ``js/model.js``, adapted by SUMO ``MSCFModel_W99.cpp``; parameter meanings from
the PTV Vissim help on "Wiedemann 99"). Notation as the paper's appendix: dx = gap [m],
dv = v_r - v (PV minus ego), X = per-driver random variable, FS = following state:
'A' decelerate / increase distance, 'B' decelerate / decrease distance, 'f' keep distance
(following), 'w' keep / increase speed (free).

Thresholds (per step):
    v_slower = v                          if dv >= 0 or a_r < -1 m/s^2
             = v_r + dv (X - 0.5)         otherwise                        (>= 0)
    sdxc = CC0 + CC1 v_slower  (= CC0 when the PV stands)   safe following distance
    sdxo = sdxc + CC2                     upper end of following
    sdxv = sdxo + CC3 (dv - CC4)          where approaching starts
    sdv  = CC6 * 1e-4 * dx^2              speed-difference perception
    sdvc = CC4 - sdv  (0 when the PV stands)     closing threshold
    sdvo = CC5 + sdv  (sdv when v <= CC5)        opening threshold
Regimes (checked in this order): A if dv < sdvo and dx <= sdxc; B if dv < sdvc and dx < sdxv;
f if dv < sdvo and dx < sdxo; otherwise w.

Choices where the formulations disagree (REFERENCE.md), each deliberate:

1. X is drawn once per driver (the paper: "a random variable unique to the driver"), given as
   ``driver_x`` (Table wie: 0.35 in the experiments). SUMO redraws every step. As in glgh, the
   same X enters v_slower (as X - 0.5) and the free-driving acceleration (added in m/s^2).
2. Leader-braking test: glgh's ``a_r < -1`` (a braking PV makes the driver use its own speed for
   the safe distance); SUMO's ``a_r < 1`` looks like a sign slip.
3. Speed tests in sdvc/sdvo and in regime A: glgh's original (sdvc uses the PV's speed, sdvo and
   regime A the ego's); SUMO swapped them.
4. Maximum acceleration: Vissim defines CC8 at standstill and CC9 at 80 km/h, so we interpolate
   linearly between them: a_max = CC8 + (CC9 - CC8) min(v, 80 km/h) / 80 km/h, plus X. (glgh and
   SUMO compute CC8 + CC9 * v, which gives ~35 m/s^2 at speed and ignores CC9's meaning.)
5. Regime A keeps glgh's min(..., a_i) with the previous acceleration; SUMO uses min(..., 0).
6. No free-driving hysteresis: glgh's "already in w -> accelerate at CC7" test compares an object
   to a string and never fires; SUMO removed it. We keep the behaviour both actually have.
7. CC6 is in Vissim's 1e-4 units (Table wie's 11.4 -> 11.4e-4 per m s); speed differences are
   perceived within sqrt(0.35 / 11.4e-4) ~ 17.5 m, as in Vissim.
8. a_i, the "current acceleration of the ego", is the model's previous command (the driver's
   intent), not the measured acceleration, so sensor noise does not switch regimes.
9. The commanded acceleration in 'w'/'f' is capped by (v_desired - v) per second, as in glgh.
10. Comfortable deceleration (vilrt): every regime's command is bounded below by
    -``comfort_decel_mps2`` (3.5 m/s^2) unless a collision is imminent (collision.py: braking at
    that bound would not keep the ego off the PV); then the formula's value stands (down to the
    hardware limit u_min). Vissim likewise brakes at its desired deceleration in car-following and
    reserves its maximum deceleration for emergencies. Without it, regime B's
    0.5 dv^2 / (sdxc - dx - 0.1) jabs at -5.5 m/s^2 for single steps on the drive cycles: when the
    PV's deceleration crosses -1 m/s^2, v_slower jumps from v_r + dv (X - 0.5) to v, sdxc jumps
    up to just below dx and the denominator to ~0.
"""

from __future__ import annotations

import math

from vilrt.control.collision import collision_imminent
from vilrt.control.following_params import ControllersConfig, W99Params
from vilrt.control.interface import Command, EgoState, PvInfo, SpeedLimitAhead
from vilrt.control.rule_based import RuleBasedController

_V_80_KMH = 80.0 / 3.6


def w99_accel(p: W99Params, v_mps: float, a_prev_mps2: float, v_desired_mps: float,
              gap_m: float = math.inf, v_pv_mps: float | None = None,
              a_pv_mps2: float = 0.0) -> tuple[float, str]:
    """One W99 decision: (a_{i+1}, following state). gap inf / v_pv None = free road.

    The regime's acceleration, bounded by the comfortable deceleration (choice 10)."""
    a, state = _regime_accel(p, v_mps, a_prev_mps2, v_desired_mps, gap_m, v_pv_mps, a_pv_mps2)
    if a < -p.comfort_decel_mps2 and not (
            v_pv_mps is not None
            and collision_imminent(gap_m, v_mps, v_pv_mps, a_pv_mps2, p.comfort_decel_mps2)):
        a = -p.comfort_decel_mps2
    return a, state


def _regime_accel(p: W99Params, v_mps: float, a_prev_mps2: float, v_desired_mps: float,
                  gap_m: float, v_pv_mps: float | None, a_pv_mps2: float) -> tuple[float, str]:
    """The unbounded W99 regimes of the module docstring: (acceleration, following state)."""
    v = v_mps
    v_r = v if v_pv_mps is None else v_pv_mps
    dx = gap_m
    dv = v_r - v
    x = p.driver_x
    if v_r <= 0.0:
        sdxc = p.cc0_m
    else:
        v_slower = v if (dv >= 0.0 or a_pv_mps2 < -1.0) else v_r + dv * (x - 0.5)
        sdxc = p.cc0_m + p.cc1_s * max(v_slower, 0.0)
    sdxo = sdxc + p.cc2_m
    sdxv = sdxo + p.cc3 * (dv - p.cc4_mps)
    sdv = p.cc6 * 1e-4 * dx * dx if math.isfinite(dx) else math.inf
    sdvc = p.cc4_mps - sdv if v_r > 0.0 else 0.0
    sdvo = sdv + p.cc5_mps if v > p.cc5_mps else sdv

    if dv < sdvo and dx <= sdxc:
        a = 0.0
        if v > 0.0:
            if dv < 0.0:
                if dx > p.cc0_m:
                    a = min(a_pv_mps2 + dv * dv / (p.cc0_m - dx), a_prev_mps2)
                else:
                    a = min(a_pv_mps2 + 0.5 * (dv - sdvo), a_prev_mps2)
            if a > -p.cc7_mps2:
                a = -p.cc7_mps2
            else:
                a = max(a, -10.0 + 0.5 * math.sqrt(v))
        return a, "A"
    if dv < sdvc and dx < sdxv:
        return max(0.5 * dv * dv / (sdxc - dx - 0.1), -10.0), "B"
    if dv < sdvo and dx < sdxo:
        if a_prev_mps2 <= 0.0:
            return min(a_prev_mps2, -p.cc7_mps2), "f"
        return min(max(a_prev_mps2, p.cc7_mps2), v_desired_mps - v), "f"
    a = 0.0
    if dx > sdxc:
        a_max = p.cc8_mps2 + (p.cc9_mps2 - p.cc8_mps2) * min(v, _V_80_KMH) / _V_80_KMH + x
        a = min(dv * dv / (sdxo - dx), a_max) if dx < sdxo else a_max
        a = min(a, v_desired_mps - v)
    return a, "w"


class W99Controller(RuleBasedController):
    """Wiedemann 99 baseline behind the shared controller interface.

    ``following_state`` exposes the last regime ('A', 'B', 'f', 'w'; '' before the first step).
    """

    def __init__(self, cfg: ControllersConfig, *, dt_s: float) -> None:
        super().__init__(cfg, dt_s=dt_s)
        self._p = cfg.w99
        self._a_prev_mps2 = 0.0
        self.following_state = ""

    @property
    def params(self) -> W99Params:
        """This driver's Table wie parameters (its X included)."""
        return self._p

    def reset(self) -> None:
        super().reset()
        self._a_prev_mps2 = 0.0
        self.following_state = ""

    def _accel(self, v_mps: float, a_mps2: float, pv: PvInfo | None,
               v0_mps: float) -> tuple[float, str]:
        if pv is None:
            u, state = w99_accel(self._p, v_mps, self._a_prev_mps2, v0_mps)
        else:
            u, state = w99_accel(self._p, v_mps, self._a_prev_mps2, v0_mps,
                                 pv.gap_m, pv.v_mps, pv.a_mps2)
        self.following_state = state
        return u, state

    def law(self, v_mps: float, a_mps2: float, pv: PvInfo | None,
            limits: SpeedLimitAhead) -> tuple[float, str, bool]:
        u, mode, switched = super().law(v_mps, a_mps2, pv, limits)
        self._a_prev_mps2 = u
        return u, mode, switched

    def step(self, ego: EgoState, pv: PvInfo | None, limits: SpeedLimitAhead) -> Command:
        cmd = super().step(ego, pv, limits)  # a_prev is the final command on every path (fallbacks too)
        self._a_prev_mps2 = cmd.a_d_mps2
        return cmd
