"""When is a collision imminent? The rule-based baselines may brake beyond their comfortable
deceleration only then (see w99.py).

Definition: a collision with the PV is *imminent* when the ego, braking from now on at the
comfortable deceleration b (until it stands), would reach the PV while the PV keeps its current
acceleration a_r (until it stands, if a_r < 0). Both motions are piecewise quadratic, so the
smallest future gap is attained at t = 0, where the two speeds are equal, or where one of the
two stops; those candidate times are checked exactly (no time grid).
"""

from __future__ import annotations

import math


def _position(v_mps: float, a_mps2: float, t_s: float) -> float:
    """Distance travelled after t at constant acceleration a, standing still once v reaches 0."""
    if a_mps2 < 0.0:
        t_s = min(t_s, v_mps / -a_mps2)
    return v_mps * t_s + 0.5 * a_mps2 * t_s * t_s


def min_future_gap_m(gap_m: float, v_mps: float, a_mps2: float, v_pv_mps: float,
                     a_pv_mps2: float) -> float:
    """Smallest gap over the future when ego (v, a) and PV (v_pv, a_pv) hold their accelerations
    (a vehicle with a < 0 stops at v = 0 and stays). Speeds are taken as >= 0."""
    v, v_r = max(v_mps, 0.0), max(v_pv_mps, 0.0)
    t_stop = v / -a_mps2 if a_mps2 < 0.0 else math.inf
    t_stop_r = v_r / -a_pv_mps2 if a_pv_mps2 < 0.0 else math.inf
    candidates = [0.0, t_stop, t_stop_r]
    if a_mps2 != a_pv_mps2:
        t_equal = (v_r - v) / (a_mps2 - a_pv_mps2)
        if 0.0 < t_equal < min(t_stop, t_stop_r):
            candidates.append(t_equal)
    return min(gap_m + _position(v_r, a_pv_mps2, t) - _position(v, a_mps2, t)
               for t in candidates if math.isfinite(t))


def collision_imminent(gap_m: float, v_mps: float, v_pv_mps: float, a_pv_mps2: float,
                       comfort_decel_mps2: float) -> bool:
    """True when braking at ``comfort_decel_mps2`` (> 0) would not keep the ego off the PV."""
    return min_future_gap_m(gap_m, v_mps, -comfort_decel_mps2, v_pv_mps, a_pv_mps2) <= 0.0
