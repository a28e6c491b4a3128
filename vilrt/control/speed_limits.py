"""Speed limit control logic (paper sec. "Speed limit control logic", eqs. vdv, deltas).

Two uses:

* MPC: the moving velocity constraint v_bar(i) of eq. (vlim), from the distance to the next limit
  change and a constant-speed estimate of the ego's positions, s~(i) = v * i * dt_h.
* IDM / W99: the switching law u+ = min(u, .) when the ego is within delta_s of a lower limit.

Deliberate choices where the paper is vague or inconsistent:

1. The paper's printed piecewise v_bar(i) has case bounds that do not match eq. (vdv) (at its own
   boundaries it gives v_bar_1 at the start and an imaginary root at the end). We use the
   kinematic envelope of eq. (vdv) it describes: the speed from which braking at a_c just reaches
   v_bar_1 at the zone start, capped at v_bar_0:
   ``v_env(d) = min(v_bar_0, sqrt(v_bar_1^2 - 2 a_c d))`` for a distance d > 0 before the zone and
   ``v_bar_1`` inside it. On the paper's nominal path (cruising at v_bar_0) this starts braking
   exactly delta_s = (v_bar_1^2 - v_bar_0^2) / (2 a_c) before the zone (eq. deltas).
2. Higher zone ahead ("similar approaches"): the limit is raised when the ego's front reaches the
   zone start (a step); the acceleration limits of each controller shape the speed-up.
3. Anticipation, IDM/W99: the distance is shortened by ``v * lead_time_s`` (default tau_a + one
   control period) so the lagging acceleration and the sampled control still arrive at or below
   v_bar_1. The MPC takes the paper's bound as printed: v_bar(i) at s~(i) of the constant-speed
   estimate, no anticipation (``mpc_anticipation_s = 0``) and no tightening (``mpc_margin_mps =
   0``). Its QP sees v only at whole steps of dt_h = 1 s and re-solves every 0.1 s, so the ego
   reaches a slower zone up to ~0.4 m/s above v_bar_1 and settles onto it from above (eq. vlim is
   soft: slack eps_2). Until stop 26 the MPC saw the bound one step later plus tau_a + 0.1 s
   (``mpc_anticipation_s = 1.375``) and 0.1 m/s below v_bar_1 (``mpc_margin_mps = 0.1``): the
   ego entered at or below v_bar_1, but it braked ~1.4 s early into every U-turn and fell behind
   the PV; offline behind the modified US06 PV that took MPC-C's headway from 3.02 to 3.39 s and
   MPC-U's from 2.77 to 2.99 s (paper 2.66 and 2.64; docs/fidelity.md, stop 26).
4. IDM/W99 switching: within delta_s (+ anticipation) of a lower zone the command is limited to
   the constant deceleration that reaches v_bar_1 at the zone, ``a_req = (v_bar_1^2 - v^2)/(2 d)``.
   On the nominal path a_req = a_c, which is the paper's u+ = min(u, a_c); from a lower speed it
   brakes only as hard as needed (the paper's min(u, a_c) would brake at a_c from any speed), it
   never overshoots v_bar_1, and it is a smooth function of the state (no chattering).
"""

from __future__ import annotations

import math

import numpy as np

from vilrt.control.following_params import SpeedLimitParams
from vilrt.control.interface import SpeedLimitAhead

#: Distance floor [m] for a_req so it stays finite right at the zone start.
_MIN_BRAKING_DISTANCE_M = 1.0


def braking_distance_m(v_from_mps: float, v_to_mps: float, a_c_mps2: float) -> float:
    """delta_s of eq. (deltas): distance to slow from v_from to v_to at a_c < 0 (0 if not slower)."""
    if v_to_mps >= v_from_mps:
        return 0.0
    return (v_to_mps * v_to_mps - v_from_mps * v_from_mps) / (2.0 * a_c_mps2)


def has_lower_zone_ahead(limits: SpeedLimitAhead) -> bool:
    return math.isfinite(limits.distance_m) and limits.v_next_mps < limits.v_now_mps


def moving_speed_limit(v_ego_mps: float, limits: SpeedLimitAhead, params: SpeedLimitParams,
                       dt_h_s: float, out: np.ndarray) -> np.ndarray:
    """v_bar(i) for i = 0..len(out)-1 (paper moving velocity constraint, choices 1-3 above; the
    MPC's ``mpc_anticipation_s`` and ``mpc_margin_mps`` of ``params``).

    Writes into ``out`` (no allocation besides small temporaries) and returns it. Invalid limit
    data (NaN, negative) is the caller's to flag; here a NaN next limit means "no change".
    """
    v_now = limits.v_now_mps
    v_next = limits.v_next_mps
    d = limits.distance_m
    out.fill(v_now)
    if not (math.isfinite(d) and math.isfinite(v_next)):
        return out
    v = max(v_ego_mps, 0.0)
    d_pred = d - v * dt_h_s * np.arange(out.shape[0])   # zone start seen from s~(i)
    if v_next < v_now:
        if params.mpc_anticipation_s > 0.0:  # choice 3: only ever makes braking earlier
            d_pred -= v * params.mpc_anticipation_s
        env = np.sqrt(np.maximum(v_next * v_next - 2.0 * params.a_c_mps2 * np.maximum(d_pred, 0.0), 0.0))
        np.minimum(env, v_now, out=out)
        out[d_pred <= 0.0] = v_next
        if params.mpc_margin_mps > 0.0:
            lowered = out < v_now
            out[lowered] = np.maximum(out[lowered] - params.mpc_margin_mps, 0.0)
    else:
        out[d_pred <= 0.0] = v_next                    # raised only once the ego is in the zone
    return out


def limit_switch(u_mps2: float, v_ego_mps: float, limits: SpeedLimitAhead,
                 params: SpeedLimitParams) -> tuple[float, bool]:
    """IDM/W99 switching law u+ (paper eq. after (deltas), choice 4). Returns (u+, active)."""
    if not has_lower_zone_ahead(limits):
        return u_mps2, False
    v = max(v_ego_mps, 0.0)
    d_eff = limits.distance_m - v * params.lead_time_s
    window = braking_distance_m(max(limits.v_now_mps, v), limits.v_next_mps, params.a_c_mps2)
    if d_eff > window:
        return u_mps2, False
    v1 = limits.v_next_mps
    a_req = (v1 * v1 - v * v) / (2.0 * max(d_eff, _MIN_BRAKING_DISTANCE_M))
    if a_req < u_mps2:
        return a_req, True
    return u_mps2, False


def zone_speed_limit(limits: SpeedLimitAhead) -> float:
    """The limit in force at the ego (v_0 of IDM/W99 desired speed)."""
    if math.isfinite(limits.distance_m) and limits.distance_m <= 0.0 and math.isfinite(limits.v_next_mps):
        return limits.v_next_mps
    return limits.v_now_mps
